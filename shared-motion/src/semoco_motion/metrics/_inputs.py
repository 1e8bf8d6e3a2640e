"""Input conversion and validation shared by the metric modules.

Every metric computes in float64: the differences the metrics take (third
finite differences, per-frame speeds of a nearly still foot, covariance
products) lose digits in float32, and the inputs are small enough that the
cost does not matter. A ``list`` or ``tuple`` argument is always a list of
clips, never a nested-list tensor.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError

ArrayLike = Tensor | np.ndarray
ClipsLike = ArrayLike | Sequence[ArrayLike]


def as_float64(x: ArrayLike, name: str) -> Tensor:
    """``x`` as a float64 tensor on its own device (numpy arrays go to the CPU); finite values only."""
    if isinstance(x, Tensor):
        t = x.detach()
    else:
        try:
            t = torch.as_tensor(np.asarray(x, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise MotionInputError(f"{name}: not a numeric array ({e})") from None
    if t.is_complex() or t.dtype == torch.bool:
        raise MotionInputError(f"{name}: expected real numbers, got dtype {t.dtype}")
    t = t.to(torch.float64)
    if not torch.isfinite(t).all():
        raise MotionInputError(f"{name}: contains NaN or inf")
    return t


def is_clip_list(x: object) -> bool:
    return isinstance(x, list | tuple)


def as_points(x: ArrayLike, name: str, min_ndim: int = 2) -> Tensor:
    """A float64 tensor whose last axis is xyz (``[..., 3]``) with at least ``min_ndim`` axes."""
    t = as_float64(x, name)
    if t.ndim < min_ndim or t.shape[-1] != 3:
        raise MotionInputError(
            f"{name}: shape {tuple(t.shape)}; expected at least {min_ndim} axes with xyz last"
        )
    return t


def as_clips(x: ClipsLike, name: str) -> list[Tensor]:
    """Clips ``[N_i, J, 3]`` from a list of clips, one ``[N, J, 3]`` clip, or a batch ``[..., N, J, 3]``."""
    if is_clip_list(x):
        clips = [as_points(c, f"{name}[{i}]", min_ndim=3) for i, c in enumerate(x)]
        for i, c in enumerate(clips):
            if c.ndim != 3:
                raise MotionInputError(f"{name}[{i}]: shape {tuple(c.shape)}; a clip is [N, J, 3]")
    else:
        t = as_points(x, name, min_ndim=3)
        clips = list(t.reshape(-1, *t.shape[-3:]).unbind(0))
    if not clips:
        raise MotionInputError(f"{name}: no clips")
    for i, c in enumerate(clips):
        if c.shape[0] == 0 or c.shape[1] == 0:
            raise MotionInputError(f"{name}[{i}]: shape {tuple(c.shape)} has no frames or no joints")
    return clips


def paired_clips(pred: ClipsLike, target: ClipsLike) -> list[tuple[Tensor, Tensor]]:
    """Pairs of equally shaped clips; a clip-list and a tensor may be mixed."""
    p = as_clips(pred, "pred")
    t = as_clips(target, "target")
    if len(p) != len(t):
        raise MotionInputError(f"pred has {len(p)} clips, target has {len(t)}")
    for i, (a, b) in enumerate(zip(p, t, strict=True)):
        if a.shape != b.shape:
            raise MotionInputError(
                f"clip {i}: pred shape {tuple(a.shape)} differs from target shape {tuple(b.shape)}"
            )
    return [(a, b.to(a.device)) for a, b in zip(p, t, strict=True)]


def joint_index(
    joints: Sequence[int] | Tensor | None, num_joints: int, name: str = "joints"
) -> Tensor | None:
    """A validated long index of joints, or ``None`` for all joints."""
    if joints is None:
        return None
    idx = torch.as_tensor(joints, dtype=torch.long).reshape(-1)
    if idx.numel() == 0:
        raise MotionInputError(f"{name}: empty joint subset")
    if int(idx.min()) < 0 or int(idx.max()) >= num_joints:
        raise MotionInputError(
            f"{name}: indices {int(idx.min())}..{int(idx.max())} outside a {num_joints}-joint skeleton"
        )
    return idx


def check_fps(fps: float) -> float:
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise MotionInputError(f"fps must be a positive number, got {fps}")
    return fps


def as_embeddings(x: ArrayLike, name: str, min_rows: int = 1) -> Tensor:
    """Embeddings ``[N, D]`` as float64."""
    t = as_float64(x, name)
    if t.ndim != 2:
        raise MotionInputError(f"{name}: shape {tuple(t.shape)}; embeddings are [N, D]")
    if t.shape[0] < min_rows:
        raise MotionInputError(f"{name}: {t.shape[0]} rows; at least {min_rows} needed")
    return t


def paired_embeddings(a: ArrayLike, b: ArrayLike, names: tuple[str, str]) -> tuple[Tensor, Tensor]:
    """Row-paired embeddings of the same shape ``[N, D]`` on one device."""
    ta = as_embeddings(a, names[0])
    tb = as_embeddings(b, names[1]).to(ta.device)
    if ta.shape != tb.shape:
        raise MotionInputError(
            f"{names[0]} shape {tuple(ta.shape)} differs from {names[1]} shape {tuple(tb.shape)}; "
            "row i of one is paired with row i of the other"
        )
    return ta, tb
