"""Pose coverage: the canonical body pose, the nearest-pose search and `corpus coverage`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion.augment.heading import rotate_points
from semoco_motion.cli import main
from semoco_motion.corpus import build_corpus
from semoco_motion.corpus.coverage import corpus_coverage, format_coverage
from semoco_motion.corpus.reader import iter_corpus_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics.coverage import canonical_body_poses, coverage_summary, nearest_pose_distance_mm
from semoco_motion.skeleton import soma77

from ..conftest import random_motion
from .test_corpus import fake_source


@pytest.fixture(scope="module")
def split_corpus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("coverage") / "c"
    build_corpus([fake_source()], out, shard_mb=0.6, progress=False)
    return out


def _brute_force_mm(query: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    d = (query[:, None].double() - reference[None].double()).norm(dim=-1).mean(-1)
    return d.min(1).values * 1000.0


def test_canonical_pose_ignores_place_and_heading():
    sk = soma77()
    joints = random_motion(30, seed=3).joints().numpy()
    turned = rotate_points(joints, 1.1) + np.array([2.0, 0.0, -3.0])
    a, b = canonical_body_poses(joints, sk), canonical_body_poses(turned, sk)
    assert a.shape == (30, 22, 3)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    assert float(a[:, 0].abs().max()) == 0.0  # the pelvis at the origin
    with pytest.raises(ValueError, match="expected"):
        canonical_body_poses(joints[:, :22], sk)


def test_nearest_pose_distance_is_the_minimum_mean_joint_distance():
    g = torch.Generator().manual_seed(0)
    reference = torch.randn(300, 22, 3, generator=g) * 0.2
    query = torch.randn(40, 22, 3, generator=g) * 0.2
    exact = _brute_force_mm(query, reference)
    torch.testing.assert_close(
        nearest_pose_distance_mm(query, reference, candidates=300), exact, rtol=1e-5, atol=1e-3
    )
    # fewer candidates never report a pose nearer than the nearest one
    few = nearest_pose_distance_mm(query, reference, candidates=4, chunk=7)
    assert bool((few >= exact - 1e-3).all()) and bool((few > exact + 1e-3).any())
    # a pose that is in the reference is at distance 0
    assert float(nearest_pose_distance_mm(reference[:5], reference).abs().max()) < 1e-3
    with pytest.raises(ValueError, match="no reference"):
        nearest_pose_distance_mm(query, reference[:0])


def test_coverage_summary():
    s = coverage_summary(np.arange(11.0))
    assert s == {"mean_mm": 5.0, "median_mm": 5.0, "p90_mm": pytest.approx(9.0), "num_frames": 11}
    with pytest.raises(ValueError):
        coverage_summary(np.zeros(0))


def test_corpus_coverage_against_its_own_split_is_zero_and_grows_with_stride(split_corpus):
    same = corpus_coverage(split_corpus, split="train", reference_split="train", show_progress=False)
    assert same["overall"]["mean_mm"] < 1e-3
    assert same["reference"]["poses"] == sum(c["num_frames"] for c in same["clips"])
    strided = corpus_coverage(
        split_corpus, split="train", reference_split="train", stride=3, show_progress=False
    )
    assert strided["reference"]["poses"] == sum(math.ceil(c["num_frames"] / 3) for c in same["clips"])
    assert strided["overall"]["mean_mm"] > same["overall"]["mean_mm"]


def test_corpus_coverage_of_the_test_split(split_corpus):
    report = corpus_coverage(split_corpus, show_progress=False)
    test_clips = list(iter_corpus_samples(split_corpus, "test"))
    assert [c["key"] for c in report["clips"]] == [s["key"] for s in test_clips]
    assert report["overall"]["num_frames"] == sum(len(s["joints"]) for s in test_clips)
    assert set(report["per_group"]) == {s["group"] for s in test_clips}
    # the random clips of other groups are far from each other
    assert report["overall"]["mean_mm"] > 10.0
    jittered = corpus_coverage(split_corpus, jitter_draws=2, show_progress=False)
    assert jittered["reference"]["poses"] == 3 * report["reference"]["poses"]
    # more reference poses can only bring the nearest one closer
    assert jittered["overall"]["mean_mm"] <= report["overall"]["mean_mm"] + 1e-6
    text = format_coverage(report)
    assert report["clips"][0]["id"] in text and "all frames" in text


def test_corpus_coverage_errors(split_corpus, tmp_path):
    with pytest.raises(MotionInputError, match="no clips of source mocap"):
        corpus_coverage(split_corpus, sources=["mocap"], show_progress=False)
    with pytest.raises(MotionInputError, match="no split 'nosuch'"):
        corpus_coverage(split_corpus, split="nosuch", show_progress=False)
    with pytest.raises(MotionInputError, match="manifest.json"):
        corpus_coverage(tmp_path / "missing", show_progress=False)


def test_coverage_command(split_corpus, tmp_path, capsys):
    out = tmp_path / "coverage.json"
    assert main(["corpus", "coverage", str(split_corpus), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["format"] == "semoco-pose-coverage/1" and f"{report['overall']['mean_mm']:.1f}" in printed
    bad = tmp_path / "bad.json"
    assert (
        main(["corpus", "coverage", str(split_corpus), "--source", "mocap", "--out", str(bad), "--quiet"])
        == 2
    )
    err = capsys.readouterr().err
    assert str(split_corpus) in err and "mocap" in err and len(err.strip().splitlines()) == 1
    assert not bad.exists()


def test_the_training_helpers_import_first_in_a_fresh_interpreter():
    # the corpus package's coverage command must not import semoco_motion.train.progress at module
    # level: the tokenizer CLI starts by importing the training helpers
    done = subprocess.run(
        [sys.executable, "-c", "import semoco_motion.train.cli, semoco_motion.train.resume"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
