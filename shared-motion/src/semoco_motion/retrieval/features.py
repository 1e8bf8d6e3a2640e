"""The retrieval model's motion input: 186-D frame features of 30 joints at 30 fps.

SOMA77 joint positions (metres, y up, 50 fps) are cut to the 30-joint
evaluator subset (``skeleton.EVALUATOR30``), resampled to 30 fps by linear
interpolation of positions, and turned into one 186-D vector per frame
(reference.md "TMR-style retrieval model"; paper sup:tmr-soma):

========== ===== ============================================================
slice      dim   content
========== ===== ============================================================
0:3        3     root (Hips) position x, y, z in the window frame, metres
3:5        2     heading cos, sin: facing yaw at t relative to frame 0
5:92       87    joints 1..29 minus the root, rotated into the heading frame of t
92:182     90    velocities of all 30 joints (m/s), heading frame of t
182:186    4     foot contacts LeftFoot, LeftToeBase, RightFoot, RightToeBase (0/1)
========== ===== ============================================================

Definitions chosen here (the paper gives only the groups):

* *Window frame*: every feature sequence is re-canonicalised at its own first
  frame: root xz there is the origin and the facing direction there is +Z.
  Heights stay absolute (corpus clips have the floor at y = 0). A random
  crop and the same motion elsewhere on the floor therefore give the same
  features, and a 64-frame teacher window needs no context.
* *Facing*: up x across, across = (right thigh - left thigh) + (right upper
  arm - left upper arm), the same rule as corpus canonicalisation
  (``canonical.facing_yaw``); yaw = atan2(f_x, f_z).
* *Heading frame of t*: rotation about +y by minus the yaw of frame t, so the
  pose and velocity channels do not depend on where the body faces.
* *Velocity*: backward difference times fps; frame 0 takes frame 1's value.
* *Contacts*: ``contacts.detect_foot_contacts`` (speed < 0.15 m/s and height
  < 0.12 m), the rule of the UMR channels and of FootSkate.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semoco_motion.canonical import facing_yaw
from semoco_motion.contacts import detect_foot_contacts
from semoco_motion.errors import MotionInputError
from semoco_motion.skeleton import CONTACT_JOINTS4, EVALUATOR30

FEATURE_FPS = 30.0
FEATURE_DIM = 186
NUM_JOINTS = len(EVALUATOR30)
#: Named slices of a feature vector (see the module docstring).
FEATURE_SLICES: dict[str, slice] = {
    "root": slice(0, 3),
    "heading": slice(3, 5),
    "local_positions": slice(5, 92),
    "velocities": slice(92, 182),
    "contacts": slice(182, 186),
}
CONTACT_SLICE = FEATURE_SLICES["contacts"]

# Positions inside the 30-joint subset (SOMA77 ids: thighs 67/72, upper arms 12/40).
_FACING30 = tuple(EVALUATOR30.index(j) for j in (67, 72, 12, 40))
_CONTACTS30 = tuple(EVALUATOR30.index(j) for j in CONTACT_JOINTS4)


def evaluator_joints(joints: Tensor) -> Tensor:
    """The 30 evaluator joints ``[..., N, 30, 3]`` of SOMA77 joints ``[..., N, 77, 3]``.

    A ``[..., N, 30, 3]`` input is taken to be the subset already.
    """
    if joints.shape[-1] != 3 or joints.shape[-2] not in (77, NUM_JOINTS):
        raise MotionInputError(
            f"joints of shape {tuple(joints.shape)}: expected [..., N, 77, 3] (SOMA77) or [..., N, 30, 3]"
        )
    if joints.shape[-2] == NUM_JOINTS:
        return joints
    return joints[..., list(EVALUATOR30), :]


def num_resampled_frames(num_frames: int, fps: float, target_fps: float = FEATURE_FPS) -> int:
    """Frames at ``target_fps`` inside a clip of ``num_frames`` at ``fps`` (no extrapolation)."""
    return math.floor((num_frames - 1) / fps * target_fps + 1e-6) + 1


def resample_positions(positions: Tensor, fps: float, target_fps: float = FEATURE_FPS) -> Tensor:
    """Linear resampling of positions ``[..., N, J, 3]`` to ``[..., M, J, 3]`` at ``target_fps``.

    Output frame k sits at time k / target_fps, as in ``resample.resample``.
    """
    n = positions.shape[-3]
    if abs(fps - target_fps) < 1e-9:
        return positions
    m = num_resampled_frames(n, fps, target_fps)
    t = torch.arange(m, dtype=torch.float64, device=positions.device) * (fps / target_fps)
    i0 = t.floor().long().clamp(max=n - 1)
    i1 = (i0 + 1).clamp(max=n - 1)
    w = (t - i0.double()).to(positions.dtype)[:, None, None]
    p0, p1 = positions[..., i0, :, :], positions[..., i1, :, :]
    return p0 + w * (p1 - p0)


def _rotate_xz(v: Tensor, yaw: Tensor) -> Tensor:
    """Rotate ``[..., 3]`` vectors about +y by ``-yaw`` (``yaw`` broadcast to ``v[..., 0]``)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack([x * c - z * s, y, x * s + z * c], dim=-1)


def motion_features(joints30: Tensor, fps: float = FEATURE_FPS) -> Tensor:
    """186-D features ``[..., N, 186]`` of evaluator joints ``[..., N, 30, 3]`` (metres, y up).

    ``fps`` is the rate of ``joints30`` (normally :data:`FEATURE_FPS`); it sets
    the velocity scale and the contact speed threshold.
    """
    if joints30.shape[-2:] != (NUM_JOINTS, 3):
        raise MotionInputError(f"expected [..., N, 30, 3] evaluator joints, got {tuple(joints30.shape)}")
    if joints30.shape[-3] < 2:
        raise MotionInputError("motion features need at least two frames")
    pos = joints30.float()
    yaw = facing_yaw(pos, _FACING30)  # [..., N]
    origin = pos[..., :1, :1, :] * torch.tensor([1.0, 0.0, 1.0], device=pos.device)
    pos = _rotate_xz(pos - origin, yaw[..., :1, None])
    yaw = yaw - yaw[..., :1]
    root = pos[..., 0, :]
    heading = torch.stack([torch.cos(yaw), torch.sin(yaw)], dim=-1)
    local = _rotate_xz(pos[..., 1:, :] - root[..., None, :], yaw[..., None])
    vel = (pos[..., 1:, :, :] - pos[..., :-1, :, :]) * fps
    vel = torch.cat([vel[..., :1, :, :], vel], dim=-3)
    vel = _rotate_xz(vel, yaw[..., None])
    contacts = detect_foot_contacts(pos[..., list(_CONTACTS30), :], fps).float()
    lead = pos.shape[:-2]
    return torch.cat([root, heading, local.reshape(*lead, -1), vel.reshape(*lead, -1), contacts], dim=-1)


def joints_to_features(joints: Tensor, fps: float) -> Tensor:
    """SOMA77 (or 30-joint) positions ``[..., N, J, 3]`` at ``fps`` -> features ``[..., M, 186]`` at 30 fps."""
    joints = torch.as_tensor(joints)
    if not torch.isfinite(joints).all():
        raise MotionInputError("joint positions contain NaN or inf")
    return motion_features(resample_positions(evaluator_joints(joints).float(), fps), FEATURE_FPS)
