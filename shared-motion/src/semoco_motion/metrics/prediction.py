"""Motion prediction errors: ADE, FDE and their best-of-K forms, in metres.

Protocol (paper, "Motion prediction" in sup:evaluation and the prediction
experiment): observe the first 0.5 s, predict the following 2 s, and measure
over the *predicted segment only* -- callers pass the predicted frames and
the matching ground-truth frames, not the observed prefix. Positions are
compared as given (in each method's native frame; no root alignment).

* ADE: mean over predicted frames and joints of the per-joint Euclidean distance.
* FDE: the same at the last predicted frame only.
* minADE_K / minFDE_K: for every clip, the lowest ADE (FDE) among K
  independent samples from the same observed prefix. As is standard
  (DLow, MoJo, and the paper's minADE_50 / minFDE_50), the minimum is taken
  independently for ADE and for FDE, so the two may come from different
  samples.

Over a test set every metric is the mean over clips of the per-clip value.
For a batch tensor all clips have the same length and this equals the mean
over all frames; a list of clips of different lengths weighs clips equally.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics._inputs import ClipsLike, as_points, is_clip_list

__all__ = ["ade_m", "best_of_k_ade_m", "best_of_k_fde_m", "fde_m"]


def _ade(pred: Tensor, target: Tensor) -> Tensor:
    return (pred - target).norm(dim=-1).mean(dim=(-2, -1))


def _fde(pred: Tensor, target: Tensor) -> Tensor:
    return (pred[..., -1, :, :] - target[..., -1, :, :]).norm(dim=-1).mean(dim=-1)


def _pairs(pred: ClipsLike, target: ClipsLike, sample_axis: bool) -> list[tuple[Tensor, Tensor]]:
    """(pred, target) tensor pairs: one pair for tensors, one per clip for lists.

    With ``sample_axis`` the prediction carries a K axis before ``[T, J, 3]``.
    """
    if is_clip_list(pred) != is_clip_list(target):
        raise MotionInputError("pred and target must both be tensors or both be lists of clips")
    if is_clip_list(pred):
        if len(pred) != len(target):
            raise MotionInputError(f"pred has {len(pred)} clips, target has {len(target)}")
        if not pred:
            raise MotionInputError("pred: no clips")
        pairs = list(zip(pred, target, strict=True))
    else:
        pairs = [(pred, target)]
    out = []
    for i, (p, t) in enumerate(pairs):
        p = as_points(p, f"pred[{i}]", min_ndim=4 if sample_axis else 3)
        t = as_points(t, f"target[{i}]", min_ndim=3).to(p.device)
        expected = (*p.shape[:-4], *p.shape[-3:]) if sample_axis else p.shape
        if tuple(t.shape) != tuple(expected):
            layout = "[..., K, T, J, 3] against [..., T, J, 3]" if sample_axis else "equal shapes"
            raise MotionInputError(
                f"clip {i}: pred shape {tuple(p.shape)} and target shape {tuple(t.shape)} "
                f"do not match ({layout})"
            )
        if t.shape[-3] == 0 or t.shape[-2] == 0:
            raise MotionInputError(f"clip {i}: no predicted frames or no joints")
        if sample_axis and p.shape[-4] == 0:
            raise MotionInputError(f"clip {i}: no samples (K = 0)")
        out.append((p, t))
    return out


def _mean_over_clips(
    pred: ClipsLike, target: ClipsLike, per_clip: Callable[[Tensor, Tensor], Tensor], best_of_k: bool
) -> float:
    values = []
    for p, t in _pairs(pred, target, sample_axis=best_of_k):
        if best_of_k:
            values.append(per_clip(p, t.unsqueeze(-4)).amin(dim=-1).reshape(-1))
        else:
            values.append(per_clip(p, t).reshape(-1))
    return float(torch.cat(values).mean())


def ade_m(pred: ClipsLike, target: ClipsLike) -> float:
    """Average displacement error in metres.

    Args:
        pred, target: predicted-segment joint positions in metres,
            ``[..., T, J, 3]`` (leading axes are clips) or lists of
            ``[T_i, J, 3]`` clips.
    """
    return _mean_over_clips(pred, target, _ade, best_of_k=False)


def fde_m(pred: ClipsLike, target: ClipsLike) -> float:
    """Final displacement error in metres: mean joint distance at the last predicted frame
    (shapes as in :func:`ade_m`)."""
    return _mean_over_clips(pred, target, _fde, best_of_k=False)


def best_of_k_ade_m(preds: ClipsLike, target: ClipsLike) -> float:
    """minADE_K in metres: per clip the lowest ADE over the K samples, averaged over clips.

    Args:
        preds: K samples per clip, ``[..., K, T, J, 3]`` or a list of ``[K, T_i, J, 3]``.
        target: ground truth, ``[..., T, J, 3]`` or a list of ``[T_i, J, 3]``.
    """
    return _mean_over_clips(preds, target, _ade, best_of_k=True)


def best_of_k_fde_m(preds: ClipsLike, target: ClipsLike) -> float:
    """minFDE_K in metres: per clip the lowest FDE over the K samples, chosen independently of
    the sample that minimises ADE (shapes as in :func:`best_of_k_ade_m`)."""
    return _mean_over_clips(preds, target, _fde, best_of_k=True)
