"""Shared fixtures: small synthetic motions on the built-in skeletons."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from semoco_motion import Motion, soma77
from semoco_motion.rotations import axis_angle_to_matrix

ASSIMP_BVH = Path("/usr/share/assimp/models/BVH")


def random_motion(n: int = 120, fps: float = 50.0, seed: int = 0, amplitude: float = 0.4) -> Motion:
    """A smooth, non-trivial SOMA77 motion: every joint rotates, the root walks and turns."""
    g = torch.Generator().manual_seed(seed)
    sk = soma77()
    t = torch.arange(n, dtype=torch.float32) / fps
    freq = 0.5 + torch.rand(1, sk.num_joints, 3, generator=g) * 2
    phase = torch.rand(1, sk.num_joints, 3, generator=g) * 6.28
    aa = amplitude * torch.sin(freq * t[:, None, None] * 6.28 + phase)
    aa[:, 0] = torch.stack([0.1 * torch.sin(t), 0.9 * t + 0.7, 0.05 * torch.cos(2 * t)], dim=-1)
    root = torch.stack(
        [0.8 * torch.sin(0.7 * t) + 2.0, 0.95 + 0.03 * torch.sin(6 * t), 1.2 * t - 1.0], dim=-1
    )
    return Motion(sk, fps, root, axis_angle_to_matrix(aa), ["a person moves"], f"random-{seed}")


@pytest.fixture(autouse=True)
def _seed_everything():
    """Every test starts from the same global RNG state, so no test depends on the ones before it."""
    import random

    import numpy as np

    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)


@pytest.fixture
def motion() -> Motion:
    return random_motion()


def assimp_file(name: str) -> Path:
    path = ASSIMP_BVH / name
    if not path.exists():
        pytest.skip(f"{path} not present (install the Debian package assimp-testmodels)")
    return path
