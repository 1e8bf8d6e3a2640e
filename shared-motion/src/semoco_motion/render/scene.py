"""The renderer's scene: everything that stays fixed across an animation's frames, and each frame's drawing.

Every panel uses the same camera (:mod:`~semoco_motion.render.camera`), so figure sizes compare.
The floor has grid lines every metre within a few metres of the camera target, fading out with
floor distance from the target; the root's floor path up to the current frame is drawn over it
(the trail fades the same way). Bones are lines from parent to child, thicker when nearer the
camera, drawn far to near together with dots at the joints. Drawing is done at twice the output
size and box-filtered down, which gives antialiased lines with pillow's aliased primitives.
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from semoco_motion.errors import MotionInputError
from semoco_motion.render.camera import Camera, smoothed_targets
from semoco_motion.render.clips import RGB, Clip
from semoco_motion.render.draw import SUPERSAMPLE, draw_panel, gradient, gray
from semoco_motion.render.text import line_height, load_font, text_width, wrap

__all__ = ["Scene"]

_REFERENCE_HEIGHT = 1.75
_GRID_STRENGTH = 0.7
_TRAIL_STEP = 0.02  # metres of root path between trail points
_MAX_CAPTION_LINES = 4

_BACKGROUND_TOP: RGB = (248, 249, 251)
_BACKGROUND_BOTTOM: RGB = (226, 229, 234)
_TEXT_COLOR: RGB = (30, 30, 36)
_CAPTION_COLOR: RGB = (88, 90, 100)
_DIVIDER_COLOR: RGB = (190, 193, 200)
_HEADER_BACKGROUND: RGB = (255, 255, 255)


class Scene:
    """Everything that stays fixed across frames, and the per-frame drawing."""

    def __init__(
        self, clips: list[Clip], fps: float | None, size: tuple[int, int], title: str | None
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

        ss = SUPERSAMPLE
        self.camera = Camera.make(self._reference_height(), (w * ss, h * ss))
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
        self.grid_fade = gray(_GRID_STRENGTH * fade_small[y0:y1, x0:x1])
        self.background = gradient((w, h), _BACKGROUND_TOP, _BACKGROUND_BOTTOM)
        self.views = [self._prepare(c) for c in clips]
        self._layout(title)

    def _reference_height(self) -> float:
        heights = [float(np.median(np.ptp(c.positions[:, :, 1], axis=1))) for c in self.clips]
        return max(_REFERENCE_HEIGHT, *heights)

    def _prepare(self, clip: Clip) -> dict[str, np.ndarray]:
        """Project the whole clip at once: image positions, depths, floor grid and trail."""
        cam = self.camera
        root_xz = clip.positions[:, 0, [0, 2]]
        targets = smoothed_targets(root_xz, clip.fps)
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
        self.title_font = load_font(16)
        self.label_font = load_font(13)
        self.caption_font = load_font(12)
        self.time_font = load_font(11)
        pad = 6
        title_lines = wrap(title, self.title_font, n * w - 2 * pad, 2) if title else []
        title_h = len(title_lines) * line_height(self.title_font) + (2 * pad if title_lines else 0)
        panel_text = []
        for c in self.clips:
            label = wrap(c.label, self.label_font, w - 2 * pad, 1) if c.label else []
            caption = wrap(c.caption, self.caption_font, w - 2 * pad, _MAX_CAPTION_LINES) if c.caption else []
            panel_text.append((label, caption))
        text_h = max(
            len(lab) * line_height(self.label_font) + len(cap) * line_height(self.caption_font)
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
            lw = text_width(self.title_font, line)
            draw.text(((n * w - lw) / 2, y), line, font=self.title_font, fill=_TEXT_COLOR)
            y += line_height(self.title_font)
        for i, (label, caption) in enumerate(panel_text):
            x0 = i * w + pad
            y = title_h + pad
            for line in label:
                draw.text((x0, y), line, font=self.label_font, fill=_TEXT_COLOR)
                y += line_height(self.label_font)
            for line in caption:
                draw.text((x0, y), line, font=self.caption_font, fill=_CAPTION_COLOR)
                y += line_height(self.caption_font)
        self.template = template

    # --- drawing ---

    def clip_frame(self, clip: Clip, k: int) -> int:
        """The clip's frame shown at timeline frame ``k`` (its last one once it has ended)."""
        return min(math.floor(k * clip.fps / self.fps + 1e-6), clip.num_frames - 1)

    def frame(self, k: int) -> Image.Image:
        """Timeline frame ``k`` -> RGB image of ``canvas_size``."""
        image = self.template.copy()
        w, h = self.panel
        draw = ImageDraw.Draw(image)
        for i, (clip, view) in enumerate(zip(self.clips, self.views, strict=True)):
            f = self.clip_frame(clip, k)
            panel = draw_panel(self, clip, view, f)
            image.paste(panel, (i * w, self.panel_top))
            stamp = f"{f / clip.fps:.2f} / {clip.num_frames / clip.fps:.2f} s"
            draw.text((i * w + 6, self.panel_top + h - 16), stamp, font=self.time_font, fill=_CAPTION_COLOR)
            if i:
                draw.line([(i * w, self.panel_top), (i * w, self.panel_top + h)], fill=_DIVIDER_COLOR)
        return image
