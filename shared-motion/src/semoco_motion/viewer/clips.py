"""What the viewer shows: joint positions per frame of one clip, which may still be growing."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.render import SIDE_COLORS, joint_sides
from semoco_motion.skeleton import Skeleton

#: Files ``semoco-motion view`` reads.
VIEW_SUFFIXES = (".npz", ".bvh")


class ViewClip:
    """Joint positions ``[N, J, 3]`` (metres, y up) of one clip, with its bones, colours, caption and source.

    A clip made with ``finished=False`` grows by :meth:`append` from another
    thread (streamed generation) until :meth:`finish`; readers see a
    consistent prefix.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        fps: float,
        *,
        caption: str = "",
        source: str = "",
        positions: np.ndarray | None = None,
        finished: bool = True,
        expected_frames: int | None = None,
    ) -> None:
        self.skeleton, self.fps, self.caption, self.source = skeleton, float(fps), caption, source
        parents = np.asarray(skeleton.parents)
        self.children = np.flatnonzero(parents >= 0)
        self.parents = parents[self.children]
        self.expected_frames = expected_frames
        self._lock = threading.Lock()
        self._chunks: list[np.ndarray] = []
        self._positions = np.zeros((0, skeleton.num_joints, 3), np.float32)
        self._colors: np.ndarray | None = None
        self.finished = False
        if positions is not None:
            self.append(positions)
        self.finished = finished

    @classmethod
    def from_motion(
        cls, motion: Motion, *, caption: str | None = None, source: str | None = None
    ) -> ViewClip:
        """A finished clip of a Motion (forward kinematics); caption and source default to the motion's."""
        return cls(
            motion.skeleton,
            motion.fps,
            caption=caption if caption is not None else (motion.captions[0] if motion.captions else ""),
            source=source if source is not None else motion.source,
            positions=motion.joints().detach().cpu().numpy(),
        )

    def append(self, positions: np.ndarray) -> None:
        """Add frames ``[k, J, 3]``."""
        positions = np.asarray(positions, dtype=np.float32)
        if positions.ndim != 3 or positions.shape[1:] != (self.skeleton.num_joints, 3):
            raise ValueError(
                f"positions of shape {positions.shape}; expected [k, {self.skeleton.num_joints}, 3]"
            )
        if self.finished:
            raise RuntimeError("append to a finished clip")
        if not len(positions):
            return
        with self._lock:
            self._positions = np.concatenate([self._positions, positions])
            if self._colors is None:
                self._colors = self._bone_colors(self._positions[0])

    def finish(self) -> None:
        """No more frames will come."""
        self.finished = True

    @property
    def num_frames(self) -> int:
        return int(self._positions.shape[0])

    def frame(self, index: int) -> np.ndarray:
        """Joint positions ``[J, 3]`` of frame ``index`` (clamped to the frames there are; needs one)."""
        p = self._positions
        return p[min(max(int(index), 0), p.shape[0] - 1)]

    def segments(self, index: int) -> np.ndarray:
        """Bones of frame ``index`` as line segments ``[B, 2, 3]`` (parent, child)."""
        joints = self.frame(index)
        return np.stack([joints[self.parents], joints[self.children]], axis=1)

    @property
    def colors(self) -> np.ndarray:
        """``[B, 2, 3]`` uint8 colour of each bone: the side of its child joint."""
        if self._colors is None:
            raise RuntimeError("a clip without frames has no colours yet")
        return self._colors

    def _bone_colors(self, first: np.ndarray) -> np.ndarray:
        sides = joint_sides(first, self.skeleton.joint_names)
        rgb = np.array([SIDE_COLORS[int(sides[j])] for j in self.children], dtype=np.uint8)
        return np.repeat(rgb[:, None], 2, axis=1)


def load_clip(path: str | Path) -> ViewClip:
    """A project motion ``.npz`` or a ``.bvh`` file (any skeleton it holds) as a finished clip.

    Raises:
        MotionInputError: no such file, another format, or a file the readers refuse.
    """
    from semoco_motion.io.bvh import read_bvh_full
    from semoco_motion.io.npz import load_motion

    path = Path(path)
    if not path.is_file():
        raise MotionInputError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix not in VIEW_SUFFIXES:
        raise MotionInputError(f"{path}: the viewer reads {', '.join(VIEW_SUFFIXES)} files")
    if suffix == ".npz":  # its recorded source (the file it was imported from, the generator, ...)
        motion = load_motion(path)
        return ViewClip.from_motion(motion, source=motion.source or path.name)
    # the file's own joints, its position channels below the root honoured (a take that moves
    # its Hips under a fixed root walks; the fixed-offset Motion would walk on the spot)
    data = read_bvh_full(path)
    return ViewClip(data.skeleton, data.fps, source=path.name, positions=data.joints().numpy())
