"""Reconstruction evaluation: every report field, plots, per-level curve, pooling equals one call."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from PIL import Image

from semoco_motion.metrics import foot_skate_m_s, jerk_m_s3, reconstruction_report
from semoco_tokenizer.evaluate import EvaluateOptions, PhysicsPool, ReconPool, evaluate_codec


@pytest.fixture(scope="module")
def report(tiny_codec, tiny_corpus, tiny_teacher, tiny_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "report.json"
    evaluate_codec(EvaluateOptions(tiny_codec, tiny_corpus, out, per_level=True, teacher=tiny_teacher,
                                   checkpoint=tiny_run["best"], max_clips=4))  # fmt: skip
    return json.loads(out.read_text())


def test_report_has_every_field(report, tiny_codec):
    meta = json.loads((tiny_codec / "config.json").read_text())
    assert report["codec_id"] == meta["codec_id"] and report["split"] == "test"
    o = report["overall"]
    for k in ("mpjpe22_mm", "mpjpe77_mm", "median_mpjpe22_mm", "median_mpjpe77_mm", "pa_mpjpe22_mm",
              "pa_mpjpe77_mm"):  # fmt: skip
        assert math.isfinite(o[k]) and o[k] > 0, k
    assert o["num_clips"] == 4 and set(report["per_source"]) == {"synthetic"}
    assert report["per_recording"] == {}  # the synthesizer's groups are performers, not recordings
    assert report["per_source"]["synthetic"]["mpjpe22_mm"] == pytest.approx(o["mpjpe22_mm"])
    for side in ("reconstruction", "ground_truth"):
        assert report["physics"][side]["foot_skate_m_s"] >= 0 and report["physics"][side]["jerk_m_s3"] > 0
    # FootSkate and Jerk per source, real and reconstructed: one source here, so it is the pool's
    per_source = report["physics"]["per_source"]
    assert set(per_source) == set(report["per_source"]) == {"synthetic"}
    for side in ("reconstruction", "ground_truth"):
        for k in ("foot_skate_m_s", "jerk_m_s3"):
            assert per_source["synthetic"][side][k] == pytest.approx(report["physics"][side][k]), (side, k)
    books = report["codebooks"]
    assert sorted(books) == [f"c{i:02d}" for i in range(16)] and books["c00"]["name"] == "semantic"
    for b in books.values():
        assert 0 < b["usage"] <= 1 and 1 <= b["perplexity"] <= b["size"]
        assert b["dead_ratio"] == pytest.approx(1 - b["usage"]) and 0 <= b["ema_dead_ratio"] <= 1
    assert report["bitrate_bps"] == 12.5 * 16 * 6  # 64-entry codebooks: 6 bits per code
    sem = report["semantic"]
    assert sem["windows"] > 0 and sem["teacher_id"].startswith("tmr-")
    for space in ("teacher_space", "head"):
        assert -1 <= sem[space]["cos"] <= 1 and 0 <= sem[space]["R@10"] <= 1
        assert sem[space]["chance_R@10"] == pytest.approx(min(1.0, 10 / sem["windows"]))
    assert report["worst"]["mpjpe22_mm"] >= report["median"]["mpjpe22_mm"]
    curve = report["per_level"]
    assert [c["levels"] for c in curve] == list(range(16)) and curve[0]["bitrate_bps"] == 75.0
    assert curve[-1]["mpjpe22_mm"] == pytest.approx(o["mpjpe22_mm"])
    files = report["files"]
    for key in ("cdf_png", "levels_png"):
        with Image.open(files[key]) as im:
            assert im.format == "PNG" and im.size == (760, 500)
    with Image.open(files["gif"]) as im:
        assert im.format == "GIF" and im.n_frames > 1


def test_levels_option_changes_the_bitrate(tiny_codec, tiny_corpus, tmp_path):
    r = evaluate_codec(
        EvaluateOptions(tiny_codec, tiny_corpus, tmp_path / "r.json", levels=2, max_clips=2, gif=False)
    )
    assert r["levels"] == 2 and r["codes_used"] == 3 and r["bitrate_bps"] == 12.5 * 3 * 6
    assert r["semantic"] is None and "gif" not in r["files"]


def test_pooling_per_clip_equals_one_call_on_all_clips():
    g = torch.Generator().manual_seed(0)
    gts = [torch.randn(n, 77, 3, generator=g).cumsum(0) * 0.01 for n in (30, 55, 41)]
    gts = [t - t[..., 1:2].amin() for t in gts]
    preds = [t + 0.01 * torch.randn(t.shape, generator=g) for t in gts]
    pool, phys = ReconPool(), PhysicsPool(50.0)
    for p, t in zip(preds, gts, strict=True):
        pool.add(p, t)
        phys.add(p)
    ours, ref = pool.report(), reconstruction_report(preds, gts)
    for k, v in ref.items():
        assert ours[k] == pytest.approx(v, rel=1e-9), k
    assert phys.report()["foot_skate_m_s"] == pytest.approx(foot_skate_m_s(preds, 50.0), rel=1e-9)
    assert phys.report()["jerk_m_s3"] == pytest.approx(jerk_m_s3(preds, 50.0), rel=1e-9)


BVH_DIR = Path("/usr/share/assimp/models/BVH")


@pytest.mark.slow
@pytest.mark.skipif(not (BVH_DIR / "01_01.bvh").is_file(), reason="assimp-testmodels not installed")
def test_per_recording_pools_the_windows_of_each_real_recording(tiny_codec, tmp_path):
    from semoco_motion.corpus import build_corpus

    bvh = tmp_path / "bvh"
    bvh.mkdir()
    (bvh / "01_01.bvh").symlink_to(BVH_DIR / "01_01.bvh")
    split = tmp_path / "split.csv"
    split.write_text("01_01,test\n")
    corpus = tmp_path / "corpus"
    build_corpus(["synthetic:3", f"bvh:{bvh}:window=8:name=mocap:split={split}"], corpus, progress=False)
    r = evaluate_codec(EvaluateOptions(tiny_codec, corpus, tmp_path / "r.json", gif=False))
    (key,) = r["per_recording"]
    assert key.startswith("mocap/")
    assert r["per_recording"][key] == pytest.approx(r["per_source"]["mocap"])
    assert r["per_recording"][key]["num_clips"] == 3  # 24 s in 8 s windows
