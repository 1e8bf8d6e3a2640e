#!/usr/bin/env bash
# The whole pipeline on the embedded default corpus (`make demo`). Every stage writes under $DEMO_DIR.
set -euo pipefail
DEMO_DIR=${DEMO_DIR:-runs/demo}
BVH_DIR=/usr/share/assimp/models/BVH
# Bandai-Namco-Research-Motiondataset-2 (real, labelled takes): its dataset-2.tar.xz, a folder holding
# it, the unpacked folder or a git clone of its repository (docs/data.md); DEMO_BANDAI_SHARE of its
# training takes (its val and test takes are the same whatever the share)
BANDAI=${BANDAI:-$(cd "$(dirname "$0")/.." && pwd)/../shared/data/bandai-namco-2}
DEMO_BANDAI_SHARE=${DEMO_BANDAI_SHARE:-0.25}
# What fits the 30 minutes on two cores: the tokenizer's tiny.yaml for 1,800 of its 2,400 steps and
# the predictor's predictor_tiny.yaml for 1,000 of its 2,000 (each cosine schedule scaled to the
# shorter run), the predictor scored with 10 samples per window (the paper: 50). The configs' full
# runs: DEMO_TOKENIZER_STEPS=2400 DEMO_PREDICTOR_STEPS=2000 DEMO_PREDICTOR_SAMPLES=20 (about 40 min)
DEMO_TOKENIZER_STEPS=${DEMO_TOKENIZER_STEPS:-1800}
DEMO_PREDICTOR_STEPS=${DEMO_PREDICTOR_STEPS:-1000}
DEMO_PREDICTOR_SAMPLES=${DEMO_PREDICTOR_SAMPLES:-10}
mkdir -p "$DEMO_DIR"
export HF_HUB_OFFLINE=1

# Wall time of every stage (scripts/lanes.sh): `stage NAME` closes the previous one; the table is
# printed at the end and written to $DEMO_DIR/reports/timings.md. Stages that read only what is
# already built run side by side in two lanes, one thread each (the retrieval models; after the
# tokenizer, the generator and the motion predictor), their output prefixed by the lane's tag.
source "$(dirname "$0")/lanes.sh"
DEMO_T0=$(date +%s)
timings_init "$DEMO_DIR/reports/.timings.tsv"

echo "== 1. representation: CMU 01_01 -> SOMA77 / UMR499 -> back, side by side"
stage "1. representation (import, UMR round trip, GIF)"
if [ -f "$BVH_DIR/01_01.bvh" ]; then
    # the source on its own 31-joint skeleton (CMU units are 0.056444 m), and retargeted to SOMA77
    semoco-motion import "$BVH_DIR/01_01.bvh" --map none --raw --scale 0.056444 --out "$DEMO_DIR/cmu_01_01.source.npz"
    semoco-motion import "$BVH_DIR/01_01.bvh" --map cmu --out "$DEMO_DIR/cmu_01_01.npz"
    semoco-motion info "$DEMO_DIR/cmu_01_01.npz"
    semoco-motion umr encode "$DEMO_DIR/cmu_01_01.npz" --out "$DEMO_DIR/cmu_01_01.umr.npz"
    semoco-motion umr decode "$DEMO_DIR/cmu_01_01.umr.npz" --out "$DEMO_DIR/cmu_01_01.roundtrip.npz"
    semoco-motion render "$DEMO_DIR/cmu_01_01.source.npz" "$DEMO_DIR/cmu_01_01.npz" "$DEMO_DIR/cmu_01_01.roundtrip.npz" \
        --labels "CMU 01_01 (source BVH)" "retargeted to SOMA77" "UMR499 round trip" --title "CMU 01_01" \
        --out "$DEMO_DIR/cmu_01_01_roundtrip.gif"
else
    echo "NOTE: $BVH_DIR/01_01.bvh is absent (install the Debian package assimp-testmodels);"
    echo "      the real-data part of the demo is skipped."
fi
echo "== 2. corpus: synthetic text-paired clips (+ the Debian BVH recordings as a real source, + the Bandai-Namco-2 takes)"
# variety=0: the synthesizer's posture style off; at this scale it costs the tiny generator more than
# it gives (docs/experiments.md)
SOURCES=(--source "synthetic:${DEMO_SYNTHETIC:-800}:variety=0")
if [ -d "$BVH_DIR" ]; then
    # 8 s windows; 01_01 trains, but its last window (01_01#14.93-22.93) is the real validation motion;
    # 01_03 and Boxing_Toes are held out as real test clips
    SOURCES+=(--source "bvh:$BVH_DIR:window=8:name=mocap:split=scripts/demo_bvh_split.csv")
fi
if [ -e "$BANDAI" ]; then
    # each take one clip with three captions of its content and style; unpacked once (an archive)
    # into $DEMO_DIR/bandai-namco-2/
    echo "using $BANDAI: Bandai-Namco-Research-Motiondataset-2, training share $DEMO_BANDAI_SHARE"
    echo "  (Bandai-Namco-Research-Motiondataset, Bandai Namco Research Inc., CC BY-NC 4.0)"
    SOURCES+=(--source "bandai:$BANDAI:share=$DEMO_BANDAI_SHARE")
else
    echo "NOTE: $BANDAI is absent: the demo runs on the synthetic corpus (and the Debian BVH files) alone."
    echo "      To add the Bandai-Namco-2 takes: git clone https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
    echo "      and run with BANDAI=<that clone> (docs/data.md)."
fi
stage "2. corpus build"
if [ ! -f "$DEMO_DIR/corpus/manifest.json" ]; then
    semoco-motion corpus build "${SOURCES[@]}" --out "$DEMO_DIR/corpus" --workers 2
fi
semoco-motion corpus info "$DEMO_DIR/corpus"
# the seconds of each build phase (sources, synthesize, import, retarget, UMR, shards), for the README
mkdir -p "$DEMO_DIR/reports"
if [ -f "$DEMO_DIR/corpus/timings.json" ]; then cp "$DEMO_DIR/corpus/timings.json" "$DEMO_DIR/reports/corpus_build.json"; fi

echo "== 3. text features, the semantic teacher and the evaluator"
stage "3. text cache (MiniLM)"
semoco-motion text cache --corpus "$DEMO_DIR/corpus" --encoder minilm --out "$DEMO_DIR/textfeats"
# the teacher (tiny.yaml, 2 s crops: it describes 64-frame windows; the tokenizer distils it) beside
# the evaluator (tiny_evaluator.yaml, whole clips, another seed; the generator's evaluation reads
# it), one thread each
retrieval_model() {  # ROLE CONFIG
    stage "3. retrieval fit + export: $1"
    if [ ! -f "$DEMO_DIR/$1/model.safetensors" ]; then
        semoco-motion retrieval fit --config "$2" --corpus "$DEMO_DIR/corpus" --text-store "$DEMO_DIR/textfeats" \
            --set threads=1 --out "$DEMO_DIR/runs/$1"
        semoco-motion retrieval export "$DEMO_DIR/runs/$1/checkpoints/best.ckpt" --out "$DEMO_DIR/$1"
    fi
}
retrieval_report() {  # ROLE REPORT_NAME
    stage "3. retrieval evaluate: $1"
    mkdir -p "$DEMO_DIR/reports"
    OMP_NUM_THREADS=1 semoco-motion retrieval evaluate --model "$DEMO_DIR/$1" --corpus "$DEMO_DIR/corpus" --split test \
        --text-store "$DEMO_DIR/textfeats" --out "$DEMO_DIR/reports/$2.json"
}
teacher_lane() {
    retrieval_model teacher tiny
    retrieval_report teacher retrieval_teacher
}
evaluator_lane() {
    retrieval_model evaluator tiny_evaluator
    retrieval_report evaluator retrieval
}
lane teacher teacher_lane
lane evaluator evaluator_lane
join_lanes "3. teacher beside evaluator (wall)"

echo "== 4. SeMoCo tokenizer: train (tiny.yaml), export, cache packets (its test report runs in the generator's lane)"
stage "4. tokenizer fit + export"
if [ ! -f "$DEMO_DIR/codec/model.safetensors" ]; then
    semoco-tokenizer fit --config tiny --data.corpus_dir "$DEMO_DIR/corpus" --model.teacher_dir "$DEMO_DIR/teacher" \
        --trainer.default_root_dir "$DEMO_DIR/tokenizer" --trainer.logger.init_args.save_dir "$DEMO_DIR/tokenizer" \
        --trainer.max_steps "$DEMO_TOKENIZER_STEPS"
    best=$(ls -t "$DEMO_DIR"/tokenizer/tiny/version_*/checkpoints/best-*.ckpt | head -n 1)
    semoco-tokenizer export "$best" --out "$DEMO_DIR/codec"
    # training curves of this run: loss (training, validation) and codebook perplexity per column
    mkdir -p "$DEMO_DIR/reports"
    semoco-tokenizer plot "$(dirname "$(dirname "$best")")" --out "$DEMO_DIR/reports"
fi
stage "4. tokenizer packet cache"
semoco-tokenizer cache --codec "$DEMO_DIR/codec" --corpus "$DEMO_DIR/corpus" --out "$DEMO_DIR/packets" --overwrite
# The tokenizer's test report and its CMU 01_01 GIF run in the generator's lane (it ends minutes
# before the predictor's), on that lane's one thread
tokenizer_report() {
    echo "== 4. SeMoCo tokenizer: test reconstruction report, CMU 01_01 encoded and decoded"
    stage "4. tokenizer evaluate"
    semoco-tokenizer evaluate --codec "$DEMO_DIR/codec" --corpus "$DEMO_DIR/corpus" --split test \
        --teacher "$DEMO_DIR/teacher" --out "$DEMO_DIR/reports/tokenizer.json"
    if [ -d "$BVH_DIR" ]; then
        # how near the training split's poses come to the held-out recordings' (a codec trained on
        # the split reconstructs a clip no better than this distance: docs/data.md, "Coverage")
        stage "4. pose coverage of the real test clips"
        semoco-motion corpus coverage "$DEMO_DIR/corpus" --split test --source mocap \
            --out "$DEMO_DIR/reports/coverage.json"
    fi
    # tokenize one motion file and look at what the codes give back, level by level
    stage "4. encode / decode CMU 01_01, GIF"
    if [ -f "$DEMO_DIR/cmu_01_01.npz" ]; then
        semoco-tokenizer encode "$DEMO_DIR/cmu_01_01.npz" --codec "$DEMO_DIR/codec" --out "$DEMO_DIR/cmu_01_01.packets.npz"
        semoco-tokenizer decode "$DEMO_DIR/cmu_01_01.packets.npz" --codec "$DEMO_DIR/codec" --out "$DEMO_DIR/cmu_01_01.codec.npz"
        semoco-tokenizer decode "$DEMO_DIR/cmu_01_01.packets.npz" --codec "$DEMO_DIR/codec" --levels 0 \
            --out "$DEMO_DIR/cmu_01_01.semantic_only.npz"
        semoco-motion render "$DEMO_DIR/cmu_01_01.npz" "$DEMO_DIR/cmu_01_01.codec.npz" "$DEMO_DIR/cmu_01_01.semantic_only.npz" \
            --labels "CMU 01_01" "SeMoCo, 16 codes" "semantic code only" --title "SeMoCo reconstruction" \
            --max-frames 500 --out "$DEMO_DIR/cmu_01_01_codec.gif"
    fi
}

# The generator and the motion predictor read only the codec, the packets and the corpus: side by
# side, one thread each (the generator's tiny.yaml asks for two threads when it runs alone)
# (one command per line, not `a && b`: set -e does not stop inside a function run left of &&)
generator_lane() {
    export OMP_NUM_THREADS=1  # every command of this lane on one thread
    tokenizer_report
    echo "== 5. dual-axis generator: train (tiny.yaml), export, sample prompts, evaluate text-to-motion"
    stage "5. generator fit + export"
    if [ ! -f "$DEMO_DIR/model/model.safetensors" ]; then
        semoco-generator fit --config tiny --threads 1 --data.packet_dir "$DEMO_DIR/packets" --data.text_store "$DEMO_DIR/textfeats" \
            --trainer.default_root_dir "$DEMO_DIR/generator" --trainer.logger.init_args.save_dir "$DEMO_DIR/generator" \
            ${DEMO_GENERATOR_STEPS:+--trainer.max_steps "$DEMO_GENERATOR_STEPS"}
        best=$(ls -t "$DEMO_DIR"/generator/tiny/version_*/checkpoints/best-*.ckpt | head -n 1)
        semoco-generator export "$best" --out "$DEMO_DIR/model"
    fi
    stage "5. generator sample"
    semoco-generator sample --threads 1 --model "$DEMO_DIR/model" --codec "$DEMO_DIR/codec" --prompts scripts/demo_prompts.txt \
        --seconds 6 --seed 7 --out "$DEMO_DIR/samples"
    stage "5. generator evaluate"
    semoco-generator evaluate --threads 1 --model "$DEMO_DIR/model" --codec "$DEMO_DIR/codec" --evaluator "$DEMO_DIR/evaluator" \
        --packets "$DEMO_DIR/packets" --corpus "$DEMO_DIR/corpus" --text-store "$DEMO_DIR/textfeats" --split test \
        --mode once --captions-per-clip 1 --batch-size 64 --repeats 30 --out "$DEMO_DIR/reports/generator.json"
    cat "$DEMO_DIR/reports/generator.md"
}
predictor_lane() {
    export OMP_NUM_THREADS=1  # every command of this lane on one thread
    echo "== 6. motion predictor: prediction windows, train (predictor_tiny.yaml), export, evaluate, predict GIFs"
    stage "6. predictor windows (prefix encoded alone)"
    if [ ! -f "$DEMO_DIR/predpackets/meta.json" ]; then
        # windows of every train and val clip every 1 s, and of the real training recordings at every
        # packet (0.08 s), so that real prefixes weigh at all (docs/experiments.md)
        semoco-generator prepare-prediction --codec "$DEMO_DIR/codec" --corpus "$DEMO_DIR/corpus" --out "$DEMO_DIR/predpackets" \
            --stride 1 --source-stride mocap=0.08 --max-future 4 ${DEMO_PREDICTOR_CLIPS:+--max-clips "$DEMO_PREDICTOR_CLIPS"}
    fi
    stage "6. predictor fit + export"
    if [ ! -f "$DEMO_DIR/predictor/model.safetensors" ]; then
        semoco-generator fit --config predictor_tiny --data.prediction_dir "$DEMO_DIR/predpackets" \
            --trainer.default_root_dir "$DEMO_DIR/predictor_run" --trainer.logger.init_args.save_dir "$DEMO_DIR/predictor_run" \
            --trainer.max_steps "$DEMO_PREDICTOR_STEPS"
        best=$(ls -t "$DEMO_DIR"/predictor_run/predictor_tiny/version_*/checkpoints/best-*.ckpt | head -n 1)
        semoco-generator export "$best" --out "$DEMO_DIR/predictor"
    fi
    stage "6. predictor evaluate"
    # every clip of the test split with DEMO_PREDICTOR_SAMPLES samples (--samples; DEMO_PREDICTOR_EVAL_CLIPS=N
    # evaluates the first N only, a smaller and less reliable sample); one intra-op thread: a model this
    # small only loses time to thread hand-offs. Temperature 0.3, chosen on the validation split
    # (docs/experiments.md)
    PREDICT_TEMPERATURE=0.3
    semoco-generator evaluate-prediction --model "$DEMO_DIR/predictor" --codec "$DEMO_DIR/codec" --corpus "$DEMO_DIR/corpus" \
        --split test --samples "$DEMO_PREDICTOR_SAMPLES" ${DEMO_PREDICTOR_EVAL_CLIPS:+--max-clips "$DEMO_PREDICTOR_EVAL_CLIPS"} \
        --temperature "$PREDICT_TEMPERATURE" \
        --out "$DEMO_DIR/reports/prediction.json"
    cat "$DEMO_DIR/reports/prediction.md"
    stage "6. predictor GIFs"
    # a real recording (CMU 01_01, retargeted in stage 1), observed from 0 s and from 4 s
    if [ -f "$DEMO_DIR/cmu_01_01.npz" ]; then
        for start in 0 4; do
            semoco-generator predict --model "$DEMO_DIR/predictor" --codec "$DEMO_DIR/codec" \
                --motion "$DEMO_DIR/cmu_01_01.npz" --start "$start" --num-samples 3 --seed 7 --temperature "$PREDICT_TEMPERATURE" \
                --out "$DEMO_DIR/predictions/cmu_01_01_from_${start}s"
        done
    fi
}
lane generator generator_lane
lane predictor predictor_lane
join_lanes "5. + 6. generator beside predictor (wall)"

stage ""
timings_table "$DEMO_DIR/reports/timings.md" $(($(date +%s) - DEMO_T0))
echo "== stage timings (wall seconds; also in $DEMO_DIR/reports/timings.md; a stage whose outputs"
echo "   already existed was skipped and shows its check only)"
column -t -s '|' "$DEMO_DIR/reports/timings.md" 2>/dev/null | grep -v -- '^ *---' || cat "$DEMO_DIR/reports/timings.md"
echo "demo outputs are in $DEMO_DIR"
