"""Heading augmentation of UMR records: a yaw about the vertical axis in the canonical frame.

A corpus clip is canonicalised at its first frame (facing +Z), but real
recordings turn: a window taken after a turn starts at any heading, and so do
the frames inside a long clip. A codec trained on clips that mostly keep
facing +Z never learns to reproduce other headings. Rotating the whole
window by a yaw ``theta`` about +y gives an equally valid motion; in UMR
(:mod:`semoco_motion.umr`) it touches only the channels expressed in the
canonical world frame:

- ``root_delta_world`` and both ``root_velocity_*`` (x, z vectors),
- ``root_rotation`` (6D of ``R_y(theta) R``: both stored columns rotate),
- in the anchor, the root position and root rotation;

the yaw-frame channels (``root_delta_local``, ``key_displacements``), the
root height, the parent-local joint rotations and the contacts do not change.
:func:`materialize_motion` of the rotated records is the rotated motion
(tests/motion/test_heading.py).

Statistics. Training on windows rotated by a uniform yaw changes the
distribution of the world-frame channels: each (x, z) pair becomes
rotationally symmetric, mean 0 and, per channel, variance
``(E[x^2] + E[z^2]) / 2`` of the unrotated data. :func:`heading_symmetric_stats`
derives exactly these from a corpus's statistics (the per-channel mean and
std give each channel's second moment), so the normalisation describes the
augmented data without another pass over the corpus.
"""

from __future__ import annotations

import math

import numpy as np

from semoco_motion.stats import NormStats
from semoco_motion.umr import SOMA77_LAYOUT, UMRLayout


def world_xz_pairs(layout: UMRLayout = SOMA77_LAYOUT) -> list[tuple[int, int]]:
    """Record channel pairs ``(x, z)`` expressed in the canonical world frame (rotate with a yaw)."""
    pairs = []
    for sl in (layout.root_delta_world, layout.root_velocity_short, layout.root_velocity_long):
        pairs.append((sl.start, sl.start + 1))
    r = layout.root_rotation.start  # 6D = (R00, R10, R20, R01, R11, R21): x, z of both columns
    pairs += [(r, r + 2), (r + 3, r + 5)]
    return pairs


def _rotate_pairs(a: np.ndarray, pairs: list[tuple[int, int]], yaw: float) -> np.ndarray:
    # R_y(yaw) (x, 0, z) = (c x + s z, 0, -s x + c z), the convention of rotations.yaw_matrix
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.array(a, copy=True)
    for i, j in pairs:
        x, z = a[..., i], a[..., j]
        out[..., i] = c * x + s * z
        out[..., j] = -s * x + c * z
    return out


def rotate_records(records: np.ndarray, yaw: float, layout: UMRLayout = SOMA77_LAYOUT) -> np.ndarray:
    """Unnormalised records ``[..., D]`` of the motion turned by ``yaw`` radians about +y."""
    return _rotate_pairs(records, world_xz_pairs(layout), yaw)


def rotate_anchor(anchor: np.ndarray, yaw: float) -> np.ndarray:
    """Anchor ``[..., 3 + 6J]``: root position and root rotation 6D turned by ``yaw`` about +y."""
    return _rotate_pairs(anchor, [(0, 2), (3, 5), (6, 8)], yaw)


def rotate_points(points: np.ndarray, yaw: float) -> np.ndarray:
    """Positions ``[..., 3]`` turned by ``yaw`` about the vertical axis through the origin."""
    return _rotate_pairs(points, [(0, 2)], yaw)


def heading_symmetric_stats(stats: NormStats, layout: UMRLayout = SOMA77_LAYOUT) -> NormStats:
    """The statistics of the data under a uniform random yaw (see the module docstring)."""
    mean = stats.mean.astype(np.float64).copy()
    std = stats.std.astype(np.float64).copy()
    for i, j in world_xz_pairs(layout):
        second = 0.5 * (std[i] ** 2 + mean[i] ** 2 + std[j] ** 2 + mean[j] ** 2)
        mean[i] = mean[j] = 0.0
        std[i] = std[j] = math.sqrt(second)
    return NormStats(mean.astype(np.float32), std.astype(np.float32), stats.count)


__all__ = ["heading_symmetric_stats", "rotate_anchor", "rotate_points", "rotate_records", "world_xz_pairs"]
