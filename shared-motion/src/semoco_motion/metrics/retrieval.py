"""Embedding-space metrics: FID, retrieval R@k / MedR, MM-Dist, Align, Diversity.

All functions take embeddings from a frozen evaluator (TMR-SOMA or the
HumanML3D evaluator, HML-263; paper sup:evaluation "Evaluator spaces") as
``[N, D]`` tensors or arrays; row ``i`` of the text embeddings is paired with
row ``i`` of the motion embeddings. Several captions of one motion stay
separate pairs (reference.md), so a motion embedding may appear in several
rows.

Retrieval (paper, "Evaluation Metrics"): R@k is the fraction of queries whose
paired item is among the top k candidates, MedR the median rank of the paired
item. Galleries hold 32 candidates (1 true + 31 others). The HumanML3D
R-precision with batches of 32 is exactly this protocol: shuffling the test
set into batches of 32 and ranking each text against the 32 motions of its
batch gives every query a gallery of its own motion plus 31 others, and
R-precision top-k is R@k. Only the similarity differs: TMR ranks by cosine,
the official HumanML3D evaluator by Euclidean distance, so pass
``similarity="euclidean"`` for HML-263 numbers.

Ties: a candidate outranks the true item only when it scores strictly
higher. Two captions of one motion give bit-identical motion rows, and
neither caption should lose rank to its own motion's duplicate.

Label-aware galleries. Many clips of a labelled source share a label (the
takes of one content and style), so in a random gallery a "wrong" retrieval
may be a clip of the query's own label. A gallery therefore never holds two
clips of one label (:func:`plan_gallery_draw`, :func:`draw_galleries`); a clip
without a label is its own label. The paper's repeat of 256 clips is 8
galleries of 32 distinct labels; a block that cannot fill them (fewer than
256 clips, fewer distinct labels than the gallery size, or too few clips of
distinct labels to fill 8 galleries) falls back to one whole-block gallery
of all its distinct labels, one clip of each drawn per repeat (a content
block's gallery is then its styles). Ranks over a whole set (``full``) are
among distinct labels: clips of the query's label never outrank its pair.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics._inputs import ArrayLike, as_embeddings, as_float64, paired_embeddings
from semoco_motion.metrics.repeat import MeanStd, mean_std

Similarity = Literal["cosine", "euclidean"]
Direction = Literal["t2m", "m2t"]
DEFAULT_KS: tuple[int, ...] = (1, 2, 3, 5, 10)

#: The paper's TMR-SOMA protocol (sup:evaluation "TMR-SOMA repeats"): 256 clips per repeat,
#: galleries of 32, 30 repeats.
PAPER_CLIPS_PER_REPEAT = 256
PAPER_GALLERY_SIZE = 32
PAPER_REPEATS = 30

__all__ = [
    "DEFAULT_KS",
    "PAPER_CLIPS_PER_REPEAT",
    "PAPER_GALLERY_SIZE",
    "PAPER_REPEATS",
    "GalleryDraw",
    "align",
    "chance_median_rank",
    "chance_recall_at_k",
    "diversity",
    "draw_galleries",
    "fid",
    "frechet_distance",
    "gallery_ranks",
    "gallery_retrieval",
    "median_rank",
    "mm_dist",
    "plan_gallery_draw",
    "recall_at_k",
    "retrieval_ranks",
]


# --- FID ---------------------------------------------------------------------------


def _psd_sqrt(matrix: Tensor) -> Tensor:
    # Covariances are PSD; eigh on the symmetrised matrix with clamped eigenvalues stays real,
    # where a general sqrtm of a nearly singular product can return complex noise.
    w, v = torch.linalg.eigh((matrix + matrix.T) / 2)
    return (v * w.clamp_min(0).sqrt()) @ v.T


def frechet_distance(mu1: ArrayLike, cov1: ArrayLike, mu2: ArrayLike, cov2: ArrayLike) -> float:
    """Fréchet distance of two Gaussians ``N(mu1, cov1)`` and ``N(mu2, cov2)``.

    ``||mu1 - mu2||^2 + tr(cov1 + cov2 - 2 (cov1 cov2)^{1/2})``, with
    ``tr (cov1 cov2)^{1/2}`` computed as ``tr (S cov2 S)^{1/2}``, ``S = cov1^{1/2}``:
    ``S cov2 S`` is symmetric PSD and similar to ``cov1 cov2``, so its
    eigenvalues are those of the product, and both square roots come from
    symmetric eigendecompositions in float64.

    Args:
        mu1, mu2: means ``[D]``; cov1, cov2: covariances ``[D, D]``.
    """
    m1, m2 = as_float64(mu1, "mu1"), as_float64(mu2, "mu2")
    c1, c2 = as_float64(cov1, "cov1"), as_float64(cov2, "cov2")
    d = m1.shape[0] if m1.ndim == 1 else -1
    if d < 0 or m2.shape != (d,) or c1.shape != (d, d) or c2.shape != (d, d):
        raise MotionInputError(
            f"frechet_distance: shapes mu1 {tuple(m1.shape)}, cov1 {tuple(c1.shape)}, "
            f"mu2 {tuple(m2.shape)}, cov2 {tuple(c2.shape)}; expected [D], [D, D], [D], [D, D]"
        )
    m2, c1, c2 = m2.to(m1.device), c1.to(m1.device), c2.to(m1.device)
    s = _psd_sqrt(c1)
    product = s @ c2 @ s
    trace_sqrt = torch.linalg.eigvalsh((product + product.T) / 2).clamp_min(0).sqrt().sum()
    value = (m1 - m2).square().sum() + torch.trace(c1) + torch.trace(c2) - 2 * trace_sqrt
    # The exact value is >= 0; only rounding can push it below.
    return max(float(value), 0.0)


def fid(real: ArrayLike, gen: ArrayLike) -> float:
    """Fréchet Inception-style distance between two embedding sets (evaluator units squared).

    Means and unbiased covariances (``ddof = 1``, as in the standard FID) of
    ``real [N, D]`` and ``gen [M, D]``, N, M >= 2, then :func:`frechet_distance`.
    """
    r = as_embeddings(real, "real", min_rows=2)
    g = as_embeddings(gen, "gen", min_rows=2).to(r.device)
    if r.shape[1] != g.shape[1]:
        raise MotionInputError(f"real has dimension {r.shape[1]}, gen has {g.shape[1]}")
    return frechet_distance(r.mean(0), torch.cov(r.T), g.mean(0), torch.cov(g.T))


# --- retrieval ---------------------------------------------------------------------


def _query_gallery(text: Tensor, motion: Tensor, direction: Direction) -> tuple[Tensor, Tensor]:
    if direction == "t2m":
        return text, motion
    if direction == "m2t":
        return motion, text
    raise MotionInputError(f"direction must be 't2m' or 'm2t', got {direction!r}")


def _prepared(x: Tensor, similarity: Similarity) -> Tensor:
    if similarity == "cosine":
        return F.normalize(x, dim=-1)
    if similarity == "euclidean":
        return x
    raise MotionInputError(f"similarity must be 'cosine' or 'euclidean', got {similarity!r}")


def _item_ids(groups: ArrayLike | None, n: int) -> Tensor | None:
    """Dense ids ``[N]`` (0 .. U-1) of the item each row belongs to, or None (every row its own item)."""
    if groups is None:
        return None
    g = torch.as_tensor(groups).reshape(-1)
    if g.numel() != n:
        raise MotionInputError(f"groups has {g.numel()} entries for {n} pairs")
    return torch.unique(g, return_inverse=True)[1]


def _count_better(scores: Tensor, true: Tensor, query_ids: Tensor | None, cand_ids: Tensor | None) -> Tensor:
    """How many distinct other items outscore the true one: ``[..., Q, C] -> [..., Q]``.

    Without ids every candidate row is an item. With ids (several captions of
    one motion are rows of one item), a candidate of the query's own item never
    counts, and an item counts once however many of its rows score higher.
    """
    better = scores > true[..., None]
    if query_ids is None:
        return better.sum(dim=-1)
    better &= cand_ids[..., None, :] != query_ids[..., :, None]
    num_items = int(cand_ids.max()) + 1
    per_item = torch.zeros(*better.shape[:-1], num_items, dtype=torch.bool, device=better.device)
    index = cand_ids[..., None, :].expand_as(better)
    per_item = per_item.scatter_reduce(-1, index, better, reduce="amax")
    return per_item.sum(dim=-1)


def _scores(query: Tensor, gallery: Tensor, similarity: Similarity) -> Tensor:
    """Higher-is-better scores ``[..., Q, G]`` of prepared queries ``[..., Q, D]`` against ``[..., G, D]``."""
    if similarity == "cosine":
        return query @ gallery.transpose(-1, -2)
    # The direct (non-matmul) distance is exact enough that identical rows tie exactly.
    return -torch.cdist(query, gallery, compute_mode="donot_use_mm_for_euclid_dist")


def retrieval_ranks(
    text_emb: ArrayLike,
    motion_emb: ArrayLike,
    direction: Direction = "t2m",
    similarity: Similarity = "cosine",
    chunk_size: int = 1024,
    groups: ArrayLike | None = None,
) -> Tensor:
    """1-based rank of the paired item for every query, over the whole set as the gallery.

    Args:
        text_emb, motion_emb: row-paired embeddings ``[N, D]``.
        direction: ``"t2m"`` ranks the N motions for each text,
            ``"m2t"`` the N texts for each motion.
        similarity: ``"cosine"`` (TMR) or ``"euclidean"`` (HumanML3D evaluator).
        chunk_size: queries scored at a time (bounds memory at ``chunk_size x N``).
        groups: ``[N]`` item id of each row (e.g. the clip of each caption when
            a motion with several captions is repeated once per caption): rows
            of the query's own item never outrank it, and another item counts
            once, so the rank is among distinct items.

    Returns:
        ``[N]`` long tensor; rank 1 means the paired item scored highest.
    """
    if chunk_size < 1:
        raise MotionInputError(f"chunk_size must be >= 1, got {chunk_size}")
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    query, gallery = _query_gallery(text, motion, direction)
    query, gallery = _prepared(query, similarity), _prepared(gallery, similarity)
    ids = _item_ids(groups, query.shape[0])
    ids = ids.to(query.device) if ids is not None else None
    ranks = []
    for start in range(0, query.shape[0], chunk_size):
        q = query[start : start + chunk_size]
        scores = _scores(q, gallery, similarity)
        rows = torch.arange(q.shape[0], device=q.device)
        true = scores[rows, rows + start]
        q_ids = ids[start : start + chunk_size] if ids is not None else None
        ranks.append(1 + _count_better(scores, true, q_ids, ids))
    return torch.cat(ranks)


def gallery_ranks(
    text_emb: ArrayLike,
    motion_emb: ArrayLike,
    gallery_size: int = 32,
    direction: Direction = "t2m",
    similarity: Similarity = "cosine",
    groups: ArrayLike | None = None,
) -> Tensor:
    """Ranks within consecutive galleries of ``gallery_size`` rows (HumanML3D batch style).

    Rows ``[b * G, (b + 1) * G)`` form gallery ``b``; each query is ranked
    against the G items of its own gallery (its pair plus G - 1 others).
    Trailing rows that do not fill a gallery are dropped, like the last
    incomplete batch of the HumanML3D evaluation. Shuffle the rows first for
    random galleries (:func:`gallery_retrieval` does). ``groups`` as in
    :func:`retrieval_ranks`.

    Returns:
        ``[(N // G) * G]`` long ranks in ``1 .. G``.
    """
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    if gallery_size < 1 or text.shape[0] < gallery_size:
        raise MotionInputError(
            f"gallery_size {gallery_size} needs at least that many pairs, got {text.shape[0]}"
        )
    query, gallery = _query_gallery(text, motion, direction)
    n = (query.shape[0] // gallery_size) * gallery_size
    d = query.shape[1]
    q = _prepared(query[:n], similarity).reshape(-1, gallery_size, d)
    g = _prepared(gallery[:n], similarity).reshape(-1, gallery_size, d)
    scores = _scores(q, g, similarity)  # [B, G, G]
    true = scores.diagonal(dim1=-2, dim2=-1)
    ids = _item_ids(groups, text.shape[0])
    if ids is not None:
        ids = ids[:n].to(q.device).reshape(-1, gallery_size)
    return (1 + _count_better(scores, true, ids, ids)).reshape(-1)


def recall_at_k(ranks: ArrayLike, ks: Sequence[int] = DEFAULT_KS) -> dict[int, float]:
    """Fraction of queries whose paired item ranks within the top k, for each k in ``ks``."""
    r = as_float64(ranks, "ranks").reshape(-1)
    if r.numel() == 0:
        raise MotionInputError("recall_at_k of no ranks")
    return {int(k): float((r <= k).double().mean()) for k in ks}


def median_rank(ranks: ArrayLike) -> float:
    """Median rank (MedR); for an even count the mean of the two middle ranks, as ``np.median``."""
    r = as_float64(ranks, "ranks").reshape(-1)
    if r.numel() == 0:
        raise MotionInputError("median_rank of no ranks")
    return float(torch.quantile(r, 0.5))


def chance_recall_at_k(k: int, gallery_size: int) -> float:
    """R@k of a random ranking in a gallery of ``gallery_size`` items: ``min(k, G) / G``.

    E.g. 1/32 for R@1 in galleries of 32; 10/11547 = 8.7e-4 for R@10 over
    the paper's 11,547-clip pool (tab:ab_sem_branch).
    """
    if gallery_size < 1 or k < 0:
        raise MotionInputError(
            f"chance_recall_at_k needs k >= 0 and gallery_size >= 1, got {k}, {gallery_size}"
        )
    return min(k, gallery_size) / gallery_size


def chance_median_rank(gallery_size: int) -> float:
    """MedR of a random ranking: the median of ranks uniform on ``1 .. G``, ``(G + 1) / 2``."""
    if gallery_size < 1:
        raise MotionInputError(f"gallery_size must be >= 1, got {gallery_size}")
    return (gallery_size + 1) / 2


def _rank_metrics(ranks: Tensor, ks: Sequence[int], prefix: str) -> dict[str, float]:
    out = {f"{prefix}_R@{k}": v for k, v in recall_at_k(ranks, ks).items()}
    out[f"{prefix}_MedR"] = median_rank(ranks)
    return out


# --- label-aware galleries -----------------------------------------------------------


@dataclass(frozen=True)
class GalleryDraw:
    """How a block's repeats draw their galleries (the report's ``gallery_draw``).

    Attributes:
        clips_per_repeat: clips drawn per repeat (``galleries * gallery_size``).
        gallery_size: candidates per gallery (1 true + G - 1 of other labels).
        galleries: galleries per repeat.
        repeats: repeats (mean and sample std over them).
        whole_block: the block could not fill the requested draw and uses one gallery of
            all its distinct labels per repeat.
        clips, labels: the block's clips and distinct labels.
    """

    clips_per_repeat: int
    gallery_size: int
    galleries: int
    repeats: int
    whole_block: bool
    clips: int
    labels: int

    @property
    def chance(self) -> float:
        """R@1 of a random ranking: ``1 / gallery_size``."""
        return 1.0 / self.gallery_size

    def to_dict(self) -> dict[str, Any]:
        return {
            "clips_per_repeat": self.clips_per_repeat,
            "gallery_size": self.gallery_size,
            "galleries": self.galleries,
            "chance": self.chance,
            "repeats": self.repeats,
            "whole_block": self.whole_block,
            "clips": self.clips,
            "labels": self.labels,
        }


def _capacity(counts: Sequence[int], galleries: int) -> int:
    # a label gives at most one clip to each gallery
    return sum(min(c, galleries) for c in counts)


def plan_gallery_draw(
    labels: Sequence[Hashable],
    gallery_size: int = PAPER_GALLERY_SIZE,
    clips_per_repeat: int | None = PAPER_CLIPS_PER_REPEAT,
    repeats: int = PAPER_REPEATS,
    fallback: bool = True,
) -> GalleryDraw | None:
    """The gallery draw of a block whose clips carry ``labels`` (one per clip).

    ``clips_per_repeat`` clips per repeat in galleries of ``gallery_size`` distinct
    labels (None: as many whole galleries as the block can fill). When the block
    cannot fill them (module docstring) ``fallback`` gives one whole-block gallery of
    its distinct labels (None when it has fewer than 2); without ``fallback`` that
    raises :class:`MotionInputError`.
    """
    if gallery_size < 2:
        raise MotionInputError(f"gallery_size must be >= 2, got {gallery_size}")
    if repeats < 1:
        raise MotionInputError(f"repeats must be >= 1, got {repeats}")
    counts = list(Counter(labels).values())
    n, n_labels = len(labels), len(counts)
    if clips_per_repeat is not None and (clips_per_repeat < 1 or clips_per_repeat % gallery_size):
        raise MotionInputError(
            f"sample_size {clips_per_repeat} is not a positive multiple of gallery_size {gallery_size}"
        )
    galleries = 0
    if n_labels >= gallery_size:
        if clips_per_repeat is None:
            galleries = 1
            while _capacity(counts, galleries + 1) >= (galleries + 1) * gallery_size:
                galleries += 1
        elif _capacity(counts, clips_per_repeat // gallery_size) >= clips_per_repeat:
            galleries = clips_per_repeat // gallery_size
    if galleries:
        return GalleryDraw(galleries * gallery_size, gallery_size, galleries, repeats, False, n, n_labels)
    if not fallback:
        raise MotionInputError(
            f"gallery_size {gallery_size} x {(clips_per_repeat or gallery_size) // gallery_size} galleries "
            f"needs at least that many items of distinct labels per gallery, got {n} items of "
            f"{n_labels} labels"
        )
    if n_labels < 2:
        return None
    return GalleryDraw(n_labels, n_labels, 1, repeats, True, n, n_labels)


def draw_galleries(labels: Sequence[Hashable], draw: GalleryDraw, generator: torch.Generator) -> Tensor:
    """One repeat's galleries: clip indices ``[galleries, gallery_size]``, no label twice in a row.

    A random order of the clips is walked, each clip taken while its label has fewer
    than ``galleries`` taken clips, until ``clips_per_repeat`` are taken (so labels
    enter in proportion to their clips, at most one per gallery); the taken clips,
    grouped by label in the order the labels first came, are dealt to the galleries in
    turn, so a label's at most ``galleries`` clips land in distinct galleries. Without
    shared labels this is a random partition of a random subset.
    """
    if len(labels) != draw.clips:
        raise MotionInputError(f"labels has {len(labels)} entries, the draw was planned for {draw.clips}")
    taken: dict[Hashable, int] = {}
    first: dict[Hashable, int] = {}
    chosen: list[int] = []
    for i in torch.randperm(len(labels), generator=generator).tolist():
        label = labels[i]
        if taken.get(label, 0) >= draw.galleries:
            continue
        taken[label] = taken.get(label, 0) + 1
        first.setdefault(label, len(first))
        chosen.append(i)
        if len(chosen) == draw.clips_per_repeat:
            break
    if len(chosen) < draw.clips_per_repeat:  # plan_gallery_draw rules this out
        raise MotionInputError(f"only {len(chosen)} clips of distinct labels for {draw.clips_per_repeat}")
    chosen.sort(key=lambda i: first[labels[i]])  # stable: a label's clips stay in their random order
    return torch.tensor(chosen, dtype=torch.long).reshape(draw.gallery_size, draw.galleries).T.contiguous()


def gallery_retrieval(
    text_emb: ArrayLike,
    motion_emb: ArrayLike,
    gallery_size: int = 32,
    repeats: int = 30,
    seed: int = 0,
    ks: Sequence[int] = DEFAULT_KS,
    similarity: Similarity = "cosine",
    sample_size: int | None = None,
    full: bool = True,
    groups: ArrayLike | None = None,
    labels: Sequence[Hashable] | None = None,
    draw: GalleryDraw | None = None,
) -> dict[str, MeanStd]:
    """R@k and MedR in random galleries and over the full set, text->motion and motion->text.

    Each repeat draws galleries of ``gallery_size`` distinct labels
    (:func:`draw_galleries`; 1 true + G - 1 others per query), ``sample_size``
    items in all (default: as many as fill whole galleries), and pools the ranks
    of all its galleries; the result is mean and sample std over repeats. With
    ``sample_size=256`` this is the paper's provenance protocol (30 repeats of
    256 clips, 8 galleries each). ``full=True`` adds the ranks over all N pairs
    as one gallery, among distinct labels (deterministic, std 0, n 1).

    Args:
        text_emb, motion_emb: row-paired embeddings ``[N, D]``.
        ks: the k of R@k.
        similarity: ``"cosine"`` (TMR-SOMA) or ``"euclidean"`` (HumanML3D evaluator).
        groups: ``[N]`` item id per row, as in :func:`retrieval_ranks`. Galleries
            then hold distinct items (one random row of each per repeat).
        labels: ``[N]`` label per row (equal within an item; default: every item its
            own label): a gallery never holds two items of one label.
        draw: the planned draw (:func:`plan_gallery_draw` over the items' labels, e.g.
            with its whole-block fallback); default: planned from ``gallery_size``,
            ``sample_size`` and ``repeats``, refusing a set that cannot fill it.

    Returns:
        Keys ``"{d}_g{G}_R@{k}"``, ``"{d}_g{G}_MedR"`` and, with ``full``,
        ``"{d}_full_R@{k}"``, ``"{d}_full_MedR"``, for ``d`` in ``t2m``, ``m2t``.
    """
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    n = text.shape[0]
    ids = _item_ids(groups, n)
    n_items = n if ids is None else int(ids.max()) + 1
    rows_of = [torch.nonzero(ids == i).flatten() for i in range(n_items)] if ids is not None else None
    if labels is not None and len(labels) != n:
        raise MotionInputError(f"labels has {len(labels)} entries for {n} pairs")
    first_row = [int(r[0]) for r in rows_of] if rows_of is not None else list(range(n))
    item_labels: list[Hashable] = (
        [labels[r] for r in first_row] if labels is not None else list(range(n_items))
    )
    if labels is not None and rows_of is not None:
        for i, rows in enumerate(rows_of):
            if any(labels[int(r)] != item_labels[i] for r in rows):
                raise MotionInputError(f"item {i} has rows of different labels")
    if draw is None:
        draw = plan_gallery_draw(item_labels, gallery_size, sample_size, repeats, fallback=False)
    size = draw.gallery_size
    order = torch.Generator().manual_seed(seed)
    pick = torch.Generator().manual_seed(seed + 1)
    per_key: dict[str, list[float]] = {}
    for _ in range(draw.repeats):
        idx = draw_galleries(item_labels, draw, order).reshape(-1)
        if rows_of is not None:
            idx = torch.stack(
                [rows_of[i][torch.randint(len(rows_of[i]), (1,), generator=pick)][0] for i in idx.tolist()]
            )
        idx = idx.to(text.device)
        for direction in ("t2m", "m2t"):
            ranks = gallery_ranks(text[idx], motion[idx], size, direction, similarity)
            for key, value in _rank_metrics(ranks, ks, f"{direction}_g{size}").items():
                per_key.setdefault(key, []).append(value)
    result = {key: mean_std(values) for key, values in per_key.items()}
    if full:
        full_groups = ids if labels is None else _item_ids(torch.tensor(_dense(labels)), n)
        for direction in ("t2m", "m2t"):
            ranks = retrieval_ranks(text, motion, direction, similarity, groups=full_groups)
            for key, value in _rank_metrics(ranks, ks, f"{direction}_full").items():
                result[key] = MeanStd(value, 0.0, 1)
    return result


def _dense(labels: Sequence[Hashable]) -> list[int]:
    """Dense ids of hashable labels, in order of first appearance."""
    seen: dict[Hashable, int] = {}
    return [seen.setdefault(label, len(seen)) for label in labels]


# --- pair and set statistics ---------------------------------------------------------


def mm_dist(text_emb: ArrayLike, motion_emb: ArrayLike) -> float:
    """MM-Dist: mean Euclidean distance between paired text and motion embeddings ``[N, D]``
    (raw embeddings, no normalisation)."""
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    return float((text - motion).norm(dim=-1).mean())


def align(text_emb: ArrayLike, motion_emb: ArrayLike) -> float:
    """Align: mean raw cosine similarity of paired text and motion embeddings ``[N, D]``.

    A zero-norm row has cosine 0 with everything.
    """
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    return float((F.normalize(text, dim=-1) * F.normalize(motion, dim=-1)).sum(dim=-1).mean())


def diversity(emb: ArrayLike, pairs: int = 300, seed: int = 0) -> float:
    """Diversity: mean Euclidean distance of ``pairs`` random pairs of distinct embeddings ``[N, D]``.

    Each pair is two different rows drawn uniformly (pairs drawn
    independently, with replacement across pairs). HumanML3D instead draws
    two index lists of 300 without replacement, which needs N >= 300 and may
    pair a row with itself; the paper's 256-clip repeats rule that out, and
    a self-pair (distance 0) measures nothing.
    """
    x = as_embeddings(emb, "emb", min_rows=2)
    if pairs < 1:
        raise MotionInputError(f"pairs must be >= 1, got {pairs}")
    n = x.shape[0]
    g = torch.Generator().manual_seed(seed)
    first = torch.randint(0, n, (pairs,), generator=g)
    # An offset in 1 .. n-1 makes the second index uniform over the other n - 1 rows.
    second = (first + torch.randint(1, n, (pairs,), generator=g)) % n
    first, second = first.to(x.device), second.to(x.device)
    return float((x[first] - x[second]).norm(dim=-1).mean())
