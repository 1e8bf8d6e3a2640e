"""Forward kinematics.

Joint 0 is placed at the root translation; every other joint at its parent's
position plus the parent's global rotation applied to its rest offset. The
root's local rotation is its global (world) rotation.

The joints are visited a tree depth at a time: all joints of one depth are one
batched matrix product against their parents (about a dozen levels for SOMA77
instead of 76 joint-by-joint products). Besides fewer, larger kernels this
matters for training: indexing one joint out of ``[..., J, 3, 3]`` per step
costs a full-size zero tensor per joint in the backward pass (it was a third
of a tiny codec's training step); one gather into depth order and one split
cost one each.
"""

from __future__ import annotations

from functools import lru_cache

import torch
from torch import Tensor

from semoco_motion.skeleton import Skeleton


@lru_cache(maxsize=32)
def _depth_levels(
    parents: tuple[int, ...],
) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], tuple[tuple[int, ...], ...]]:
    """Joints in depth order and back, the level sizes, and each level's parents within the level above.

    Returns ``(order, inverse, sizes, parent_slots)``: ``order`` lists the joints
    depth by depth (the root first), ``inverse[j]`` is joint ``j``'s position in
    ``order``, ``sizes[d]`` counts the joints of depth ``d``, and
    ``parent_slots[d - 1][i]`` is the position, within level ``d - 1``, of the
    parent of the ``i``-th joint of level ``d``.
    """
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    levels: list[list[int]] = [[] for _ in range(max(depth) + 1)]
    for j, d in enumerate(depth):
        levels[d].append(j)
    slot = {j: i for level in levels for i, j in enumerate(level)}
    order = tuple(j for level in levels for j in level)
    inverse = tuple(sorted(range(len(order)), key=order.__getitem__))
    sizes = tuple(len(level) for level in levels)
    parent_slots = tuple(tuple(slot[parents[j]] for j in level) for level in levels[1:])
    return order, inverse, sizes, parent_slots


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
    order, inverse, sizes, parent_slots = _depth_levels(tuple(skeleton.parents))
    device = local_rotations.device
    order_t = torch.tensor(order, device=device)
    offsets = torch.as_tensor(skeleton.offsets, dtype=local_rotations.dtype, device=device)
    local_levels = local_rotations.index_select(-3, order_t).split(sizes, dim=-3)
    offset_levels = offsets[order_t].split(sizes, dim=0)
    g_levels: list[Tensor] = [local_levels[0]]
    p_levels: list[Tensor] = [root_translation.unsqueeze(-2)]
    for d, slots in enumerate(parent_slots, start=1):
        slots_t = torch.tensor(slots, device=device)
        g_parent = g_levels[-1].index_select(-3, slots_t)  # [..., n_d, 3, 3]
        p_parent = p_levels[-1].index_select(-2, slots_t)  # [..., n_d, 3]
        g_levels.append(g_parent @ local_levels[d])
        p_levels.append(p_parent + (g_parent @ offset_levels[d][..., None])[..., 0])
    inverse_t = torch.tensor(inverse, device=device)
    g_rot = torch.cat(g_levels, dim=-3).index_select(-3, inverse_t)
    pos = torch.cat(p_levels, dim=-2).index_select(-2, inverse_t)
    return g_rot, pos


def joint_positions(skeleton: Skeleton, root_translation: Tensor, local_rotations: Tensor) -> Tensor:
    """Joint positions ``[..., J, 3]`` (see :func:`forward_kinematics`)."""
    return forward_kinematics(skeleton, root_translation, local_rotations)[1]


def global_to_local(skeleton: Skeleton, global_rotations: Tensor) -> Tensor:
    """Parent-local rotations from global ones, ``[..., J, 3, 3] -> [..., J, 3, 3]``."""
    parents = list(skeleton.parents)
    parent_rot = global_rotations[..., [max(p, 0) for p in parents], :, :]
    local = parent_rot.transpose(-1, -2) @ global_rotations
    return torch.cat([global_rotations[..., :1, :, :], local[..., 1:, :, :]], dim=-3)
