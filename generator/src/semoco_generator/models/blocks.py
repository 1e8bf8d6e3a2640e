"""Transformer blocks shared by both axes: RMSNorm, RoPE, grouped-query attention with a KV cache, SwiGLU.

Every block is pre-norm and bias-free (docs/reference.md, "Dual-axis
generator": "pre-norm RMSNorm, SwiGLU, rotary embeddings (base 1e6), QK-norm
(RMSNorm on q and k per head, before RoPE), grouped-query attention, no
biases, no dropout"). ``dropout`` (default 0, the paper's) drops the attention
and FFN outputs before each residual add during training only: not in the
paper, for the tiny demo model, which overfits its few hundred captioned clips.

Attention runs through :func:`torch.nn.functional.scaled_dot_product_attention`.
The caller passes either a boolean mask ``[B, 1, S_q, S_k]`` (True = may
attend; the temporal axis, whose text/motion structure is not plain causal)
or ``is_causal=True`` (the depth axis), so that a GPU can pick its flash
kernel where the structure allows. Grouped-query attention lets each KV head
serve a contiguous group of ``heads / kv_heads`` query heads (the layout of
``repeat_interleave`` on the head axis, which ``enable_gqa`` uses).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class RotaryEmbedding(nn.Module):
    """Rotary position embedding (rotate-half form) with per-row positions.

    Positions come in per row (``[B, S]``) rather than as one range, so that a
    row whose caption is shorter than the batch's longest still places its
    BOS and packets at the positions it would have alone (reference.md
    pitfalls: left or right padding must not change positions), and a cached
    step continues from the tokens already cached.
    """

    def __init__(self, head_dim: int, max_positions: int, base: float) -> None:
        super().__init__()
        if head_dim % 2:
            raise ValueError(f"RoPE needs an even head dim, got {head_dim}")
        inv_freq = 1.0 / (base ** (torch.arange(0, head_dim, 2, dtype=torch.float64) / head_dim))
        angles = torch.arange(max_positions, dtype=torch.float64)[:, None] * inv_freq[None]
        # not persistent: derived from the config, so exports hold no copy of them
        self.register_buffer("cos", angles.cos().float(), persistent=False)
        self.register_buffer("sin", angles.sin().float(), persistent=False)

    def forward(self, x: Tensor, positions: Tensor) -> Tensor:
        """Rotate ``x [B, H, S, D]`` by ``positions [B, S]`` (long)."""
        cos = self.cos[positions].unsqueeze(1).to(x.dtype)  # [B, 1, S, D/2]
        sin = self.sin[positions].unsqueeze(1).to(x.dtype)
        x1, x2 = x.chunk(2, dim=-1)
        return torch.cat((x1 * cos - x2 * sin, x2 * cos + x1 * sin), dim=-1)


class KVCache:
    """Keys and values of one attention layer for incremental decoding.

    ``k``, ``v``: ``[B, kv_heads, capacity, head_dim]``; slots ``0 .. length-1``
    are filled. All rows advance together (one slot per step); which slots a
    row may attend to is the caller's mask (the temporal axis keeps a
    ``[B, capacity]`` validity mask beside its caches).
    """

    def __init__(self, batch: int, kv_heads: int, capacity: int, head_dim: int, device, dtype) -> None:
        self.k = torch.zeros(batch, kv_heads, capacity, head_dim, device=device, dtype=dtype)
        self.v = torch.zeros_like(self.k)
        self.length = 0

    @property
    def capacity(self) -> int:
        return self.k.shape[2]

    def append(self, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """Store ``k, v [B, KV, S, D]`` after the filled slots; return all filled keys and values."""
        s = k.shape[2]
        if self.length + s > self.capacity:
            raise RuntimeError(f"KV cache full: {self.length} + {s} > {self.capacity}")
        self.k[:, :, self.length : self.length + s] = k
        self.v[:, :, self.length : self.length + s] = v
        self.length += s
        return self.k[:, :, : self.length], self.v[:, :, : self.length]

    def select(self, rows: Tensor) -> None:
        """Keep only ``rows`` (long ``[B']``) of the batch."""
        self.k, self.v = self.k[rows], self.v[rows]


class Attention(nn.Module):
    """Grouped-query self-attention with QK-norm and RoPE: ``[B, S, W] -> [B, S, W]``."""

    def __init__(self, width: int, heads: int, kv_heads: int, head_dim: int, eps: float) -> None:
        super().__init__()
        self.heads, self.kv_heads, self.head_dim = heads, kv_heads, head_dim
        self.q_proj = nn.Linear(width, heads * head_dim, bias=False)
        self.k_proj = nn.Linear(width, kv_heads * head_dim, bias=False)
        self.v_proj = nn.Linear(width, kv_heads * head_dim, bias=False)
        self.o_proj = nn.Linear(heads * head_dim, width, bias=False)
        self.q_norm = nn.RMSNorm(head_dim, eps=eps)
        self.k_norm = nn.RMSNorm(head_dim, eps=eps)

    def forward(
        self,
        x: Tensor,
        rope: RotaryEmbedding,
        positions: Tensor,
        mask: Tensor | None = None,
        is_causal: bool = False,
        cache: KVCache | None = None,
    ) -> Tensor:
        b, s, _ = x.shape
        q = self.q_proj(x).view(b, s, self.heads, self.head_dim).transpose(1, 2)
        k = self.k_proj(x).view(b, s, self.kv_heads, self.head_dim).transpose(1, 2)
        v = self.v_proj(x).view(b, s, self.kv_heads, self.head_dim).transpose(1, 2)
        q = rope(self.q_norm(q), positions)
        k = rope(self.k_norm(k), positions)
        if cache is not None:
            k, v = cache.append(k, v)
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=mask,
            is_causal=is_causal and mask is None,
            enable_gqa=self.heads != self.kv_heads,
        )
        return self.o_proj(out.transpose(1, 2).reshape(b, s, self.heads * self.head_dim))


class SwiGLU(nn.Module):
    """``down(silu(gate(x)) * up(x))``: ``[B, S, W] -> [B, S, W]``."""

    def __init__(self, width: int, hidden: int) -> None:
        super().__init__()
        self.gate = nn.Linear(width, hidden, bias=False)
        self.up = nn.Linear(width, hidden, bias=False)
        self.down = nn.Linear(hidden, width, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        return self.down(F.silu(self.gate(x)) * self.up(x))


class TransformerBlock(nn.Module):
    """Pre-norm block: ``x + drop(attn(norm(x)))``, then ``x + drop(ffn(norm(x)))``."""

    def __init__(
        self, width: int, heads: int, kv_heads: int, head_dim: int, ffn: int, eps: float, dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.attn_norm = nn.RMSNorm(width, eps=eps)
        self.attn = Attention(width, heads, kv_heads, head_dim, eps)
        self.ffn_norm = nn.RMSNorm(width, eps=eps)
        self.ffn = SwiGLU(width, ffn)
        # Identity at 0 so that the paper's models hold no extra module
        self.drop = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    def forward(
        self,
        x: Tensor,
        rope: RotaryEmbedding,
        positions: Tensor,
        mask: Tensor | None = None,
        is_causal: bool = False,
        cache: KVCache | None = None,
    ) -> Tensor:
        x = x + self.drop(self.attn(self.attn_norm(x), rope, positions, mask, is_causal, cache))
        return x + self.drop(self.ffn(self.ffn_norm(x)))


def init_weights(module: nn.Module, std: float, num_layers: int) -> None:
    """Normal(0, std) for linear and embedding weights; residual output projections scaled by
    ``1 / sqrt(2 * num_layers)`` so that the residual stream's variance does not grow with depth."""
    for name, m in module.named_modules():
        if isinstance(m, nn.Linear | nn.Embedding):
            scale = 1.0 / math.sqrt(2 * num_layers) if name.endswith(("o_proj", "ffn.down")) else 1.0
            nn.init.normal_(m.weight, mean=0.0, std=std * scale)
