"""Pose augmentation of UMR windows: smooth random rotations of the upper body, optionally the legs.

The embedded corpus is synthetic: its spine, neck, arms and hands keep close
to the synthesizer's relaxed pose, so a codec trained on it reconstructs a
recording's raised arms, bent trunk or turned head as that relaxed pose. The corpus
cannot be made to cover every pose, but a codec's training windows can:
:func:`jitter_window` adds to each upper-body joint a rotation offset that
moves smoothly across the window, in the joint's parent frame,

    R'_j(t) = exp([(1 - s) v0_j + s v1_j]_x) R_j(t),   s = t / (F - 1),

with two random rotation vectors ``v0_j, v1_j`` per joint (uniform axis,
angle uniform in ``[0, limit_j]``; :data:`UPPER_BODY_LIMITS_DEG`). The root
and its trajectory are never touched, so the root channels stay exactly as
recorded (they are copied, not recomputed: a window's multi-scale root
velocities would otherwise lose the frames before it), while the joint
rotations and the key displacements of the chest, head and hands are
recomputed from the jittered pose by forward kinematics
(:func:`semoco_motion.umr.key_displacements`, as
:func:`~semoco_motion.umr.encode_umr` does). With ``legs`` the hips, knees,
ankles and toes are turned too (:data:`LOWER_BODY_LIMITS_DEG`), and the
feet's key displacements and the foot contacts are recomputed (a contact of
record t reads frames t and t + 1 only, both inside the window, so they are
exactly what ``encode_umr`` gives for the jittered motion). The pelvis keeps
its recorded height, so a turned leg lifts its foot (a leg hanging straight
is its lowest pose): the jittered windows may float, they do not sink far
below the floor. Not in the paper, whose corpus is large and real.

Statistics. The jitter widens the distribution of the channels it changes;
:func:`jittered_stats` mixes the corpus statistics with moments measured on
jittered sample windows, channel by channel for the changed channels only,
so that the normalisation describes the training data as the codec sees it.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.contacts import detect_foot_contacts
from semoco_motion.kinematics import forward_kinematics
from semoco_motion.motion import Motion
from semoco_motion.rotations import axis_angle_to_matrix, matrix_to_rotation_6d, yaw_from_matrix
from semoco_motion.skeleton import Skeleton, get_skeleton, joint_role, soma77
from semoco_motion.stats import NormStats
from semoco_motion.umr import SOMA77_LAYOUT, UMRLayout, key_displacements, materialize_root_and_rotations

#: Largest offset angle per joint (degrees). The trunk and neck joints add up
#: (three spine joints: up to 45 degrees of bend or twist); the arms get the
#: most, since they are where synthetic and recorded motion differ most.
UPPER_BODY_LIMITS_DEG: dict[str, float] = {
    "Spine1": 15.0, "Spine2": 15.0, "Chest": 15.0,
    "Neck1": 20.0, "Neck2": 20.0, "Head": 30.0,
    "LeftShoulder": 15.0, "RightShoulder": 15.0,
    "LeftArm": 80.0, "RightArm": 80.0,
    "LeftForeArm": 60.0, "RightForeArm": 60.0,
    "LeftHand": 40.0, "RightHand": 40.0,
}  # fmt: skip

#: Largest offset angle per leg joint (degrees) under ``legs``: the hip joints most (a raised
#: knee, a stride, a kick), the knees enough for a crouch or a climbing step, the feet least.
LOWER_BODY_LIMITS_DEG: dict[str, float] = {
    "LeftLeg": 45.0, "RightLeg": 45.0,
    "LeftShin": 45.0, "RightShin": 45.0,
    "LeftFoot": 25.0, "RightFoot": 25.0,
    "LeftToeBase": 15.0, "RightToeBase": 15.0,
}  # fmt: skip


def _limits_deg(legs: bool) -> dict[str, float]:
    return {**UPPER_BODY_LIMITS_DEG, **LOWER_BODY_LIMITS_DEG} if legs else UPPER_BODY_LIMITS_DEG


def jittered_joints(skeleton: Skeleton, legs: bool = False) -> list[int]:
    """Indices of the joints :func:`jitter_window` turns (:data:`UPPER_BODY_LIMITS_DEG`, with
    ``legs`` also :data:`LOWER_BODY_LIMITS_DEG`)."""
    return skeleton.indices(list(_limits_deg(legs)))


def jitter_limits(scale: float = 1.0, legs: bool = False) -> np.ndarray:
    """Largest offset angle ``[K]`` (radians) of each of :func:`jittered_joints`, in its order."""
    return np.radians(np.array(list(_limits_deg(legs).values()))) * scale


def jitter_vectors(frames: int, limits: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotation vectors ``[F, K, 3]`` (float64) blending two random rotation vectors per joint."""
    K = limits.shape[0]
    axes = rng.normal(size=(2, K, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True).clip(min=1e-12)
    vectors = axes * (rng.uniform(size=(2, K, 1)) * limits[None, :, None])
    s = np.linspace(0.0, 1.0, frames)[:, None, None] if frames > 1 else np.zeros((1, 1, 1))
    return (1.0 - s) * vectors[0] + s * vectors[1]


def jitter_offsets(frames: int, limits: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
    """Rotation offsets ``[F, K, 3, 3]`` (float64): :func:`jitter_vectors` as matrices."""
    return axis_angle_to_matrix(torch.from_numpy(jitter_vectors(frames, limits, rng)))


def jitter_motion(motion: Motion, joints: list[int], offsets: torch.Tensor) -> Motion:
    """``motion`` with the local rotations of ``joints`` pre-multiplied by ``offsets [N, K, 3, 3]``
    (in the parent's frame)."""
    rot = motion.local_rotations.clone()
    rot[:, joints] = offsets.to(rot.dtype) @ rot[:, joints]
    return Motion(
        motion.skeleton, motion.fps, motion.root_translation, rot, list(motion.captions), motion.source
    )


@functools.lru_cache(maxsize=8)
def _channels(skeleton_name: str, layout: UMRLayout, legs: bool) -> np.ndarray:
    skeleton = get_skeleton(skeleton_name)
    changed = np.zeros(layout.dim, bool)
    jittered = set(jittered_joints(skeleton, legs))
    start = layout.joint_rotations.start
    for j in jittered:
        changed[start + 6 * (j - 1) : start + 6 * j] = True
    start = layout.key_displacements.start
    for k, j in enumerate(joint_role(skeleton, "key")):
        p = j
        while p >= 0 and p not in jittered:  # a key joint moves when a joint above it turns
            p = int(skeleton.parents[p])
        if p >= 0:
            changed[start + 3 * k : start + 3 * k + 3] = True
    if legs:
        changed[layout.contacts] = True
    changed.setflags(write=False)
    return changed


def jittered_channels(
    layout: UMRLayout = SOMA77_LAYOUT, skeleton: Skeleton | None = None, legs: bool = False
) -> np.ndarray:
    """Record channels :func:`jitter_window` may change ``[D]`` bool (read-only): the jittered
    joints' rotations, the key displacements of the key joints below them and, with ``legs``,
    the foot contacts."""
    return _channels((skeleton or _soma77()).name, layout, bool(legs))


@functools.lru_cache(maxsize=1)
def _soma77() -> Skeleton:
    return soma77()


def jitter_window(
    records: np.ndarray,
    anchor: np.ndarray,
    rng: np.random.Generator,
    skeleton: Skeleton | None = None,
    scale: float = 1.0,
    with_joints: bool = True,
    legs: bool = False,
    fps: float = CORPUS_FPS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A window with its upper body (and with ``legs`` its legs) jittered (module docstring).

    Args:
        records: unnormalised records ``[L, D]`` of a window.
        anchor: its start-frame anchor ``[3 + 6J]``.
        rng: the source of the offsets.
        scale: multiplies every angle limit.
        with_joints: also return the joint positions.
        legs: also turn the legs and recompute the foot contacts.
        fps: the record rate (the contacts' speed threshold is in m/s).

    Returns:
        ``(records [L, D], anchor [3 + 6J], joints [L + 1, J, 3] or None)`` float32: the
        jittered window and the world joint positions of its frames (the teacher's input).
    """
    return jitter_windows([records], [anchor], [rng], skeleton, scale, with_joints, legs, fps)[0]


def jitter_windows(
    records: list[np.ndarray],
    anchors: list[np.ndarray],
    rngs: list[np.random.Generator],
    skeleton: Skeleton | None = None,
    scale: float = 1.0,
    with_joints: bool = True,
    legs: bool = False,
    fps: float = CORPUS_FPS,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """:func:`jitter_window` of several windows (of any lengths) in one pass.

    One materialisation and one forward kinematics for all of them: for a 64-record
    window the per-call overhead of the dozen tree levels is most of the cost, so a
    reader that jitters a batch of windows at once spends a fraction of the time.
    Window ``i`` draws its offsets from ``rngs[i]`` alone and gets what
    :func:`jitter_window` gives it.
    """
    if not (len(records) == len(anchors) == len(rngs)):
        raise ValueError(f"{len(records)} windows, {len(anchors)} anchors, {len(rngs)} generators")
    if not records:
        return []
    skeleton = skeleton or _soma77()
    layout = UMRLayout.for_skeleton(skeleton)
    lengths = [int(r.shape[0]) for r in records]
    n, longest = len(records), max(lengths)
    # shorter windows repeat their last record: materialisation runs forward in time, so the
    # padding only makes frames that are cut off again (and never a degenerate 6D rotation)
    padded = np.stack(
        [np.asarray(r, np.float32)[np.minimum(np.arange(longest), len(r) - 1)] for r in records]
    )
    # the root and the rotations of frames 0..L as materialize_motion recovers them (eq. umr-materialization)
    root, local = materialize_root_and_rotations(
        torch.from_numpy(padded), layout, torch.from_numpy(np.stack([np.asarray(a, np.float32) for a in anchors]))
    )  # fmt: skip
    joints = jittered_joints(skeleton, legs)
    limits = jitter_limits(scale, legs)
    vectors = np.zeros((n, longest + 1, len(joints), 3))  # a zero vector is the identity (the padding)
    for i, (length, rng) in enumerate(zip(lengths, rngs, strict=True)):
        vectors[i, : length + 1] = jitter_vectors(length + 1, limits, rng)
    offsets = axis_angle_to_matrix(torch.from_numpy(vectors)).to(local.dtype)
    local[:, :, joints] = offsets @ local[:, :, joints]
    _, positions = forward_kinematics(skeleton, root, local)  # [N, L + 1, J, 3]
    start = layout.joint_rotations.start
    six_d = matrix_to_rotation_6d(local[:, :, joints]).flatten(-2).numpy()  # [N, L + 1, 6K]
    # the 6D channels of the jittered joints in the records and in the anchor (joint j's six)
    record_columns = np.concatenate([np.arange(start + 6 * (j - 1), start + 6 * j) for j in joints])
    anchor_columns = np.concatenate([np.arange(3 + 6 * j, 3 + 6 * j + 6) for j in joints])
    keys = list(joint_role(skeleton, "key"))
    feet = list(joint_role(skeleton, "contact"))
    yaw_next = yaw_from_matrix(local[:, 1:, 0])  # [N, L]
    moved = jittered_channels(layout, skeleton, legs)[layout.key_displacements]
    contacts = detect_foot_contacts(positions[:, :, feet], fps).numpy() if legs else None
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
    for i, length in enumerate(lengths):
        rec = np.array(records[i], dtype=np.float32, copy=True)
        rec[:, record_columns] = six_d[i, 1 : length + 1]
        kd = rec[:, layout.key_displacements]  # a view: writing it writes rec
        pos = positions[i, : length + 1]
        kd[:, moved] = key_displacements(pos[:, keys], yaw_next[i, :length]).numpy()[:, moved]
        if contacts is not None:  # record t's contacts are frame t + 1's (as encode_umr computes them)
            rec[:, layout.contacts] = contacts[i, 1 : length + 1]
        anchor = np.array(anchors[i], dtype=np.float32, copy=True)
        anchor[anchor_columns] = six_d[i, 0]  # the jittered joints' rotations at the start frame
        out.append((rec, anchor, pos.numpy() if with_joints else None))
    return out


def jittered_stats(
    stats: NormStats,
    samples: list[np.ndarray],
    probability: float,
    layout: UMRLayout = SOMA77_LAYOUT,
    skeleton: Skeleton | None = None,
    legs: bool = False,
) -> NormStats:
    """The statistics of data jittered with ``probability`` (see the module docstring).

    Args:
        stats: the corpus's statistics (of the data as it is).
        samples: jittered sample windows, unnormalised records ``[L_i, D]`` each.
        probability: the share of training windows that are jittered.
        legs: the samples were jittered with ``legs`` (the contacts stay binary: not mixed).
    """
    if not samples:
        raise ValueError("jittered_stats needs at least one jittered sample window")
    changed = jittered_channels(layout, skeleton, legs).copy()
    changed[layout.contacts] = False  # binary channels keep mean 0 / std 1 (RunningStats.finalize)
    x = np.concatenate([np.asarray(s, np.float64) for s in samples])[:, changed]
    mean, std = stats.mean.astype(np.float64).copy(), stats.std.astype(np.float64).copy()
    second = std[changed] ** 2 + mean[changed] ** 2
    mixed_mean = (1.0 - probability) * mean[changed] + probability * x.mean(0)
    mixed_second = (1.0 - probability) * second + probability * (x**2).mean(0)
    # never narrower than the corpus's own (already floored) spread
    mixed_std = np.maximum(np.sqrt(np.maximum(mixed_second - mixed_mean**2, 0.0)), std[changed])
    mean[changed], std[changed] = mixed_mean, mixed_std
    return NormStats(mean.astype(np.float32), std.astype(np.float32), stats.count)


__all__ = ["LOWER_BODY_LIMITS_DEG", "UPPER_BODY_LIMITS_DEG", "jitter_limits", "jitter_motion", "jitter_offsets",
           "jitter_vectors", "jitter_window", "jitter_windows", "jittered_channels", "jittered_joints", "jittered_stats"]  # fmt: skip
