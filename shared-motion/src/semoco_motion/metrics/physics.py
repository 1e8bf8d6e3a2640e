"""Physical plausibility: FootSkate (m/s) and Jerk (m/s^3).

Both read *world-space* joint positions in metres with y up (reference.md,
"Pitfalls": foot skate must be measured on world-space positions -- a
pelvis-aligned or root-relative clip hides the sliding). Positions are
``[..., N, J, 3]`` with any leading axes being independent clips, or a list
of clips ``[N_i, J, 3]`` of different lengths, which are pooled.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from semoco_motion.contacts import detect_foot_contacts, joint_speeds
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics._inputs import ClipsLike, as_clips, as_points, check_fps, is_clip_list, joint_index
from semoco_motion.skeleton import CONTACT_JOINTS4

__all__ = ["FootSkateStats", "foot_skate_m_s", "foot_skate_stats", "jerk_m_s3"]


class FootSkateStats(NamedTuple):
    """FootSkate with its support: ``num_contacts`` of ``num_pairs`` (frame, foot joint) pairs."""

    foot_skate_m_s: float
    num_contacts: int
    num_pairs: int


def _clip_tensors(positions: ClipsLike) -> list[Tensor]:
    # A batch keeps its leading axes: the contact rule and the differences run along the frame axis only.
    if is_clip_list(positions):
        return as_clips(positions, "positions")
    return [as_points(positions, "positions", min_ndim=3)]


def foot_skate_stats(
    positions: ClipsLike, fps: float, foot_joints: Sequence[int] = CONTACT_JOINTS4
) -> FootSkateStats:
    """FootSkate and the number of contact pairs it averages over (see :func:`foot_skate_m_s`)."""
    fps = check_fps(fps)
    total = 0.0
    contacts_n = 0
    pairs_n = 0
    for i, clip in enumerate(_clip_tensors(positions)):
        idx = joint_index(foot_joints, clip.shape[-2], "foot_joints").to(clip.device)
        if clip.shape[-3] < 2:
            raise MotionInputError(f"positions clip {i}: {clip.shape[-3]} frame(s); FootSkate needs two")
        feet = clip[..., idx, :]
        contact = detect_foot_contacts(feet, fps)
        # Horizontal speed by the very backward difference (and frame-0 rule) that the contact rule uses.
        horizontal = feet * torch.tensor([1.0, 0.0, 1.0], dtype=feet.dtype, device=feet.device)
        speed_xz = joint_speeds(horizontal, fps)
        total += float(speed_xz[contact].sum())
        contacts_n += int(contact.sum())
        pairs_n += contact.numel()
    mean = total / contacts_n if contacts_n else 0.0
    return FootSkateStats(mean, contacts_n, pairs_n)


def foot_skate_m_s(positions: ClipsLike, fps: float, foot_joints: Sequence[int] = CONTACT_JOINTS4) -> float:
    """Mean horizontal foot speed over detected contacts, m/s (paper, sup:evaluation "FootSkate").

    Contacts come from :func:`semoco_motion.contacts.detect_foot_contacts`
    (3-D speed < 0.15 m/s and height y < 0.12 m, backward difference). The
    value is the mean horizontal (x, z) speed, by the same backward
    difference, over all contact (frame, joint) pairs; for a list of clips
    the pairs of all clips are pooled, so each contact counts once whatever
    clip it is in.

    Args:
        positions: world-space joint positions in metres, y up,
            ``[..., N, J, 3]`` or a list of ``[N_i, J, 3]`` clips (N >= 2).
        fps: frame rate of the positions.
        foot_joints: the foot joints; SOMA77 LeftFoot, LeftToeBase,
            RightFoot, RightToeBase by default.

    Returns:
        0.0 when no contact is detected at all (nothing skates). That is
        also what a perfectly planted foot gives; use
        :func:`foot_skate_stats` to tell the two apart.
    """
    return foot_skate_stats(positions, fps, foot_joints).foot_skate_m_s


def jerk_m_s3(positions: ClipsLike, fps: float, joints: Sequence[int] | None = None) -> float:
    """Mean joint-jerk magnitude in m/s^3 (paper, eq. sup-jerk and sup-mean-jerk).

    ``J_{t,j} = (p_{t+3,j} - 3 p_{t+2,j} + 3 p_{t+1,j} - p_{t,j}) / dt^3`` with
    ``dt = 1 / fps``; the value is the mean of ``||J_{t,j}||`` over
    ``t = 0 .. N-4`` and the evaluated joints. A list of clips pools all
    (t, j) terms of all clips. No smoothing is applied.

    Args:
        positions: joint positions in metres, ``[..., N, J, 3]`` or a list of
            ``[N_i, J, 3]`` clips, each with N >= 4 frames.
        fps: frame rate of the positions (after any protocol resampling).
        joints: evaluated joint subset; ``None`` for all joints.
    """
    fps = check_fps(fps)
    total = 0.0
    count = 0
    for i, clip in enumerate(_clip_tensors(positions)):
        if clip.shape[-3] < 4:
            raise MotionInputError(f"positions clip {i}: {clip.shape[-3]} frame(s); Jerk needs four")
        idx = joint_index(joints, clip.shape[-2])
        if idx is not None:
            clip = clip[..., idx.to(clip.device), :]
        third = torch.diff(clip, n=3, dim=-3)
        magnitude = third.norm(dim=-1) * fps**3
        total += float(magnitude.sum())
        count += magnitude.numel()
    return total / count
