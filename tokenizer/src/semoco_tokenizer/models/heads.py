"""The training-only semantic head G and its loss (paper eq. semantic-alignment).

G maps the sequence of quantized semantic embeddings of a training window
(16 packets for the 64-frame windows of the paper) to one unit vector that
is compared with the frozen teacher's 256-D window descriptor. It is not
needed to encode or decode and an export may drop it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class SemanticHead(nn.Module):
    """Linear -> GELU -> Linear per packet, mask-aware mean over the window, L2 normalisation."""

    def __init__(self, in_dim: int = 512, hidden_dim: int = 512, out_dim: int = 256) -> None:
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, out_dim)

    def forward(self, semantic: Tensor, mask: Tensor | None = None) -> Tensor:
        """Window descriptors.

        Args:
            semantic: ``[B, T, D]`` quantized semantic embeddings of a window.
            mask: ``[B, T]`` bool, true at real packets; padded packets do
                not enter the mean.

        Returns:
            ``[B, out_dim]`` unit vectors.
        """
        per_packet = self.fc2(F.gelu(self.fc1(semantic)))
        if mask is None:
            pooled = per_packet.mean(1)
        else:
            w = mask.to(per_packet.dtype)[..., None]
            pooled = (per_packet * w).sum(1) / w.sum(1).clamp_min(1.0)
        return F.normalize(pooled, dim=-1, eps=1e-8)


def semantic_loss(prediction: Tensor, teacher: Tensor, weight: Tensor | None = None) -> Tensor:
    """``1 - cos(G(z_sem), sg[teacher])``, averaged over windows (eq. semantic-alignment).

    Args:
        prediction: ``[B, C]`` head output.
        teacher: ``[B, C]`` frozen teacher descriptors; detached here (the
            stop-gradient of the equation) and re-normalised, so that a
            teacher that is only nearly unit does not change the loss scale.
        weight: optional ``[B]`` window weights (0 drops a window that has
            no teacher descriptor).

    Returns:
        scalar loss in [0, 2].
    """
    if prediction.shape != teacher.shape:
        raise ValueError(f"prediction {tuple(prediction.shape)} and teacher {tuple(teacher.shape)} differ")
    cos = F.cosine_similarity(prediction.float(), teacher.detach().float(), dim=-1, eps=1e-8)
    loss = 1.0 - cos
    if weight is None:
        return loss.mean()
    w = weight.to(loss.dtype)
    return (loss * w).sum() / w.sum().clamp_min(torch.finfo(loss.dtype).tiny)
