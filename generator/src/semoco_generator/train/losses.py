"""The dual-axis generator's training objective (paper eq. sup-generator-objective).

    L = 1.5 CE(q_sem) + lambda_code(step) * SUM_{i=1..15} w_i CE(q_kin_i) + 1.0 BCE(EOS)

with ``w = (1.2, 1.0 x 10, 0.7 x 4)`` and ``lambda_code`` ramped linearly from
0 to 0.3 over the first 5,000 steps. The weighted level terms are SUMMED, not
averaged (the weights add up to 14; reference.md "Dual-axis generator").
Every cross-entropy is a mean over the valid packets of the batch (``code_mask``),
the EOS term a mean over the valid temporal positions (``eos_mask``, which
leaves out the end of a truncated clip). Teacher forcing on both axes: the
model's logits come from the ground-truth history (see ``DualAxisLM.forward``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

#: Level weights w_1 .. w_15 of the kinematic cross-entropies (paper eq. sup-generator-objective).
PAPER_LEVEL_WEIGHTS: tuple[float, ...] = (1.2,) + (1.0,) * 10 + (0.7,) * 4


@dataclass(frozen=True)
class GeneratorLossWeights:
    """Weights of the generator objective; the defaults are the paper's.

    Attributes:
        semantic: weight of CE(q_sem) (1.5).
        lambda_code: final weight of the summed kinematic term (0.3).
        lambda_code_ramp_steps: steps over which ``lambda_code`` rises linearly from 0 (5,000;
            0 switches the ramp off).
        eos: weight of BCE(EOS) (1.0).
        level_weights: w_1 .. w_15, one per kinematic level.
    """

    semantic: float = 1.5
    lambda_code: float = 0.3
    lambda_code_ramp_steps: int = 5000
    eos: float = 1.0
    level_weights: tuple[float, ...] = PAPER_LEVEL_WEIGHTS

    def __post_init__(self) -> None:
        object.__setattr__(self, "level_weights", tuple(float(w) for w in self.level_weights))
        if self.lambda_code_ramp_steps < 0:
            raise ValueError(f"lambda_code_ramp_steps must be >= 0, got {self.lambda_code_ramp_steps}")

    def code_weight(self, step: int) -> float:
        """``lambda_code`` at optimisation step ``step`` (0 at step 0, full from the ramp's end on)."""
        if self.lambda_code_ramp_steps <= 0:
            return self.lambda_code
        return self.lambda_code * min(1.0, max(0, step) / self.lambda_code_ramp_steps)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["level_weights"] = list(self.level_weights)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> GeneratorLossWeights:
        """Field overrides on the paper's defaults; unknown keys raise ValueError."""
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        if set(data) - known:
            raise ValueError(f"unknown loss weight keys {sorted(set(data) - known)}; known: {sorted(known)}")
        return cls(**data)


def _masked_ce(logits: Tensor, targets: Tensor) -> tuple[Tensor, Tensor]:
    """Mean cross-entropy and accuracy of ``logits [N, K]`` against ``targets [N]`` (float32)."""
    logits = logits.float()
    ce = F.cross_entropy(logits, targets)
    acc = (logits.argmax(-1) == targets).float().mean()
    return ce, acc


def generator_loss(
    output: Any, batch: dict[str, Any], step: int, weights: GeneratorLossWeights | None = None
) -> dict[str, Tensor]:
    """The objective and its parts for one batch.

    Args:
        output: a ``DualAxisOutput``: ``semantic_logits [B, T, K_0]``,
            ``kinematic_logits [B, T, 15, K_1]``, ``eos_logits [B, T + 1]``.
        batch: ``codes`` long ``[B, T, 16]``, ``code_mask`` bool ``[B, T]``,
            ``eos_target`` float ``[B, T + 1]``, ``eos_mask`` bool ``[B, T + 1]``.
        step: the optimisation step (drives the ``lambda_code`` ramp).
        weights: the paper's weights by default.

    Returns:
        ``total`` (the loss to minimise), ``semantic`` (CE of q_sem), ``code`` (the weighted sum
        SUM w_i CE_i, before ``lambda_code``), ``lambda_code``, ``eos`` (BCE), ``ce/kinNN`` and
        ``acc/kinNN`` per kinematic level (NN = 01 .. 15), ``acc/semantic``, ``acc/eos`` (threshold
        0.5 over every valid position) and, when the batch has an EOS target, ``acc/eos_end``
        (the same at the positions whose target is 1). All scalars; only ``total`` carries a
        gradient that matters (the others are detached).
    """
    w = weights or GeneratorLossWeights()
    codes, mask = batch["codes"], batch["code_mask"]
    kin_logits = output.kinematic_logits
    levels = kin_logits.shape[2]
    if levels != len(w.level_weights):
        raise ValueError(
            f"{levels} kinematic levels in the model output but {len(w.level_weights)} level weights"
        )
    if codes.shape[-1] != levels + 1:
        raise ValueError(f"codes have {codes.shape[-1]} columns; the model predicts 1 + {levels}")
    valid_codes = codes[mask]  # [N, 16]: every valid packet of the batch
    sem_ce, sem_acc = _masked_ce(output.semantic_logits[mask], valid_codes[:, 0])
    kin = kin_logits[mask]  # [N, 15, K_1]
    terms: dict[str, Tensor] = {}
    code = sem_ce.new_zeros(())
    for i in range(levels):
        ce, acc = _masked_ce(kin[:, i], valid_codes[:, i + 1])
        code = code + w.level_weights[i] * ce  # a weighted SUM over the levels (the paper's eq.)
        terms[f"ce/kin{i + 1:02d}"] = ce.detach()
        terms[f"acc/kin{i + 1:02d}"] = acc.detach()

    eos_mask = batch["eos_mask"]
    eos_logits = output.eos_logits[eos_mask].float()
    eos_target = batch["eos_target"][eos_mask].float()
    eos = F.binary_cross_entropy_with_logits(eos_logits, eos_target)
    hit = ((eos_logits > 0).float() == eos_target).float()

    lam = w.code_weight(step)
    total = w.semantic * sem_ce + lam * code + w.eos * eos
    out = {
        "total": total,
        "semantic": sem_ce.detach(),
        "code": code.detach(),
        "lambda_code": torch.tensor(lam, device=total.device),
        "eos": eos.detach(),
        "acc/semantic": sem_acc.detach(),
        "acc/eos": hit.mean().detach(),
        **terms,
    }
    positives = eos_target > 0.5
    if bool(positives.any()):
        out["acc/eos_end"] = hit[positives].mean().detach()
    return out
