import math

import pytest
import torch

from semoco_motion.rotations import (
    EULER_ORDERS,
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    euler_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_slerp,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
    yaw_from_matrix,
    yaw_matrix,
)


@pytest.fixture
def rotations():
    g = torch.Generator().manual_seed(1)
    return axis_angle_to_matrix(torch.randn(256, 3, generator=g, dtype=torch.float64) * 1.5)


def test_matrices_are_rotations(rotations):
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(rotations @ rotations.transpose(-1, -2), eye.expand_as(rotations), atol=1e-12)
    assert torch.allclose(torch.linalg.det(rotations), torch.ones(256, dtype=torch.float64))


def test_6d_round_trip_and_layout(rotations):
    d6 = matrix_to_rotation_6d(rotations)
    assert torch.equal(d6[:, :3], rotations[:, :, 0]) and torch.equal(d6[:, 3:], rotations[:, :, 1])
    assert torch.allclose(rotation_6d_to_matrix(d6), rotations, atol=1e-12)
    # Gram-Schmidt maps any perturbed 6-vector to a valid rotation
    noisy = rotation_6d_to_matrix(d6 * 1.3 + 0.05)
    assert torch.allclose(torch.linalg.det(noisy), torch.ones(256, dtype=torch.float64))


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_round_trip(order, rotations):
    angles = matrix_to_euler(rotations, order)
    assert torch.allclose(euler_to_matrix(angles, order), rotations, atol=1e-10)
    # exactly at and just inside gimbal lock
    for b in (math.pi / 2, math.pi / 2 - 1e-4, -math.pi / 2 + 1e-6):
        m = euler_to_matrix(torch.tensor([[0.4, b, -0.3]], dtype=torch.float64), order)
        assert torch.allclose(euler_to_matrix(matrix_to_euler(m, order), order), m, atol=1e-9)


def test_euler_is_intrinsic_in_listed_order():
    # "ZYX" with (a, b, c) is Rz(a) @ Ry(b) @ Rx(c)
    a, b, c = 0.3, -0.5, 1.1
    rz = euler_to_matrix(torch.tensor([a, 0.0, 0.0]), "ZYX")
    ry = euler_to_matrix(torch.tensor([b, 0.0, 0.0]), "YZX")
    rx = euler_to_matrix(torch.tensor([c, 0.0, 0.0]), "XYZ")
    assert torch.allclose(euler_to_matrix(torch.tensor([a, b, c]), "ZYX"), rz @ ry @ rx, atol=1e-6)
    # a quarter turn about z takes x to y
    m = euler_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0]), "ZYX")
    assert torch.allclose(m @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)
    with pytest.raises(ValueError, match="Euler order"):
        euler_to_matrix(torch.zeros(3), "XXY")


def test_quaternion_and_axis_angle(rotations):
    q = matrix_to_quaternion(rotations)
    assert torch.allclose(quaternion_to_matrix(q), rotations, atol=1e-12)
    assert torch.allclose(axis_angle_to_matrix(matrix_to_axis_angle(rotations)), rotations, atol=1e-10)
    aa = torch.tensor([[0.0, 0.0, 0.0], [1e-9, 0, 0], [0, 3.0, 0]], dtype=torch.float64)
    assert torch.allclose(quaternion_to_matrix(axis_angle_to_quaternion(aa)), axis_angle_to_matrix(aa))


def test_slerp_halfway_and_gradients():
    q0 = axis_angle_to_quaternion(torch.tensor([0.0, 0.0, 0.0]))
    q1 = axis_angle_to_quaternion(torch.tensor([0.0, 2.0, 0.0]))
    mid = quaternion_slerp(q0, q1, 0.5)
    assert torch.allclose(mid, axis_angle_to_quaternion(torch.tensor([0.0, 1.0, 0.0])), atol=1e-6)
    assert torch.allclose(quaternion_slerp(q0, -q1, 0.5), mid, atol=1e-6)  # shorter arc
    aa = torch.tensor([[0.3, -0.2, 0.9]], requires_grad=True)
    matrix_to_rotation_6d(axis_angle_to_matrix(aa)).sum().backward()
    assert torch.isfinite(aa.grad).all() and aa.grad.abs().sum() > 0


def test_yaw():
    for yaw in (-2.5, -0.3, 0.0, 1.0, 3.0):
        assert yaw_from_matrix(yaw_matrix(torch.tensor(yaw))).item() == pytest.approx(yaw, abs=1e-6)
