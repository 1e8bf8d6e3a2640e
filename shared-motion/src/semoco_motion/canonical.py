"""Canonicalisation: floor at y = 0, frame-0 root at x = z = 0, frame-0 facing +Z.

reference.md: subtract the floor (minimum joint height over the clip),
subtract the frame-0 root xz, rotate about y so that the frame-0 facing
direction becomes +Z. Facing is up x across, across = (right thigh - left
thigh) + (right upper arm - left upper arm).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.resample import resample
from semoco_motion.rotations import yaw_matrix
from semoco_motion.skeleton import joint_role


@dataclass(frozen=True)
class CanonicalAnchor:
    """The global state that canonicalisation removed (to put a clip back in its world)."""

    floor_height_m: float
    origin_xz_m: tuple[float, float]
    yaw_rad: float  # the rotation about +y that was applied

    def to_dict(self) -> dict:
        return {"floor_height_m": self.floor_height_m, "origin_xz_m": list(self.origin_xz_m),
                "yaw_rad": self.yaw_rad}  # fmt: skip


def facing_yaw(positions: Tensor, facing_joints: tuple[int, ...]) -> Tensor:
    """Heading angle about +y of the facing direction, ``[..., J, 3] -> [...]`` radians."""
    lt, rt, la, ra = facing_joints
    across = (positions[..., rt, :] - positions[..., lt, :]) + (positions[..., ra, :] - positions[..., la, :])
    # up x across with up = +y: (across_z, 0, -across_x)
    fx, fz = across[..., 2], -across[..., 0]
    return torch.atan2(fx, fz)


def canonicalize(
    motion: Motion, facing_joints: tuple[int, ...] | None = None
) -> tuple[Motion, CanonicalAnchor]:
    """Return the canonical motion and the removed global state."""
    facing_joints = facing_joints or joint_role(motion.skeleton, "facing")
    joints = motion.joints()
    across = joints[0, facing_joints[1]] - joints[0, facing_joints[0]]
    if float(across.norm()) < 1e-6:
        raise MotionInputError(f"{motion.source or 'motion'}: cannot find the facing direction at frame 0")
    floor = joints[..., 1].min()
    origin = motion.root_translation[0].clone()
    yaw = facing_yaw(joints[0], facing_joints)
    rot = yaw_matrix(-yaw).to(motion.root_translation.dtype)
    shift = torch.stack([origin[0], floor, origin[2]])
    root = (motion.root_translation - shift) @ rot.T
    local = motion.local_rotations.clone()
    local[:, 0] = rot @ local[:, 0]
    anchor = CanonicalAnchor(float(floor), (float(origin[0]), float(origin[2])), float(-yaw))
    out = Motion(motion.skeleton, motion.fps, root, local, list(motion.captions), motion.source)
    return out, anchor


#: The frame rate every corpus clip is resampled to, and so the rate of UMR records (architecture.md).
CORPUS_FPS = 50.0


def standardize(motion: Motion, fps: float = CORPUS_FPS) -> tuple[Motion, CanonicalAnchor]:
    """Resample to ``fps`` then canonicalise: what every corpus clip goes through."""
    return canonicalize(resample(motion, fps))
