"""The rotation helpers of the retargeting solver, batched over frames, in float64."""

from __future__ import annotations

import torch
from torch import Tensor

from semoco_motion.rotations import axis_angle_to_matrix, skew

_PARALLEL_SIN = 0.2  # bones within ~11 degrees of one line leave the twist about it to other cues

__all__ = ["align", "angle_deg", "parallel", "project_so3", "rotation_between", "twisted", "unit", "wahba"]


def unit(x: Tensor) -> Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def rotation_between(a: Tensor, b: Tensor) -> Tensor:
    """Smallest rotation taking unit ``a`` to unit ``b``, ``[..., 3] -> [..., 3, 3]``."""
    a, b = torch.broadcast_tensors(a, b)
    c = torch.cross(a, b, dim=-1)
    d = (a * b).sum(-1)
    k = skew(c)
    eye = torch.eye(3, dtype=a.dtype).expand(k.shape)
    rot = eye + k + (k @ k) / (1 + d).clamp_min(1e-12)[..., None, None]
    opposite = d < -1 + 1e-9
    if opposite.any():
        # any half turn about an axis perpendicular to a will do
        helper = torch.zeros_like(a)
        helper.scatter_(-1, a.abs().argmin(-1, keepdim=True), 1.0)
        axis = unit(torch.cross(a, helper, dim=-1))
        half_turn = 2 * axis[..., :, None] * axis[..., None, :] - eye
        rot = torch.where(opposite[..., None, None], half_turn, rot)
    return rot


def align(rot: Tensor, v: Tensor, u: Tensor) -> Tensor:
    """``rot`` turned by the smallest rotation that makes ``rot @ v`` equal ``u`` (unit vectors)."""
    return rotation_between(unit((rot @ v[:, None])[..., 0]), u) @ rot


def twisted(rot: Tensor, v: Tensor, u: Tensor, s_rest: Tensor, s_posed: Tensor) -> Tensor:
    """``rot`` aligned so that ``v -> u`` exactly and ``s_rest`` turns towards ``s_posed`` about ``u``.

    The two-vector (TRIAD) frame: the bone fixes the direction, the side vector only
    the twist about it. Where ``s_posed`` is parallel to ``u`` it says nothing, and
    the twist of ``rot`` stays.
    """
    aligned = align(rot, v, u)
    s_from = (aligned @ s_rest[:, None])[..., 0]
    # both side vectors projected onto the plane across the bone
    a = s_from - (s_from * u).sum(-1, keepdim=True) * u
    b = s_posed - (s_posed * u).sum(-1, keepdim=True) * u
    usable = (a.norm(dim=-1) > 1e-6) & (b.norm(dim=-1) > 1e-6)
    a, b = unit(a), unit(b)
    twist = torch.atan2((torch.cross(a, b, dim=-1) * u).sum(-1), (a * b).sum(-1))
    twist = torch.where(usable, twist, torch.zeros_like(twist))
    return axis_angle_to_matrix(u * twist[..., None]) @ aligned


def project_so3(m: Tensor) -> Tensor:
    """The rotation nearest to ``m`` in the Frobenius norm, ``[..., 3, 3]``."""
    u, _, vh = torch.linalg.svd(m)
    d = torch.linalg.det(u @ vh)
    fix = torch.ones_like(u[..., 0])
    fix[..., 2] = d
    return (u * fix[..., None, :]) @ vh


def wahba(pairs: list[tuple[Tensor, Tensor, float]], prior: Tensor, prior_weight: float = 1e-6) -> Tensor:
    """Rotation ``R`` maximising ``sum w u.(R v)`` for ``(v [3], u [..., 3], w)`` pairs.

    A faint pull towards ``prior [..., 3, 3]`` decides the rotation only where the
    pairs leave it free (all directions parallel); elsewhere it moves the answer by
    about ``prior_weight`` radians.
    """
    b = prior_weight * prior
    for v, u, w in pairs:
        b = b + w * u[..., :, None] * v[None, :]
    return project_so3(b)


def parallel(directions: list[Tensor]) -> bool:
    """Whether unit vectors ``[3]`` lie (nearly) along one line, which leaves a fit a free twist."""
    if len(directions) < 2:
        return True
    spread = torch.linalg.svdvals(torch.stack(directions))
    return bool(spread[1] < _PARALLEL_SIN * spread[0])


def angle_deg(a: Tensor, b: Tensor) -> Tensor:
    """Angle between unit vectors in degrees (atan2 form: accurate near 0 and 180)."""
    return torch.rad2deg(torch.atan2(torch.cross(a, b, dim=-1).norm(dim=-1), (a * b).sum(-1)))
