"""Resampling a motion to another frame rate (the project's rate is 50 fps)."""

from __future__ import annotations

import math

import torch

from semoco_motion.motion import Motion
from semoco_motion.rotations import matrix_to_quaternion, quaternion_slerp, quaternion_to_matrix

TARGET_FPS = 50.0


def resample(motion: Motion, fps: float = TARGET_FPS) -> Motion:
    """Resample to ``fps``: linear root translation, slerp for every joint rotation.

    Output frame k sits at time k / fps; frames run while that time stays within
    the source clip, so no extrapolation happens.
    """
    if abs(motion.fps - fps) < 1e-9:
        return motion
    n = motion.num_frames
    duration = (n - 1) / motion.fps
    n_out = math.floor(duration * fps + 1e-6) + 1
    t = torch.arange(n_out, dtype=torch.float64) * (motion.fps / fps)  # in source frames
    i0 = t.floor().long().clamp(max=n - 1)
    i1 = (i0 + 1).clamp(max=n - 1)
    w = (t - i0.double()).to(motion.root_translation.dtype)
    root = motion.root_translation
    root_out = root[i0] + w[:, None] * (root[i1] - root[i0])
    q = matrix_to_quaternion(motion.local_rotations)
    q_out = quaternion_slerp(q[i0], q[i1], w[:, None].expand(-1, q.shape[1]))
    return Motion(
        motion.skeleton, fps, root_out, quaternion_to_matrix(q_out), list(motion.captions), motion.source
    )
