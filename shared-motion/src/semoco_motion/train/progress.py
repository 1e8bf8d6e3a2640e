"""What a Lightning training run prints: progress where output is not a terminal, and no advertisements.

Every Lightning command of the project (``semoco-motion retrieval fit``,
``semoco-tokenizer fit`` / ``validate``, the generator's trainers) adds one
:class:`ProgressLog` to its trainer's callbacks::

    trainer = L.Trainer(callbacks=[..., ProgressLog()], ...)          # in Python
    # or in a LightningCLI YAML config (keep enable_progress_bar at its default, true):
    trainer:
      callbacks:
        - class_path: semoco_motion.train.progress.ProgressLog
          init_args: {every_s: 30}

On a terminal (stderr, where progress goes, is a TTY) Lightning's own
progress bar shows the run and the callback stays quiet. Elsewhere (CI,
``make demo > log 2>&1``) it turns the bar off, since tqdm's carriage-return redraws make
unreadable logs, and prints one line every ``every_s`` seconds (and/or every
``every_n_steps`` optimizer steps) to stderr, plus one after every validation
and one at the end; stdout stays for the commands' results (JSON)::

    [train] step 240/2000 (12%)  train/loss 0.3121  3.84 steps/s  elapsed 0:01:03  left 0:07:39
    [val]   step 300/2000  val_loss 0.2874  (4.1 s)
    [train] done: 2000 steps in 0:08:41

The metrics shown are the ones the LightningModule logs with
``prog_bar=True`` (what it asks a progress bar to show) plus those the
checkpoint callbacks monitor; ``steps/s`` is the rate since the previous
line, ``left`` extrapolates the run's average rate (validation included) to
``max_steps`` (or to the estimated total when only ``max_epochs`` is set).
``mode="always"`` prints the lines even on a terminal, ``"never"`` never.

Work outside Lightning (corpus build, text cache, packet cache,
evaluation) counts its items with :func:`progress`, the same rule as a
plain object: a tqdm bar on a terminal, otherwise a line every ``every_s``
seconds and one at the end::

    with progress(len(clips), "tokenizer cache test", "clip") as bar:
        for clip in clips:
            ...
            bar.update()
    # [tokenizer cache test] 320/812 clips (39%)  10.5 clips/s  elapsed 0:00:30  left 0:00:47

Constructing the callback also calls :func:`quiet_lightning`, so a run
configured with it prints no Lightning advertisement; commands may call it
earlier themselves.
"""

from __future__ import annotations

import logging
import math
import sys
import time
import warnings
from collections.abc import Mapping
from typing import IO, Any, Literal

import lightning.pytorch as pl
import torch

from semoco_motion.train.loop import unvalidated_tail

__all__ = ["ProgressLines", "ProgressLog", "format_duration", "progress", "quiet_lightning"]

Mode = Literal["auto", "always", "never"]

# Messages that are noise to a user of this project (nothing in them is about the run):
# Lightning's "Tip: ... litlogger / litmodels" advertisements.
_NOISE_PREFIXES = ("💡 Tip:",)


class _DropNoise(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(_NOISE_PREFIXES)


_NOISE_FILTER = _DropNoise()


def quiet_lightning() -> None:
    """Silence Lightning's advertisements and torch's ``LeafSpec`` deprecation warning; idempotent.

    Real warnings stay: only Lightning's "Tip:" info lines and the ``FutureWarning``
    that Lightning 2.6's own ``_pytree`` helper triggers by constructing
    ``torch.utils._pytree.LeafSpec`` (not something a user can act on) are dropped.
    """
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero",
                 "lightning_utilities.core.rank_zero"):  # fmt: skip
        logger = logging.getLogger(name)
        if _NOISE_FILTER not in logger.filters:
            logger.addFilter(_NOISE_FILTER)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)", category=FutureWarning)


def format_duration(seconds: float) -> str:
    """``H:MM:SS`` for a number of seconds (``?`` when unknown)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _interactive() -> bool:
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def _scalar(value: Any) -> float | None:
    if isinstance(value, torch.Tensor):
        return float(value.detach().float().mean()) if value.numel() else None
    if isinstance(value, (int, float)):
        return float(value)
    return None


class ProgressLines:
    """A counter that prints ``[desc] done/total unit (pct)  rate  elapsed  left`` every ``every_s`` seconds.

    The stand-in for a tqdm bar where output is not a terminal: the same
    ``update(n)`` / ``close()`` / context-manager interface. ``total=None``
    counts without a percentage or time left.
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str = "item",
        every_s: float = 30.0,
        stream: IO[str] | None = None,
    ) -> None:
        self.total, self.desc, self.unit, self.every_s, self.stream = total, desc, unit, every_s, stream
        self.n = 0
        self._start = self._last = time.monotonic()
        self._closed = False

    def __enter__(self) -> ProgressLines:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _line(self) -> str:
        elapsed = time.monotonic() - self._start
        rate = self.n / max(elapsed, 1e-9)
        units = self.unit if (self.total or self.n) == 1 else f"{self.unit}s"
        if self.total:
            left = (self.total - self.n) / rate if rate > 0 else math.inf
            done = f"{self.n}/{self.total} {units} ({100 * self.n / self.total:.0f}%)"
            tail = f"  left {format_duration(left)}"
        else:
            done, tail = f"{self.n} {units}", ""
        return f"[{self.desc}] {done}  {rate:.3g} {self.unit}s/s  elapsed {format_duration(elapsed)}{tail}"

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            print(self._line(), file=self.stream or sys.stderr, flush=True)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            print(self._line(), file=self.stream or sys.stderr, flush=True)


def progress(
    total: int | None, desc: str, unit: str = "item", enabled: bool = True, every_s: float = 30.0
) -> Any:
    """A progress counter for ``total`` items: tqdm on a terminal, :class:`ProgressLines` elsewhere.

    ``enabled=False`` gives a silent one (same interface). Use as a context
    manager or call ``update(n)`` and ``close()``.
    """
    if not enabled:
        return _Silent()
    if _interactive():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr)
    return ProgressLines(total, desc, unit, every_s=every_s)


class _Silent:
    def __enter__(self) -> _Silent:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class ProgressLog(pl.Callback):
    """Periodic one-line progress of ``fit`` where output is not a terminal (see the module docstring).

    Args:
        every_s: seconds between two lines (``0`` or ``None``: no time-based lines).
        every_n_steps: optimizer steps between two lines (``None``: no step-based lines).
        mode: ``"auto"`` (lines when stderr is not a terminal, or when the
            trainer has no progress bar), ``"always"`` or ``"never"``.
        stream: where lines go (default: ``sys.stderr`` at print time), flushed each line.
    """

    def __init__(
        self,
        every_s: float | None = 30.0,
        every_n_steps: int | None = None,
        mode: Mode = "auto",
        stream: IO[str] | None = None,
    ) -> None:
        if mode not in ("auto", "always", "never"):
            raise ValueError(f"ProgressLog: mode must be auto, always or never, not {mode!r}")
        self.every_s = float(every_s) if every_s else 0.0
        self.every_n_steps = int(every_n_steps) if every_n_steps else 0
        self.mode = mode
        self.stream = stream
        self.active = False
        quiet_lightning()

    # --- helpers ---------------------------------------------------------------------------

    def _print(self, line: str) -> None:
        stream = self.stream if self.stream is not None else sys.stderr
        print(line, file=stream, flush=True)

    @staticmethod
    def _total_steps(trainer: pl.Trainer) -> float:
        if trainer.max_steps is not None and trainer.max_steps > 0:
            return float(trainer.max_steps)
        try:
            return float(trainer.estimated_stepping_batches)
        except Exception:  # unknown length (an iterable dataset without max_steps)
            return math.inf

    @staticmethod
    def _metrics(trainer: pl.Trainer, validation: bool) -> str:
        names = list(trainer.progress_bar_metrics)
        for cb in trainer.checkpoint_callbacks:
            monitor = getattr(cb, "monitor", None)
            if monitor and monitor not in names:
                names.append(monitor)
        metrics: Mapping[str, Any] = {**trainer.callback_metrics, **trainer.progress_bar_metrics}
        parts = []
        for name in names:
            if name.startswith("val") != validation:
                continue
            value = _scalar(metrics.get(name))
            if value is not None:
                parts.append(f"{name} {value:.4g}")
        return "  ".join(parts)

    # --- hooks -----------------------------------------------------------------------------

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        bar = trainer.progress_bar_callback
        self.active = self.mode == "always" or (self.mode == "auto" and (bar is None or not _interactive()))
        if self.active and bar is not None:
            bar.disable()  # tqdm redraws are unreadable in a log; these lines replace them
        self.active = self.active and trainer.is_global_zero

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._start = self._last_t = time.monotonic()
        self._start_step = self._last_step = trainer.global_step
        self._val_start = 0.0
        if self.active:
            total = self._total_steps(trainer)
            steps = (
                f"{trainer.global_step}/{int(total)}" if math.isfinite(total) else str(trainer.global_step)
            )
            self._print(f"[train] start at step {steps}")
            tail = unvalidated_tail(
                trainer.max_steps, trainer.val_check_interval, trainer.check_val_every_n_epoch,
                trainer.limit_val_batches,
            )  # fmt: skip
            if tail:
                self._print(
                    f"[train] warning: max_steps {trainer.max_steps} is not a multiple of val_check_interval "
                    f"{trainer.val_check_interval}: the last {tail} steps are never validated, so the best "
                    "checkpoint cannot be one of them"
                )

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if not self.active:
            return
        now, step = time.monotonic(), trainer.global_step
        due_time = self.every_s > 0 and now - self._last_t >= self.every_s
        due_step = self.every_n_steps > 0 and step != self._last_step and step % self.every_n_steps == 0
        first = self._last_step == self._start_step and step > self._start_step
        if not (due_time or due_step or first):
            return
        total = self._total_steps(trainer)
        rate = (step - self._last_step) / max(now - self._last_t, 1e-9)
        done = step - self._start_step
        left = (total - step) * (now - self._start) / done if done > 0 else math.inf
        steps = f"{step}/{int(total)} ({100 * step / total:.0f}%)" if math.isfinite(total) else f"{step}"
        metrics = self._metrics(trainer, validation=False)
        if not any("loss" in m for m in metrics.split("  ")):
            loss = _scalar(outputs.get("loss") if isinstance(outputs, Mapping) else outputs)
            metrics = (f"loss {loss:.4g}  " if loss is not None else "") + metrics
        self._print(
            f"[train] step {steps}  {metrics}  {rate:.2f} steps/s  "
            f"elapsed {format_duration(now - self._start)}  left {format_duration(left)}".replace(
                "    ", "  "
            )
        )
        self._last_t, self._last_step = now, step

    def on_validation_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._val_start = time.monotonic()

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self.active or trainer.sanity_checking:
            return
        total = self._total_steps(trainer)
        steps = f"{trainer.global_step}/{int(total)}" if math.isfinite(total) else f"{trainer.global_step}"
        metrics = self._metrics(trainer, validation=True)
        seconds = time.monotonic() - self._val_start
        self._print(f"[val]   step {steps}  {metrics}  ({seconds:.1f} s)".replace("    ", "  "))

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self.active:
            elapsed = time.monotonic() - self._start
            self._print(f"[train] done: {trainer.global_step} steps in {format_duration(elapsed)}")
