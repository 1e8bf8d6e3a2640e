"""The tokenizer's plots, drawn with matplotlib (Agg, no display): evaluation and training curves.

* :func:`plot_cdf` - per-sequence MPJPE CDF of an evaluation (``report.cdf.png``);
* :func:`plot_levels` - reconstruction error by packet prefix (``report.levels.png``, ``per_level``);
* :func:`plot_training` - from a Lightning ``CSVLogger`` run (``metrics.csv``): training loss
  (per logged step, with a running mean) and validation loss against steps (``loss.png``), and
  each packet column's codebook perplexity on the training batches (``perplexity.png``).
  ``semoco-tokenizer plot RUN_DIR`` and an evaluation with a training checkpoint call it.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas
directly (never ``pyplot``), so plotting changes no global backend state, and
written through :func:`semoco_motion.atomic.atomic_path`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from semoco_motion.atomic import atomic_path
from semoco_motion.errors import MotionInputError

__all__ = ["find_metrics_csv", "plot_cdf", "plot_levels", "plot_training", "read_metrics_csv"]

TRAIN_LOSS = "train/loss"
VAL_LOSS = "val_loss"
PERPLEXITY_PREFIX = "train/perplexity/"


def _figure(width: float = 7.6, height: float = 5.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return path


def plot_cdf(path: str | Path, per_sequence: dict[str, Sequence[float]], title: str) -> Path:
    """Cumulative distribution of per-sequence MPJPE (mm), one step line per joint set."""
    fig = _figure()
    ax = fig.add_subplot()
    hi = 0.0
    for name, values in per_sequence.items():
        v = np.sort(np.asarray(values, dtype=np.float64))
        if v.size:
            # right-continuous empirical CDF, starting from (0, 0)
            ax.step(np.r_[0.0, v], np.r_[0.0, np.arange(1, v.size + 1) / v.size], where="post", label=name)
            hi = max(hi, float(v[-1]))
    ax.set(xlim=(0.0, hi * 1.05 if hi > 0 else 1.0), ylim=(0.0, 1.0), title=title,
           xlabel="per-sequence MPJPE (mm)", ylabel="fraction of sequences")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return _save(fig, path)


def plot_levels(path: str | Path, curve: Sequence[dict[str, Any]], num_codes: int, title: str) -> Path:
    """MPJPE-22 / MPJPE-77 / PA-MPJPE-22 (mm) against the kinematic levels used after the semantic code."""
    fig = _figure()
    ax = fig.add_subplot()
    xs = [c["levels"] for c in curve]
    for key, name in (
        ("mpjpe22_mm", "MPJPE-22"),
        ("mpjpe77_mm", "MPJPE-77"),
        ("pa_mpjpe22_mm", "PA-MPJPE-22"),
    ):
        ax.plot(xs, [c[key] for c in curve], marker="o", label=name)
    ax.set(xlim=(-0.3, num_codes - 0.7), ylim=(0.0, None), xticks=range(num_codes), title=title,
           xlabel="kinematic levels after the semantic code (k)", ylabel="error (mm)")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


# --- training curves ------------------------------------------------------------------------------


def find_metrics_csv(run_dir: str | Path) -> Path:
    """``run_dir/metrics.csv``, or the newest ``metrics.csv`` below ``run_dir`` (e.g. ``tiny/version_3``)."""
    run_dir = Path(run_dir)
    if run_dir.is_file() and run_dir.name == "metrics.csv":
        return run_dir
    if not run_dir.is_dir():
        raise MotionInputError(f"{run_dir}: no such run folder")
    if (run_dir / "metrics.csv").is_file():
        return run_dir / "metrics.csv"
    found = sorted(run_dir.rglob("metrics.csv"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise MotionInputError(f"{run_dir}: no metrics.csv (the CSVLogger output of `semoco-tokenizer fit`)")
    return found[-1]


def read_metrics_csv(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every column of a Lightning ``metrics.csv`` as ``name -> (steps [n], values [n])``, empty cells dropped."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MotionInputError(f"{path}: cannot read the metrics CSV ({exc})") from None
    if not rows or "step" not in (rows[0].keys() if rows else ()):
        raise MotionInputError(f"{path}: not a Lightning metrics.csv (no rows, or no 'step' column)")
    series: dict[str, tuple[list[float], list[float]]] = {}
    for line, row in enumerate(rows, start=2):
        if None in row or None in row.values():
            raise MotionInputError(
                f"{path}, line {line}: {len(row)} columns where the header has a different count"
            )
        try:
            step = float(row["step"])
            for name, cell in row.items():
                if name not in ("step", "epoch") and cell not in ("", None):
                    value = float(cell)
                    if math.isfinite(value):
                        s = series.setdefault(name, ([], []))
                        s[0].append(step)
                        s[1].append(value)
        except ValueError as exc:
            raise MotionInputError(f"{path}, line {line}: not a number ({exc})") from None
    return {k: (np.asarray(x), np.asarray(y)) for k, (x, y) in series.items()}


def _running_mean(values: np.ndarray, window: int) -> np.ndarray:
    if values.size < 3 or window < 2:
        return values
    window = min(window, values.size)
    cum = np.cumsum(np.r_[0.0, values])
    head = cum[1:window] / np.arange(1, window)  # the first points average what there is so far
    return np.r_[head, (cum[window:] - cum[:-window]) / window]


def plot_training(run_dir: str | Path, out_dir: str | Path | None = None, prefix: str = "") -> dict[str, str]:
    """Loss curves and per-level codebook perplexity of a training run (module docstring).

    Args:
        run_dir: a CSVLogger version folder, a folder above it (the newest run is used) or metrics.csv.
        out_dir: where to write (default: the folder holding metrics.csv).
        prefix: file-name prefix (``report.`` gives ``report.loss.png``).

    Returns:
        ``{"metrics_csv": ..., "loss_png": ..., "perplexity_png": ...}`` (perplexity only when logged).

    Raises:
        MotionInputError: no metrics.csv, a malformed one, or one without a ``train/loss`` column.
    """
    csv_path = find_metrics_csv(run_dir)
    series = read_metrics_csv(csv_path)
    if TRAIN_LOSS not in series:
        raise MotionInputError(f"{csv_path}: no {TRAIN_LOSS!r} column (not a `semoco-tokenizer fit` run?)")
    out = Path(out_dir) if out_dir is not None else csv_path.parent
    out.mkdir(parents=True, exist_ok=True)
    files = {"metrics_csv": str(csv_path)}

    fig = _figure()
    ax = fig.add_subplot()
    steps, loss = series[TRAIN_LOSS]
    ax.plot(steps, loss, color="C0", alpha=0.3, linewidth=1, label="train (logged steps)")
    window = max(5, loss.size // 40)
    ax.plot(steps, _running_mean(loss, window), color="C0", linewidth=2, label=f"train, mean of {window}")
    if VAL_LOSS in series:
        ax.plot(*series[VAL_LOSS], color="C3", marker="o", linewidth=2, label="validation")
    shown = np.r_[loss, series[VAL_LOSS][1] if VAL_LOSS in series else []]
    if shown.min() > 0 and shown.max() / shown.min() > 20:  # a loss falling by orders of magnitude
        ax.set_yscale("log")
    ax.set(title=f"Training loss ({csv_path.parent.name})", xlabel="optimizer step", ylabel="total loss")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    files["loss_png"] = str(_save(fig, out / f"{prefix}loss.png"))

    columns = sorted(k for k in series if k.startswith(PERPLEXITY_PREFIX))
    if columns:
        fig = _figure(8.6, 5.0)
        ax = fig.add_subplot()
        # column 0 (the semantic code in SeMoCo) dark, the finest kinematic level light
        colors = [colormaps["viridis"](0.9 * i / max(1, len(columns) - 1)) for i in range(len(columns))]
        for name, color in zip(columns, colors, strict=True):
            x, y = series[name]
            column = name[len(PERPLEXITY_PREFIX) :]
            ax.plot(x, _running_mean(y, max(3, y.size // 40)), color=color, linewidth=1.5, label=column)
        ax.set(title=f"Codebook perplexity per packet column ({csv_path.parent.name})",
               xlabel="optimizer step", ylabel="perplexity (training batches, running mean)", ylim=(0, None))  # fmt: skip
        ax.grid(alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small", title="column")
        files["perplexity_png"] = str(_save(fig, out / f"{prefix}perplexity.png"))
    return files
