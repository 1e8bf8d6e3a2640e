"""The depth axis: the code predictor that fills in the 15 kinematic levels of one packet.

For packet t, given the temporal state ``h_t`` (which has seen packets < t)
and the packet's semantic code, a small causal transformer reads (paper,
"Dual-axis motion language model")::

    position   0           1            2             ...  15
    input      bridge(h_t) emb(q_sem)   emb(q_kin1)   ...  emb(q_kin14)
    predicts   -           q_kin1       q_kin2        ...  q_kin15

with its own input table per position (15 tables: q_sem, q_kin1 .. q_kin14)
and one untied head per level. Position 0's output predicts nothing: q_sem
comes from the temporal axis. Lite bridges its 768-D state to the 1,024-D
depth width with a linear map; Base, already 1,024-D, uses the identity.

The structure is plainly causal, so attention passes ``is_causal`` (a GPU
can use its flash kernel). At most 16 positions: a KV cache saves little
here, but sampling uses one so that each level costs one position.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from semoco_generator.models.blocks import KVCache, RotaryEmbedding, TransformerBlock
from semoco_generator.models.config import GeneratorConfig


class CodePredictor(nn.Module):
    """``h [N, width]`` + packet codes ``[N, 16]`` -> kinematic logits ``[N, 15, K]`` (teacher-forced)."""

    def __init__(self, config: GeneratorConfig) -> None:
        super().__init__()
        c = self.config = config
        d = c.depth_width
        self.bridge = nn.Identity() if c.width == d else nn.Linear(c.width, d, bias=False)
        # input table i embeds column i of the packet (0 = q_sem, i = q_kin_i) at position i + 1
        self.inputs = nn.ModuleList(nn.Embedding(k, d) for k in c.codebook_sizes[: c.num_kinematic])
        self.rope = RotaryEmbedding(c.depth_head_dim, c.num_codes, c.rope_base)
        self.blocks = nn.ModuleList(
            TransformerBlock(
                d, c.depth_heads, c.depth_kv_heads, c.depth_head_dim, c.depth_ffn, c.norm_eps, c.dropout
            )
            for _ in range(c.depth_layers)
        )
        self.norm = nn.RMSNorm(d, eps=c.norm_eps)
        # untied heads, one per kinematic level, as one [15, K, d] weight
        self.heads = nn.Parameter(torch.empty(c.num_kinematic, c.codebook_sizes[1], d))
        nn.init.normal_(self.heads, std=c.init_std)

    def _positions(self, n: int, start: int, length: int, device) -> Tensor:
        return torch.arange(start, start + length, device=device).expand(n, length)

    def forward(self, h: Tensor, codes: Tensor) -> Tensor:
        """Teacher-forced logits of q_kin1 .. q_kin15: ``h [N, width]``, ``codes [N, 16]`` -> ``[N, 15, K]``."""
        n = h.shape[0]
        x = torch.cat(
            [self.bridge(h)[:, None], *(emb(codes[:, i])[:, None] for i, emb in enumerate(self.inputs))],
            dim=1,
        )  # [N, 16, d]
        positions = self._positions(n, 0, x.shape[1], x.device)
        for block in self.blocks:
            x = block(x, self.rope, positions, is_causal=True)
        return torch.einsum("nld,lkd->nlk", self.norm(x[:, 1:]), self.heads.to(x.dtype))

    # --- incremental decoding ----------------------------------------------------------

    def new_cache(self, batch: int) -> list[KVCache]:
        c, p = self.config, self.heads
        return [
            KVCache(batch, c.depth_kv_heads, c.num_codes, c.depth_head_dim, p.device, p.dtype)
            for _ in self.blocks
        ]

    def start(self, cache: list[KVCache], h: Tensor, semantic: Tensor) -> Tensor:
        """Positions 0-1 (``bridge(h) [N, width]``, ``emb(q_sem) [N]``) into an empty cache -> logits of q_kin1 ``[N, K]``."""
        x = torch.stack([self.bridge(h), self.inputs[0](semantic)], dim=1)
        positions = self._positions(h.shape[0], 0, 2, x.device)
        for block, layer_cache in zip(self.blocks, cache, strict=True):
            x = block(x, self.rope, positions, is_causal=True, cache=layer_cache)
        return self.norm(x[:, -1]) @ self.heads[0].to(x.dtype).T

    def step(self, cache: list[KVCache], level: int, code: Tensor) -> Tensor:
        """Feed ``q_kin_level [N]`` (level 1..14) -> logits of ``q_kin_{level+1}`` ``[N, K]``."""
        x = self.inputs[level](code)[:, None]
        positions = self._positions(code.shape[0], level + 1, 1, x.device)
        for block, layer_cache in zip(self.blocks, cache, strict=True):
            x = block(x, self.rope, positions, cache=layer_cache)  # one query sees every cached key
        return self.norm(x[:, 0]) @ self.heads[level].to(x.dtype).T
