"""``evaluate-motions``: our own clips exported to each foreign format and scored back.

The clips are the corpus's train split (the tiny evaluator retrieves its training clips well
above chance), materialised from their records and written as ``.npz``, as ``.bvh``
(:func:`semoco_motion.io.bvh.write_bvh`) and as HumanML3D-style SMPL-22 joint arrays at 20 fps;
scored back, each gives the real row's R@3 within two repeat standard deviations, and with
the prompts shuffled at most half of it.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion.errors import MotionInputError
from tests.generator.conftest import scoring_pipeline

REPEATS = 10
#: the whole train split (24 clips) in one gallery: chance R@3 is 1/8
GALLERY = 24


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from semoco_motion.corpus.reader import iter_corpus_samples
    from semoco_motion.io.bvh import write_bvh
    from semoco_motion.io.npz import save_motion
    from semoco_motion.retrieval.features import resample_positions
    from semoco_motion.skeleton import SMPL22_IN_SOMA77, soma77
    from semoco_motion.umr import materialize_motion

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("foreign")
    built = scoring_pipeline(root)
    dirs = {fmt: root / fmt for fmt in ("npz", "bvh", "hml-joints")}
    for d in dirs.values():
        d.mkdir()
    prompts: dict[str, dict[str, str]] = {fmt: {} for fmt in dirs}
    for s in iter_corpus_samples(built["corpus"], "train"):
        key = s["key"]
        motion = materialize_motion(torch.from_numpy(s["records"]), torch.from_numpy(s["anchor"]), soma77())
        save_motion(motion, dirs["npz"] / f"{key}.npz")
        write_bvh(motion, dirs["bvh"] / f"{key}.bvh")
        smpl = resample_positions(motion.joints().float()[:, list(SMPL22_IN_SOMA77)], 50.0, 20.0)
        np.save(dirs["hml-joints"] / f"{key}.npy", smpl.numpy())
        # every caption its own entry (a link to the clip's file): each repeat draws one per clip
        for fmt, ext in (("npz", "npz"), ("bvh", "bvh"), ("hml-joints", "npy")):
            for k, caption in enumerate(s["captions"]):
                (dirs[fmt] / f"{key}-{k}.{ext}").symlink_to(dirs[fmt] / f"{key}.{ext}")
                prompts[fmt][f"{key}-{k}.{ext}"] = {"clip": key, "prompt": caption}
    for fmt, d in dirs.items():
        (d / "prompts.json").write_text(json.dumps(prompts[fmt]))
    torch.set_num_threads(threads)
    return {**built, "root": root, "dirs": dirs}


def run(exported: dict, fmt: str, out: Path, motions: Path | None = None, **kw):
    from semoco_generator.eval.foreign import EvaluateMotionsOptions, evaluate_motions

    options = EvaluateMotionsOptions(motions or exported["dirs"][fmt], exported["evaluator"], exported["corpus"],
                                     exported["text"], fmt=fmt, split="train", out_path=out, repeats=REPEATS,
                                     gallery_size=GALLERY, clips_per_repeat=None, show_progress=False, **kw)  # fmt: skip
    return evaluate_motions(options)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["npz", "bvh", "hml-joints"])
def test_scored_back(exported: dict, fmt: str, tmp_path: Path) -> None:
    report = run(exported, fmt, tmp_path / "report.json")
    rows = report["results"]["overall"]["rows"]
    real, gen = rows["real"]["R@3"], rows["generated"]["R@3"]
    assert real["mean"] > 2 * 3 / GALLERY  # well above chance, so that halving it below means something
    assert abs(gen["mean"] - real["mean"]) <= 2 * max(real["std"], gen["std"]), (fmt, real, gen)
    assert rows["generated"]["FID"]["mean"] >= 0 and rows["real"]["FID"] is None
    r = report["retargeted_from"]
    assert (
        r["format"] == fmt
        and r["files"] == report["counts"]["motions"] > report["counts"]["clips"] == GALLERY
    )
    assert r["retargeted_files"] == (r["files"] if fmt == "hml-joints" else 0)  # our BVH is SOMA77 as it is
    assert (fmt == "hml-joints") == (r["joint_map"] == "smpl22 (positions)") and r["resampled_to_fps"] == 50.0
    md = (tmp_path / "report.md").read_text()
    assert f"retargeted from **{fmt}**" in md and "| generated |" in md

    # the same motions with their prompts shuffled among them: retrieval falls to chance
    d = exported["dirs"][fmt]
    shuffled = tmp_path / "shuffled"
    shuffled.mkdir()
    entries = json.loads((d / "prompts.json").read_text())
    names = list(entries)
    prompts = [entries[n]["prompt"] for n in names]
    random.Random(0).shuffle(prompts)
    for n in names:
        (shuffled / n).symlink_to(d / n)
    (shuffled / "prompts.json").write_text(
        json.dumps(
            {n: {"clip": entries[n]["clip"], "prompt": p} for n, p in zip(names, prompts, strict=True)}
        )
    )
    worse = run(exported, fmt, tmp_path / "shuffled.json", motions=shuffled)
    assert worse["results"]["overall"]["rows"]["generated"]["R@3"]["mean"] <= real["mean"] / 2


@pytest.mark.slow
def test_bad_inputs(exported: dict, tmp_path: Path) -> None:
    from semoco_generator.cli import main

    bad = tmp_path / "bad"
    bad.mkdir()
    np.save(bad / "x.npy", np.zeros((10, 21, 3), np.float32))
    (bad / "prompts.json").write_text(json.dumps({"x.npy": {"clip": "nope", "prompt": "a person walks"}}))
    with pytest.raises(MotionInputError, match="no clip 'nope'"):
        run(exported, "hml-joints", tmp_path / "r.json", motions=bad)
    key = next(iter(json.loads((exported["dirs"]["npz"] / "prompts.json").read_text()).values()))
    (bad / "prompts.json").write_text(json.dumps({"x.npy": key}))
    args = ["evaluate-motions", str(bad), "--format", "hml-joints", "--evaluator", str(exported["evaluator"]),
            "--corpus", str(exported["corpus"]), "--text-store", str(exported["text"]), "--split", "train",
            "--out", str(tmp_path / "r.json")]  # fmt: skip
    assert main(args) == 2
    assert not (tmp_path / "r.json").exists()
    with pytest.raises(MotionInputError, match=r"x\.npy.*\[T, 22, 3\]"):
        run(exported, "hml-joints", tmp_path / "r.json", motions=bad)
    with pytest.raises(MotionInputError, match="format 'bvh' only"):
        run(exported, "npz", tmp_path / "r.json", joint_map="cmu")
