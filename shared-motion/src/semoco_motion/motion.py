"""The motion type every stage passes around: skeleton + fps + root + local rotations."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.kinematics import forward_kinematics
from semoco_motion.skeleton import Skeleton


def _all_finite(x: Tensor) -> bool:
    # One reduction first: NaN and inf propagate through a sum, and an elementwise
    # isfinite over [N, J, 3, 3] is far slower under thread contention.
    return bool(torch.isfinite(x.sum())) or bool(torch.isfinite(x).all())


@dataclass
class Motion:
    """A skeletal motion clip.

    Attributes:
        skeleton: the joint tree (names, parents, rest offsets in metres).
        fps: frames per second.
        root_translation: ``[N, 3]`` world root position, metres, y up.
        local_rotations: ``[N, J, 3, 3]`` parent-local rotation matrices
            (joint 0: world rotation of the root).
        captions: optional text descriptions.
        source: where the clip came from (file name, generator, ...).
    """

    skeleton: Skeleton
    fps: float
    root_translation: Tensor
    local_rotations: Tensor
    captions: list[str] = field(default_factory=list)
    source: str = ""

    def __post_init__(self) -> None:
        self.root_translation = torch.as_tensor(self.root_translation)
        self.local_rotations = torch.as_tensor(self.local_rotations)
        n, J = self.root_translation.shape[0], self.skeleton.num_joints
        where = self.source or "motion"
        if self.root_translation.shape != (n, 3):
            raise MotionInputError(
                f"{where}: root translation has shape {tuple(self.root_translation.shape)}, expected [N, 3]"
            )
        if self.local_rotations.shape != (n, J, 3, 3):
            raise MotionInputError(
                f"{where}: local rotations have shape {tuple(self.local_rotations.shape)}, "
                f"expected [{n}, {J}, 3, 3] for skeleton {self.skeleton.name!r}"
            )
        if not (_all_finite(self.root_translation) and _all_finite(self.local_rotations)):
            raise MotionInputError(f"{where}: motion contains NaN or infinite values")
        if not self.fps > 0:
            raise MotionInputError(f"{where}: fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.root_translation.shape[0])

    @property
    def seconds(self) -> float:
        return self.num_frames / self.fps

    def forward_kinematics(self) -> tuple[Tensor, Tensor]:
        """``(global_rotations [N, J, 3, 3], positions [N, J, 3])``."""
        return forward_kinematics(self.skeleton, self.root_translation, self.local_rotations)

    def joints(self) -> Tensor:
        """Joint positions ``[N, J, 3]`` in metres."""
        return self.forward_kinematics()[1]

    def slice(self, start: int, stop: int) -> Motion:
        return Motion(
            self.skeleton,
            self.fps,
            self.root_translation[start:stop],
            self.local_rotations[start:stop],
            list(self.captions),
            self.source,
        )

    def to(self, dtype: torch.dtype) -> Motion:
        return Motion(
            self.skeleton,
            self.fps,
            self.root_translation.to(dtype),
            self.local_rotations.to(dtype),
            list(self.captions),
            self.source,
        )
