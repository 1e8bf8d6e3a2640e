"""Scoring motions with their captions against real clips in a frozen evaluator's space.

The per-block scoring of the text-to-motion report (:mod:`semoco_generator.eval.text_to_motion`),
for any set of motions: each repeat draws the block's clips as label-aware galleries
(:func:`semoco_motion.metrics.plan_gallery_draw`; the paper's 256 clips per repeat, 8 galleries
of 32 distinct labels, 30 repeats, sample standard deviation) and computes, on those clips,
FID against the real motions, R@1/2/3/5 and MedR (text -> motion), MM-Dist, Align, Diversity,
FootSkate and Jerk for every row. :func:`motion_stats` embeds world-space joints exactly as
``semoco-motion retrieval evaluate`` does.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from semoco_generator.eval.text_to_motion_report import DIVERSITY_PAIRS, METRICS
from semoco_motion.metrics import (
    GalleryDraw,
    align,
    diversity,
    draw_galleries,
    fid,
    foot_skate_stats,
    gallery_ranks,
    jerk_m_s3,
    mean_std,
    median_rank,
    mm_dist,
    recall_at_k,
)
from semoco_motion.retrieval import RetrievalModel
from semoco_motion.retrieval.features import (
    FEATURE_FPS,
    evaluator_joints,
    motion_features,
    resample_positions,
)

RECALL_KS = (1, 2, 3, 5)


@dataclass
class MotionStats:
    """What the metrics need of one motion: its evaluator embedding and its physics sums."""

    embedding: Tensor  # [D], unit norm
    skate_sum: float  # sum of horizontal foot speeds at contacts (m/s)
    contacts: int
    jerk_sum: float  # sum of jerk magnitudes (m/s^3)
    jerk_terms: int


def _evaluator_features(joints: Tensor, fps: float, max_frames: int) -> Tensor:
    """186-D features of the clip's first ``max_frames`` at 30 fps (exactly what retrieval evaluate embeds)."""
    j30 = resample_positions(evaluator_joints(joints).float(), fps, FEATURE_FPS)
    return motion_features(j30[:max_frames])


def motion_stats(evaluator: RetrievalModel, clips: Sequence[Tensor], fps: float) -> list[MotionStats]:
    """Embeddings and physics sums of world-space joint clips ``[N_i, 77, 3]`` (metres, ``fps``)."""
    feats = [_evaluator_features(j, fps, evaluator.config.max_frames) for j in clips]
    emb = evaluator.embed_features(feats).cpu()
    out = []
    for j, e in zip(clips, emb, strict=True):
        skate = foot_skate_stats(j, fps)
        terms = (j.shape[0] - 3) * j.shape[1]
        out.append(MotionStats(e, skate.foot_skate_m_s * skate.num_contacts, skate.num_contacts,
                               jerk_m_s3(j, fps) * terms, terms))  # fmt: skip
    return out


# --- metrics of one draw -------------------------------------------------------------------


def _physics(stats: Sequence[MotionStats]) -> dict[str, float]:
    contacts = sum(s.contacts for s in stats)
    terms = sum(s.jerk_terms for s in stats)
    return {
        "FootSkate_m_s": sum(s.skate_sum for s in stats) / contacts if contacts else 0.0,
        "Jerk_m_s3": sum(s.jerk_sum for s in stats) / terms if terms else float("nan"),
    }


def draw_metrics(
    real: Sequence[MotionStats],
    row: Sequence[MotionStats],
    text: Tensor | None,
    gallery_size: int | None,
    seed: int,
    is_real: bool,
) -> dict[str, float | None]:
    """Every metric of one row on one repeat's drawn clips.

    ``row`` are the row's motions of the drawn clips in gallery order (consecutive runs of
    ``gallery_size``), ``real`` the real motions of the same clips, ``text [N, D]`` their drawn
    captions' embeddings (None: no text metrics).
    """
    emb = torch.stack([s.embedding for s in row])
    out: dict[str, float | None] = dict.fromkeys(METRICS)
    if emb.shape[0] >= 2:
        out["FID"] = None if is_real else fid(torch.stack([s.embedding for s in real]), emb)
        out["Diversity"] = diversity(emb, DIVERSITY_PAIRS, seed=seed)
    if text is not None and gallery_size:
        ranks = gallery_ranks(text, emb, gallery_size, "t2m")
        for k, v in recall_at_k(ranks, RECALL_KS).items():
            out[f"R@{k}"] = v
        out["MedR"] = median_rank(ranks)
        out["MM-Dist"] = mm_dist(text, emb)
        out["Align"] = align(text, emb)
    out.update(_physics(row))
    return out


def _summarise(values: list[dict[str, float | None]]) -> dict[str, dict[str, float] | None]:
    out: dict[str, dict[str, float] | None] = {}
    for m in METRICS:
        vals = [v[m] for v in values if v[m] is not None and not math.isnan(v[m])]
        out[m] = mean_std(vals)._asdict() if vals else None
    return out


def _block_generator(seed: int, name: str) -> torch.Generator:
    # each block draws its own galleries, reproducibly, whatever other blocks the report holds
    return torch.Generator().manual_seed(zlib.crc32(f"{seed}:{name}".encode()))


def score_block(
    labels: Sequence[str],
    rows: Mapping[str, Callable[[int, int], MotionStats]],
    text_of: Callable[[int, int], Tensor] | None,
    draw: GalleryDraw | None,
    repeats: int,
    seed: int,
    name: str = "block",
    reference: str = "real",
) -> dict[str, dict[str, dict[str, float] | None]]:
    """Score motions with their captions against real clips, in the evaluator's space.

    The block holds N clips, ``labels[p]`` the gallery label of clip ``p`` (its key when
    unlabelled). ``rows[row](p, r)`` gives the stats of clip ``p``'s motion of that row in
    repeat ``r`` (``rows[reference]`` the real motion, FID's reference); ``text_of(p, r)``
    the evaluator embedding of the caption drawn for clip ``p`` in repeat ``r`` (None: no
    text metrics). Each repeat draws the clips of ``draw`` (:func:`plan_gallery_draw`; None:
    every clip, no galleries) and scores every row on them.

    Returns:
        ``{row: {metric: {"mean", "std", "n"} | None}}`` (sample std over the repeats).
    """
    gen = _block_generator(seed, name)
    values: dict[str, list[dict[str, float | None]]] = {row: [] for row in rows}
    for r in range(repeats):
        drawn = draw_galleries(labels, draw, gen).reshape(-1).tolist() if draw else list(range(len(labels)))
        text = torch.stack([text_of(p, r) for p in drawn]) if text_of is not None and draw else None
        real = [rows[reference](p, r) for p in drawn]
        for row, stats in rows.items():
            values[row].append(draw_metrics(real, [stats(p, r) for p in drawn], text,
                                            draw.gallery_size if draw else None, seed + r, row == reference))  # fmt: skip
    return {row: _summarise(v) for row, v in values.items()}
