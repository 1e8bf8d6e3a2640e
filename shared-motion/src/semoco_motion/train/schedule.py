"""The learning-rate schedule every trainer of the project shares, and the AdamW optimiser it steps.

:func:`warmup_cosine` is the per-step factor (linear warm-up, then cosine decay);
:func:`adamw_warmup_cosine` builds a LightningModule's ``configure_optimizers`` result from it, after
:func:`check_adamw_settings` refuses settings AdamW cannot train with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch

from semoco_motion.errors import MotionInputError

__all__ = ["adamw_warmup_cosine", "check_adamw_settings", "warmup_cosine"]


def warmup_cosine(step: int, warmup_steps: int, total_steps: int, min_ratio: float = 0.0) -> float:
    """Learning-rate factor: linear warm-up over ``warmup_steps``, then cosine decay to ``min_ratio``."""
    if warmup_steps > 0 and step < warmup_steps:
        return (step + 1) / warmup_steps
    span = max(1, total_steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / span)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def adamw_warmup_cosine(
    parameters: Any,
    lr: float,
    betas: tuple[float, float],
    weight_decay: float,
    warmup_steps: int,
    min_lr_ratio: float,
    max_steps: int,
) -> dict[str, Any]:
    """A LightningModule's ``configure_optimizers`` result: AdamW, stepped by a warm-up + cosine factor.

    The factor is :func:`warmup_cosine` over ``max_steps``
    (the Trainer's; both papers' schedules are per step).

    Raises:
        MotionInputError: a setting :func:`check_adamw_settings` refuses.
    """
    check_adamw_settings(lr, betas, weight_decay, max_steps)
    optimizer = torch.optim.AdamW(parameters, lr=lr, betas=betas, weight_decay=weight_decay)
    total = int(max_steps)

    def factor(step: int) -> float:
        return warmup_cosine(step, warmup_steps, total, min_lr_ratio)

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


def check_adamw_settings(
    lr: float,
    betas: Sequence[float],
    weight_decay: float,
    max_steps: int | None = None,
    section: str = "model",
) -> None:
    """Refuse settings AdamW (and the cosine over ``max_steps``, unless None) cannot train with.

    ``section`` is the config section that holds them, for the message.

    Raises:
        MotionInputError: ``lr`` not a positive number, ``betas`` not two numbers in
            ``[0, 1)``, ``weight_decay`` not a number >= 0, or ``max_steps`` unset (the
            cosine needs the step budget).
    """

    def number(v: Any) -> float:
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan

    if not (math.isfinite(number(lr)) and number(lr) > 0):
        raise MotionInputError(f"{section}.lr {lr}: must be a positive number")
    if not (isinstance(betas, Sequence) and len(betas) == 2 and all(0 <= number(b) < 1 for b in betas)):
        raise MotionInputError(f"{section}.betas {betas}: must be two numbers in [0, 1)")
    if not (math.isfinite(number(weight_decay)) and number(weight_decay) >= 0):
        raise MotionInputError(f"{section}.weight_decay {weight_decay}: must be a number >= 0")
    if max_steps is not None and int(max_steps) <= 0:
        given = "" if int(max_steps) == -1 else f" (got {max_steps})"  # -1: Lightning's "unset"
        raise MotionInputError(
            f"set trainer.max_steps to a positive number of steps{given}: the cosine schedule needs the step budget"
        )
