"""Pose augmentation: a jittered window is the encoding of the jittered motion, touches only
the upper body (with ``legs`` also the legs and contacts), stays within its angle limits; its
statistics; the reader's jittered windows."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from semoco_motion.augment.pose_jitter import (
    LOWER_BODY_LIMITS_DEG,
    UPPER_BODY_LIMITS_DEG,
    jitter_limits,
    jitter_motion,
    jitter_offsets,
    jitter_window,
    jitter_windows,
    jittered_channels,
    jittered_joints,
    jittered_stats,
)
from semoco_motion.canonical import canonicalize
from semoco_motion.corpus import CorpusDataset
from semoco_motion.rotations import matrix_to_axis_angle
from semoco_motion.stats import RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr, materialize_motion

from ..conftest import random_motion


def _window(seed: int = 3, n: int = 65):
    m, _ = canonicalize(random_motion(n=n, seed=seed))
    clip = encode_umr(m)
    return m, clip.records.numpy(), clip.anchor.numpy()


def test_jittered_window_is_the_encoding_of_the_jittered_motion():
    m, rec, anchor = _window()
    out, new_anchor, joints = jitter_window(rec, anchor, np.random.default_rng(11))
    # the same draws applied to the motion itself
    offsets = jitter_offsets(m.num_frames, jitter_limits(), np.random.default_rng(11))
    base = materialize_motion(torch.from_numpy(rec), torch.from_numpy(anchor), m.skeleton)
    want = jitter_motion(base, jittered_joints(m.skeleton), offsets)
    back = materialize_motion(torch.from_numpy(out), torch.from_numpy(new_anchor), m.skeleton)
    assert (back.joints() - want.joints()).abs().max() < 1e-4
    assert np.abs(joints - want.joints().numpy()).max() < 1e-4
    changed = jittered_channels()
    assert np.abs(out[:, changed] - encode_umr(want).records.numpy()[:, changed]).max() < 1e-4
    # everything else is copied: root channels, legs, feet key joints, contacts
    assert np.array_equal(out[:, ~changed], rec[:, ~changed])
    assert np.array_equal(new_anchor[:9], anchor[:9])
    # the jitter is not a no-op: the hands move by centimetres at least
    hands = [m.skeleton.index("LeftHand"), m.skeleton.index("RightHand")]
    assert (back.joints()[:, hands] - base.joints()[:, hands]).norm(dim=-1).mean() > 0.05
    # the legs do not move at all
    feet = [m.skeleton.index(n) for n in ("LeftFoot", "RightToeBase")]
    assert (back.joints()[:, feet] - base.joints()[:, feet]).abs().max() < 1e-5


def test_leg_jitter_is_the_encoding_of_the_jittered_motion_contacts_included():
    m, rec, anchor = _window(seed=4)
    out, new_anchor, joints = jitter_window(rec, anchor, np.random.default_rng(2), legs=True)
    offsets = jitter_offsets(m.num_frames, jitter_limits(legs=True), np.random.default_rng(2))
    base = materialize_motion(torch.from_numpy(rec), torch.from_numpy(anchor), m.skeleton)
    want = jitter_motion(base, jittered_joints(m.skeleton, legs=True), offsets)
    back = materialize_motion(torch.from_numpy(out), torch.from_numpy(new_anchor), m.skeleton)
    assert (back.joints() - want.joints()).abs().max() < 1e-4
    assert np.abs(joints - want.joints().numpy()).max() < 1e-4
    changed = jittered_channels(legs=True)
    encoded = encode_umr(want).records.numpy()
    assert np.abs(out[:, changed] - encoded[:, changed]).max() < 1e-4
    assert np.array_equal(out[:, SOMA77_LAYOUT.contacts], encoded[:, SOMA77_LAYOUT.contacts])
    assert np.array_equal(out[:, ~changed], rec[:, ~changed])  # the root channels are copied
    feet = [m.skeleton.index(n) for n in ("LeftFoot", "RightToeBase")]
    assert (back.joints()[:, feet] - base.joints()[:, feet]).norm(dim=-1).mean() > 0.03
    root = back.joints()[:, 0] - base.joints()[:, 0]
    assert root.abs().max() < 1e-5  # the pelvis stays where it was


def test_leg_channels_add_the_legs_feet_and_contacts_only():
    layout = SOMA77_LAYOUT
    upper, both = jittered_channels(), jittered_channels(legs=True)
    assert (both | upper).tolist() == both.tolist()  # a superset
    assert both[layout.joint_rotations].sum() == 6 * (len(UPPER_BODY_LIMITS_DEG) + len(LOWER_BODY_LIMITS_DEG))
    assert both[layout.key_displacements].all() and both[layout.contacts].all()
    for sl in (layout.root_delta_local, layout.root_delta_world, layout.root_height, layout.root_rotation,
               layout.root_velocity_short, layout.root_velocity_long):  # fmt: skip
        assert not both[sl].any()


def test_channels_are_the_upper_body_rotations_and_the_key_joints_below_them():
    changed = jittered_channels()
    layout = SOMA77_LAYOUT
    assert changed[layout.joint_rotations].sum() == 6 * len(UPPER_BODY_LIMITS_DEG)
    # Chest, Head, both hands move; the four foot key joints do not
    assert changed[layout.key_displacements].reshape(8, 3).all(axis=1).tolist() == [True] * 4 + [False] * 4
    for sl in (layout.root_delta_local, layout.root_rotation, layout.root_height, layout.contacts):
        assert not changed[sl].any()


@pytest.mark.parametrize("legs", [False, True])
def test_windows_jittered_together_are_each_as_jittered_alone(legs):
    # windows of different lengths in one pass (the reader's batches): each as jitter_window gives it
    windows = [_window(seed=s, n=n)[1:] for s, n in ((3, 65), (4, 40), (5, 65), (6, 9))]
    together = jitter_windows([r for r, _ in windows], [a for _, a in windows],
                              [np.random.default_rng(10 + i) for i in range(4)], legs=legs)  # fmt: skip
    for i, ((rec, anchor), got) in enumerate(zip(windows, together, strict=True)):
        alone = jitter_window(rec, anchor, np.random.default_rng(10 + i), legs=legs)
        for a, b in zip(alone, got, strict=True):
            assert a.shape == b.shape and np.allclose(a, b, atol=1e-6)
    assert jitter_windows([], [], []) == []
    with pytest.raises(ValueError, match="windows"):
        jitter_windows([windows[0][0]], [], [])


def test_offsets_stay_within_their_limits_and_move_smoothly():
    limits = jitter_limits(scale=0.5)
    offsets = jitter_offsets(65, limits, np.random.default_rng(0))
    angles = matrix_to_axis_angle(offsets).norm(dim=-1)  # [F, K]
    assert offsets.shape == (65, len(limits), 3, 3)
    assert (angles <= torch.from_numpy(limits) + 1e-9).all()
    step = matrix_to_axis_angle(offsets[1:].transpose(-1, -2) @ offsets[:-1]).norm(dim=-1)
    assert step.max() < 2 * limits.max() / 64 + 1e-6  # a straight blend, no jumps between frames
    assert angles.max() > 0.2 * limits.max()  # and not a no-op


def test_jittered_stats_mix_the_measured_moments_into_the_changed_channels():
    _, rec, anchor = _window(seed=5, n=120)
    plain = RunningStats(rec.shape[1])
    plain.update(rec.astype(np.float64))
    stats = plain.finalize(SOMA77_LAYOUT.contacts)
    samples = [jitter_window(rec, anchor, np.random.default_rng(s), with_joints=False)[0] for s in range(8)]
    changed = jittered_channels()
    full = jittered_stats(stats, samples, probability=1.0)
    pooled = np.concatenate(samples).astype(np.float64)[:, changed]
    assert np.allclose(full.mean[changed], pooled.mean(0), atol=1e-5)
    assert np.allclose(full.std[changed], np.maximum(pooled.std(0), stats.std[changed]), rtol=1e-4, atol=1e-6)
    assert np.array_equal(full.mean[~changed], stats.mean[~changed])
    assert np.array_equal(full.std[~changed], stats.std[~changed])
    none = jittered_stats(stats, samples, probability=0.0)
    assert np.allclose(none.mean, stats.mean) and np.allclose(none.std, stats.std)
    half = jittered_stats(stats, samples, probability=0.5)
    assert (half.std[changed] >= stats.std[changed]).all()
    assert (half.std[changed] > 2 * stats.std[changed]).any()  # the jitter widens what barely moved
    with pytest.raises(ValueError, match="sample"):
        jittered_stats(stats, [], 0.5)
    # with the legs, the contacts change in the samples but stay binary in the statistics
    rngs = [np.random.default_rng(s) for s in range(8)]
    legs = [jitter_window(rec, anchor, rng, with_joints=False, legs=True)[0] for rng in rngs]
    mixed = jittered_stats(stats, legs, probability=0.5, legs=True)
    contacts = SOMA77_LAYOUT.contacts
    assert np.array_equal(mixed.mean[contacts], stats.mean[contacts])
    assert np.array_equal(mixed.std[contacts], stats.std[contacts])
    leg_rot = jittered_channels(legs=True) & ~jittered_channels()
    leg_rot[contacts] = False
    assert (mixed.std[leg_rot] >= stats.std[leg_rot]).all()
    assert (mixed.std[leg_rot] > stats.std[leg_rot]).any()


@pytest.mark.slow
def test_reader_jitters_a_share_of_the_windows_reproducibly(window_corpus):
    kw = dict(mode="windows", normalize=False, shuffle=False, with_joints=True)
    plain = {(w["key"], w["start"]): w for w in CorpusDataset(window_corpus, "train", **kw)}
    jittered = list(CorpusDataset(window_corpus, "train", pose_augment=0.5, **kw))
    again = list(CorpusDataset(window_corpus, "train", pose_augment=0.5, **kw))
    changed = torch.from_numpy(jittered_channels())
    moved = []
    skeleton = random_motion(n=10).skeleton
    for w, w2 in zip(jittered, again, strict=True):
        assert torch.equal(w["records"], w2["records"])  # the same draws for the same seed and epoch
        p = plain[(w["key"], w["start"])]
        n = int(w["length"])
        assert torch.equal(w["records"][:n][:, ~changed], p["records"][:n][:, ~changed])
        moved.append(bool((w["records"][:n] - p["records"][:n]).abs().max() > 1e-3))
        # the window's joints are its own (jittered) motion's
        back = materialize_motion(w["records"][:n].double(), w["anchor"].double(), skeleton)
        assert (back.joints() - w["joints"][: n + 1].double()).abs().max() < 1e-3
    assert 0.2 < np.mean(moved) < 0.8
    with pytest.raises(ValueError, match="probability"):
        CorpusDataset(window_corpus, "train", pose_augment=1.5)
