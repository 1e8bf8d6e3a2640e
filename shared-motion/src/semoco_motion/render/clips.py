"""The clips the renderer draws: the public :class:`RenderClip`, its validated form, and each joint's side.

A joint whose name contains "left" or "right" (any case) is on that side; without names, the sign
of its x offset from the root in the first frame decides (+x is the character's left when the clip
starts facing +Z), and joints within 2 cm of the root's x are central. Left bones are red, right
bones blue, central bones the clip's colour. Bones shorter than 5 cm in the first frame (fingers)
are thin and get no joint dots, which would blur into a blob at the render size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion

if TYPE_CHECKING:
    from torch import Tensor

RGB = tuple[int, int, int]

__all__ = ["RGB", "SIDE_COLORS", "Clip", "ClipLike", "RenderClip", "as_clips", "joint_sides", "shade"]

_CENTRE_TOLERANCE = 0.02
_SHORT_BONE = 0.05
_LEFT_COLOR: RGB = (208, 56, 48)
_RIGHT_COLOR: RGB = (38, 98, 204)
_CENTRE_COLOR: RGB = (52, 54, 64)


@dataclass
class RenderClip:
    """One clip to draw.

    Attributes:
        positions: ``[N, J, 3]`` joint positions (numpy array or torch
            tensor), metres, y up, floor at y = 0; joint 0 is the root.
        parents: ``J`` parent indices, ``-1`` for a root (no bone drawn).
        fps: frames per second of ``positions``.
        caption: text shown under the label (wrapped to the panel width).
        label: short name shown in bold-ish dark text, e.g. "ground truth";
            also names the clip in error messages.
        color: RGB colour of the central bones and the trail (default dark
            grey); left and right bones keep their red and blue.
        joint_names: optional names; used to tell the left side from the right.
        observed_frames: the first this many frames are drawn in grey, every bone alike (an
            observed prefix, e.g. of a motion prediction); the rest in the colours above.
    """

    positions: np.ndarray | Tensor
    parents: tuple[int, ...]
    fps: float
    caption: str = ""
    label: str = ""
    color: RGB | None = None
    joint_names: tuple[str, ...] | None = None
    observed_frames: int = 0

    @classmethod
    def from_motion(
        cls,
        motion: Motion,
        *,
        caption: str | None = None,
        label: str | None = None,
        color: RGB | None = None,
        observed_frames: int = 0,
    ) -> RenderClip:
        """Joint positions by forward kinematics; caption and label default to the
        motion's first caption and its source."""
        positions = motion.joints().detach().cpu().numpy()
        return cls(
            positions=positions,
            parents=tuple(motion.skeleton.parents),
            fps=float(motion.fps),
            caption=caption if caption is not None else (motion.captions[0] if motion.captions else ""),
            label=label if label is not None else motion.source,
            color=color,
            joint_names=tuple(motion.skeleton.joint_names),
            observed_frames=observed_frames,
        )


ClipLike = RenderClip | Motion


@dataclass
class Clip:
    """A validated clip: float64 positions ``[N, J, 3]`` and per-bone drawing style."""

    name: str
    label: str
    caption: str
    fps: float
    positions: np.ndarray
    bone_child: np.ndarray  # [B] child joint of each bone
    bone_parent: np.ndarray  # [B]
    bone_color: list[RGB]  # [B]
    bone_width: np.ndarray  # [B] base width in output pixels
    dot_joint: np.ndarray  # [D]
    dot_color: list[RGB]  # [D]
    trail_color: RGB
    observed_frames: int = 0

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])


def as_clips(clips: Sequence[ClipLike] | ClipLike) -> list[Clip]:
    if isinstance(clips, RenderClip | Motion):
        clips = [clips]
    clips = list(clips)
    if not clips:
        raise MotionInputError("render: no clips given")
    out = []
    for i, clip in enumerate(clips):
        if isinstance(clip, Motion):
            clip = RenderClip.from_motion(clip)
        if not isinstance(clip, RenderClip):
            raise MotionInputError(
                f"render: clip {i} is a {type(clip).__name__}, expected a RenderClip or a Motion"
            )
        out.append(_check_clip(clip, i))
    return out


def _to_numpy(x: np.ndarray | Tensor) -> np.ndarray:
    if hasattr(x, "detach"):  # a torch tensor, possibly on an accelerator
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _check_clip(clip: RenderClip, index: int) -> Clip:
    name = repr(clip.label) if clip.label else f"{index}"
    where = f"render: clip {name}"
    try:
        pos = _to_numpy(clip.positions)
    except (TypeError, ValueError) as e:
        raise MotionInputError(f"{where}: positions are not numeric ({e})") from None
    parents = tuple(int(p) for p in clip.parents)
    J = len(parents)
    if pos.ndim != 3 or pos.shape[1:] != (J, 3):
        raise MotionInputError(
            f"{where}: positions have shape {tuple(pos.shape)}, expected [N, {J}, 3] for {J} parents"
        )
    if pos.shape[0] == 0 or J == 0:
        raise MotionInputError(f"{where}: the clip is empty ({pos.shape[0]} frames, {J} joints)")
    if not np.isfinite(pos).all():
        bad = np.flatnonzero(~np.isfinite(pos).all(axis=(1, 2)))
        raise MotionInputError(
            f"{where}: positions contain NaN or infinite values (first bad frame {bad[0]})"
        )
    for j, p in enumerate(parents):
        if p != -1 and not (0 <= p < J and p != j):
            raise MotionInputError(f"{where}: joint {j} has parent {p}, not in [-1, {J}) or itself")
    try:
        fps = float(clip.fps)
    except (TypeError, ValueError):
        fps = math.nan
    if not (math.isfinite(fps) and fps > 0):
        raise MotionInputError(f"{where}: fps must be a positive number, got {clip.fps!r}")
    if clip.joint_names is not None and len(clip.joint_names) != J:
        raise MotionInputError(f"{where}: {len(clip.joint_names)} joint names for {J} joints")

    sides = _sides(pos[0], clip.joint_names)
    centre = tuple(int(c) for c in clip.color) if clip.color is not None else _CENTRE_COLOR
    side_color = {-1: _RIGHT_COLOR, 0: centre, 1: _LEFT_COLOR}
    child = np.array([j for j, p in enumerate(parents) if p >= 0], dtype=np.int64)
    parent = np.array([parents[j] for j in child], dtype=np.int64)
    length = np.linalg.norm(pos[0, child] - pos[0, parent], axis=-1) if len(child) else np.zeros(0)
    width = np.where(length < _SHORT_BONE, 1.25, 3.0)
    incoming = np.full(J, np.inf)
    incoming[child] = length
    dots = np.flatnonzero(incoming >= _SHORT_BONE)
    return Clip(
        name=name,
        label=clip.label,
        caption=clip.caption,
        fps=fps,
        positions=pos,
        bone_child=child,
        bone_parent=parent,
        bone_color=[side_color[int(sides[j])] for j in child],
        bone_width=width,
        dot_joint=dots,
        dot_color=[shade(side_color[int(sides[j])], 0.72) for j in dots],
        trail_color=_mix(centre, (255, 255, 255), 0.25) if clip.color is not None else (96, 150, 90),
        observed_frames=max(0, int(clip.observed_frames)),
    )


#: RGB colour of each side (+1 the character's left, -1 its right, 0 central); the 3D viewer uses them too.
SIDE_COLORS: dict[int, RGB] = {1: _LEFT_COLOR, -1: _RIGHT_COLOR, 0: _CENTRE_COLOR}


def joint_sides(first_frame: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
    """``[J]`` side of each joint, +1 left, -1 right, 0 centre (the rule of the module docstring).

    Args:
        first_frame: ``[J, 3]`` joint positions of the clip's first frame.
        names: joint names (used when given).
    """
    return _sides(first_frame, names)


def _sides(first_frame: np.ndarray, names: Sequence[str] | None) -> np.ndarray:
    """``[J]`` side of each joint: +1 left, -1 right, 0 centre."""
    if names is not None:
        lower = [n.lower() for n in names]
        return np.array([1 if "left" in n else -1 if "right" in n else 0 for n in lower])
    dx = first_frame[:, 0] - first_frame[0, 0]
    return np.where(dx > _CENTRE_TOLERANCE, 1, np.where(dx < -_CENTRE_TOLERANCE, -1, 0))


def shade(c: RGB, k: float) -> RGB:
    return (int(c[0] * k), int(c[1] * k), int(c[2] * k))


def _mix(a: RGB, b: RGB, t: float) -> RGB:
    return (
        round(a[0] + (b[0] - a[0]) * t),
        round(a[1] + (b[1] - a[1]) * t),
        round(a[2] + (b[2] - a[2]) * t),
    )
