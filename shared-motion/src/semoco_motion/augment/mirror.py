"""Left/right mirroring of motions and UMR records (reflection in the body's x = 0 plane).

A reflection ``M = diag(-1, 1, 1)`` of the world turns a motion into its
mirror image: positions ``p -> M p``, every rotation ``R -> M R M`` (global
and, because ``M M = I``, parent-local alike), and each joint takes the part
of its left/right counterpart (``LeftArm`` <-> ``RightArm``; joints without a
side keep their own). SOMA77's rest offsets are mirror-symmetric (tested), so
the mirror of a motion is again a motion of the same skeleton.

In UMR (:mod:`semoco_motion.umr`) the mirror is a signed permutation of the
channels: x components of every planar vector change sign (a root-yaw frame
vector mirrors like a world one, since ``M R_y(a) M = R_y(-a)``); a 6D block
``(c0x, c0y, c0z, c1x, c1y, c1z)`` of ``M R M`` is ``R``'s times
``(1, -1, -1, -1, 1, 1)``; joint blocks, key joints and contacts move to
their counterparts. :func:`mirror_records` is exact:
``materialize(mirror_records(r)) = mirror_motion(materialize(r))``
(tests/motion/test_mirror.py). A mirrored captioned clip describes the other
side: :func:`mirror_caption` swaps "left" and "right" in its text.

Statistics under mirroring with probability 1/2 are a two-part mixture:
:func:`mirror_mixed_stats` derives them from a corpus's statistics.
"""

from __future__ import annotations

import functools
import re

import numpy as np
import torch

from semoco_motion.motion import Motion
from semoco_motion.skeleton import Skeleton, joint_role, soma77
from semoco_motion.stats import NormStats
from semoco_motion.umr import UMRLayout

#: Signs of a 6D block ``(c0x, c0y, c0z, c1x, c1y, c1z)`` under ``R -> M R M``.
SIGN_6D = (1.0, -1.0, -1.0, -1.0, 1.0, 1.0)
_SIDE = re.compile(r"Left|Right")


def joint_mirror_map(skeleton: Skeleton) -> list[int]:
    """``sigma[j]``: the joint on the other side of ``j`` (``j`` itself when it has no side)."""
    names = list(skeleton.joint_names)
    out = []
    for name in names:
        other = _SIDE.sub(lambda m: "Right" if m.group() == "Left" else "Left", name)
        if other not in names:
            raise ValueError(f"{skeleton.name}: joint {name!r} has no mirror joint {other!r}")
        out.append(names.index(other))
    return out


def mirror_motion(motion: Motion) -> Motion:
    """The mirror image of a motion (same skeleton, left and right exchanged)."""
    sigma = joint_mirror_map(motion.skeleton)
    m = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=motion.local_rotations.dtype))
    rot = m @ motion.local_rotations[:, sigma] @ m
    root = motion.root_translation * torch.tensor([-1.0, 1.0, 1.0], dtype=motion.root_translation.dtype)
    return Motion(motion.skeleton, motion.fps, root, rot, list(motion.captions), motion.source)


def _signed_permutation(layout: UMRLayout, skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    sigma = joint_mirror_map(skeleton)
    perm = np.arange(layout.dim)
    sign = np.ones(layout.dim)
    for sl in (layout.root_delta_local, layout.root_delta_world, layout.root_velocity_short,
               layout.root_velocity_long):  # fmt: skip
        sign[sl.start] = -1.0
    sign[layout.root_rotation] = SIGN_6D
    j0 = layout.joint_rotations.start
    for j in range(1, layout.num_joints):  # record blocks hold joints 1..J-1
        dst, src = j0 + 6 * (j - 1), j0 + 6 * (sigma[j] - 1)
        perm[dst : dst + 6] = np.arange(src, src + 6)
        sign[dst : dst + 6] = SIGN_6D
    keys, contacts = list(joint_role(skeleton, "key")), list(joint_role(skeleton, "contact"))
    k0 = layout.key_displacements.start
    for i, j in enumerate(keys):
        src = k0 + 3 * keys.index(sigma[j])
        perm[k0 + 3 * i : k0 + 3 * i + 3] = np.arange(src, src + 3)
        sign[k0 + 3 * i] = -1.0
    c0 = layout.contacts.start
    for i, j in enumerate(contacts):
        perm[c0 + i] = c0 + contacts.index(sigma[j])
    return perm, sign


@functools.lru_cache(maxsize=8)
def _soma77_record_map(layout: UMRLayout) -> tuple[np.ndarray, np.ndarray]:
    return _signed_permutation(layout, soma77())


def record_mirror(layout: UMRLayout, skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(perm [D], sign [D])`` with ``mirrored = records[..., perm] * sign`` (default: SOMA77)."""
    if skeleton is None or skeleton.name == "soma77":
        return _soma77_record_map(layout)
    return _signed_permutation(layout, skeleton)


def anchor_mirror(skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(perm, sign)`` of an anchor ``[3 + 6J]``: root position, then a 6D block per joint."""
    skeleton = skeleton or soma77()
    sigma = joint_mirror_map(skeleton)
    perm = np.concatenate([[0, 1, 2]] + [3 + 6 * sigma[j] + np.arange(6) for j in range(len(sigma))])
    sign = np.concatenate([[-1.0, 1.0, 1.0]] + [np.asarray(SIGN_6D)] * len(sigma))
    return perm, sign


def mirror_records(records: np.ndarray, layout: UMRLayout, skeleton: Skeleton | None = None) -> np.ndarray:
    """Unnormalised records ``[..., D]`` of the mirrored motion."""
    perm, sign = record_mirror(layout, skeleton)
    return (records[..., perm] * sign).astype(records.dtype)


def mirror_anchor(anchor: np.ndarray, skeleton: Skeleton | None = None) -> np.ndarray:
    """Anchor ``[..., 3 + 6J]`` of the mirrored motion."""
    perm, sign = anchor_mirror(skeleton)
    return (anchor[..., perm] * sign).astype(anchor.dtype)


def mirror_points(points: np.ndarray, skeleton: Skeleton | None = None) -> np.ndarray:
    """Joint positions ``[..., J, 3]`` of the mirrored motion (x negated, joints exchanged)."""
    sigma = joint_mirror_map(skeleton or soma77())
    return (points[..., sigma, :] * np.array([-1.0, 1.0, 1.0])).astype(points.dtype)


def mirror_mixed_stats(stats: NormStats, layout: UMRLayout, skeleton: Skeleton | None = None) -> NormStats:
    """Statistics of the data mirrored with probability 1/2 (an equal mixture of both)."""
    perm, sign = record_mirror(layout, skeleton)
    mean, std = stats.mean.astype(np.float64), stats.std.astype(np.float64)
    second = std**2 + mean**2
    mixed_mean = 0.5 * (mean + sign * mean[perm])
    mixed_second = 0.5 * (second + second[perm])
    mixed_std = np.sqrt(np.maximum(mixed_second - mixed_mean**2, 0.0))
    # a channel constant in both halves keeps its (already floored) std
    mixed_std = np.maximum(mixed_std, np.minimum(std, std[perm]))
    return NormStats(mixed_mean.astype(np.float32), mixed_std.astype(np.float32), stats.count)


def mirror_caption(text: str) -> str:
    """A caption of the mirrored motion: "left" and "right" exchanged (case kept)."""

    def swap(m: re.Match) -> str:
        word = m.group()
        other = {"left": "right", "right": "left"}[word.lower()]
        if word.isupper():
            return other.upper()
        return other.capitalize() if word[0].isupper() else other

    return re.sub(r"\b(left|right)\b", swap, text, flags=re.IGNORECASE)


__all__ = ["anchor_mirror", "joint_mirror_map", "mirror_anchor", "mirror_caption", "mirror_mixed_stats",
           "mirror_motion", "mirror_points", "mirror_records", "record_mirror"]  # fmt: skip
