"""Drawing one panel of a frame: the floor grid, the root's trail and the figure, far to near.

Drawing is done at :data:`SUPERSAMPLE` times the output size and box-filtered down, which gives
antialiased lines with pillow's aliased primitives; only the part of the panel a layer can touch
is redrawn (:func:`bounding_box`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageChops, ImageDraw

from semoco_motion.render.clips import RGB, Clip, shade

if TYPE_CHECKING:
    from semoco_motion.render.scene import Scene

__all__ = ["SUPERSAMPLE", "bounding_box", "draw_panel", "gradient", "gray", "runs"]

SUPERSAMPLE = 2
_TRAIL_STRENGTH = 0.9
_GRID_COLOR: RGB = (120, 126, 138)
_OBSERVED_COLOR: RGB = (150, 152, 160)


def draw_panel(scene: Scene, clip: Clip, view: dict[str, np.ndarray], f: int) -> Image.Image:
    panel = scene.background.copy()
    _grid(scene, panel, view, f)
    _trail(scene, panel, clip, view, f)
    _figure(scene, panel, clip, view, f)
    return panel


def _grid(scene: Scene, panel: Image.Image, view: dict[str, np.ndarray], f: int) -> None:
    ss = SUPERSAMPLE
    x0, y0, x1, y1 = scene.floor_box
    if x1 <= x0 or y1 <= y0:
        return
    lines = Image.new("L", ((x1 - x0) * ss, (y1 - y0) * ss), 0)
    draw = ImageDraw.Draw(lines)
    grid = view["grid_uv"][f][view["grid_ok"][f]] - np.array([x0 * ss, y0 * ss])
    for seg in grid.reshape(-1, 4).tolist():
        draw.line(seg, fill=255, width=ss)
    mask = ImageChops.multiply(lines.reduce(ss), scene.grid_fade)
    panel.paste(_GRID_COLOR, scene.floor_box, mask)


def _trail(scene: Scene, panel: Image.Image, clip: Clip, view: dict[str, np.ndarray], f: int) -> None:
    """The root's floor path up to frame ``f``, kept to the fade disc: beyond it, it
    would be invisible anyway and could reach behind the camera."""
    if f < 1:
        return
    ss = SUPERSAMPLE
    keep = view["trail_keep"]
    n = int(np.searchsorted(keep, f, side="right"))
    path = view["trail"][np.append(keep[:n], f)]
    target = view["targets"][f]
    inside = np.hypot(path[:, 0] - target[0], path[:, 2] - target[1]) < scene.grid_radius
    if inside.sum() < 2:
        return
    uv = scene.camera.to_image(scene.camera.to_camera(path[None], view["eyes"][f : f + 1]))[0]
    box = bounding_box(uv[inside], 2 * ss, panel.size, ss)
    if box is None:
        return
    x0, y0, x1, y1 = box
    trail = Image.new("L", ((x1 - x0) * ss, (y1 - y0) * ss), 0)
    draw = ImageDraw.Draw(trail)
    uv = uv - np.array([x0 * ss, y0 * ss])
    for run in runs(inside):
        if len(run) >= 2:
            draw.line(uv[run].ravel().tolist(), fill=255, width=2 * ss, joint="curve")
    fade = gray(_TRAIL_STRENGTH * scene.fade[y0:y1, x0:x1])
    panel.paste(clip.trail_color, box, ImageChops.multiply(trail.reduce(ss), fade))


def _figure(scene: Scene, panel: Image.Image, clip: Clip, view: dict[str, np.ndarray], f: int) -> None:
    """Bones and dots, far to near, drawn at the supersampled size on a blown-up copy
    of the figure's part of the panel. Nearest-neighbour up and box-filter down
    give back the untouched pixels exactly, so only the figure gets filtered."""
    ss = SUPERSAMPLE
    uv = view["uv"][f]
    depth = view["depth"][f]
    near = scene.camera.near
    ok = depth > near
    if not ok.any():
        return
    scale = scene.camera.distance / np.maximum(depth, near)
    reach = float(3.0 * ss * scale[ok].max()) + 2
    box = bounding_box(uv[ok], reach, panel.size, ss)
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
    size = (scene.camera.distance / np.maximum(all_depth, near)).tolist()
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
                fill = shade(_OBSERVED_COLOR, 0.72) if observed else clip.dot_color[p - n_bones]
                draw.ellipse([x - r, y - r, x + r, y + r], fill=fill)
    panel.paste(canvas.reduce(ss), (x0, y0))


def bounding_box(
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


def gray(values: np.ndarray) -> Image.Image:
    """``[H, W]`` weights in [0, 1] -> an "L" mask."""
    return Image.fromarray(np.round(255 * np.clip(values, 0.0, 1.0)).astype(np.uint8), "L")


def runs(mask: np.ndarray) -> Iterator[np.ndarray]:
    """Index arrays of the maximal runs of True in a 1-D boolean mask."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    yield from np.split(idx, breaks)


def gradient(size: tuple[int, int], top: RGB, bottom: RGB) -> Image.Image:
    w, h = size
    t = np.linspace(0.0, 1.0, h)[:, None]
    rows = np.asarray(top, dtype=np.float64) * (1 - t) + np.asarray(bottom, dtype=np.float64) * t
    arr = np.broadcast_to(np.round(rows).astype(np.uint8)[:, None, :], (h, w, 3))
    return Image.fromarray(np.ascontiguousarray(arr), "RGB")
