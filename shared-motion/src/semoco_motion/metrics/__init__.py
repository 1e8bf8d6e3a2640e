"""Every evaluation number of the paper (sup:evaluation), with units in the names.

* :mod:`.reconstruction` -- MPJPE-22/-77, median and PA-MPJPE (mm).
* :mod:`.physics` -- FootSkate (m/s) and Jerk (m/s^3).
* :mod:`.prediction` -- ADE, FDE, minADE_K, minFDE_K (m).
* :mod:`.retrieval` -- FID, R@k, MedR, MM-Dist, Align, Diversity (embedding space).
* :mod:`.repeat` -- mean and std over repeated random subsets.
* :mod:`.coverage` -- distance of each pose to the nearest training pose (mm).

Inputs are torch tensors or numpy arrays; computation is in float64 (the nearest-pose
search of :mod:`.coverage` in float32, its result float64).
"""

from semoco_motion.metrics.coverage import canonical_body_poses, coverage_summary, nearest_pose_distance_mm
from semoco_motion.metrics.physics import FootSkateStats, foot_skate_m_s, foot_skate_stats, jerk_m_s3
from semoco_motion.metrics.prediction import ade_m, best_of_k_ade_m, best_of_k_fde_m, fde_m
from semoco_motion.metrics.reconstruction import (
    ProcrustesResult,
    median_mpjpe_mm,
    mpjpe_mm,
    pa_mpjpe_mm,
    per_sequence_mpjpe_mm,
    per_sequence_pa_mpjpe_mm,
    reconstruction_report,
    similarity_procrustes,
)
from semoco_motion.metrics.repeat import MeanStd, mean_std, repeat_metric, repeat_metrics
from semoco_motion.metrics.retrieval import (
    DEFAULT_KS,
    GalleryDraw,
    align,
    chance_median_rank,
    chance_recall_at_k,
    diversity,
    draw_galleries,
    fid,
    frechet_distance,
    gallery_ranks,
    gallery_retrieval,
    median_rank,
    mm_dist,
    plan_gallery_draw,
    recall_at_k,
    retrieval_ranks,
)

__all__ = [
    "DEFAULT_KS",
    "FootSkateStats",
    "GalleryDraw",
    "MeanStd",
    "ProcrustesResult",
    "ade_m",
    "align",
    "best_of_k_ade_m",
    "best_of_k_fde_m",
    "canonical_body_poses",
    "chance_median_rank",
    "chance_recall_at_k",
    "coverage_summary",
    "diversity",
    "draw_galleries",
    "fde_m",
    "fid",
    "foot_skate_m_s",
    "foot_skate_stats",
    "frechet_distance",
    "gallery_ranks",
    "gallery_retrieval",
    "jerk_m_s3",
    "mean_std",
    "median_mpjpe_mm",
    "median_rank",
    "mm_dist",
    "mpjpe_mm",
    "nearest_pose_distance_mm",
    "pa_mpjpe_mm",
    "per_sequence_mpjpe_mm",
    "per_sequence_pa_mpjpe_mm",
    "plan_gallery_draw",
    "recall_at_k",
    "reconstruction_report",
    "repeat_metric",
    "repeat_metrics",
    "retrieval_ranks",
    "similarity_procrustes",
]
