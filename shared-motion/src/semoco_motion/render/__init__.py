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
from collections.abc import Sequence
from pathlib import Path

from PIL import Image

from semoco_motion.atomic import atomic_path
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.render.clips import SIDE_COLORS, RenderClip, as_clips, joint_sides
from semoco_motion.render.scene import Scene
from semoco_motion.render.writers import ffmpeg_exe, write_gif, write_mp4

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
    ffmpeg = ffmpeg_exe() if suffix == ".mp4" else None
    if max_frames is not None and max_frames < 1:
        raise MotionInputError(f"{out_path}: max_frames must be at least 1, got {max_frames}")
    scene = Scene(as_clips(clips), fps, size, title)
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
            write_gif(scene, indices, tmp, out_fps)
        else:
            assert ffmpeg is not None
            frames = (scene.frame(k) for k in indices)
            write_mp4(frames, tmp, out_fps, scene.canvas_size, ffmpeg)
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
    scene = Scene(as_clips(clips), fps, size, title)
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
