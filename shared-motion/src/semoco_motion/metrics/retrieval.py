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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics._inputs import ArrayLike, as_embeddings, as_float64, paired_embeddings
from semoco_motion.metrics.repeat import MeanStd, repeat_metrics

Similarity = Literal["cosine", "euclidean"]
Direction = Literal["t2m", "m2t"]
DEFAULT_KS: tuple[int, ...] = (1, 2, 3, 5, 10)

__all__ = [
    "DEFAULT_KS",
    "align",
    "chance_median_rank",
    "chance_recall_at_k",
    "diversity",
    "fid",
    "frechet_distance",
    "gallery_ranks",
    "gallery_retrieval",
    "median_rank",
    "mm_dist",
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
) -> dict[str, MeanStd]:
    """R@k and MedR in random galleries and over the full set, text->motion and motion->text.

    Each repeat draws ``sample_size`` pairs (default: as many as fill whole
    galleries, ``(N // G) * G``) in random order, splits them into galleries
    of ``gallery_size`` (1 true + G - 1 others per query) and pools the
    ranks of all its galleries; the result is mean and std over repeats.
    With ``sample_size=256`` this is the paper's provenance protocol (30
    repeats of 256 clips, 8 galleries each). ``full=True`` adds the ranks
    over all N pairs as one gallery (deterministic, std 0, n 1).

    Args:
        text_emb, motion_emb: row-paired embeddings ``[N, D]``, N >= gallery_size.
        ks: the k of R@k.
        similarity: ``"cosine"`` (TMR-SOMA) or ``"euclidean"`` (HumanML3D evaluator).
        groups: ``[N]`` item id per row, as in :func:`retrieval_ranks`. Galleries
            then hold distinct items (one random row of each), and the full-set
            ranks are among distinct items.

    Returns:
        Keys ``"{d}_g{G}_R@{k}"``, ``"{d}_g{G}_MedR"`` and, with ``full``,
        ``"{d}_full_R@{k}"``, ``"{d}_full_MedR"``, for ``d`` in ``t2m``, ``m2t``.
    """
    text, motion = paired_embeddings(text_emb, motion_emb, ("text_emb", "motion_emb"))
    n = text.shape[0]
    ids = _item_ids(groups, n)
    # With groups a gallery holds distinct items: each repeat draws items, then one
    # random row (caption) of each, so a gallery is 1 true + G - 1 other items.
    n_items = n if ids is None else int(ids.max()) + 1
    if gallery_size < 1 or n_items < gallery_size:
        raise MotionInputError(f"gallery_size {gallery_size} needs at least that many items, got {n_items}")
    size = (n_items // gallery_size) * gallery_size if sample_size is None else sample_size
    if size % gallery_size:
        raise MotionInputError(f"sample_size {size} is not a multiple of gallery_size {gallery_size}")
    pick = torch.Generator().manual_seed(seed + 1)
    rows_of = [torch.nonzero(ids == i).flatten() for i in range(n_items)] if ids is not None else None

    def one_repeat(idx: Tensor) -> dict[str, float]:
        if rows_of is not None:
            idx = torch.stack(
                [rows_of[i][torch.randint(len(rows_of[i]), (1,), generator=pick)][0] for i in idx.tolist()]
            )
        idx = idx.to(text.device)
        out: dict[str, float] = {}
        for direction in ("t2m", "m2t"):
            ranks = gallery_ranks(text[idx], motion[idx], gallery_size, direction, similarity)
            out.update(_rank_metrics(ranks, ks, f"{direction}_g{gallery_size}"))
        return out

    result = repeat_metrics(one_repeat, n_items, repeats=repeats, sample_size=size, seed=seed)
    if full:
        for direction in ("t2m", "m2t"):
            ranks = retrieval_ranks(text, motion, direction, similarity, groups=ids)
            for key, value in _rank_metrics(ranks, ks, f"{direction}_full").items():
                result[key] = MeanStd(value, 0.0, 1)
    return result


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
