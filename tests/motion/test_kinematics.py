import math

import numpy as np
import torch

from semoco_motion import Skeleton, soma77
from semoco_motion.kinematics import forward_kinematics, global_to_local
from semoco_motion.rotations import axis_angle_to_matrix


def test_fk_hand_computed_chain():
    # root -> a (1 m up) -> b (1 m up); rotate the root 90 deg about z, joint a 90 deg about z
    sk = Skeleton("chain", ("root", "a", "b"), (-1, 0, 1), np.array([[0, 0, 0], [0, 1, 0], [0, 1, 0.0]]))
    rz = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    local = torch.stack([rz, rz, torch.eye(3)])[None]
    g, pos = forward_kinematics(sk, torch.tensor([[1.0, 2.0, 3.0]]), local)
    # root at (1,2,3); a = root + Rz(90) (0,1,0) = root + (-1,0,0); b = a + Rz(180) (0,1,0) = a + (0,-1,0)
    expect = torch.tensor([[1.0, 2, 3], [0, 2, 3], [0, 1, 3]])
    assert torch.allclose(pos[0], expect, atol=1e-6)
    assert torch.allclose(g[0, 2], rz @ rz, atol=1e-6)


def test_fk_rest_pose_matches_template():
    sk = soma77()
    local = torch.eye(3, dtype=torch.float64).expand(2, 77, 3, 3)
    root = torch.tensor(sk.offsets[0]).expand(2, 3)
    _, pos = forward_kinematics(sk, root, local)
    assert np.allclose(pos[0].numpy(), sk.rest_positions())


def test_fk_batched_differentiable_and_global_to_local(motion):
    local = motion.local_rotations.clone().requires_grad_(True)
    g, pos = forward_kinematics(motion.skeleton, motion.root_translation, local)
    assert pos.shape == (motion.num_frames, 77, 3)
    pos.sum().backward()
    assert torch.isfinite(local.grad).all()
    assert torch.allclose(global_to_local(motion.skeleton, g.detach()), motion.local_rotations, atol=1e-5)
    # extra leading batch dims
    batched = forward_kinematics(motion.skeleton, motion.root_translation[None].expand(3, -1, -1),
                                 motion.local_rotations[None].expand(3, -1, -1, -1, -1))[1]  # fmt: skip
    assert torch.allclose(batched[2], pos.detach())


def _fk_joint_by_joint(sk: Skeleton, root: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """The definition, one joint after another (the reference for the depth-batched FK)."""
    offsets = torch.as_tensor(sk.offsets, dtype=local.dtype)
    g, pos = [local[..., 0, :, :]], [root]
    for j in range(1, sk.num_joints):
        p = sk.parents[j]
        g.append(g[p] @ local[..., j, :, :])
        pos.append(pos[p] + (g[p] @ offsets[j, :, None])[..., 0])
    return torch.stack(pos, dim=-2)


def test_fk_depth_batched_equals_joint_by_joint_with_gradients():
    # a branching tree whose joint order is not depth order (depths 0 1 2 1 3 2 2)
    sk = Skeleton(
        "tree", tuple("rabcdef"), (-1, 0, 1, 0, 2, 3, 3), np.random.default_rng(0).normal(size=(7, 3))
    )
    for skel in (sk, soma77()):
        gen = torch.Generator().manual_seed(1)
        a = torch.randn(2, 5, skel.num_joints, 3, 3, generator=gen, dtype=torch.float64)
        local = torch.linalg.qr(a)[0].requires_grad_()
        root = torch.randn(2, 5, 3, generator=gen, dtype=torch.float64, requires_grad=True)
        weights = torch.randn(2, 5, skel.num_joints, 3, generator=gen, dtype=torch.float64)
        got = forward_kinematics(skel, root, local)[1]
        want = _fk_joint_by_joint(skel, root, local)
        assert torch.allclose(got, want, atol=1e-12)
        g_got = torch.autograd.grad((got * weights).sum(), (root, local))
        g_want = torch.autograd.grad((want * weights).sum(), (root, local))
        for x, y in zip(g_got, g_want, strict=True):
            assert torch.allclose(x, y, atol=1e-10)
