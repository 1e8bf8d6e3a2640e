"""Heading augmentation: rotated records materialise to the rotated motion; the statistics
describe the rotated data; the reader's augmented and oversampled windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from semoco_motion import Motion
from semoco_motion.augment.heading import (
    heading_symmetric_stats,
    rotate_anchor,
    rotate_points,
    rotate_records,
)
from semoco_motion.augment.mirror import mirror_mixed_stats
from semoco_motion.canonical import canonicalize
from semoco_motion.corpus import CorpusDataset
from semoco_motion.corpus.reader import dense_window_starts
from semoco_motion.rotations import yaw_matrix
from semoco_motion.stats import NormStats, RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr, materialize_motion

from ..conftest import random_motion


def _turned(m: Motion, yaw: float) -> Motion:
    r = yaw_matrix(torch.tensor(yaw, dtype=m.root_translation.dtype))
    rot = m.local_rotations.clone()
    rot[:, 0] = r @ rot[:, 0]
    return Motion(m.skeleton, m.fps, m.root_translation @ r.T, rot)


@pytest.mark.parametrize("yaw", [0.7, -2.4, math.pi])
def test_rotated_records_materialise_to_the_rotated_motion(yaw):
    m, _ = canonicalize(random_motion(n=80, seed=3))
    clip = encode_umr(m)
    rec = rotate_records(clip.records.numpy(), yaw)
    anchor = rotate_anchor(clip.anchor.numpy(), yaw)
    back = materialize_motion(torch.from_numpy(rec), torch.from_numpy(anchor), m.skeleton)
    want = _turned(m, yaw).joints()
    assert (back.joints() - want).abs().max() < 1e-4
    assert (back.joints() - m.joints()).abs().max() > 0.05  # the turn is not a no-op
    # and equal to encoding the turned motion, channel by channel (contacts, local channels unchanged)
    direct = encode_umr(_turned(m, yaw)).records.numpy()
    assert np.abs(rec - direct).max() < 1e-4
    # joints: the same rotation about the vertical axis through the origin
    assert np.abs(rotate_points(m.joints().numpy(), yaw) - want.numpy()).max() < 1e-5


def test_heading_symmetric_stats_describe_the_rotated_data():
    m, _ = canonicalize(random_motion(n=120, seed=5, amplitude=0.6))
    rec = encode_umr(m).records.numpy().astype(np.float64)
    plain, turned = RunningStats(rec.shape[1]), RunningStats(rec.shape[1])
    plain.update(rec)
    for yaw in np.linspace(0.0, 2 * np.pi, 72, endpoint=False):  # uniform over the circle
        turned.update(rotate_records(rec, float(yaw)))
    got = heading_symmetric_stats(plain.finalize(SOMA77_LAYOUT.contacts))
    want = turned.finalize(SOMA77_LAYOUT.contacts)
    moved = [2, 3, 5, 6, 7, 8, 9, 11, 12, 14]
    assert np.allclose(got.mean[moved], 0.0) and np.abs(want.mean[moved]).max() < 1e-6
    assert np.allclose(got.std, want.std, rtol=2e-2, atol=2e-5)
    same = np.setdiff1d(np.arange(rec.shape[1]), moved)
    assert np.array_equal(got.mean[same], plain.finalize(SOMA77_LAYOUT.contacts).mean[same])


def test_dense_window_starts_reach_any_record():
    starts = dense_window_starts(400, 200, window=64, seed=1, epoch=0, key="k")
    assert len(starts) == 200 and min(starts) >= 0 and max(starts) <= 400 - 64
    assert len({s % 32 for s in starts}) > 16  # not tied to the stride
    assert starts != dense_window_starts(400, 200, window=64, seed=1, epoch=1, key="k")
    assert dense_window_starts(50, 7, window=64) == [0]


@pytest.mark.slow
@pytest.mark.parametrize("mirror", [False, True])
def test_reader_turns_each_window_consistently(window_corpus, mirror):
    stats = NormStats.load(window_corpus / "stats.json")
    stats = heading_symmetric_stats(mirror_mixed_stats(stats, SOMA77_LAYOUT) if mirror else stats)
    kw = dict(mode="windows", stats=stats, shuffle=False, with_joints=True)
    plain = {(w["key"], w["start"]): w for w in CorpusDataset(window_corpus, "train", **kw)}
    turned = list(CorpusDataset(window_corpus, "train", heading_augment=True, mirror_augment=mirror, **kw))
    assert len(turned) == len(plain)
    yaws = []
    for w in turned:
        p = plain[(w["key"], w["start"])]
        n = int(w["length"])
        rec = stats.denormalize(w["records"][:n].double())
        back = materialize_motion(rec, w["anchor"].double(), random_motion(n=10).skeleton)
        # the turned window materialises to its own (turned) joints, from the window origin
        assert (back.joints() - w["joints"][: n + 1].double()).abs().max() < 1e-3
        # joints are the plain window's joints turned by one yaw
        a, b = p["joints"][1 : n + 1, 0, [0, 2]], w["joints"][1 : n + 1, 0, [0, 2]]
        assert torch.allclose(a.norm(dim=-1), b.norm(dim=-1), atol=1e-4)
        yaws.append(math.atan2(float(w["anchor"][3 + 2]), float(w["anchor"][3])))
    assert np.std(yaws) > 0.5  # windows get different headings
    if mirror:  # about half the windows are mirrored: the left hand's path is then the right one's
        hands = [(w, plain[(w["key"], w["start"])]) for w in turned]
        swapped = [
            bool(torch.allclose((w["joints"][:, 14] - w["joints"][:, 0]).norm(dim=-1),
                                (p["joints"][:, 42] - p["joints"][:, 0]).norm(dim=-1), atol=1e-4))
            for w, p in hands
        ]  # fmt: skip
        assert 0.2 < np.mean(swapped) < 0.8


@pytest.mark.slow
def test_reader_oversamples_a_source(window_corpus):
    kw = dict(mode="windows", shuffle=False)
    base = list(CorpusDataset(window_corpus, "train", **kw))
    dense = list(CorpusDataset(window_corpus, "train", oversample={"fake": 6}, **kw))
    per_clip = {}
    for w in dense:
        per_clip[w["key"]] = per_clip.get(w["key"], 0) + 1
    assert len(dense) > len(base)
    assert max(per_clip.values()) == 6
    with pytest.raises(ValueError, match="oversample"):
        CorpusDataset(window_corpus, "train", oversample={"fake": 0})
