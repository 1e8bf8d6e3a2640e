"""Stick-figure animations of motion clips: GIF, MP4 and PNG stills, drawn with pillow.

One or more clips are drawn side by side in panels of equal size (for
example ground truth beside a reconstruction), each under its label and
wrapped caption, with an optional shared title across the top. Clips of
different lengths share one timeline; a clip that has ended holds its last
frame.

Scene conventions (all panels use the same camera, so figure sizes compare):

* World: metres, y up, floor at y = 0. Joint 0 is the root.
* Camera: a perspective camera at a fixed world direction, in front of and
  to the right of a figure that faces +Z (the project's rest-pose facing:
  azimuth 30 degrees from +Z towards -X), 15 degrees above the horizontal.
  It keeps that direction and distance and follows the root: its target is
  the root's floor position (x, z) averaged over a centred one-second
  window, at a fixed height, so steps and sway do not shake the view while
  walks and runs stay centred. Distance and focal length come from one
  reference figure height shared by every panel (the tallest clip's median
  standing extent, at least 1.75 m).
* Floor: grid lines every metre within a few metres of the camera target,
  fading out with floor distance from the target. The root's floor path up
  to the current frame is drawn over it (the trail fades the same way).
* Figure: bones are lines from parent to child, thicker when nearer the
  camera, drawn far to near together with dots at the joints. Sides: a
  joint whose name contains "left" or "right" (any case) is on that side;
  without names, the sign of its x offset from the root in the first frame
  decides (+x is the character's left when the clip starts facing +Z), and
  joints within 2 cm of the root's x are central. Left bones are red,
  right bones blue, central bones the clip's colour. Bones shorter than
  5 cm in the first frame (fingers) are thin and get no joint dots, which
  would blur into a blob at this size.
* Drawing is done at twice the output size and box-filtered down, which
  gives antialiased lines with pillow's aliased primitives.

Output: ``.gif`` (pillow, one shared adaptive palette, loops forever; by
default frames are subsampled to at most 25 fps), ``.mp4`` (H.264, yuv420p,
through imageio-ffmpeg's bundled ffmpeg binary) and still images
(``.png``, ``.jpg``). The canvas is always of even width and height (H.264
needs it). Every file is written atomically.
"""

from __future__ import annotations

import math
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageChops, ImageDraw, ImageFont

from semoco_motion.atomic import atomic_path
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion

if TYPE_CHECKING:
    from torch import Tensor

RGB = tuple[int, int, int]

__all__ = [
    "GIF_MAX_FPS",
    "SIDE_COLORS",
    "RenderClip",
    "joint_sides",
    "render_frame",
    "render_motions",
    "save_still",
]

#: Frame-rate ceiling of GIFs when no stride is given.
GIF_MAX_FPS = 25.0
VIDEO_SUFFIXES = (".gif", ".mp4")
STILL_SUFFIXES = (".png", ".jpg", ".jpeg")

_SUPERSAMPLE = 2
_AZIMUTH = math.radians(30.0)
_ELEVATION = math.radians(15.0)
_REFERENCE_HEIGHT = 1.75
_DISTANCE_PER_HEIGHT = 2.6  # camera distance in reference heights
_VIEW_SPAN_PER_HEIGHT = 1.4  # vertical view span at the target, in reference heights
_TARGET_HEIGHT_PER_HEIGHT = 0.48
_GRID_RADIUS = 4.0  # metres; reduced when the camera is closer than this allows
_GRID_STRENGTH = 0.7
_TRAIL_STRENGTH = 0.9
_TRAIL_STEP = 0.02  # metres of root path between trail points
_CENTRE_TOLERANCE = 0.02
_SHORT_BONE = 0.05
_MAX_CAPTION_LINES = 4

_BACKGROUND_TOP: RGB = (248, 249, 251)
_BACKGROUND_BOTTOM: RGB = (226, 229, 234)
_GRID_COLOR: RGB = (120, 126, 138)
_LEFT_COLOR: RGB = (208, 56, 48)
_RIGHT_COLOR: RGB = (38, 98, 204)
_CENTRE_COLOR: RGB = (52, 54, 64)
_TEXT_COLOR: RGB = (30, 30, 36)
_CAPTION_COLOR: RGB = (88, 90, 100)
_DIVIDER_COLOR: RGB = (190, 193, 200)
_HEADER_BACKGROUND: RGB = (255, 255, 255)
_OBSERVED_COLOR: RGB = (150, 152, 160)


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


# --- public API ---------------------------------------------------------------------


def render_motions(
    clips: Sequence[RenderClip] | Sequence[Motion] | RenderClip | Motion,
    out_path: str | Path,
    fps: float | None = None,
    size: tuple[int, int] = (360, 360),
    title: str | None = None,
    max_frames: int | None = None,
    stride: int | None = None,
) -> Path:
    """Render clips side by side into an animated ``.gif`` or an ``.mp4``.

    Args:
        clips: one clip or several (``RenderClip`` or ``Motion``), one panel each.
        out_path: target file; its extension picks the format.
        fps: timeline frame rate; default the highest clip frame rate. Clips
            at other rates show their nearest earlier frame.
        size: ``(width, height)`` in pixels of each panel's drawing area;
            labels, captions and the title add rows above it.
        title: shared title across the top.
        max_frames: keep at most this many output frames (from the start).
        stride: draw every ``stride``-th timeline frame; the output plays at
            ``fps / stride``. Default 1 for MP4 and the smallest stride that
            keeps a GIF at or under 25 fps.

    Returns:
        ``out_path`` as a ``Path``. A GIF of a scene that stands still for a
        while has fewer frames than drawn: pillow merges identical
        consecutive frames and adds up their durations.

    Raises:
        MotionInputError: unknown extension (naming the path); a clip that
            is empty, of the wrong shape or not finite (naming the clip).
        RuntimeError: MP4 requested without imageio-ffmpeg, or ffmpeg failed.
    """
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise MotionInputError(
            f"{out_path}: cannot render to {suffix or 'a file without extension'!r}; "
            f"use one of {', '.join(VIDEO_SUFFIXES)} (or save_still for {', '.join(STILL_SUFFIXES)})"
        )
    ffmpeg = _ffmpeg_exe() if suffix == ".mp4" else None
    if max_frames is not None and max_frames < 1:
        raise MotionInputError(f"{out_path}: max_frames must be at least 1, got {max_frames}")
    scene = _Scene(_as_clips(clips), fps, size, title)
    if stride is None:
        stride = max(1, math.ceil(scene.fps / GIF_MAX_FPS - 1e-9)) if suffix == ".gif" else 1
    if stride < 1:
        raise MotionInputError(f"{out_path}: stride must be at least 1, got {stride}")
    indices = list(range(0, scene.num_frames, stride))
    if max_frames is not None:
        indices = indices[:max_frames]
    out_fps = scene.fps / stride
    with atomic_path(out_path, suffix) as tmp:
        if suffix == ".gif":
            _write_gif(scene, indices, tmp, out_fps)
        else:
            assert ffmpeg is not None
            frames = (scene.frame(k) for k in indices)
            _write_mp4(frames, tmp, out_fps, scene.canvas_size, ffmpeg)
    return out_path


def render_frame(
    clips: Sequence[RenderClip] | Sequence[Motion] | RenderClip | Motion,
    frame_index: int = 0,
    fps: float | None = None,
    size: tuple[int, int] = (360, 360),
    title: str | None = None,
) -> Image.Image:
    """One frame of the animation :func:`render_motions` would draw, as an RGB image.

    ``frame_index`` counts timeline frames (at ``fps``, default the highest
    clip frame rate); negative values count from the end. The image has the
    same size as the animation's frames: ``(n_panels * width, height + text
    rows)``, rounded up to even numbers.
    """
    scene = _Scene(_as_clips(clips), fps, size, title)
    k = frame_index + scene.num_frames if frame_index < 0 else frame_index
    if not 0 <= k < scene.num_frames:
        raise MotionInputError(f"frame {frame_index} is outside the timeline of {scene.num_frames} frames")
    return scene.frame(k)


def save_still(
    clips: Sequence[RenderClip] | Sequence[Motion] | RenderClip | Motion,
    out_png: str | Path,
    frame_index: int = 0,
    fps: float | None = None,
    size: tuple[int, int] = (360, 360),
    title: str | None = None,
) -> Path:
    """Write :func:`render_frame` to a ``.png`` (or ``.jpg``) atomically; returns the path."""
    out_png = Path(out_png)
    suffix = out_png.suffix.lower()
    if suffix not in STILL_SUFFIXES:
        raise MotionInputError(
            f"{out_png}: cannot save a still as {suffix or 'a file without extension'!r}; "
            f"use one of {', '.join(STILL_SUFFIXES)}"
        )
    image = render_frame(clips, frame_index, fps=fps, size=size, title=title)
    with atomic_path(out_png, suffix) as tmp:
        if suffix == ".png":
            image.save(tmp, format="PNG", optimize=True)
        else:
            image.save(tmp, format="JPEG", quality=92)
    return out_png


# --- input checking -----------------------------------------------------------------


@dataclass
class _Clip:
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


def _as_clips(clips: Sequence[ClipLike] | ClipLike) -> list[_Clip]:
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


def _check_clip(clip: RenderClip, index: int) -> _Clip:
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
    return _Clip(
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
        dot_color=[_shade(side_color[int(sides[j])], 0.72) for j in dots],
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


def _shade(c: RGB, k: float) -> RGB:
    return (int(c[0] * k), int(c[1] * k), int(c[2] * k))


def _mix(a: RGB, b: RGB, t: float) -> RGB:
    return (
        round(a[0] + (b[0] - a[0]) * t),
        round(a[1] + (b[1] - a[1]) * t),
        round(a[2] + (b[2] - a[2]) * t),
    )


# --- camera -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Camera:
    """A pinhole camera at a fixed offset from a moving target.

    ``rotation`` rows are the camera's right, up and forward axes in world
    coordinates; image x grows to the right and image y downwards.
    """

    rotation: np.ndarray  # [3, 3]
    offset: np.ndarray  # [3] eye minus target
    target_height: float
    distance: float
    focal: float  # pixels, at the supersampled resolution
    centre: tuple[float, float]
    near: float

    @classmethod
    def make(cls, height: float, panel: tuple[int, int]) -> _Camera:
        back = np.array(
            [
                -math.sin(_AZIMUTH) * math.cos(_ELEVATION),
                math.sin(_ELEVATION),
                math.cos(_AZIMUTH) * math.cos(_ELEVATION),
            ]
        )
        forward = -back
        right = np.cross(forward, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        distance = _DISTANCE_PER_HEIGHT * height
        w, h = panel
        return cls(
            rotation=np.stack([right, up, forward]),
            offset=distance * back,
            target_height=_TARGET_HEIGHT_PER_HEIGHT * height,
            distance=distance,
            focal=h * distance / (_VIEW_SPAN_PER_HEIGHT * height),
            centre=(w / 2.0, h / 2.0),
            near=0.05 * distance,
        )

    def eyes(self, target_xz: np.ndarray) -> np.ndarray:
        """``[N, 2]`` floor targets -> ``[N, 3]`` eye positions."""
        t = np.stack([target_xz[:, 0], np.full(len(target_xz), self.target_height), target_xz[:, 1]], axis=-1)
        return t + self.offset

    def to_camera(self, points: np.ndarray, eyes: np.ndarray) -> np.ndarray:
        """World ``[N, ..., 3]`` -> camera coordinates ``[N, ..., 3]`` for per-frame eyes ``[N, 3]``."""
        shape = (eyes.shape[0],) + (1,) * (points.ndim - 2) + (3,)
        return (points - eyes.reshape(shape)) @ self.rotation.T

    def to_image(self, cam: np.ndarray) -> np.ndarray:
        """Camera ``[..., 3]`` -> image ``[..., 2]`` pixels (z must be positive)."""
        z = np.maximum(cam[..., 2], self.near)
        u = self.centre[0] + self.focal * cam[..., 0] / z
        v = self.centre[1] - self.focal * cam[..., 1] / z
        return np.stack([u, v], axis=-1)

    def grid_radius(self) -> float:
        """Floor radius around the target that stays well in front of the camera.

        A floor point at horizontal distance r from the target has camera
        depth at least ``distance - r cos(elevation) + target_height sin(elevation)``.
        """
        limit = (0.8 * self.distance + self.target_height * math.sin(_ELEVATION)) / math.cos(_ELEVATION)
        return min(_GRID_RADIUS, limit)

    def floor_fade(self, size: tuple[int, int], radius: float) -> np.ndarray:
        """``[H, W]`` fade weight in [0, 1] of the floor seen at each pixel.

        The camera keeps a fixed offset from its target, so the floor point
        behind each pixel sits at the same offset from the target's floor
        point in every frame, and this map is drawn once.
        """
        w, h = size
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        rays_cam = np.stack(
            [(u - self.centre[0]) / self.focal, -(v - self.centre[1]) / self.focal, np.ones_like(u)],
            axis=-1,
        )
        rays = rays_cam @ self.rotation  # rows of ``rotation`` are the camera axes in world terms
        eye_height = self.target_height + self.offset[1]
        down = rays[..., 1] < -1e-6
        t = np.where(down, eye_height / np.where(down, -rays[..., 1], 1.0), 0.0)
        fx = self.offset[0] + t * rays[..., 0]
        fz = self.offset[2] + t * rays[..., 2]
        dist = np.hypot(fx, fz)
        fade = np.clip(1.0 - dist / radius, 0.0, 1.0) ** 1.5
        return np.where(down, fade, 0.0)


def _smoothed_targets(root_xz: np.ndarray, fps: float) -> np.ndarray:
    """``[N, 2]`` root floor path -> ``[N, 2]`` its moving average over a centred 1 s window."""
    n = len(root_xz)
    half = max(0, round(fps / 2.0))
    if half == 0 or n == 1:
        return root_xz.copy()
    padded = np.concatenate([np.repeat(root_xz[:1], half, 0), root_xz, np.repeat(root_xz[-1:], half, 0)])
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(padded, axis=0)])
    window = 2 * half + 1
    return (csum[window:] - csum[:-window]) / window


# --- text ---------------------------------------------------------------------------


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):
        # pillow < 10.1 (or without FreeType): only the fixed-size bitmap font
        return ImageFont.load_default()


def _text_width(font: ImageFont.ImageFont | ImageFont.FreeTypeFont, text: str) -> float:
    if hasattr(font, "getlength"):
        return float(font.getlength(text))
    box = font.getbbox(text)
    return float(box[2] - box[0])


def _line_height(font: ImageFont.ImageFont | ImageFont.FreeTypeFont) -> int:
    box = font.getbbox("Ag|")
    return int(box[3]) + 3


def _wrap(
    text: str, font: ImageFont.ImageFont | ImageFont.FreeTypeFont, width: float, max_lines: int
) -> list[str]:
    """Greedy word wrap to ``width`` pixels; words longer than a line are split;
    more than ``max_lines`` lines end in "..."."""
    lines: list[str] = []
    current = ""
    for word in text.split():
        trial = f"{current} {word}" if current else word
        if _text_width(font, trial) <= width:
            current = trial
            continue
        if current:
            lines.append(current)
        while len(word) > 1 and _text_width(font, word) > width:
            cut = len(word) - 1
            while cut > 1 and _text_width(font, word[:cut]) > width:
                cut -= 1
            lines.append(word[:cut])
            word = word[cut:]
        current = word
    if current:
        lines.append(current)
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        last = lines[-1]
        while last and _text_width(font, last + "...") > width:
            last = last[:-1]
        lines[-1] = last.rstrip() + "..."
    return lines


# --- the scene ----------------------------------------------------------------------


class _Scene:
    """Everything that stays fixed across frames, and the per-frame drawing."""

    def __init__(
        self, clips: list[_Clip], fps: float | None, size: tuple[int, int], title: str | None
    ) -> None:
        try:
            w, h = (int(size[0]), int(size[1]))
        except (TypeError, ValueError, IndexError):
            raise MotionInputError(f"render: size must be (width, height), got {size!r}") from None
        if w < 32 or h < 32:
            raise MotionInputError(f"render: panel size {size!r} is too small (at least 32 x 32)")
        timeline_fps = max(c.fps for c in clips)
        if fps is not None:
            try:
                timeline_fps = float(fps)
            except (TypeError, ValueError):
                timeline_fps = math.nan
            if not (math.isfinite(timeline_fps) and timeline_fps > 0):
                raise MotionInputError(f"render: fps must be a positive number, got {fps!r}")
        self.clips = clips
        self.panel = (w, h)
        self.fps = timeline_fps
        self.num_frames = max(1, max(round(c.num_frames * self.fps / c.fps) for c in clips))

        ss = _SUPERSAMPLE
        self.camera = _Camera.make(self._reference_height(), (w * ss, h * ss))
        self.grid_radius = self.camera.grid_radius()
        # The floor is composited at output size through masks drawn at the supersampled
        # size and box-filtered down; only the part of the panel where the floor can show.
        fade = self.camera.floor_fade((w * ss, h * ss), self.grid_radius)
        fade_small = fade.reshape(h, ss, w, ss).mean(axis=(1, 3))
        rows, cols = np.nonzero(fade_small > 0)
        if len(rows):
            self.floor_box = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
        else:
            self.floor_box = (0, 0, 0, 0)
        self.fade = fade_small
        x0, y0, x1, y1 = self.floor_box
        self.grid_fade = _gray(_GRID_STRENGTH * fade_small[y0:y1, x0:x1])
        self.background = _gradient((w, h), _BACKGROUND_TOP, _BACKGROUND_BOTTOM)
        self.views = [self._prepare(c) for c in clips]
        self._layout(title)

    def _reference_height(self) -> float:
        heights = [float(np.median(np.ptp(c.positions[:, :, 1], axis=1))) for c in self.clips]
        return max(_REFERENCE_HEIGHT, *heights)

    def _prepare(self, clip: _Clip) -> dict[str, np.ndarray]:
        """Project the whole clip at once: image positions, depths, floor grid and trail."""
        cam = self.camera
        root_xz = clip.positions[:, 0, [0, 2]]
        targets = _smoothed_targets(root_xz, clip.fps)
        eyes = cam.eyes(targets)
        joints_cam = cam.to_camera(clip.positions, eyes)  # [N, J, 3]
        trail_world = np.stack(
            [root_xz[:, 0], np.zeros(len(root_xz)), root_xz[:, 1]], axis=-1
        )  # [N, 3] root on the floor
        # The trail keeps one point per _TRAIL_STEP of path, so standing still adds nothing
        # and a long clip's per-frame trail stays short.
        path_length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(root_xz, axis=0), axis=-1))])
        step = np.floor(path_length / _TRAIL_STEP)
        trail_keep = np.flatnonzero(np.diff(step, prepend=-1.0) > 0)

        # Grid: the chords of the fade disc along x = i and z = i, for whole metres i.
        r = self.grid_radius
        k = np.arange(-math.ceil(r), math.ceil(r) + 1)
        chords = []
        for axis in (0, 1):
            along = 1 - axis
            lines = np.floor(targets[:, axis])[:, None] + k  # [N, K]
            half = np.sqrt(np.clip(r**2 - (lines - targets[:, axis, None]) ** 2, 0.0, None))
            ends = np.empty((*lines.shape, 2, 2))  # [N, K, end, (x, z)]
            ends[..., axis] = lines[..., None]
            ends[..., 0, along] = targets[:, along, None] - half
            ends[..., 1, along] = targets[:, along, None] + half
            chords.append((ends, half > 1e-3))
        ends = np.concatenate([c[0] for c in chords], axis=1)
        grid_ok = np.concatenate([c[1] for c in chords], axis=1)
        grid_world = np.stack([ends[..., 0], np.zeros(ends.shape[:-1]), ends[..., 1]], axis=-1)
        grid_uv = cam.to_image(cam.to_camera(grid_world, eyes))  # [N, L, 2, 2]
        return {
            "targets": targets,
            "eyes": eyes,
            "uv": cam.to_image(joints_cam),
            "depth": joints_cam[..., 2],
            "trail": trail_world,
            "trail_keep": trail_keep,
            "grid_uv": grid_uv,
            "grid_ok": grid_ok,
        }

    # --- layout and text ---

    def _layout(self, title: str | None) -> None:
        w, h = self.panel
        n = len(self.clips)
        self.title_font = _font(16)
        self.label_font = _font(13)
        self.caption_font = _font(12)
        self.time_font = _font(11)
        pad = 6
        title_lines = _wrap(title, self.title_font, n * w - 2 * pad, 2) if title else []
        title_h = len(title_lines) * _line_height(self.title_font) + (2 * pad if title_lines else 0)
        panel_text = []
        for c in self.clips:
            label = _wrap(c.label, self.label_font, w - 2 * pad, 1) if c.label else []
            caption = (
                _wrap(c.caption, self.caption_font, w - 2 * pad, _MAX_CAPTION_LINES) if c.caption else []
            )
            panel_text.append((label, caption))
        text_h = max(
            len(lab) * _line_height(self.label_font) + len(cap) * _line_height(self.caption_font)
            for lab, cap in panel_text
        )
        header_h = text_h + 2 * pad if text_h else 0
        width = n * w + (n * w) % 2
        height = title_h + header_h + h
        height += height % 2
        self.canvas_size = (width, height)
        self.panel_top = title_h + header_h

        template = Image.new("RGB", self.canvas_size, _HEADER_BACKGROUND)
        draw = ImageDraw.Draw(template)
        y = pad
        for line in title_lines:
            lw = _text_width(self.title_font, line)
            draw.text(((n * w - lw) / 2, y), line, font=self.title_font, fill=_TEXT_COLOR)
            y += _line_height(self.title_font)
        for i, (label, caption) in enumerate(panel_text):
            x0 = i * w + pad
            y = title_h + pad
            for line in label:
                draw.text((x0, y), line, font=self.label_font, fill=_TEXT_COLOR)
                y += _line_height(self.label_font)
            for line in caption:
                draw.text((x0, y), line, font=self.caption_font, fill=_CAPTION_COLOR)
                y += _line_height(self.caption_font)
        self.template = template

    # --- drawing ---

    def clip_frame(self, clip: _Clip, k: int) -> int:
        """The clip's frame shown at timeline frame ``k`` (its last one once it has ended)."""
        return min(math.floor(k * clip.fps / self.fps + 1e-6), clip.num_frames - 1)

    def frame(self, k: int) -> Image.Image:
        """Timeline frame ``k`` -> RGB image of ``canvas_size``."""
        image = self.template.copy()
        w, h = self.panel
        draw = ImageDraw.Draw(image)
        for i, (clip, view) in enumerate(zip(self.clips, self.views, strict=True)):
            f = self.clip_frame(clip, k)
            panel = self._draw_panel(clip, view, f)
            image.paste(panel, (i * w, self.panel_top))
            stamp = f"{f / clip.fps:.2f} / {clip.num_frames / clip.fps:.2f} s"
            draw.text((i * w + 6, self.panel_top + h - 16), stamp, font=self.time_font, fill=_CAPTION_COLOR)
            if i:
                draw.line([(i * w, self.panel_top), (i * w, self.panel_top + h)], fill=_DIVIDER_COLOR)
        return image

    def _draw_panel(self, clip: _Clip, view: dict[str, np.ndarray], f: int) -> Image.Image:
        panel = self.background.copy()
        self._draw_grid(panel, view, f)
        self._draw_trail(panel, clip, view, f)
        self._draw_figure(panel, clip, view, f)
        return panel

    def _draw_grid(self, panel: Image.Image, view: dict[str, np.ndarray], f: int) -> None:
        ss = _SUPERSAMPLE
        x0, y0, x1, y1 = self.floor_box
        if x1 <= x0 or y1 <= y0:
            return
        lines = Image.new("L", ((x1 - x0) * ss, (y1 - y0) * ss), 0)
        draw = ImageDraw.Draw(lines)
        grid = view["grid_uv"][f][view["grid_ok"][f]] - np.array([x0 * ss, y0 * ss])
        for seg in grid.reshape(-1, 4).tolist():
            draw.line(seg, fill=255, width=ss)
        mask = ImageChops.multiply(lines.reduce(ss), self.grid_fade)
        panel.paste(_GRID_COLOR, self.floor_box, mask)

    def _draw_trail(self, panel: Image.Image, clip: _Clip, view: dict[str, np.ndarray], f: int) -> None:
        """The root's floor path up to frame ``f``, kept to the fade disc: beyond it, it
        would be invisible anyway and could reach behind the camera."""
        if f < 1:
            return
        ss = _SUPERSAMPLE
        keep = view["trail_keep"]
        n = int(np.searchsorted(keep, f, side="right"))
        path = view["trail"][np.append(keep[:n], f)]
        target = view["targets"][f]
        inside = np.hypot(path[:, 0] - target[0], path[:, 2] - target[1]) < self.grid_radius
        if inside.sum() < 2:
            return
        uv = self.camera.to_image(self.camera.to_camera(path[None], view["eyes"][f : f + 1]))[0]
        box = _box(uv[inside], 2 * ss, panel.size, ss)
        if box is None:
            return
        x0, y0, x1, y1 = box
        trail = Image.new("L", ((x1 - x0) * ss, (y1 - y0) * ss), 0)
        draw = ImageDraw.Draw(trail)
        uv = uv - np.array([x0 * ss, y0 * ss])
        for run in _runs(inside):
            if len(run) >= 2:
                draw.line(uv[run].ravel().tolist(), fill=255, width=2 * ss, joint="curve")
        fade = _gray(_TRAIL_STRENGTH * self.fade[y0:y1, x0:x1])
        panel.paste(clip.trail_color, box, ImageChops.multiply(trail.reduce(ss), fade))

    def _draw_figure(self, panel: Image.Image, clip: _Clip, view: dict[str, np.ndarray], f: int) -> None:
        """Bones and dots, far to near, drawn at the supersampled size on a blown-up copy
        of the figure's part of the panel. Nearest-neighbour up and box-filter down
        give back the untouched pixels exactly, so only the figure gets filtered."""
        ss = _SUPERSAMPLE
        uv = view["uv"][f]
        depth = view["depth"][f]
        near = self.camera.near
        ok = depth > near
        if not ok.any():
            return
        scale = self.camera.distance / np.maximum(depth, near)
        reach = float(3.0 * ss * scale[ok].max()) + 2
        box = _box(uv[ok], reach, panel.size, ss)
        if box is None:
            return
        x0, y0 = box[:2]
        region = panel.crop(box)
        canvas = region.resize((region.width * ss, region.height * ss), Image.Resampling.NEAREST)
        draw = ImageDraw.Draw(canvas)

        bone_depth = 0.5 * (depth[clip.bone_child] + depth[clip.bone_parent])
        # Dots sit a hair nearer than the bones that meet at them, so they cover the line ends.
        dot_depth = depth[clip.dot_joint] - 1e-3
        all_depth = np.concatenate([bone_depth, dot_depth])
        order = np.argsort(-all_depth, kind="stable").tolist()
        size = (self.camera.distance / np.maximum(all_depth, near)).tolist()
        pts = (uv - np.array([x0 * ss, y0 * ss])).tolist()
        ok_list = ok.tolist()
        child = clip.bone_child.tolist()
        parent = clip.bone_parent.tolist()
        base = clip.bone_width.tolist()
        dots = clip.dot_joint.tolist()
        n_bones = len(child)
        observed = f < clip.observed_frames
        for p in order:
            if p < n_bones:
                a, b = parent[p], child[p]
                if ok_list[a] and ok_list[b]:
                    width = max(1, round(base[p] * ss * size[p]))
                    fill = _OBSERVED_COLOR if observed else clip.bone_color[p]
                    draw.line([*pts[a], *pts[b]], fill=fill, width=width)
            else:
                j = dots[p - n_bones]
                if ok_list[j]:
                    r = 2.4 * ss * size[p]
                    x, y = pts[j]
                    fill = _shade(_OBSERVED_COLOR, 0.72) if observed else clip.dot_color[p - n_bones]
                    draw.ellipse([x - r, y - r, x + r, y + r], fill=fill)
        panel.paste(canvas.reduce(ss), (x0, y0))


def _box(
    points: np.ndarray, margin: float, size: tuple[int, int], ss: int
) -> tuple[int, int, int, int] | None:
    """Output-pixel box holding supersampled ``points [P, 2]`` plus ``margin``, inside the
    panel of output ``size``; None when it is empty."""
    lo = np.floor((points.min(axis=0) - margin) / ss).astype(int)
    hi = np.ceil((points.max(axis=0) + margin) / ss).astype(int)
    x0, y0 = max(0, lo[0]), max(0, lo[1])
    x1, y1 = min(size[0], hi[0]), min(size[1], hi[1])
    if x1 <= x0 or y1 <= y0:
        return None
    return (int(x0), int(y0), int(x1), int(y1))


def _gray(values: np.ndarray) -> Image.Image:
    """``[H, W]`` weights in [0, 1] -> an "L" mask."""
    return Image.fromarray(np.round(255 * np.clip(values, 0.0, 1.0)).astype(np.uint8), "L")


def _runs(mask: np.ndarray) -> Iterator[np.ndarray]:
    """Index arrays of the maximal runs of True in a 1-D boolean mask."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    yield from np.split(idx, breaks)


def _gradient(size: tuple[int, int], top: RGB, bottom: RGB) -> Image.Image:
    w, h = size
    t = np.linspace(0.0, 1.0, h)[:, None]
    rows = np.asarray(top, dtype=np.float64) * (1 - t) + np.asarray(bottom, dtype=np.float64) * t
    arr = np.broadcast_to(np.round(rows).astype(np.uint8)[:, None, :], (h, w, 3))
    return Image.fromarray(np.ascontiguousarray(arr), "RGB")


# --- writers ------------------------------------------------------------------------


def _write_gif(scene: _Scene, indices: list[int], path: Path, fps: float) -> None:
    """Quantise every frame to one palette drawn from a sample of frames, so colours
    do not flicker from frame to frame, and let pillow store only what changes.

    The sample frames are drawn twice rather than keeping every RGB frame in memory.
    Frame durations are whole centiseconds (the GIF unit), chosen so the running
    total stays on the clip's clock; above 50 fps some would be 10 ms, which many
    viewers slow down.
    """
    sample = [scene.frame(k) for k in indices[:: max(1, len(indices) // 6)][:6]]
    w, h = sample[0].size
    montage = Image.new("RGB", (w, h * len(sample)))
    for i, im in enumerate(sample):
        montage.paste(im, (0, i * h))
    del sample
    palette = montage.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    ticks = np.round(100.0 * np.arange(len(indices) + 1) / fps).astype(np.int64)
    durations = (10 * np.maximum(np.diff(ticks), 1)).tolist()
    indexed = (scene.frame(k).quantize(palette=palette, dither=Image.Dither.NONE) for k in indices)
    first = next(indexed)
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=indexed,
        duration=durations,
        loop=0,
        optimize=True,
    )


def _ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RuntimeError(
            "writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg, "
            "or the semoco-motion[video] extra); or render to .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _write_mp4(
    frames: Iterator[Image.Image], path: Path, fps: float, size: tuple[int, int], ffmpeg: str
) -> None:
    w, h = size
    cmd = [
        ffmpeg, "-hide_banner", "-nostdin", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:.6g}", "-i", "pipe:0",
        "-an", "-c:v", "libx264", "-preset", "medium", "-crf", "20", "-pix_fmt", "yuv420p",
        "-movflags", "+faststart", "-f", "mp4", str(path),
    ]  # fmt: skip
    # stderr goes to a file, not a pipe: a pipe nobody reads while we write could fill and stall ffmpeg
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        assert proc.stdin is not None
        try:
            try:
                for frame in frames:
                    proc.stdin.write(frame.tobytes())
            finally:
                proc.stdin.close()
        except BrokenPipeError:
            pass  # ffmpeg quit early; its exit status and message say why
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        rc = proc.wait()
        if rc != 0:
            err.seek(0)
            message = err.read().decode("utf-8", "replace").strip()[-2000:]
            raise RuntimeError(f"ffmpeg failed writing {path} (exit status {rc}): {message}")
