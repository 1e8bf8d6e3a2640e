"""Ranking metrics for text-motion retrieval: R@k, MedR, chance levels, gallery protocol.

A query may have several correct gallery items (one motion with several
captions; several clips sharing an identical caption), so ranks are taken
against a boolean ``positives`` matrix: the rank of a query is 1 + the number
of wrong items that score strictly higher than its best correct item.
(Reference.md "Evaluation protocols": galleries of 32 = 1 true + 31 others,
mean and std over 30 repeats.)
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics.repeat import mean_std

DEFAULT_KS = (1, 2, 3, 5, 10)


def positive_ranks(scores: Tensor, positives: Tensor) -> Tensor:
    """1-based rank ``[Q]`` (long) of the best positive of each query in ``scores [Q, G]``."""
    if scores.shape != positives.shape or scores.ndim != 2:
        raise MotionInputError(f"scores {tuple(scores.shape)} and positives {tuple(positives.shape)} must be equal [Q, G]")
    if not positives.any(1).all():
        raise MotionInputError("every query needs at least one positive gallery item")
    best = scores.masked_fill(~positives, float("-inf")).max(1, keepdim=True).values
    return 1 + ((scores > best) & ~positives).sum(1)


def recall_at_k(ranks: Tensor, k: int) -> float:
    """Fraction of queries whose rank is at most ``k``."""
    return float((ranks <= k).double().mean())


def median_rank(ranks: Tensor) -> float:
    """Median rank (the mean of the two middle ranks for an even count)."""
    return float(ranks.double().median() if ranks.numel() % 2 else ranks.double().quantile(0.5))


def chance_recall_at_k(gallery_size: int, k: int, num_positives: Tensor | int = 1) -> float:
    """Expected R@k of a random ranking: ``1 - C(G - p, k) / C(G, k)``, averaged over queries."""
    p = torch.as_tensor(num_positives).reshape(-1).tolist()
    g = gallery_size
    vals = [1.0 if k >= g or g - pi < k else 1.0 - math.comb(g - pi, k) / math.comb(g, k) for pi in p]
    return sum(vals) / len(vals)


def chance_median_rank(gallery_size: int) -> float:
    """Median rank of a random ranking with one positive: ``(G + 1) / 2``."""
    return (gallery_size + 1) / 2


def _summary(ranks: Tensor, ks: tuple[int, ...]) -> dict[str, float]:
    out = {f"R@{k}": recall_at_k(ranks, k) for k in ks}
    out["MedR"] = median_rank(ranks)
    return out


def _chance(gallery_size: int, npos: Tensor, ks: tuple[int, ...]) -> dict[str, float]:
    out = {f"R@{k}": chance_recall_at_k(gallery_size, k, npos) for k in ks}
    out["MedR"] = chance_median_rank(gallery_size)
    return out


def pair_positives(text_clip: Tensor, text_group: Tensor, num_clips: int) -> Tensor:
    """``[Nt, Nc]`` bool: caption t is correct for clip c (its own clip, or c has an identical caption).

    Args:
        text_clip: clip index of each caption ``[Nt]``.
        text_group: id of each caption's normalised text ``[Nt]`` (equal texts, equal ids).
    """
    groups = int(text_group.max()) + 1
    clip_has = torch.zeros(num_clips, groups, dtype=torch.bool)
    clip_has[text_clip, text_group] = True
    own = torch.zeros(len(text_clip), num_clips, dtype=torch.bool)
    own[torch.arange(len(text_clip)), text_clip] = True
    return own | clip_has[:, text_group].T


def full_split_retrieval(
    text_emb: Tensor, motion_emb: Tensor, positives: Tensor, ks: tuple[int, ...] = DEFAULT_KS, chunk: int = 1024
) -> dict:
    """Text->motion over every caption against every clip, motion->text the other way round.

    ``text_emb [Nt, D]``, ``motion_emb [Nc, D]`` unit rows; ``positives [Nt, Nc]``.
    """
    t2m = torch.cat([positive_ranks(text_emb[i : i + chunk] @ motion_emb.T, positives[i : i + chunk])
                     for i in range(0, len(text_emb), chunk)])  # fmt: skip
    m2t = torch.cat([positive_ranks(motion_emb[i : i + chunk] @ text_emb.T, positives.T[i : i + chunk])
                     for i in range(0, len(motion_emb), chunk)])  # fmt: skip
    return {
        "num_texts": len(text_emb),
        "num_motions": len(motion_emb),
        "t2m": _summary(t2m, ks),
        "m2t": _summary(m2t, ks),
        "chance": {"t2m": _chance(len(motion_emb), positives.sum(1), ks),
                   "m2t": _chance(len(text_emb), positives.sum(0), ks)},  # fmt: skip
    }


def gallery_retrieval(
    text_emb: Tensor,
    motion_emb: Tensor,
    text_clip: Tensor,
    positives: Tensor,
    gallery_size: int = 32,
    repeats: int = 30,
    seed: int = 0,
    ks: tuple[int, ...] = DEFAULT_KS,
) -> dict:
    """Galleries of ``gallery_size`` distinct clips, one random caption each, ``repeats`` times.

    In each gallery every caption ranks the gallery's clips (t2m) and every
    clip ranks the gallery's captions (m2t); metrics are averaged over the
    gallery, then mean and population std over repeats are reported.
    """
    num_clips = len(motion_emb)
    if num_clips < gallery_size:
        raise MotionInputError(f"{num_clips} clips cannot fill a gallery of {gallery_size}")
    captions_of = [[] for _ in range(num_clips)]
    for t, c in enumerate(text_clip.tolist()):
        captions_of[c].append(t)
    if any(not c for c in captions_of):
        raise MotionInputError("every clip needs at least one caption")
    g = torch.Generator().manual_seed(seed)
    per: dict[str, dict[str, list[float]]] = {"t2m": {}, "m2t": {}}
    chance_pos = []
    for _ in range(repeats):
        clips = torch.randperm(num_clips, generator=g)[:gallery_size]
        texts = torch.tensor(
            [captions_of[c][int(torch.randint(len(captions_of[c]), (1,), generator=g))] for c in clips.tolist()]
        )
        pos = positives[texts][:, clips]
        scores = text_emb[texts] @ motion_emb[clips].T
        chance_pos.append(pos.sum(1))
        for name, ranks in (("t2m", positive_ranks(scores, pos)), ("m2t", positive_ranks(scores.T, pos.T))):
            for key, value in _summary(ranks, ks).items():
                per[name].setdefault(key, []).append(value)
    out: dict = {"gallery_size": gallery_size, "repeats": repeats, "seed": seed}
    for name, metrics in per.items():
        out[name] = {k: mean_std(v)._asdict() for k, v in metrics.items()}
    out["chance"] = _chance(gallery_size, torch.cat(chance_pos), ks)
    return out
