"""How Lightning's training loop paces logging and validation, as the codec's and the generator's trainings rely on it.

Which steps' logged values reach the loggers (:func:`writes_step_logs`), how many last steps no
validation sees (:func:`unvalidated_tail`), and validation loaders whose passes leave the
training's random state alone (:func:`validation_loader`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.data import DataLoader

__all__ = ["unvalidated_tail", "validation_loader", "writes_step_logs"]


def writes_step_logs(trainer: Any) -> bool:
    """Whether the training step running now is one whose logged values the loggers write.

    Lightning writes step metrics every ``log_every_n_steps`` optimiser steps, counted from 1
    (the step about to finish is ``global_step + 1``), and drops the others; but every
    ``self.log`` still costs about a millisecond of bookkeeping (the generator logs 38 loss terms a
    step): a module logs its breakdown only when this is True (the progress bar's loss every step). A test of each package reads the
    terms back from the CSV log, so a Lightning that counts otherwise fails it.
    """
    every = int(getattr(trainer, "log_every_n_steps", 0) or 0)
    return every > 0 and (int(trainer.global_step) + 1) % every == 0


def validation_loader(dataset: Any, **kwargs: Any) -> DataLoader:
    """A ``DataLoader`` for validation whose passes leave torch's global random state as it was.

    Every DataLoader iterator draws a base seed for its workers from the loader's ``generator``,
    or from the global generator when it has none, even with no workers: each validation pass
    would then shift every later random draw of the training (dropout masks, crops, quantizer
    dropout), so how often a run validates would change the model it trains.
    With a private generator the draw is its own.
    """
    return DataLoader(dataset, generator=torch.Generator(), **kwargs)


def unvalidated_tail(
    max_steps: Any, val_check_interval: Any, check_val_every_n_epoch: Any, limit_val_batches: Any = None
) -> int:
    """How many of a run's last training steps no validation sees (0 when the last step is validated).

    The arguments are the Trainer's settings of those names. With ``val_check_interval`` an
    integer number of steps and ``check_val_every_n_epoch`` None (how every SeMoCo config
    validates), Lightning validates after each multiple of the interval and not at the end of
    training: the steps after the last multiple are trained and never validated, so the best
    checkpoint cannot be one of them. Any other schedule, or no step budget, gives 0.
    :class:`semoco_motion.train.progress.ProgressLog` says so when training starts.
    """
    if check_val_every_n_epoch is not None or limit_val_batches == 0:
        return 0
    if not all(
        isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (max_steps, val_check_interval)
    ):
        return 0
    return max_steps % val_check_interval
