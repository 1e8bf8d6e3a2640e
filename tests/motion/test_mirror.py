"""Left/right mirror: SOMA77 symmetry, records materialise to the mirrored motion, statistics, captions."""

from __future__ import annotations

import numpy as np
import torch

from semoco_motion.augment.mirror import (
    joint_mirror_map,
    mirror_anchor,
    mirror_caption,
    mirror_mixed_stats,
    mirror_motion,
    mirror_points,
    mirror_records,
)
from semoco_motion.canonical import canonicalize
from semoco_motion.skeleton import soma77
from semoco_motion.stats import RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr, materialize_motion

from ..conftest import random_motion


def test_soma77_is_mirror_symmetric():
    sk = soma77()
    sigma = joint_mirror_map(sk)
    names = sk.joint_names
    assert names[sigma[names.index("LeftHandIndex3")]] == "RightHandIndex3"
    assert sigma[names.index("Head")] == names.index("Head")
    assert all(sigma[sigma[j]] == j for j in range(sk.num_joints))
    off = np.asarray(sk.offsets)
    assert np.allclose(off[sigma] * [-1, 1, 1], off, atol=1e-9)


def test_mirrored_motion_is_the_reflection():
    m = random_motion(n=40, seed=2)
    mm = mirror_motion(m)
    sigma = joint_mirror_map(m.skeleton)
    want = m.joints()[:, sigma] * torch.tensor([-1.0, 1.0, 1.0], dtype=m.root_translation.dtype)
    assert (mm.joints() - want).abs().max() < 1e-5
    assert (mirror_motion(mm).joints() - m.joints()).abs().max() < 1e-5
    assert np.abs(mirror_points(m.joints().numpy()) - want.numpy()).max() < 1e-5


def test_mirrored_records_materialise_to_the_mirrored_motion():
    m, _ = canonicalize(random_motion(n=80, seed=4, amplitude=0.6))
    clip = encode_umr(m)
    rec = mirror_records(clip.records.numpy(), SOMA77_LAYOUT)
    anchor = mirror_anchor(clip.anchor.numpy())
    back = materialize_motion(torch.from_numpy(rec), torch.from_numpy(anchor), m.skeleton)
    want = mirror_motion(m)
    assert (back.joints() - want.joints()).abs().max() < 1e-4
    # every channel, the velocity, key-joint and contact ones included, equals encoding the mirror
    direct = encode_umr(want).records.numpy()
    assert np.abs(rec - direct).max() < 1e-4
    assert np.abs(mirror_records(rec, SOMA77_LAYOUT) - clip.records.numpy()).max() == 0.0


def test_mirror_mixed_stats_describe_the_mixture():
    m, _ = canonicalize(random_motion(n=120, seed=6, amplitude=0.6))
    rec = encode_umr(m).records.numpy().astype(np.float64)
    plain, mixed = RunningStats(rec.shape[1]), RunningStats(rec.shape[1])
    plain.update(rec)
    mixed.update(rec)
    mixed.update(mirror_records(rec, SOMA77_LAYOUT))
    got = mirror_mixed_stats(plain.finalize(SOMA77_LAYOUT.contacts), SOMA77_LAYOUT)
    want = mixed.finalize(SOMA77_LAYOUT.contacts)
    assert np.allclose(got.mean, want.mean, atol=1e-5)
    assert np.allclose(got.std, want.std, rtol=2e-2, atol=2e-3)


def test_mirror_caption_swaps_sides():
    assert mirror_caption("a person raises the left hand, then Right leg") == (
        "a person raises the right hand, then Left leg"
    )
    assert mirror_caption("LEFT") == "RIGHT" and mirror_caption("leftover rightly") == "leftover rightly"
