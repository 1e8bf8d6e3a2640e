"""UMR: the transition-record motion representation (paper Sec. 3.1, eq. umr-representation).

A clip of N frames becomes N-1 records plus a clip-level anchor. Record t
describes the transition into frame t+1; on SOMA77 with 8 key joints it has
499 channels:

======== ===== =============================================================
slice    dim   content
======== ===== =============================================================
0:2      2     root (x, z) displacement t -> t+1 in the root-yaw frame of t+1
2:4      2     the same displacement in the canonical world frame
4        1     absolute root height at t+1
5:7      2     mean world xz root velocity over the last 0.2 s
7:9      2     the same over 0.4 s
9:15     6     absolute canonical root rotation at t+1, 6D
15:471   456   parent-local rotations of joints 1..76 at t+1, 6D
471:495  24    displacement t -> t+1 of the 8 key joints, root-yaw frame of t+1
495:499  4     foot contacts (LeftFoot, LeftToeBase, RightFoot, RightToeBase)
======== ===== =============================================================

The anchor holds frame 0: root position (3), root rotation 6D (6) and the
parent-local rotations of joints 1..J-1 (6 each): 465 floats on SOMA77.
The layout generalises to J joints and K key joints: 9 + 6 + 6(J-1) + 3K + 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.contacts import detect_foot_contacts
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.rotations import (
    matrix_to_rotation_6d,
    rotation_6d_to_matrix,
    yaw_from_matrix,
)
from semoco_motion.skeleton import Skeleton, joint_role

#: Fewer frames than this give under two 4-record packets.
MIN_FRAMES = 9
#: Windows of the multi-scale root velocities (seconds).
VELOCITY_WINDOWS_S = (0.2, 0.4)


@dataclass(frozen=True)
class UMRLayout:
    """Named slices of a UMR record for ``num_joints`` joints and ``num_key_joints`` key joints."""

    num_joints: int = 77
    num_key_joints: int = 8
    num_contacts: int = 4

    @classmethod
    def for_skeleton(cls, skeleton: Skeleton) -> UMRLayout:
        return cls(
            skeleton.num_joints, len(joint_role(skeleton, "key")), len(joint_role(skeleton, "contact"))
        )

    @property
    def root_delta_local(self) -> slice:
        return slice(0, 2)

    @property
    def root_delta_world(self) -> slice:
        return slice(2, 4)

    @property
    def root_height(self) -> slice:
        return slice(4, 5)

    @property
    def root_velocity_short(self) -> slice:
        return slice(5, 7)

    @property
    def root_velocity_long(self) -> slice:
        return slice(7, 9)

    @property
    def root_rotation(self) -> slice:
        return slice(9, 15)

    @property
    def joint_rotations(self) -> slice:
        return slice(15, 15 + 6 * (self.num_joints - 1))

    @property
    def rotations(self) -> slice:
        """Every 6D rotation channel: the root's, then the joints' (adjacent in the record)."""
        return slice(self.root_rotation.start, self.joint_rotations.stop)

    @property
    def key_displacements(self) -> slice:
        start = self.joint_rotations.stop
        return slice(start, start + 3 * self.num_key_joints)

    @property
    def contacts(self) -> slice:
        start = self.key_displacements.stop
        return slice(start, start + self.num_contacts)

    @property
    def dim(self) -> int:
        return self.contacts.stop

    @property
    def anchor_dim(self) -> int:
        return 3 + 6 * self.num_joints

    def slices(self) -> dict[str, slice]:
        names = ("root_delta_local", "root_delta_world", "root_height", "root_velocity_short",
                 "root_velocity_long", "root_rotation", "joint_rotations", "key_displacements", "contacts")  # fmt: skip
        return {n: getattr(self, n) for n in names}


SOMA77_LAYOUT = UMRLayout(77, 8, 4)
assert SOMA77_LAYOUT.dim == 499 and SOMA77_LAYOUT.anchor_dim == 465


@dataclass
class UMRClip:
    """A clip in UMR form: ``records [N-1, D]`` and ``anchor [3 + 6J]`` (float32)."""

    records: Tensor
    anchor: Tensor
    fps: float


def _to_yaw_frame(vec_xz: Tensor, yaw: Tensor) -> Tensor:
    """Rotate world ``[..., 2]`` (x, z) vectors by ``-yaw`` about +y."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, z = vec_xz[..., 0], vec_xz[..., 1]
    # R_y(-yaw) (x, 0, z) = (c x - s z, 0, s x + c z)
    return torch.stack([c * x - s * z, s * x + c * z], dim=-1)


def _window_velocity(root_xz: Tensor, frames: int, fps: float) -> Tensor:
    """Mean velocity over the last ``frames`` frames at each of frames 1..N-1 ``[N-1, 2]``.

    Early frames average over the frames that exist.
    """
    n = root_xz.shape[0]
    t = torch.arange(1, n)
    start = (t - frames).clamp(min=0)
    elapsed = (t - start).to(root_xz.dtype) / fps
    return (root_xz[t] - root_xz[start]) / elapsed[:, None]


def key_displacements(key_positions: Tensor, yaw_next: Tensor) -> Tensor:
    """Key-joint channels of the records: ``[N, K, 3]`` world positions of the key joints and
    ``[N-1]`` root yaw at frames 1..N-1 -> ``[N-1, 3K]`` displacements t -> t+1 in the root-yaw
    frame of t+1."""
    delta = key_positions[1:] - key_positions[:-1]  # [N-1, K, 3]
    xz = _to_yaw_frame(delta[..., [0, 2]], yaw_next[:, None])
    return torch.stack([xz[..., 0], delta[..., 1], xz[..., 1]], dim=-1).reshape(delta.shape[0], -1)


def encode_umr(
    motion: Motion,
    key_joints: tuple[int, ...] | None = None,
    contact_joints: tuple[int, ...] | None = None,
) -> UMRClip:
    """Motion (canonical, normally at 50 fps) -> UMR records and anchor."""
    where = motion.source or "motion"
    n = motion.num_frames
    if n < MIN_FRAMES:
        raise MotionInputError(
            f"{where}: {n} frames is too short; UMR needs at least {MIN_FRAMES} (two packets)"
        )
    key_joints = key_joints if key_joints is not None else joint_role(motion.skeleton, "key")
    contact_joints = contact_joints if contact_joints is not None else joint_role(motion.skeleton, "contact")
    layout = UMRLayout(motion.skeleton.num_joints, len(key_joints), len(contact_joints))
    m = motion.to(torch.float64)  # float64 inside so that materialise(encode(x)) is exact to 1e-6 m
    _, pos = m.forward_kinematics()
    root = m.root_translation
    rot = m.local_rotations
    yaw_next = yaw_from_matrix(rot[1:, 0])
    root_xz = root[:, [0, 2]]
    delta_xz = root_xz[1:] - root_xz[:-1]
    contacts = detect_foot_contacts(pos[:, list(contact_joints)], motion.fps)[1:]
    records = torch.zeros(n - 1, layout.dim, dtype=torch.float64)
    records[:, layout.root_delta_local] = _to_yaw_frame(delta_xz, yaw_next)
    records[:, layout.root_delta_world] = delta_xz
    records[:, layout.root_height] = root[1:, 1:2]
    for sl, seconds in zip((layout.root_velocity_short, layout.root_velocity_long), VELOCITY_WINDOWS_S,
                           strict=True):  # fmt: skip
        records[:, sl] = _window_velocity(root_xz, max(1, round(seconds * motion.fps)), motion.fps)
    records[:, layout.root_rotation] = matrix_to_rotation_6d(rot[1:, 0])
    records[:, layout.joint_rotations] = matrix_to_rotation_6d(rot[1:, 1:]).reshape(n - 1, -1)
    records[:, layout.key_displacements] = key_displacements(pos[:, list(key_joints)], yaw_next)
    records[:, layout.contacts] = contacts.to(torch.float64)
    anchor = torch.cat([root[0], matrix_to_rotation_6d(rot[0]).reshape(-1)])
    return UMRClip(records.float(), anchor.float(), motion.fps)


def materialize_motion(
    records: Tensor,
    anchor: Tensor,
    skeleton: Skeleton,
    fps: float = CORPUS_FPS,
    layout: UMRLayout | None = None,
) -> Motion:
    """Records ``[N-1, D]`` + anchor ``[3 + 6J]`` -> Motion of N frames (paper eq. umr-materialization).

    The planar root is integrated from the anchor with the mean of the local
    displacement (rotated back by the decoded yaw at t+1) and the world
    displacement; root height and all rotations are absolute; the velocity and
    key-joint channels are supervision only and are not read.
    """
    layout = layout or UMRLayout.for_skeleton(skeleton)
    if records.ndim != 2 or records.shape[1] != layout.dim:
        raise MotionInputError(f"records of shape {tuple(records.shape)}; expected [N-1, {layout.dim}]")
    if anchor.shape != (layout.anchor_dim,):
        raise MotionInputError(f"anchor of shape {tuple(anchor.shape)}; expected [{layout.anchor_dim}]")
    if not (torch.isfinite(records).all() and torch.isfinite(anchor).all()):
        raise MotionInputError("records or anchor contain NaN or infinite values")
    root, rotations = materialize_root_and_rotations(records[None], layout, anchor[None])
    return Motion(skeleton, fps, root[0], rotations[0])


def _from_yaw_of_forward(vec_xz: Tensor, forward: Tensor) -> Tensor:
    """Rotate root-yaw-frame ``[..., 2]`` (x, z) vectors back to the world by the yaw of ``forward [..., 3]``.

    Cosine and sine come from the normalised horizontal part of the root's
    forward axis (third column): the same rotation as ``yaw_from_matrix``
    without an atan2, whose gradient is singular at a vertical forward axis.
    """
    fx, fz = forward[..., 0], forward[..., 2]
    norm = torch.sqrt(fx * fx + fz * fz).clamp_min(1e-12)
    c, s = fz / norm, fx / norm
    x, z = vec_xz[..., 0], vec_xz[..., 1]
    return torch.stack([c * x + s * z, -s * x + c * z], dim=-1)


def materialize_root_and_rotations(
    records: Tensor, layout: UMRLayout, anchor: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """The recovery M of eq. umr-materialization, batched and differentiable.

    Args:
        records: ``[B, T, D]`` records (record t = the transition into frame t + 1).
        anchor: optional ``[B, 3 + 6J]`` frame-0 anchors.

    Returns:
        ``(root [B, F, 3], local rotations [B, F, J, 3, 3])``: frames 1..T
        (F = T) with the planar root integrated from the origin, or with an
        anchor frames 0..T (F = T + 1) integrated from the anchor's root.
    """
    b, t, _ = records.shape
    J = layout.num_joints
    root_rot = rotation_6d_to_matrix(records[..., layout.root_rotation])  # [B, T, 3, 3]
    joint_rot = rotation_6d_to_matrix(records[..., layout.joint_rotations].reshape(b, t, J - 1, 6))
    local = torch.cat([root_rot[:, :, None], joint_rot], dim=2)
    # Sec. 3.1: average the two redundant planar displacements, then integrate
    delta = 0.5 * _from_yaw_of_forward(records[..., layout.root_delta_local], root_rot[..., :, 2])
    delta = delta + 0.5 * records[..., layout.root_delta_world]
    root_xz = delta.cumsum(dim=1)
    height = records[..., layout.root_height.start]
    if anchor is not None:
        if anchor.shape != (b, layout.anchor_dim):
            raise MotionInputError(
                f"anchor of shape {tuple(anchor.shape)}; expected [{b}, {layout.anchor_dim}]"
            )
        anchor = anchor.to(records.dtype)
        root_xz = torch.cat([torch.zeros_like(root_xz[:, :1]), root_xz], dim=1) + anchor[:, None, [0, 2]]
        height = torch.cat([anchor[:, 1:2], height], dim=1)
        local = torch.cat([rotation_6d_to_matrix(anchor[:, 3:].reshape(b, 1, J, 6)), local], dim=1)
    root = torch.stack([root_xz[..., 0], height, root_xz[..., 1]], dim=-1)
    return root, local


def canonical_anchor(skeleton: Skeleton, dtype: torch.dtype = torch.float32) -> Tensor:
    """The fixed anchor text-to-motion generation starts from: rest pose, standing at the origin."""
    rot = torch.eye(3, dtype=torch.float64).expand(skeleton.num_joints, 3, 3)
    pos = torch.tensor([0.0, float(skeleton.offsets[0, 1] - skeleton.rest_positions()[:, 1].min()), 0.0],
                       dtype=torch.float64)  # fmt: skip
    return torch.cat([pos, matrix_to_rotation_6d(rot).reshape(-1)]).to(dtype)


__all__ = ["MIN_FRAMES", "SOMA77_LAYOUT", "UMRClip", "UMRLayout", "canonical_anchor", "encode_umr", "key_displacements",
           "materialize_motion", "materialize_root_and_rotations"]  # fmt: skip
