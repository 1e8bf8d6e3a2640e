"""Forward kinematics.

Joint 0 is placed at the root translation; every other joint at its parent's
position plus the parent's global rotation applied to its rest offset. The
root's local rotation is its global (world) rotation.
"""

from __future__ import annotations

import torch
from torch import Tensor

from semoco_motion.skeleton import Skeleton


def forward_kinematics(
    skeleton: Skeleton, root_translation: Tensor, local_rotations: Tensor
) -> tuple[Tensor, Tensor]:
    """Global rotations and joint positions.

    Args:
        root_translation: ``[..., 3]`` metres.
        local_rotations: ``[..., J, 3, 3]`` parent-local rotation matrices.

    Returns:
        ``(global_rotations [..., J, 3, 3], positions [..., J, 3])``.
    """
    J = skeleton.num_joints
    if local_rotations.shape[-3:] != (J, 3, 3):
        raise ValueError(
            f"local rotations of shape {tuple(local_rotations.shape)} do not match "
            f"skeleton {skeleton.name!r} with {J} joints (expected [..., {J}, 3, 3])"
        )
    offsets = torch.as_tensor(skeleton.offsets, dtype=local_rotations.dtype, device=local_rotations.device)
    g_rot: list[Tensor] = [local_rotations[..., 0, :, :]]
    pos: list[Tensor] = [root_translation]
    for j in range(1, J):
        p = skeleton.parents[j]
        g_rot.append(g_rot[p] @ local_rotations[..., j, :, :])
        pos.append(pos[p] + (g_rot[p] @ offsets[j, :, None])[..., 0])
    return torch.stack(g_rot, dim=-3), torch.stack(pos, dim=-2)


def joint_positions(skeleton: Skeleton, root_translation: Tensor, local_rotations: Tensor) -> Tensor:
    """Joint positions ``[..., J, 3]`` (see :func:`forward_kinematics`)."""
    return forward_kinematics(skeleton, root_translation, local_rotations)[1]


def global_to_local(skeleton: Skeleton, global_rotations: Tensor) -> Tensor:
    """Parent-local rotations from global ones, ``[..., J, 3, 3] -> [..., J, 3, 3]``."""
    parents = list(skeleton.parents)
    parent_rot = global_rotations[..., [max(p, 0) for p in parents], :, :]
    local = parent_rot.transpose(-1, -2) @ global_rotations
    return torch.cat([global_rotations[..., :1, :, :], local[..., 1:, :, :]], dim=-3)
