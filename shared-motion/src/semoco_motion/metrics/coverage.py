"""Pose coverage: how far each frame's body pose lies from the nearest pose of a reference set.

A codec trained on a small corpus reconstructs a recording about as well as
the recording's poses are covered by its training poses. The distance of a
frame is the MPJPE-22 between its body pose and the nearest reference pose,
both pelvis-centred and turned to face +Z (per frame, by
:func:`~semoco_motion.canonical.facing_yaw`), so that neither where the body
is nor where it faces counts: the codec is trained on every heading.

    d(q) = min_r  1/22 sum_j || p_j(q) - p_j(r) ||,

with ``p_j`` the 22 body joints of the canonical pose (the search:
:func:`nearest_pose_distance_mm`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from semoco_motion.canonical import facing_yaw
from semoco_motion.rotations import yaw_matrix
from semoco_motion.skeleton import Skeleton, joint_role


def canonical_body_poses(joints: np.ndarray | Tensor, skeleton: Skeleton) -> Tensor:
    """World joint positions ``[N, J, 3]`` -> body poses ``[N, 22, 3]`` float32, pelvis at the
    origin and each frame turned about +y to face +Z."""
    p = torch.as_tensor(np.asarray(joints) if not isinstance(joints, Tensor) else joints).float()
    if p.ndim != 3 or p.shape[1:] != (skeleton.num_joints, 3):
        raise ValueError(f"joints of shape {tuple(p.shape)}; expected [N, {skeleton.num_joints}, 3]")
    yaw = facing_yaw(p, joint_role(skeleton, "facing"))  # [N]
    body = p[:, list(joint_role(skeleton, "body"))] - p[:, :1]
    # undo each frame's heading: R_y(-yaw) maps its facing direction onto +Z
    return body @ yaw_matrix(-yaw).float().transpose(-1, -2)


@torch.no_grad()
def nearest_pose_distance_mm(
    query: Tensor, reference: Tensor, candidates: int = 4096, chunk: int = 32
) -> Tensor:
    """Distance (mm) of every query pose to its nearest reference pose (module docstring).

    The search is two-stage: the ``candidates`` reference poses nearest by the
    Euclidean distance of the stacked coordinates (one matrix product per chunk,
    ``torch.cdist``), then the mean per-joint distance to each of them. The
    per-joint mean and the stacked distance order poses almost alike (one lies
    between 1/K and 1/sqrt(K) of the other), but not exactly: 4,096 candidates came within
    0.22 mm of the exhaustive minimum on the embedded corpus's held-out windows, in a
    fourteenth of its time.

    Args:
        query: ``[N, K, 3]`` poses (:func:`canonical_body_poses`).
        reference: ``[M, K, 3]`` poses, ``M >= 1``.
        candidates: reference poses measured per query (all of them when ``M`` is smaller).
        chunk: query poses searched at once (memory ``chunk x M`` floats).

    Returns:
        ``[N]`` float64 millimetres: the smallest mean per-joint distance.
    """
    if query.ndim != 3 or reference.ndim != 3 or query.shape[1:] != reference.shape[1:]:
        raise ValueError(
            f"query {tuple(query.shape)} and reference {tuple(reference.shape)}: expected [N, K, 3]"
        )
    if reference.shape[0] == 0:
        raise ValueError("no reference poses")
    ref = reference.float()
    flat = ref.flatten(1)
    k = min(candidates, ref.shape[0])
    out = []
    for q in query.float().split(chunk):
        nearest = torch.cdist(q.flatten(1), flat).topk(k, dim=1, largest=False).indices  # [c, k]
        out.append((q[:, None] - ref[nearest]).norm(dim=-1).mean(-1).min(1).values)
    return torch.cat(out).double() * 1000.0 if out else torch.zeros(0, dtype=torch.float64)


def coverage_summary(distances_mm: np.ndarray | Tensor) -> dict[str, float]:
    """Mean, median and 90th percentile (mm) of per-frame nearest-pose distances, and the frame count."""
    d = np.asarray(distances_mm, dtype=np.float64)
    if d.size == 0:
        raise ValueError("no distances")
    return {"mean_mm": float(d.mean()), "median_mm": float(np.median(d)), "p90_mm": float(np.quantile(d, 0.9)),
            "num_frames": int(d.size)}  # fmt: skip


__all__ = ["canonical_body_poses", "coverage_summary", "nearest_pose_distance_mm"]
