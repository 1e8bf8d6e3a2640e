"""Rotation conversions, batched over any leading dims and differentiable.

Conventions:

* matrices act on column vectors (``v' = R v``), shape ``[..., 3, 3]``;
* quaternions are ``(w, x, y, z)``, shape ``[..., 4]``;
* axis-angle is the rotation vector (axis times angle in radians), ``[..., 3]``;
* 6D is the first two matrix columns, ``(R00, R10, R20, R01, R11, R21)``,
  decoded by Gram-Schmidt (Zhou et al. 2019; reference.md);
* Euler angles are in radians, ``[..., 3]``, one per letter of ``order``
  (e.g. ``"ZYX"``), applied as intrinsic rotations: ``R = R_a R_b R_c`` for
  order ``"abc"``, which is how BVH channel orders read.
"""

from __future__ import annotations

import torch
from torch import Tensor

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _safe_norm(x: Tensor, dim: int = -1, keepdim: bool = False, eps: float = 1e-12) -> Tensor:
    return torch.sqrt((x * x).sum(dim=dim, keepdim=keepdim).clamp_min(eps))


# --- axis-angle -----------------------------------------------------------------------


def axis_angle_to_matrix(aa: Tensor) -> Tensor:
    """Rodrigues' formula. ``[..., 3] -> [..., 3, 3]``; exact and smooth at angle 0."""
    theta2 = (aa * aa).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    # sin(t)/t and (1-cos t)/t^2 with Taylor fall-backs near zero
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix ``[..., 3] -> [..., 3, 3]``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape, 3)


def matrix_to_axis_angle(m: Tensor) -> Tensor:
    """``[..., 3, 3] -> [..., 3]`` via quaternions (stable for all angles)."""
    return quaternion_to_axis_angle(matrix_to_quaternion(m))


def quaternion_to_axis_angle(q: Tensor) -> Tensor:
    q = standardize_quaternion(q)
    xyz = q[..., 1:]
    s = _safe_norm(xyz, keepdim=True)
    angle = 2 * torch.atan2(s, q[..., :1])
    # angle/sin(angle/2) -> 2 as angle -> 0
    scale = torch.where(s < 1e-6, 2.0 / q[..., :1].clamp_min(1e-6), angle / s)
    return xyz * scale


def axis_angle_to_quaternion(aa: Tensor) -> Tensor:
    theta = _safe_norm(aa, keepdim=True)
    half = theta / 2
    small = theta < 1e-6
    k = torch.where(small, 0.5 - theta * theta / 48, torch.sin(half) / theta)
    return torch.cat([torch.cos(half), aa * k], dim=-1)


# --- quaternions ----------------------------------------------------------------------


def standardize_quaternion(q: Tensor) -> Tensor:
    """Unit quaternion with a non-negative real part (q and -q are one rotation)."""
    q = q / _safe_norm(q, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    q = q / _safe_norm(q, keepdim=True)
    w, x, y, z = q.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    )  # fmt: skip
    return m.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(m: Tensor) -> Tensor:
    """``[..., 3, 3] -> [..., 4]``, picking the best-conditioned of four formulas."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # 4*q_i^2 for w, x, y, z
    sq = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    r = torch.sqrt(sq.clamp_min(1e-12))  # 2*|q_i|
    cand = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1) / (2 * r[..., :1]),
            torch.stack([m21 - m12, r[..., 1] ** 2, m10 + m01, m02 + m20], -1) / (2 * r[..., 1:2]),
            torch.stack([m02 - m20, m10 + m01, r[..., 2] ** 2, m12 + m21], -1) / (2 * r[..., 2:3]),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, r[..., 3] ** 2], -1) / (2 * r[..., 3:4]),
        ],
        dim=-2,
    )  # [..., 4 candidates, 4]
    best = sq.argmax(-1)
    q = torch.gather(cand, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    return standardize_quaternion(q)


def quaternion_slerp(q0: Tensor, q1: Tensor, t: Tensor | float) -> Tensor:
    """Spherical interpolation along the shorter arc; ``t`` broadcasts against ``[...]``."""
    t = torch.as_tensor(t, dtype=q0.dtype, device=q0.device)
    if t.dim() == q0.dim() - 1:
        t = t[..., None]
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    w0 = torch.where(near, 1 - t, torch.sin((1 - t) * theta) / sin_theta.clamp_min(1e-6))
    w1 = torch.where(near, t, torch.sin(t * theta) / sin_theta.clamp_min(1e-6))
    q = w0 * q0 + w1 * q1
    return q / _safe_norm(q, keepdim=True)


# --- 6D -------------------------------------------------------------------------------


def matrix_to_rotation_6d(m: Tensor) -> Tensor:
    """``[..., 3, 3] -> [..., 6]``: columns 0 and 1, (R00, R10, R20, R01, R11, R21)."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """Gram-Schmidt ``[..., 6] -> [..., 3, 3]``; any (non-degenerate) 6-vector is valid."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / _safe_norm(a1, keepdim=True)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / _safe_norm(a2, keepdim=True)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


# --- Euler ----------------------------------------------------------------------------


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise ValueError(f"unknown Euler order {order!r}; expected one of {EULER_ORDERS}")
    return order


def _elementary(axis: str, angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, i = torch.zeros_like(angle), torch.ones_like(angle)
    if axis == "X":
        m = [i, o, o, o, c, -s, o, s, c]
    elif axis == "Y":
        m = [c, o, s, o, i, o, -s, o, c]
    else:
        m = [c, -s, o, s, c, o, o, o, i]
    return torch.stack(m, dim=-1).reshape(*angle.shape, 3, 3)


def euler_to_matrix(angles: Tensor, order: str) -> Tensor:
    """Intrinsic Euler ``[..., 3]`` (radians, one per letter) ``-> [..., 3, 3]``."""
    order = _check_order(order)
    m = _elementary(order[0], angles[..., 0])
    for k in (1, 2):
        m = m @ _elementary(order[k], angles[..., k])
    return m


def matrix_to_euler(m: Tensor, order: str) -> Tensor:
    """Inverse of :func:`euler_to_matrix` (middle angle in [-pi/2, pi/2])."""
    order = _check_order(order)
    i, j, k = (_AXIS[a] for a in order)
    # parity of the permutation (i, j, k): +1 for cyclic XYZ/YZX/ZXY
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # For R = R_i(a) R_j(b) R_k(c): R[i, k] = sign * sin(b), and |cos b| is the norm of
    # (R[i, i], R[i, j]); atan2 of the two stays accurate right up to b = +-90 deg.
    sin_b = sign * m[..., i, k]
    cos_b = torch.sqrt(m[..., i, i] ** 2 + m[..., i, j] ** 2)
    b = torch.atan2(sin_b, cos_b)
    a = torch.atan2(-sign * m[..., j, k], m[..., k, k])
    c = torch.atan2(-sign * m[..., i, j], m[..., i, i])
    # gimbal lock: a and c rotate about the same axis; put everything into a
    lock = cos_b < 1e-12
    a_lock = torch.atan2(sign * m[..., k, j], m[..., j, j])
    a = torch.where(lock, a_lock, a)
    c = torch.where(lock, torch.zeros_like(c), c)
    return torch.stack([a, b, c], dim=-1)


# --- yaw ------------------------------------------------------------------------------


def yaw_from_matrix(m: Tensor) -> Tensor:
    """Heading about +y: forward = third column, yaw = atan2(fwd_x, fwd_z) (reference.md)."""
    return torch.atan2(m[..., 0, 2], m[..., 2, 2])


def yaw_matrix(yaw: Tensor) -> Tensor:
    """Rotation about +y by ``yaw`` radians, ``[...] -> [..., 3, 3]``."""
    return _elementary("Y", yaw)
