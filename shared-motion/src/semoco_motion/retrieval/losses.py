"""The TMR-SOMA training objective (paper sup:tmr-soma, "Initialization and adaptation").

total = 1.0 reconstruction (text->motion and motion->motion decodes, SmoothL1)
      + 0.1 symmetric InfoNCE on L2-normalised reparameterised samples,
            learnable logit scale (initial temperature 0.1), near-duplicate
            negatives masked out
      + 1e-5 SmoothL1 between the text and motion means
      + 1e-5 KL of both posteriors to N(0, I)
      + 1e-5 cross-modal KL, text->motion and motion->text
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from semoco_motion.errors import MotionInputError

#: CLIP's cap on the logit scale (temperature >= 0.01) keeps the InfoNCE from collapsing.
MAX_LOGIT_SCALE = math.log(100.0)


@dataclass
class LossConfig:
    """Loss weights and the near-duplicate rule (defaults: the paper's)."""

    recon: float = 1.0
    contrastive: float = 0.1
    latent: float = 1e-5
    kl: float = 1e-5
    cross_kl: float = 1e-5
    #: Two captions whose mean-pooled text features have a cosine above this are
    #: treated as the same text: not negatives of each other.
    duplicate_cosine: float = 0.95

    @classmethod
    def from_dict(cls, data: dict) -> LossConfig:
        known = {f.name for f in fields(cls)}
        if set(data) - known:
            raise MotionInputError(
                f"unknown loss settings {sorted(set(data) - known)}; known: {sorted(known)}"
            )
        return cls(**data)


class LossOutput(NamedTuple):
    total: Tensor
    terms: dict[str, Tensor]


def reparameterize(mu: Tensor, logvar: Tensor) -> Tensor:
    """A sample of N(mu, exp(logvar)) differentiable in both."""
    return mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)


def gaussian_kl(mu_q: Tensor, logvar_q: Tensor, mu_p: Tensor, logvar_p: Tensor) -> Tensor:
    """Mean over batch and dimensions of KL(q || p) for diagonal Gaussians."""
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p) ** 2) / logvar_p.exp() - 1.0).mean()


def masked_smooth_l1(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """SmoothL1 ``[B, T, F]`` averaged over the valid frames (``mask [B, T]``) and channels."""
    err = F.smooth_l1_loss(pred, target, reduction="none").mean(-1)
    return (err * mask).sum() / mask.sum().clamp_min(1)


def info_nce(
    text_z: Tensor, motion_z: Tensor, logit_scale: Tensor, same_text: Tensor | None = None
) -> Tensor:
    """Symmetric InfoNCE of paired latents ``[B, D]`` (L2-normalised here).

    ``same_text [B, B]`` bool marks pairs whose captions count as the same
    text; those off-diagonal entries leave the softmax denominators, so a
    duplicate caption elsewhere in the batch is not pushed away as a negative.
    """
    t = F.normalize(text_z, dim=-1)
    m = F.normalize(motion_z, dim=-1)
    logits = logit_scale.clamp(max=MAX_LOGIT_SCALE).exp() * (t @ m.T)
    if same_text is not None:
        eye = torch.eye(len(t), dtype=torch.bool, device=t.device)
        logits = logits.masked_fill(same_text & ~eye, float("-inf"))
    target = torch.arange(len(t), device=t.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


def near_duplicates(pooled: Tensor, normalized_captions: list[str], threshold: float) -> Tensor:
    """``[B, B]`` bool: identical normalised captions or pooled-feature cosine above ``threshold``."""
    p = F.normalize(pooled.float(), dim=-1)
    dup = (p @ p.T) > threshold
    ids = {c: i for i, c in enumerate(dict.fromkeys(normalized_captions))}
    code = torch.tensor([ids[c] for c in normalized_captions], device=pooled.device)
    return dup | (code[:, None] == code[None, :])


def normalize_caption(caption: str) -> str:
    """Lower case, letters and digits only, single spaces: "A man walks." == "a man walks"."""
    kept = "".join(ch if ch.isalnum() else " " for ch in caption.lower())
    return " ".join(kept.split())


def tmr_loss(
    cfg: LossConfig,
    decode,
    motion: Tensor,
    motion_mask: Tensor,
    text_dist: tuple[Tensor, Tensor],
    motion_dist: tuple[Tensor, Tensor],
    logit_scale: Tensor,
    same_text: Tensor | None = None,
    sample: bool = True,
) -> LossOutput:
    """The weighted objective and its terms.

    Args:
        decode: ``(z [B, D], mask [B, T]) -> features [B, T, 186]``, the motion decoder.
        motion: normalised target features ``[B, T, 186]``; ``motion_mask [B, T]``.
        text_dist, motion_dist: ``(mu, logvar)`` ``[B, D]`` of the two encoders.
        sample: reparameterised samples (training) or the means (validation).
    """
    (mu_t, lv_t), (mu_m, lv_m) = text_dist, motion_dist
    z_t = reparameterize(mu_t, lv_t) if sample else mu_t
    z_m = reparameterize(mu_m, lv_m) if sample else mu_m
    recon = masked_smooth_l1(decode(z_t, motion_mask), motion, motion_mask) + masked_smooth_l1(
        decode(z_m, motion_mask), motion, motion_mask
    )
    zeros = torch.zeros_like(mu_t)
    terms = {
        "recon": recon,
        "contrastive": info_nce(z_t, z_m, logit_scale, same_text),
        "latent": F.smooth_l1_loss(mu_t, mu_m),
        "kl": gaussian_kl(mu_t, lv_t, zeros, zeros) + gaussian_kl(mu_m, lv_m, zeros, zeros),
        "cross_kl": gaussian_kl(mu_t, lv_t, mu_m, lv_m) + gaussian_kl(mu_m, lv_m, mu_t, lv_t),
    }
    total = sum(getattr(cfg, name) * value for name, value in terms.items())
    return LossOutput(total, terms)
