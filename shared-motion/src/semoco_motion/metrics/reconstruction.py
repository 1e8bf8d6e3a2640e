"""Reconstruction errors: MPJPE, median MPJPE and PA-MPJPE, in millimetres.

Protocol (paper, sup:evaluation "Reconstruction"; reference.md "Evaluation
protocols"): decoded output is converted to joint positions in metres and
*pelvis aligned* before MPJPE -- at every frame the root joint is subtracted
from every joint, in prediction and target alike. PA-MPJPE additionally fits
one similarity transform (rotation, uniform scale, translation) per
*sequence*. MPJPE-22 is taken over the SMPL-22 joints inside SOMA77
(:data:`semoco_motion.skeleton.SMPL22_IN_SOMA77`), MPJPE-77 over all 77.

Aggregation over a test set:

* MPJPE / PA-MPJPE: the frame-weighted mean -- the mean over every
  (frame, joint) pair of every clip, so a 300-frame clip weighs ten times a
  30-frame one. (Every frame has the same joints, so weighting frames and
  weighting (frame, joint) pairs agree.)
* Median: the median of the per-sequence MPJPE values (each clip's own
  frame mean), with the two middle values averaged for an even clip count.

Procrustes minimises the summed *squared* error, so PA-MPJPE (a mean of
unsquared distances) is usually, but not always, below MPJPE: a single large
outlier joint can be spread over the others.

The root joint stays in a joint subset that contains it (SMPL-22 does):
its pelvis-aligned error is zero and it counts in the mean, as in the usual
MPJPE-22 convention.

Clips may be given as a list of ``[N_i, J, 3]`` tensors or numpy arrays
(clips of different lengths), as one clip ``[N, J, 3]``, or as a batch
``[B, N, J, 3]`` of B clips.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics._inputs import ArrayLike, ClipsLike, as_points, joint_index, paired_clips
from semoco_motion.skeleton import SMPL22_IN_SOMA77

Joints = Sequence[int] | Tensor | None

__all__ = [
    "ProcrustesResult",
    "median_mpjpe_mm",
    "mpjpe_mm",
    "pa_mpjpe_mm",
    "per_sequence_mpjpe_mm",
    "per_sequence_pa_mpjpe_mm",
    "reconstruction_report",
    "similarity_procrustes",
]


class ProcrustesResult(NamedTuple):
    """``aligned = scale * source @ rotation.T + translation``; shapes ``[..., M, 3]``, ``[...]``,
    ``[..., 3, 3]``, ``[..., 3]``."""

    aligned: Tensor
    scale: Tensor
    rotation: Tensor
    translation: Tensor


def similarity_procrustes(source: ArrayLike, target: ArrayLike) -> ProcrustesResult:
    """Least-squares similarity transform of ``source`` onto ``target`` (Umeyama 1991).

    Args:
        source: ``[..., M, 3]`` points (metres), one point set per leading index.
        target: ``[..., M, 3]`` corresponding points.

    Returns:
        The aligned source and the fitted transform. The rotation is proper
        (det +1): when the SVD of the cross-covariance would give a
        reflection, the sign of the last singular direction is flipped, so a
        mirrored body is *not* explained away. A source whose points all
        coincide gets scale 0 (it is mapped to the target centroid).
    """
    x = as_points(source, "source")
    y = as_points(target, "target").to(x.device)
    if x.shape != y.shape:
        raise MotionInputError(f"source shape {tuple(x.shape)} differs from target shape {tuple(y.shape)}")
    if x.shape[-2] == 0:
        raise MotionInputError("similarity_procrustes needs at least one point")
    mu_x = x.mean(dim=-2, keepdim=True)
    mu_y = y.mean(dim=-2, keepdim=True)
    xc = x - mu_x
    yc = y - mu_y
    m = x.shape[-2]
    cov = yc.transpose(-1, -2) @ xc / m  # Sigma_xy of Umeyama: target rows, source columns
    u, d, vh = torch.linalg.svd(cov)
    sign = torch.sign(torch.linalg.det(u) * torch.linalg.det(vh))
    # det is +-1 for orthogonal factors; a numerically zero product still means "no reflection"
    sign = torch.where(sign == 0, torch.ones_like(sign), sign)
    s = torch.ones_like(d)
    s[..., -1] = sign
    rotation = u @ torch.diag_embed(s) @ vh
    var_x = (xc**2).sum(dim=(-2, -1)) / m
    trace = (d * s).sum(dim=-1)
    scale = torch.where(var_x > 0, trace / torch.where(var_x > 0, var_x, torch.ones_like(var_x)), 0.0)
    translation = mu_y[..., 0, :] - scale[..., None] * (rotation @ mu_x[..., 0, :, None])[..., 0]
    aligned = scale[..., None, None] * (x @ rotation.transpose(-1, -2)) + translation[..., None, :]
    return ProcrustesResult(aligned, scale, rotation, translation)


def _root_aligned(clip: Tensor, root_index: int | None) -> Tensor:
    if root_index is None:
        return clip
    if not -clip.shape[-2] <= root_index < clip.shape[-2]:
        raise MotionInputError(f"root_index {root_index} outside a {clip.shape[-2]}-joint skeleton")
    return clip - clip[..., root_index : root_index + 1, :]


def _aligned_subset(
    pred: Tensor, target: Tensor, root_index: int | None, joints: Joints
) -> tuple[Tensor, Tensor]:
    """Pelvis-aligned prediction and target, cut to the evaluated joints (after alignment)."""
    p = _root_aligned(pred, root_index)
    t = _root_aligned(target, root_index)
    idx = joint_index(joints, p.shape[-2])
    if idx is not None:
        idx = idx.to(p.device)
        p = p[..., idx, :]
        t = t[..., idx, :]
    return p, t


def _joint_errors_m(pred: Tensor, target: Tensor, root_index: int | None, joints: Joints) -> Tensor:
    """Per-(frame, joint) Euclidean errors ``[..., N, J']`` in metres after pelvis alignment."""
    p, t = _aligned_subset(pred, target, root_index, joints)
    return (p - t).norm(dim=-1)


def _pa_joint_errors_m(pred: Tensor, target: Tensor, root_index: int | None, joints: Joints) -> Tensor:
    """Per-(frame, joint) errors ``[N, J']`` of one clip after one similarity fit over the whole clip."""
    p, t = _aligned_subset(pred, target, root_index, joints)
    n, j, _ = p.shape
    # One transform for the clip: fit on all frames and evaluated joints as one point cloud.
    aligned = similarity_procrustes(p.reshape(n * j, 3), t.reshape(n * j, 3)).aligned.reshape(n, j, 3)
    return (aligned - t).norm(dim=-1)


def _clip_sums(
    pred: ClipsLike, target: ClipsLike, root_index: int | None, joints: Joints, procrustes: bool
) -> tuple[Tensor, Tensor]:
    """Per-clip error sums (metres) and (frame, joint) counts, both ``[num_clips]``."""
    sums, counts = [], []
    for p, t in paired_clips(pred, target):
        err = (_pa_joint_errors_m if procrustes else _joint_errors_m)(p, t, root_index, joints)
        sums.append(err.sum())
        counts.append(err.numel())
    return torch.stack(sums), torch.tensor(counts, dtype=torch.float64, device=sums[0].device)


def _median(values: Tensor) -> float:
    # torch.median returns the lower middle value; the protocol median averages the two middle values.
    return float(torch.quantile(values, 0.5))


def mpjpe_mm(pred: ClipsLike, target: ClipsLike, root_index: int | None = 0, joints: Joints = None) -> float:
    """Pelvis-aligned mean per-joint position error in millimetres.

    Args:
        pred, target: joint positions in metres, ``[..., N, J, 3]`` (any
            leading axes) or a list of clips ``[N_i, J, 3]``.
        root_index: the joint subtracted per frame (pelvis/Hips, joint 0 of
            SOMA77 and SMPL); ``None`` compares raw positions.
        joints: evaluated joint subset (e.g. ``SMPL22_IN_SOMA77``), applied
            after alignment; ``None`` for all joints.

    Returns:
        The frame-weighted mean over every frame of every clip (see module docstring).
    """
    sums, counts = _clip_sums(pred, target, root_index, joints, procrustes=False)
    return float(sums.sum() / counts.sum() * 1000.0)


def per_sequence_mpjpe_mm(
    pred: ClipsLike, target: ClipsLike, root_index: int | None = 0, joints: Joints = None
) -> Tensor:
    """Pelvis-aligned MPJPE of each clip, ``[num_clips]`` float64 millimetres (clip inputs as in the
    module docstring)."""
    sums, counts = _clip_sums(pred, target, root_index, joints, procrustes=False)
    return sums / counts * 1000.0


def median_mpjpe_mm(
    pred: ClipsLike, target: ClipsLike, root_index: int | None = 0, joints: Joints = None
) -> float:
    """Median over clips of the per-sequence MPJPE, millimetres (the paper's "Median" column)."""
    return _median(per_sequence_mpjpe_mm(pred, target, root_index, joints))


def per_sequence_pa_mpjpe_mm(
    pred: ClipsLike, target: ClipsLike, root_index: int | None = 0, joints: Joints = None
) -> Tensor:
    """PA-MPJPE of each clip, ``[num_clips]`` float64 millimetres.

    Each clip is pelvis aligned, then one similarity transform (rotation,
    scale, translation) is fitted over all its frames and evaluated joints
    by :func:`similarity_procrustes` and applied to the prediction; the error
    is the mean distance to the pelvis-aligned target.
    """
    sums, counts = _clip_sums(pred, target, root_index, joints, procrustes=True)
    return sums / counts * 1000.0


def pa_mpjpe_mm(
    pred: ClipsLike, target: ClipsLike, root_index: int | None = 0, joints: Joints = None
) -> float:
    """Per-sequence Procrustes-aligned MPJPE in millimetres, frame-weighted over clips.

    A ``[N, J, 3]`` tensor is one sequence and a ``[B, N, J, 3]`` tensor is B
    sequences: the alignment is per sequence, never per frame (see
    :func:`per_sequence_pa_mpjpe_mm`).
    """
    sums, counts = _clip_sums(pred, target, root_index, joints, procrustes=True)
    return float(sums.sum() / counts.sum() * 1000.0)


def reconstruction_report(
    pred_clips: ClipsLike, target_clips: ClipsLike, root_index: int = 0
) -> dict[str, float]:
    """All reconstruction numbers of the paper for SOMA77 clips.

    Args:
        pred_clips, target_clips: SOMA77 joint positions in metres, a list
            of ``[N_i, 77, 3]`` clips or a batch ``[B, N, 77, 3]``.

    Returns:
        ``mpjpe22_mm``, ``mpjpe77_mm`` (frame-weighted means),
        ``median_mpjpe22_mm``, ``median_mpjpe77_mm`` (medians of per-sequence
        values), ``pa_mpjpe22_mm``, ``pa_mpjpe77_mm`` (per-sequence similarity
        alignment, frame-weighted), ``root_error_mm`` (the root joint's
        unaligned position error, frame-weighted: the path the alignment
        removes), and the counts ``num_clips`` and ``num_frames``.
    """
    pairs = paired_clips(pred_clips, target_clips)
    for i, (p, _) in enumerate(pairs):
        if p.shape[-2] != 77:
            raise MotionInputError(f"clip {i} has {p.shape[-2]} joints; the report needs SOMA77 (77 joints)")
    preds = [p for p, _ in pairs]
    targets = [t for _, t in pairs]
    report: dict[str, float] = {}
    for tag, joints in (("22", SMPL22_IN_SOMA77), ("77", None)):
        sums, counts = _clip_sums(preds, targets, root_index, joints, procrustes=False)
        report[f"mpjpe{tag}_mm"] = float(sums.sum() / counts.sum() * 1000.0)
        report[f"median_mpjpe{tag}_mm"] = _median(sums / counts * 1000.0)
        pa_sums, pa_counts = _clip_sums(preds, targets, root_index, joints, procrustes=True)
        report[f"pa_mpjpe{tag}_mm"] = float(pa_sums.sum() / pa_counts.sum() * 1000.0)
    # the global path, which pelvis alignment removes: raw root (joint 0) position error
    sums, counts = _clip_sums(preds, targets, None, [root_index], procrustes=False)
    report["root_error_mm"] = float(sums.sum() / counts.sum() * 1000.0)
    report["num_clips"] = len(pairs)
    report["num_frames"] = sum(p.shape[0] for p in preds)
    return report
