"""Repeated evaluation over random subsets: mean and standard deviation.

The TMR-SOMA tables report every metric as mean +- std over 30 repeats with
256 clips per repeat (paper, sup:evaluation "TMR-SOMA repeats"; reference.md
"Evaluation protocols"). :func:`repeat_metric` draws, for each repeat, a
subset of clip indices without replacement and evaluates a metric on it.

The std is the SAMPLE standard deviation of the per-repeat values
(``ddof = 1``), the one the paper states for its source-wise table
(tab:ab_t2m_tokenizer_per_dataset: "mean +- sample standard deviation over
30 repeats"); the common HumanML3D scripts' ``np.std`` is the population one
(``ddof = 0``), smaller by a factor ``sqrt((n - 1) / n)`` (0.983 at 30
repeats). A single value has no measured spread: its std is reported as 0
with ``n = 1``. ``MeanStd.ci95`` gives the usual ``1.96 * std / sqrt(n)``
interval half-width.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Mapping
from typing import NamedTuple

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError

__all__ = ["MeanStd", "mean_std", "repeat_metric", "repeat_metrics"]


class MeanStd(NamedTuple):
    """Mean and sample std (``ddof = 1``; 0 when ``n = 1``) of ``n`` repeated values."""

    mean: float
    std: float
    n: int

    @property
    def ci95(self) -> float:
        """Half-width of the normal-approximation 95% confidence interval of the mean."""
        return 1.96 * self.std / math.sqrt(self.n) if self.n else float("nan")

    def format(self, digits: int = 3) -> str:
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"


def mean_std(values: list[float] | Tensor) -> MeanStd:
    """``MeanStd`` of a list of values (sample std, ``ddof = 1``; 0 for a single value).

    Exact arithmetic (:mod:`statistics`): values that do not depend on the
    draw give exactly their value and a std of exactly 0, not a rounding
    residue of a float sum.
    """
    t = torch.as_tensor(values, dtype=torch.float64).reshape(-1)
    if t.numel() == 0:
        raise MotionInputError("mean_std of no values")
    if not bool(t.isfinite().all()):  # statistics refuses inf / nan; they make both non-finite
        spread = float(t.std(correction=1)) if t.numel() > 1 else 0.0
        return MeanStd(float(t.mean()), spread, t.numel())
    v = t.tolist()
    return MeanStd(statistics.mean(v), statistics.stdev(v) if len(v) > 1 else 0.0, len(v))


def _subsets(n_items: int, repeats: int, sample_size: int, seed: int) -> list[Tensor]:
    if repeats < 1:
        raise MotionInputError(f"repeats must be >= 1, got {repeats}")
    if not 1 <= sample_size <= n_items:
        raise MotionInputError(f"sample_size {sample_size} must be between 1 and n_items = {n_items}")
    g = torch.Generator().manual_seed(seed)
    return [torch.randperm(n_items, generator=g)[:sample_size] for _ in range(repeats)]


def repeat_metric(
    fn: Callable[[Tensor], float | Tensor],
    n_items: int,
    repeats: int = 30,
    sample_size: int = 256,
    seed: int = 0,
) -> MeanStd:
    """Mean and std of ``fn`` over ``repeats`` random subsets of ``range(n_items)``.

    Args:
        fn: maps a long tensor of ``sample_size`` distinct item indices, in
            random order, to a scalar metric value.
        n_items: number of items (clips, or text-motion pairs) to draw from.
        repeats: number of subsets (30 in the paper).
        sample_size: items per subset (256 in the paper's provenance tables).
        seed: seed of the subset draws; the same seed gives the same subsets.
    """
    values = [float(fn(idx)) for idx in _subsets(n_items, repeats, sample_size, seed)]
    return mean_std(values)


def repeat_metrics(
    fn: Callable[[Tensor], Mapping[str, float | Tensor]],
    n_items: int,
    repeats: int = 30,
    sample_size: int = 256,
    seed: int = 0,
) -> dict[str, MeanStd]:
    """:func:`repeat_metric` for a ``fn`` that returns several named metrics at once."""
    per_key: dict[str, list[float]] = {}
    for r, idx in enumerate(_subsets(n_items, repeats, sample_size, seed)):
        result = fn(idx)
        if r > 0 and set(result) != set(per_key):
            raise MotionInputError("fn returned different metric names in different repeats")
        for key, value in result.items():
            per_key.setdefault(key, []).append(float(value))
    return {key: mean_std(values) for key, values in per_key.items()}
