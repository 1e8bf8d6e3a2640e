"""Generator evaluation: the four rows on a tiny real pipeline (corpus -> codec -> packets -> evaluator).

Module fixtures build, once: a synthetic corpus, hash-encoder caption features,
a briefly trained tiny evaluator (so that retrieval is well above chance), an
exported tiny codec whose codebooks are initialised from the corpus (no
training: an exported codec is what the evaluation needs), its packet cache,
and a random tiny generator with its export metadata.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.text import HashTextEncoder, build_text_store
from tests.generator.conftest import scoring_pipeline

TEXT_WIDTH = 16


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from semoco_motion.stats import NormStats
    from semoco_tokenizer.cache import CacheOptions, cache_packets
    from semoco_tokenizer.export import export_checkpoint
    from semoco_tokenizer.models import CodecConfig, SeMoCo

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("geneval")
    built = scoring_pipeline(root)
    corpus, text, evaluator = built["corpus"], built["text"], built["evaluator"]

    # codec: tiny architecture, codebooks initialised from the corpus's records, exported
    config = CodecConfig.tiny(semantic_dim=32)
    torch.manual_seed(0)
    codec = SeMoCo(config)
    stats = NormStats.load(corpus / "stats.json")
    from semoco_tokenizer.evaluate import iter_split

    windows = [torch.as_tensor(s["records"][:64]) for s in iter_split(corpus, "train", with_joints=False)]
    x = stats.normalize(torch.stack([w for w in windows if w.shape[0] == 64]).float())
    codec.train()
    with torch.no_grad():
        codec(x)
    state = {f"codec.{k}": v for k, v in codec.state_dict().items()}
    entry = {"codec_config": config.to_dict(), "stats": {"mean": torch.as_tensor(stats.mean),
             "std": torch.as_tensor(stats.std), "count": int(stats.count)},
             "teacher": {"dir": str(root / "no-teacher"), "id": "tmr-0000000000000000"}, "corpus": {}}  # fmt: skip
    torch.save({"semoco": entry, "state_dict": state, "global_step": 0}, root / "codec.ckpt")
    codec_dir = root / "codec"
    codec_meta = export_checkpoint(root / "codec.ckpt", codec_dir)
    packets = root / "packets"
    cache_packets(CacheOptions(codec_dir, corpus, packets))
    torch.set_num_threads(threads)
    return {"root": root, "corpus": corpus, "text": text, "evaluator": evaluator, "codec": codec_dir,
            "codec_meta": codec_meta, "packets": packets, "codec_ckpt": root / "codec.ckpt"}  # fmt: skip


def tiny_generator(pipeline: dict, seed: int = 0, out: Path | None = None):
    """A random tiny generator for the pipeline's codec, exported through ``semoco-generator export``'s code
    (a checkpoint in the training module's layout), and loaded back: ``(model, config.json dict)``."""
    from semoco_generator.export.load import load_generator
    from semoco_generator.export.write import export_checkpoint
    from semoco_generator.models import DualAxisLM, GeneratorConfig

    torch.manual_seed(seed)
    codec_meta = pipeline["codec_meta"]
    config = GeneratorConfig.tiny(codebook_sizes=tuple(codec_meta["packet"]["codebook_sizes"]), text_dim=TEXT_WIDTH,
                                  width=32, layers=1, ffn=64, depth_width=32, depth_layers=1, depth_ffn=64)  # fmt: skip
    model = DualAxisLM(config)
    data = {"codec_id": codec_meta["codec_id"], "packets": {"dir": str(pipeline["packets"])},
            "text_encoder": {"id": HashTextEncoder(TEXT_WIDTH).encoder_id, "width": TEXT_WIDTH}}  # fmt: skip
    entry = {"generator_config": config.to_dict(), "data": data}
    ckpt = pipeline["root"] / f"gen{seed}.ckpt"
    torch.save({"semoco_generator": entry, "state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
                "global_step": 0}, ckpt)  # fmt: skip
    out = out or pipeline["root"] / f"gen{seed}"
    export_checkpoint(ckpt, out)
    return load_generator(out)


def run_eval(
    pipeline: dict,
    out: Path,
    model=None,
    meta=None,
    text_store: Path | None = None,
    split: str = "test",
    **kw,
) -> dict:
    from semoco_generator.eval.text_to_motion import evaluate_generator
    from semoco_generator.options import EvaluateOptions

    if model is None:
        model, meta = tiny_generator(pipeline)
    args = dict(repeats=3, mode="once", gallery_size=8, batch_size=16, show_progress=False)
    args.update(kw)
    options = EvaluateOptions("model", pipeline["codec"], pipeline["evaluator"], pipeline["packets"],
                              pipeline["corpus"], text_store or pipeline["text"], split, out, **args)  # fmt: skip
    return evaluate_generator(options, model, meta)


@pytest.mark.slow
def test_four_rows_and_sanity(pipeline: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import semoco_generator.eval.text_to_motion as ev
    from semoco_motion.retrieval import RetrievalModel
    from semoco_motion.retrieval.evaluate import evaluate_retrieval

    calls = []
    real_sample = ev.sample_packets

    def spy(model, text, mask, settings, **kw):
        calls.append((kw["drop_text"].clone(), list(kw["lengths"]), settings))
        return real_sample(model, text, mask, settings, **kw)

    monkeypatch.setattr(ev, "sample_packets", spy)
    # the train split: the 150-step evaluator generalises little, but retrieves its training clips well,
    # so that agreement with its own report is a check of the pairing rather than of two chance levels
    # clips_per_repeat None: as many galleries of 8 as the split fills, the retrieval report's own draw
    report = run_eval(pipeline, tmp_path / "report.json", repeats=30, split="train", clips_per_repeat=None)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["results"] == json.loads(json.dumps(report["results"]))
    md = (tmp_path / "report.md").read_text()
    assert "mode: **once**" in md and "| model, null text |" in md and "| codec reconstruction |" in md

    counts = report["counts"]
    overall = report["results"]["overall"]
    assert counts["captioned_clips"] == overall["captioned_clips"] == overall["clips"] >= 16
    # once: one sample per caption, one null-text sample per clip
    assert counts["generated_samples"] == counts["captions"] + counts["clips"]
    assert report["evaluator"]["evaluator_id"].startswith("tmr-")
    assert report["sampling"]["cfg_scale"] == 4.0 and report["sampling"]["temperature"][0] == 0.9
    assert report["sampling"]["precision"] == "reference"  # the model object given, sampled as it is

    # the null-text samples have their text dropped (one per clip), the model's (one per caption) do not
    assert sum(int(d.sum()) for d, _, _ in calls) == counts["clips"]
    assert sum(int((~d).sum()) for d, _, _ in calls) == counts["captions"]
    assert all(s.cfg_scale == 4.0 for _, _, s in calls)
    # forced ground-truth lengths: every generated clip has its cached packet count
    assert sum(len(lengths) for _, lengths, _ in calls) == counts["generated_samples"]

    rows = overall["rows"]
    assert rows["real"]["FID"] is None and rows["codec"]["FID"]["mean"] > 0
    for name in ("model", "null_text"):
        for m in ("FID", "R@1", "R@3", "MedR", "MM-Dist", "Align", "Diversity", "FootSkate_m_s", "Jerk_m_s3"):
            assert rows[name][m] is not None and math.isfinite(rows[name][m]["mean"]), (name, m)
        assert rows[name]["R@3"]["n"] == 30
    assert rows["model"] != rows["null_text"]
    # the real row's R-precision agrees with the evaluator's own report on the split (same protocol)
    own = evaluate_retrieval(RetrievalModel.from_pretrained(pipeline["evaluator"]), pipeline["corpus"], "train",
                             pipeline["text"], gallery_size=8, repeats=30)  # fmt: skip
    for k in ("R@1", "R@3"):
        theirs, ours = own["gallery"]["t2m"][k], rows["real"][k]
        assert abs(theirs["mean"] - ours["mean"]) < 0.05 + 1.5 * max(theirs["std"], ours["std"]) / math.sqrt(
            30
        )
    assert rows["real"]["R@1"]["mean"] > 2 / 8  # twice chance: the agreement is not between two chance levels
    draw = report["gallery_draw"]["overall"]
    assert draw == overall["gallery_draw"] and draw["gallery_size"] == 8 and draw["chance"] == 1 / 8
    assert draw["clips_per_repeat"] == 8 * draw["galleries"] and draw["repeats"] == 30
    if draw["clips_per_repeat"] == overall["clips"]:  # every clip in every repeat: physics cannot vary
        assert rows["real"]["FootSkate_m_s"]["std"] < 1e-9 and rows["codec"]["Jerk_m_s3"]["std"] < 1e-9
    # the default: the paper's 256 clips per repeat, which this small split cannot fill, so one
    # whole-block gallery of its clips (each synthetic clip its own label)
    default = run_eval(pipeline, tmp_path / "default.json", repeats=2, split="train")
    whole = default["gallery_draw"]["overall"]
    assert whole["whole_block"] and whole["gallery_size"] == whole["clips_per_repeat"] == overall["clips"]
    assert default["protocol"]["clips_per_repeat"] == 256 and "ddof = 1" in default["protocol"]["std"]


@pytest.mark.slow
def test_regenerate_mode_and_reproducible(pipeline: dict, tmp_path: Path) -> None:
    a = run_eval(pipeline, tmp_path / "a.json", repeats=2, mode="regenerate", max_clips=10)
    b = run_eval(pipeline, tmp_path / "b.json", repeats=2, mode="regenerate", max_clips=10)
    assert a["results"] == b["results"]
    assert a["mode"] == "regenerate" and "afresh" in a["mode_note"]
    c = a["counts"]
    assert c["clips"] == 10 and c["generated_samples"] == 2 * (c["captioned_clips"] + c["clips"])
    assert a["results"]["overall"]["rows"]["model"]["Diversity"]["n"] == 2


def test_refusals(pipeline: dict, tmp_path: Path) -> None:
    from semoco_generator.eval.text_to_motion import check_inputs
    from semoco_motion.retrieval import RetrievalModel
    from semoco_tokenizer.inference import load_codec
    from semoco_tokenizer.packets import read_packet_meta

    _, meta = tiny_generator(pipeline)
    _, _, codec_meta = load_codec(pipeline["codec"])
    packet_meta = read_packet_meta(pipeline["packets"])
    evaluator = RetrievalModel.from_pretrained(pipeline["evaluator"])
    args = ("model", meta, pipeline["codec"], codec_meta, pipeline["packets"], packet_meta, evaluator, "ev")
    check_inputs(*args)

    other = {**meta, "codec": {"id": "semoco-ffffffffffffffff"}}
    with pytest.raises(MotionInputError, match="semoco-ffffffffffffffff"):
        check_inputs("model", other, *args[2:])
    foreign_packets = {**packet_meta, "codec": {"id": "semoco-eeeeeeeeeeeeeeee"}}
    with pytest.raises(MotionInputError, match="packets written by codec semoco-eeeeeeeeeeeeeeee"):
        check_inputs(*args[:5], foreign_packets, *args[6:])
    teacher_codec = {**codec_meta, "teacher": {"id": evaluator.model_id, "dir": "teacher"}}
    with pytest.raises(MotionInputError, match="is the teacher"):
        check_inputs(*args[:3], teacher_codec, *args[4:])

    # a text store of another encoder, named with both encoder ids; nothing written
    foreign = tmp_path / "foreign"
    build_text_store(["a person walks"], HashTextEncoder(8), foreign)
    out = tmp_path / "r.json"
    with pytest.raises(MotionInputError, match="hash:8"):
        run_eval(pipeline, out, text_store=foreign)
    assert not out.exists() and not out.with_suffix(".md").exists()


def test_split_without_captions_is_refused(
    pipeline: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import semoco_generator.eval.text_to_motion as ev

    real_iter = ev.iter_clips
    monkeypatch.setattr(ev, "iter_clips", lambda c, s: ({**x, "captions": []} for x in real_iter(c, s)))
    out = tmp_path / "r.json"
    with pytest.raises(MotionInputError, match="no captioned clip"):
        run_eval(pipeline, out)
    assert not out.exists()


@pytest.mark.slow
def test_cli(pipeline: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from semoco_generator.cli import main

    model_dir = tmp_path / "model"
    tiny_generator(pipeline, out=model_dir)
    out = tmp_path / "reports" / "generator.json"
    args = ["evaluate", "--model", str(model_dir), "--codec", str(pipeline["codec"]),
            "--evaluator", str(pipeline["evaluator"]), "--packets", str(pipeline["packets"]),
            "--corpus", str(pipeline["corpus"]), "--split", "test", "--repeats", "2", "--mode", "once",
            "--max-clips", "10", "--gallery-size", "8", "--out", str(out)]  # fmt: skip
    out.parent.mkdir()
    assert main([*args, "--text-store", str(pipeline["text"])]) == 0
    printed = json.loads(capsys.readouterr().out)
    report = json.loads(out.read_text())
    assert printed["mode"] == report["mode"] == "once" and report["model"]["model_id"].startswith(
        "semoco-gen-"
    )
    assert set(printed["R@3"]) == set(report["results"]["overall"]["rows"])
    assert out.with_suffix(".md").is_file()

    foreign = tmp_path / "foreign"
    build_text_store(["a person walks"], HashTextEncoder(8), foreign)
    out.unlink()
    out.with_suffix(".md").unlink()
    assert main([*args, "--text-store", str(foreign)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hash:8" in err[0] and str(foreign) in err[0]
    assert not out.exists() and not out.with_suffix(".md").exists()


def test_evaluate_from_http_equals_the_local_folders(pipeline: dict, tmp_path: Path) -> None:
    # the packets and the corpus served by a loopback server (started and stopped here) give the
    # same report as the local folders
    from tests.loopback import serve

    model, meta = tiny_generator(pipeline)
    local = run_eval(pipeline, tmp_path / "local.json", model, meta, max_clips=10)
    with serve(pipeline["root"]) as url:
        remote_pipeline = {**pipeline, "packets": f"{url}/packets", "corpus": f"{url}/corpus"}
        remote = run_eval(remote_pipeline, tmp_path / "http.json", model, meta, max_clips=10)
    assert remote["results"] == local["results"] and remote["counts"] == local["counts"]
