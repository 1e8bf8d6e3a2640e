"""The renderer's camera: a perspective camera that keeps its direction and distance and follows the root.

It looks from in front of and to the right of a figure that faces +Z (azimuth 30 degrees from +Z
towards -X), 15 degrees above the horizontal. Its target is the root's floor position (x, z)
averaged over a centred one-second window (:func:`smoothed_targets`), at a fixed height, so steps
and sway do not shake the view while walks and runs stay centred. Distance and focal length come
from one reference figure height shared by every panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Camera", "smoothed_targets"]

_AZIMUTH = math.radians(30.0)
_ELEVATION = math.radians(15.0)
_DISTANCE_PER_HEIGHT = 2.6  # camera distance in reference heights
_VIEW_SPAN_PER_HEIGHT = 1.4  # vertical view span at the target, in reference heights
_TARGET_HEIGHT_PER_HEIGHT = 0.48
_GRID_RADIUS = 4.0  # metres; reduced when the camera is closer than this allows


@dataclass(frozen=True)
class Camera:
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
    def make(cls, height: float, panel: tuple[int, int]) -> Camera:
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


def smoothed_targets(root_xz: np.ndarray, fps: float) -> np.ndarray:
    """``[N, 2]`` root floor path -> ``[N, 2]`` its moving average over a centred 1 s window."""
    n = len(root_xz)
    half = max(0, round(fps / 2.0))
    if half == 0 or n == 1:
        return root_xz.copy()
    padded = np.concatenate([np.repeat(root_xz[:1], half, 0), root_xz, np.repeat(root_xz[-1:], half, 0)])
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(padded, axis=0)])
    window = 2 * half + 1
    return (csum[window:] - csum[:-window]) / window
