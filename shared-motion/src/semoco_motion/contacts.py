"""Foot-contact detection: one rule for the UMR contact channels and for FootSkate.

A foot joint is in contact at frame t when its 3-D speed is below 0.15 m/s
and its height is below 0.12 m (the paper's FootSkate protocol,
sup:evaluation). The speed at frame t is the backward difference
``|p_t - p_{t-1}| * fps``, so the contact of a UMR record (the transition
into frame t+1) is measured over that same transition; frame 0 takes the
speed of frame 1.
"""

from __future__ import annotations

import torch
from torch import Tensor

CONTACT_SPEED_M_S = 0.15
CONTACT_HEIGHT_M = 0.12


def joint_speeds(positions: Tensor, fps: float) -> Tensor:
    """Per-frame 3-D speed ``[..., N, C, 3] -> [..., N, C]`` in m/s (backward difference)."""
    if positions.shape[-3] < 2:
        raise ValueError("speeds need at least two frames")
    v = (positions[..., 1:, :, :] - positions[..., :-1, :, :]).norm(dim=-1) * fps
    return torch.cat([v[..., :1, :], v], dim=-2)


def detect_foot_contacts(
    positions: Tensor,
    fps: float,
    speed_threshold: float = CONTACT_SPEED_M_S,
    height_threshold: float = CONTACT_HEIGHT_M,
) -> Tensor:
    """Boolean contacts ``[..., N, C]`` of foot joints ``[..., N, C, 3]`` (metres, y up)."""
    speed = joint_speeds(positions, fps)
    return (speed < speed_threshold) & (positions[..., 1] < height_threshold)
