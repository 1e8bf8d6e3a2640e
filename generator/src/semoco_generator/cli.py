"""``semoco-generator``: train, export, sample and evaluate the dual-axis models.

Commands (each has ``--help``)::

    fit       --config lite|base|tiny|FILE [--data.packet_dir DIR --data.text_store DIR ...]
              train (Lightning CLI; YAML configs; --ckpt_path CKPT resumes)
    validate  --config CONFIG --ckpt_path CKPT        validation loss of a checkpoint
    export    CKPT --out model/ [--packets DIR]       model.safetensors + config.json
    sample    --model model/ --codec codec/ --text "..." [--prompts FILE] [--seconds S]
              [--cfg 3.0] [--num-samples K] [--seed N] --out out/   packets, .npz, .bvh, .gif, index.json
    prepare-prediction --codec codec/ --corpus corpus/ --out predpackets/   predictor training windows
    predict   --model predictor/ --codec codec/ --motion clip.npz|clip.bvh [--observe 0.5] [--seconds 2]
              [--num-samples K] [--seed N] [--start S] [--temperature 0.9] [--top-p 0.9] --out out/
              continue an observed motion
    evaluate  --model model/ --codec codec/ --evaluator evaluator/ --packets packets/ --corpus corpus/
              --text-store textfeats/ --split test [--repeats 30] [--mode regenerate|once] --out report.json
    evaluate-motions DIR --format npz|bvh|hml-joints [--map MAP] --evaluator evaluator/ --corpus corpus/
              --text-store textfeats/ --split test --out report.json   score another model's motions
    evaluate-prediction --model predictor/ --codec codec/ --corpus corpus/ --split test|val [--samples 50]
              [--temperature 0.9] [--top-p 0.9] --out report.json    ADE/FDE, minADE/minFDE, APD, baselines, ceiling
    serve     --model model/ --codec codec/ [--predictor predictor/ --corpus corpus/] [--host H] [--port P]
              a local web page: type a prompt, watch the motion stream in 3D as it is sampled

User errors (missing or mismatched inputs) exit with status 2 and one line
naming the file; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from semoco_generator import __version__
from semoco_generator.options import add_precision_option
from semoco_generator.train.lightning_cli import run_lightning
from semoco_motion.corpus.shard_source import SOURCE_HELP
from semoco_motion.errors import MotionInputError
from semoco_motion.train.console import console_parser, run_console

if TYPE_CHECKING:
    from semoco_generator.infer.sampling import SamplingConfig


def _print(obj: dict) -> None:
    print(json.dumps(obj, indent=1))


def _export(a: argparse.Namespace) -> int:
    from semoco_generator.export.write import export_checkpoint

    meta = export_checkpoint(a.checkpoint, a.out, packet_dir=a.packets)
    _print({"out": str(a.out), "model_id": meta["model_id"], "codec_id": meta["codec"]["id"],
            "text_encoder": meta["text_encoder"]["id"], "step": meta["training"]["global_step"]})  # fmt: skip
    return 0


def add_export_command(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser(
        "export",
        help="training checkpoint -> model/ (model.safetensors + config.json)",
        description="Reads a checkpoint of `semoco-generator fit` and the train split of its packets (for the "
        "canonical start anchor); writes model/model.safetensors and model/config.json.",
    )
    e.add_argument("checkpoint", help="Lightning checkpoint of `semoco-generator fit` (reads)")
    e.add_argument("--out", required=True, help="model directory to write")
    e.add_argument(
        "--packets",
        default=None,
        help="packet cache whose train split gives the canonical anchor (default: the one trained on)",
    )
    e.set_defaults(func=_export)


def read_prompts(text: str | None, prompts_file: str | None) -> list[str]:
    """``--text`` and/or ``--prompts FILE`` (one prompt per line; blank lines and ``#`` comments skipped)."""
    prompts = [text] if text is not None else []
    if prompts_file is not None:
        path = Path(prompts_file)
        if not path.is_file():
            raise MotionInputError(f"{path}: no such prompt file")
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError as e:
            raise MotionInputError(f"{path}: not UTF-8 text ({e.reason})") from None
        from_file = [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
        if not from_file:
            raise MotionInputError(f"{path}: no prompts (one per line)")
        prompts += from_file
    if not prompts:
        raise MotionInputError("give a prompt with --text or a prompt file with --prompts")
    return prompts


def _sampling(a: argparse.Namespace) -> SamplingConfig:
    """The :class:`SamplingConfig` of ``--cfg`` (1 = no guidance where the command has none),
    ``--temperature`` and ``--top-p``; the command's options check it."""
    from semoco_generator.infer.sampling import SamplingConfig

    return SamplingConfig(cfg_scale=getattr(a, "cfg", 1.0), temperature=a.temperature, top_p=a.top_p)


def _sample(a: argparse.Namespace) -> int:
    from semoco_generator.infer.text_to_motion import sample_to_dir
    from semoco_generator.options import SampleOptions

    options = SampleOptions(a.model, a.codec, tuple(read_prompts(a.text, a.prompts)), a.out, seconds=a.seconds,
                            sampling=_sampling(a), num_samples=a.num_samples, seed=a.seed,
                            text_encoder=a.text_encoder, device=a.device,
                            precision=a.precision)  # fmt: skip
    index = sample_to_dir(options)
    for e in index["samples"]:
        print(f"{a.out}/{e['files']['gif']}: {e['seconds']:.2f} s ({e['packets']} packets)  {e['prompt']!r}")
    return 0


def add_sample_command(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "sample",
        help="text -> motion: packets, .npz, .bvh and .gif per sample, plus index.json",
        description="Reads an exported text-to-motion model and the codec its packets came from; encodes the "
        "prompts with the model's text encoder; writes per sample PREFIX.packets.npz, PREFIX.npz, PREFIX.bvh, "
        "PREFIX.gif (titled with the prompt) and out/index.json. Without --seconds a sample ends at EOS.",
    )
    s.add_argument("--model", required=True, help="exported generator (semoco-generator export)")
    s.add_argument("--codec", required=True, help="exported codec the model's packets came from")
    s.add_argument("--text", default=None, help="one prompt")
    s.add_argument("--prompts", default=None, help="a UTF-8 file with one prompt per line (# comments)")
    s.add_argument(
        "--seconds", type=float, default=None, help="forced length in seconds (default: stop at EOS)"
    )
    add_sampling_options(s, guidance=True)
    s.add_argument("--num-samples", type=int, default=1, help="samples per prompt")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--text-encoder", default=None,
                   help="encoder spec when its weights live in a local folder (t5:/path); default: from the model")  # fmt: skip
    s.add_argument("--device", default="cpu")
    add_precision_option(s)
    s.add_argument("--out", required=True, help="output folder")
    s.set_defaults(func=_sample)


def _source_seconds(text: str) -> tuple[str, float]:
    """``SOURCE=SECONDS`` (``--source-stride mocap=0.08``) -> ``("mocap", 0.08)``."""
    source, sep, value = text.partition("=")
    try:
        if not sep or not source:
            raise ValueError
        return source, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SOURCE=SECONDS, e.g. mocap=0.08") from None


def _prepare_prediction(a: argparse.Namespace) -> int:
    from semoco_generator.options import PrepareOptions
    from semoco_generator.train.prediction_data import prepare_prediction

    options = PrepareOptions(a.codec, a.corpus, a.out, splits=tuple(a.splits), observe_seconds=a.observe,
                             stride_seconds=a.stride, source_strides=dict(a.source_stride),
                             max_future_seconds=a.max_future, max_clips=a.max_clips, shard_mb=a.shard_mb,
                             overwrite=a.overwrite, device=a.device)  # fmt: skip
    meta = prepare_prediction(options)
    _print({"out": str(a.out), "codec_id": meta["codec"]["id"], "counts": meta["counts"]})
    return 0


def _predict(a: argparse.Namespace) -> int:
    from semoco_generator.infer.prediction import predict_to_dir
    from semoco_generator.options import PredictOptions

    options = PredictOptions(a.model, a.codec, a.motion, a.out, observe=a.observe, seconds=a.seconds,
                             num_samples=a.num_samples, seed=a.seed, start=a.start, joint_map=a.map, scale=a.scale,
                             sampling=_sampling(a), device=a.device,
                            precision=a.precision)  # fmt: skip
    index = predict_to_dir(options)
    for e in index["samples"]:
        print(f"{a.out}/{e['files']['gif']}: {e['observed_frames']} + {e['predicted_frames']} frames")
    print(
        f"{a.out}/{index['gif']}: the samples side by side (sample {index['consensus']}, the consensus, first)"
    )
    return 0


def _evaluate_prediction(a: argparse.Namespace) -> int:
    from semoco_generator.eval.prediction import ROWS, evaluate_prediction
    from semoco_generator.options import EvaluatePredictionOptions

    options = EvaluatePredictionOptions(a.model, a.codec, a.corpus, a.out, split=a.split, samples=a.samples,
                                        observe=a.observe, seconds=a.seconds, start_every=a.start_every,
                                        max_clips=a.max_clips, seed=a.seed, sampling=_sampling(a),
                                        device=a.device)  # fmt: skip
    report = evaluate_prediction(options)
    overall = {p: {r: v["overall"][r].get("ADE_smpl22") for r in ROWS} for p, v in report["results"].items()}
    _print({"out": str(a.out), "split": report["split"], "clips": report["clips"],
            "temperature": report["sampling"]["temperature"], "top_p": report["sampling"]["top_p"],
            "ADE_smpl22_m": overall})  # fmt: skip
    return 0


def add_prediction_commands(sub: argparse._SubParsersAction) -> None:
    """``prepare-prediction``, ``predict`` and ``evaluate-prediction`` (the motion predictor)."""
    p = sub.add_parser(
        "prepare-prediction",
        help="corpus -> prediction windows: prefix encoded on its own + future packets (predictor training)",
        description="Reads the codec and the corpus's train and val splits (never test); for windows starting "
        "every --stride seconds writes the observed prefix's packets (cut, canonicalised and encoded alone), the "
        "future packets (the window encoded in the prefix's frame) and the observed anchor, as shards + meta.json.",
    )
    p.add_argument("--codec", required=True, help="exported codec")
    p.add_argument(
        "--corpus", required=True, help=f"corpus built by `semoco-motion corpus build`: {SOURCE_HELP}"
    )
    p.add_argument("--out", required=True, help="output folder (predpackets/)")
    p.add_argument("--splits", nargs="+", default=["train", "val"], help="splits to prepare (never test)")
    p.add_argument("--observe", type=float, default=0.5, help="observed seconds (1 + 4k frames)")
    p.add_argument("--stride", type=float, default=1.0, help="seconds between window starts")
    p.add_argument(
        "--source-stride",
        type=_source_seconds,
        action="append",
        default=[],
        metavar="SOURCE=S",
        help="the clips of SOURCE (meta source, e.g. mocap) start a window every S seconds instead; "
        "repeatable",
    )
    p.add_argument("--max-future", type=float, default=None, help="cap the future at this many seconds")
    p.add_argument("--max-clips", type=int, default=None, help="at most this many clips per split")
    p.add_argument("--shard-mb", type=float, default=64.0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=_prepare_prediction)

    r = sub.add_parser(
        "predict",
        help="continue an observed motion: .npz, .bvh and .gif per sample, samples side by side",
        description="Reads a prediction model, its codec and a motion (.npz, or .bvh: SOMA77 as it is, else retargeted with --map); "
        "observes --observe seconds from --start, samples --num-samples continuations of --seconds and writes "
        "sample-KK.npz/.bvh/.gif, samples.gif (observed frames grey) and index.json into --out.",
    )
    r.add_argument("--model", required=True, help="exported prediction model")
    r.add_argument("--codec", required=True, help="exported codec the model's packets came from")
    r.add_argument("--motion", required=True, help="a .npz motion (semoco-motion/1) or a .bvh file")
    r.add_argument("--observe", type=float, default=0.5, help="observed seconds (1 + 4k frames at 50 fps)")
    r.add_argument("--seconds", type=float, default=2.0, help="predicted seconds")
    r.add_argument("--start", type=float, default=0.0, help="seconds into the clip where observing starts")
    r.add_argument("--num-samples", type=int, default=3)
    r.add_argument("--seed", type=int, default=0)
    add_sampling_options(r)
    r.add_argument("--map", default=None,
                   help="BVH joint map, as `semoco-motion import` (default: a SOMA77 file as it is, any other cmu)")  # fmt: skip
    r.add_argument("--scale", type=float, default=1.0, help="BVH units -> metres")
    r.add_argument("--device", default="cpu")
    add_precision_option(r)
    r.add_argument("--out", required=True, help="output folder")
    r.set_defaults(func=_predict)

    e = sub.add_parser(
        "evaluate-prediction",
        help="ADE/FDE, minADE_K/minFDE_K, APD beside zero/constant velocity and the codec ceiling",
        description="Reads a prediction model, its codec and a corpus split; writes the JSON report and a "
        "markdown table (same name, .md).",
    )
    e.add_argument("--model", required=True)
    e.add_argument("--codec", required=True)
    e.add_argument("--corpus", required=True)
    e.add_argument("--split", default="test", help="corpus split (choose sampling settings on val)")
    e.add_argument("--samples", type=int, default=50, help="samples per observed prefix (minADE_K, APD)")
    e.add_argument("--observe", type=float, default=0.5)
    e.add_argument("--seconds", type=float, default=2.0)
    e.add_argument("--start-every", type=float, default=2.5, help="seconds between inside start points")
    e.add_argument("--max-clips", type=int, default=None, help="evaluate the first N clips only")
    e.add_argument("--seed", type=int, default=0)
    add_sampling_options(e)
    e.add_argument("--device", default="cpu")
    e.add_argument("--out", required=True, help="report.json (the table goes beside it as .md)")
    e.set_defaults(func=_evaluate_prediction)


def add_sampling_options(parser: argparse.ArgumentParser, guidance: bool = False) -> None:
    """``--temperature`` and ``--top-p`` (and, with ``guidance``, ``--cfg``) of the commands that sample:
    ``sample``, ``predict``, ``evaluate-prediction`` (checked by
    :func:`semoco_generator.infer.sampling.check_sampling`; no greedy decoding)."""
    from semoco_generator.infer.sampling import SamplingConfig

    if guidance:
        parser.add_argument("--cfg", type=float, default=SamplingConfig.cfg_scale,
                            help="classifier-free guidance scale s >= 0: uncond + s (cond - uncond); 1 = no "
                            "guidance, above 1 guides harder, 0 = the null text alone (default 3.0)")  # fmt: skip
    parser.add_argument("--temperature", type=float, default=SamplingConfig.temperature,
                        help="sampling temperature, > 0 (choose it on a validation split)")  # fmt: skip
    parser.add_argument("--top-p", type=float, default=SamplingConfig.top_p,
                        help="nucleus: keep the likeliest codes up to this probability, in (0, 1]")  # fmt: skip


def _evaluate(a: argparse.Namespace) -> int:
    from semoco_generator.eval.text_to_motion import evaluate_generator
    from semoco_generator.options import EvaluateOptions

    options = EvaluateOptions(a.model, a.codec, a.evaluator, a.packets, a.corpus, a.text_store, split=a.split,
                              out_path=a.out, repeats=a.repeats, mode=a.mode, max_clips=a.max_clips,
                              captions_per_clip=a.captions_per_clip, gallery_size=a.gallery_size,
                              clips_per_repeat=a.clips_per_repeat or None, batch_size=a.batch_size, seed=a.seed,
                              evaluator_text_store=a.evaluator_text_store, device=a.device,
                              precision=a.precision)  # fmt: skip
    report = evaluate_generator(options)
    rows = report["results"]["overall"]["rows"]
    _print({"out": str(a.out), "table": report["files"]["table"], "mode": report["mode"],
            "gallery_draw": report["gallery_draw"]["overall"],
            **{m: {r: v[m]["mean"] for r, v in rows.items() if v[m]} for m in ("R@3", "FID")}})  # fmt: skip
    return 0


def add_evaluate_command(sub: argparse._SubParsersAction) -> None:
    """``evaluate``: the text-to-motion report (real, codec, model and null-text rows)."""
    e = sub.add_parser(
        "evaluate",
        help="text-to-motion report: FID, R@k, MedR, MM-Dist, Align, Diversity, FootSkate, Jerk for real, codec, "
        "model and null-text rows",
        description="Reads an exported text-to-motion model, its codec, an independent evaluator, the packet "
        "cache, the corpus and the caption features of a split; writes the JSON report and a markdown table "
        "(same name, .md). Ground-truth lengths are forced; the model decodes from its canonical anchor.",
    )
    e.add_argument("--model", required=True, help="exported generator (semoco-generator export)")
    e.add_argument("--codec", required=True, help="exported codec the model's packets came from")
    e.add_argument(
        "--evaluator", required=True, help="exported retrieval evaluator (not the codec's teacher)"
    )
    e.add_argument(
        "--packets", required=True, help=f"packet cache of the corpus (semoco-tokenizer cache): {SOURCE_HELP}"
    )
    e.add_argument(
        "--corpus", required=True, help=f"corpus (ground-truth joints, captions, sources): {SOURCE_HELP}"
    )
    e.add_argument("--text-store", required=True, help="caption features of the model's text encoder")
    e.add_argument("--evaluator-text-store", default=None,
                   help="caption features of the evaluator's encoder, when it is not the model's")  # fmt: skip
    e.add_argument("--split", default="test")
    e.add_argument(
        "--repeats", type=int, default=30, help="repeats (mean and sample std over them; default 30)"
    )
    e.add_argument("--mode", choices=("regenerate", "once"), default="regenerate",
                   help="regenerate per repeat (the paper's protocol) or sample each caption once (cheaper)")  # fmt: skip
    e.add_argument("--captions-per-clip", type=int, default=None,
                   help="--mode once: sample only the first K captions of a clip (galleries draw among them)")  # fmt: skip
    e.add_argument("--max-clips", type=int, default=None, help="evaluate the first N clips only")
    e.add_argument("--gallery-size", type=int, default=32,
                   help="R-precision gallery: 1 true + N-1 others of distinct labels (default 32, the paper's)")  # fmt: skip
    e.add_argument("--clips-per-repeat", type=int, default=256,
                   help="clips each repeat draws per block, as galleries of distinct labels (default 256, the "
                   "paper's: 8 galleries of 32); 0: as many whole galleries as a block fills; a block that cannot "
                   "fill the draw uses one gallery of all its distinct labels")  # fmt: skip
    e.add_argument("--batch-size", type=int, default=32, help="prompts per sampling call")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--device", default="cpu")
    add_precision_option(e)
    e.add_argument("--out", required=True, help="report.json (the table goes beside it as .md)")
    e.set_defaults(func=_evaluate)


def _evaluate_motions(a: argparse.Namespace) -> int:
    from semoco_generator.eval.foreign import EvaluateMotionsOptions, evaluate_motions

    options = EvaluateMotionsOptions(a.motions, a.evaluator, a.corpus, a.text_store, fmt=a.format, split=a.split,
                                     out_path=a.out, joint_map=a.map, scale=a.scale, fps=a.fps, repeats=a.repeats,
                                     gallery_size=a.gallery_size, clips_per_repeat=a.clips_per_repeat or None,
                                     seed=a.seed, device=a.device)  # fmt: skip
    report = evaluate_motions(options)
    rows = report["results"]["overall"]["rows"]
    _print({"out": str(a.out), "table": report["files"]["table"], "retargeted_from": report["retargeted_from"],
            "gallery_draw": report["gallery_draw"]["overall"],
            **{m: {r: v[m]["mean"] for r, v in rows.items() if v[m]} for m in ("R@3", "FID")}})  # fmt: skip
    return 0


def add_evaluate_motions_command(sub: argparse._SubParsersAction) -> None:
    """``evaluate-motions``: another model's motions scored with ``evaluate``'s table."""
    from semoco_generator.eval.foreign import FORMATS, HML_FPS, PROMPTS_FILE

    e = sub.add_parser(
        "evaluate-motions",
        help="score a folder of generated motions (ours, BVH, or HumanML3D SMPL-22 joints) with evaluate's table",
        description=f'Reads DIR/{PROMPTS_FILE} ({{FILE: {{"clip": KEY, "prompt": TEXT}}}}, or {{FILE: TEXT}} with '
        "the clip FILE's stem) and one motion file per entry; converts each to SOMA77 at 50 fps (BVH through the "
        "joint map, SMPL-22 joint arrays by position-based retargeting) and scores it against the corpus clips "
        "in the evaluator's space; writes the JSON report and a markdown table (same name, .md).",
    )
    e.add_argument("motions", help=f"folder with {PROMPTS_FILE} and the motion files")
    e.add_argument("--format", choices=FORMATS, required=True,
                   help="npz: our motion files; bvh: BVH files; hml-joints: .npy [T, 22, 3] SMPL-22 positions")  # fmt: skip
    e.add_argument("--map", default=None,
                   help="bvh: joint map, as `semoco-motion import` (default: a SOMA77 file as it is, any other cmu)")  # fmt: skip
    e.add_argument("--scale", type=float, default=1.0, help="bvh: file units -> metres")
    e.add_argument(
        "--fps", type=float, default=None, help=f"hml-joints: frame rate of the arrays (default {HML_FPS:g})"
    )
    e.add_argument("--evaluator", required=True, help="exported retrieval evaluator")
    e.add_argument("--corpus", required=True, help="corpus holding the clips the motions were generated for")
    e.add_argument("--text-store", required=True, help="prompt features of the evaluator's text encoder")
    e.add_argument("--split", default="test")
    e.add_argument(
        "--repeats", type=int, default=30, help="repeats (mean and sample std over them; default 30)"
    )
    e.add_argument(
        "--gallery-size", type=int, default=32, help="R-precision gallery of distinct labels (default 32)"
    )
    e.add_argument("--clips-per-repeat", type=int, default=256,
                   help="clips each repeat draws per block (default 256, the paper's); 0: as many whole galleries "
                   "as a block fills")  # fmt: skip
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--device", default="cpu")
    e.add_argument("--out", required=True, help="report.json (the table goes beside it as .md)")
    e.set_defaults(func=_evaluate_motions)


def build_parser() -> argparse.ArgumentParser:
    p, sub = console_parser("semoco-generator", __version__, __doc__)
    add_export_command(sub)
    add_sample_command(sub)
    add_evaluate_command(sub)
    add_evaluate_motions_command(sub)
    add_prediction_commands(sub)
    from semoco_generator.serve.cli import add_serve_command

    add_serve_command(sub)
    for name in INFERENCE_COMMANDS:
        add_threads_option(sub.choices[name])
    return p


#: Commands that sample: their many small matrix products run fastest on one thread for the tiny
#: models (several times faster than two threads of a busy machine); big models want more.
INFERENCE_COMMANDS = ("sample", "evaluate", "evaluate-motions", "predict", "evaluate-prediction", "serve")


def add_threads_option(parser: argparse.ArgumentParser) -> None:
    """``--threads N``: torch's CPU threads for this command (default: torch's own choice)."""
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: torch's; 1 is fastest for the tiny demo models)")  # fmt: skip
    func = parser.get_default("func")

    def with_threads(a: argparse.Namespace) -> int:
        if a.threads is not None:
            if a.threads < 1:
                raise MotionInputError(f"--threads {a.threads}: must be at least 1")
            import torch

            torch.set_num_threads(a.threads)
        return func(a)

    parser.set_defaults(func=with_threads)


def main(argv: list[str] | None = None) -> int:
    """The console script (:func:`semoco_motion.train.console.run_console`): user errors exit 2 with one line."""
    return run_console(
        "semoco-generator", list(sys.argv[1:] if argv is None else argv), build_parser, run_lightning
    )


if __name__ == "__main__":
    sys.exit(main())
