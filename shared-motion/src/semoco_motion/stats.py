"""Per-channel normalisation statistics for UMR records.

Streaming (Chan et al.'s parallel variance update in float64, so that shards
can be reduced in any order), saved as JSON (no pickle). Contact channels keep
their 0/1 meaning: mean 0, std 1, so that normalisation leaves them alone.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.errors import MotionInputError

#: Channels whose spread is below this are treated as constant (std 1), so
#: that they normalise to 0 instead of amplifying float noise.
CONSTANT_STD = 1e-6
#: Floor for the remaining channels: keeps near-constant channels (rarely
#: moving fingers) from dominating a normalised loss.
MIN_STD = 1e-3


class RunningStats:
    """Streaming mean and variance of ``[..., D]`` batches."""

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.count = 0
        self.mean = np.zeros(dim, dtype=np.float64)
        self.m2 = np.zeros(dim, dtype=np.float64)

    def update(self, x: Tensor | np.ndarray) -> None:
        x = np.asarray(x.detach().cpu().numpy() if isinstance(x, Tensor) else x, dtype=np.float64)
        x = x.reshape(-1, self.dim)
        n = x.shape[0]
        if n == 0:
            return
        mean = x.mean(0)
        m2 = ((x - mean) ** 2).sum(0)
        total = self.count + n
        delta = mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self.m2 = self.m2 + m2 + delta**2 * (self.count * n / total)
        self.count = total

    def merge(self, other: RunningStats) -> None:
        if other.count == 0:
            return
        total = self.count + other.count
        delta = other.mean - self.mean
        self.mean = self.mean + delta * (other.count / total)
        self.m2 = self.m2 + other.m2 + delta**2 * (self.count * other.count / total)
        self.count = total

    def finalize(self, binary_channels: slice | None = None) -> NormStats:
        if self.count < 2:
            raise ValueError("normalisation statistics need at least two records")
        std = np.sqrt(self.m2 / (self.count - 1))
        std = np.where(std < CONSTANT_STD, 1.0, np.maximum(std, MIN_STD))
        mean = self.mean.copy()
        if binary_channels is not None:
            mean[binary_channels] = 0.0
            std[binary_channels] = 1.0
        return NormStats(mean.astype(np.float32), std.astype(np.float32), self.count)


@dataclass
class NormStats:
    """``mean [D]`` and ``std [D]`` (float32) over ``count`` records."""

    mean: np.ndarray
    std: np.ndarray
    count: int = 0

    def normalize(self, x: Tensor) -> Tensor:
        return (x - self._t(self.mean, x)) / self._t(self.std, x)

    def denormalize(self, x: Tensor) -> Tensor:
        return x * self._t(self.std, x) + self._t(self.mean, x)

    @staticmethod
    def _t(a: np.ndarray, like: Tensor) -> Tensor:
        return torch.as_tensor(a, dtype=like.dtype, device=like.device)

    def to_dict(self) -> dict:
        return {"format": "semoco-normstats/1", "count": int(self.count),
                "mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}  # fmt: skip

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> NormStats:
        try:
            mean = np.asarray(data["mean"], dtype=np.float32)
            std = np.asarray(data["std"], dtype=np.float32)
        except (KeyError, TypeError, ValueError) as e:
            raise MotionInputError(f"{source}: not a normalisation statistics file ({e})") from None
        if mean.shape != std.shape or mean.ndim != 1:
            raise MotionInputError(
                f"{source}: mean {mean.shape} and std {std.shape} must be equal 1-D shapes"
            )
        if not (np.isfinite(mean).all() and np.isfinite(std).all()) or (std <= 0).any():
            raise MotionInputError(f"{source}: statistics must be finite with positive std")
        return cls(mean, std, int(data.get("count", 0)))

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_dict()))

    def with_std_floor(self, channels: slice | np.ndarray, floor: float) -> NormStats:
        """These statistics with the spread of ``channels`` raised to at least ``floor``.

        Per-channel z-scores divide a channel the training data barely moves (a
        neck joint, a finger) by its tiny spread: a recording that moves it
        lands tens of spreads out at the encoder, and the decoder would have
        to emit as many to put it back. A floor in the channels'
        own units (6D rotation components lie in [-1, 1]) bounds that.
        """
        std = self.std.copy()
        std[channels] = np.maximum(std[channels], np.float32(floor))
        return NormStats(self.mean.copy(), std, self.count)

    @classmethod
    def load(cls, path: str | Path) -> NormStats:
        path = Path(path)
        data = read_json(path, missing=f"{path}: statistics file not found")
        return cls.from_dict(data, source=str(path))
