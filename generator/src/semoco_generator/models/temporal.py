"""The temporal axis: one transformer step per 12.5 Hz packet, conditioned on text.

Sequence (paper, "Dual-axis motion language model")::

    [ text tokens (L) | motion BOS | p_0 p_1 ... p_{T-1} ]

    text   attends to valid text, bidirectionally; never to motion
    motion attends to all valid text, and causally to motion (BOS included)

A packet enters as the sum of its 16 per-codebook embeddings. Text token
features are L2-normalised per token, then projected to the width; a row
whose text is dropped (classifier-free guidance) holds the learned null-text
token alone, with a valid length of 1. Padded text slots are invisible to
every query.

Outputs are the states at BOS and at every packet, ``h_0 .. h_T``: state
``h_t`` has seen packets ``< t`` only, so it predicts packet ``t``
(reference.md pitfall "dual-axis off-by-one": packet t's own embedding
enters at the next position).

Positions (RoPE) are per row: text token i sits at i, BOS at the row's text
length l, packet t at l + 1 + t, whatever the longest caption of the batch;
a cached step continues from the row's last position, so training and
KV-cached sampling place every token identically.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_generator.models.blocks import KVCache, RotaryEmbedding, TransformerBlock
from semoco_generator.models.config import GeneratorConfig


@dataclass
class TemporalCache:
    """Incremental state of the temporal axis for a batch of rows.

    ``layers`` hold one :class:`KVCache` per block; ``key_valid [B, capacity]``
    marks the slots a motion query may attend to (valid text, BOS, packets);
    ``next_position [B]`` is each row's RoPE position for the next packet.
    """

    layers: list[KVCache]
    key_valid: Tensor
    next_position: Tensor

    @property
    def length(self) -> int:
        return self.layers[0].length

    def select(self, rows: Tensor) -> None:
        """Keep only ``rows`` (long ``[B']``)."""
        for c in self.layers:
            c.select(rows)
        self.key_valid, self.next_position = self.key_valid[rows], self.next_position[rows]


class TemporalTransformer(nn.Module):
    """Text + packets -> temporal states ``[B, T + 1, width]`` (final-normed)."""

    def __init__(self, config: GeneratorConfig) -> None:
        super().__init__()
        c = self.config = config
        self.packet_embeddings = nn.ModuleList(nn.Embedding(k, c.width) for k in c.codebook_sizes)
        self.bos = nn.Parameter(torch.zeros(c.width))
        if c.text_conditioned:
            self.text_proj = nn.Linear(c.text_dim, c.width, bias=False)
            self.null_text = nn.Parameter(torch.zeros(c.width))
        self.rope = RotaryEmbedding(c.head_dim, c.max_seq_len, c.rope_base)
        self.blocks = nn.ModuleList(
            TransformerBlock(c.width, c.heads, c.kv_heads, c.head_dim, c.ffn, c.norm_eps, c.dropout)
            for _ in range(c.layers)
        )
        self.norm = nn.RMSNorm(c.width, eps=c.norm_eps)

    # --- inputs ------------------------------------------------------------------------

    def embed_packets(self, codes: Tensor) -> Tensor:
        """``codes [B, T, 16]`` long -> ``[B, T, width]``: the sum of the per-codebook embeddings."""
        return sum(emb(codes[..., i]) for i, emb in enumerate(self.packet_embeddings))

    def embed_text(
        self, batch: int, text: Tensor | None, text_mask: Tensor | None, drop_text: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """Token features ``[B, L, C]`` -> ``(tokens [B, L', width], valid [B, L'])``.

        Rows in ``drop_text [B]`` hold the null-text token alone. ``L' = 0``
        for the predictor; at least 1 otherwise.
        """
        c = self.config
        if not c.text_conditioned:
            if text is not None:
                raise ValueError("this model has no text path (text_conditioned=False) but was given text")
            return self.bos.new_zeros(batch, 0, c.width), torch.zeros(
                batch, 0, dtype=torch.bool, device=self.bos.device
            )
        if text is None:
            raise ValueError("a text-conditioned model needs text features (or drop_text for every row)")
        if text.shape[-1] != c.text_dim:
            raise ValueError(f"text features are {text.shape[-1]}-D, the model expects {c.text_dim}")
        b = text.shape[0]
        text, text_mask = text[:, : c.max_text_tokens], text_mask[:, : c.max_text_tokens].bool()
        if text.shape[1] == 0:  # every row dropped: keep one slot for the null token
            text, text_mask = text.new_zeros(b, 1, c.text_dim), text_mask.new_zeros(b, 1)
        tokens = self.text_proj(F.normalize(text.to(self.text_proj.weight.dtype), dim=-1))
        valid = text_mask
        # always through the null token when drop_text is given, even if no row is dropped: under DDP
        # every parameter must take part in every step's graph (and no host sync is needed)
        if drop_text is not None:
            drop = drop_text.bool().to(tokens.device)
            null_row = torch.zeros_like(tokens)
            null_row[:, 0] = self.null_text.to(tokens.dtype)
            tokens = torch.where(drop[:, None, None], null_row, tokens)
            only_first = torch.zeros_like(valid)
            only_first[:, 0] = True
            valid = torch.where(drop[:, None], only_first, valid)
        if not bool(valid[:, 0].all()):
            raise ValueError("every text row needs at least one valid token (a prefix mask)")
        return tokens, valid

    # --- full forward ------------------------------------------------------------------

    def forward(
        self,
        codes: Tensor,
        code_mask: Tensor,
        text: Tensor | None = None,
        text_mask: Tensor | None = None,
        drop_text: Tensor | None = None,
    ) -> Tensor:
        """States ``h_0 .. h_T`` ``[B, T + 1, width]`` for ``codes [B, T, 16]`` (valid where ``code_mask``)."""
        b, t = codes.shape[:2]
        tokens, text_valid = self.embed_text(b, text, text_mask, drop_text)
        ell = tokens.shape[1]
        if ell + 1 + t > self.config.max_seq_len:
            raise ValueError(
                f"sequence of {ell} text + 1 + {t} packets exceeds max_seq_len {self.config.max_seq_len}"
            )
        x = torch.cat([tokens, self.bos.to(tokens.dtype).expand(b, 1, -1), self.embed_packets(codes)], dim=1)
        text_len = text_valid.sum(1)  # [B]
        steps = torch.arange(t + 1, device=x.device)
        positions = torch.cat(
            [torch.arange(ell, device=x.device).expand(b, ell), text_len[:, None] + steps[None]], dim=1
        )
        mask = self.attention_mask(text_valid, t + 1) if ell else None
        for block in self.blocks:
            x = block(x, self.rope, positions, mask=mask, is_causal=mask is None)
        return self.norm(x[:, ell:])

    @staticmethod
    def attention_mask(text_valid: Tensor, motion_len: int) -> Tensor:
        """The paper's block mask ``[B, 1, L + M, L + M]`` (True = may attend), built once per batch.

        Key j is visible to query i when j is valid text, or when both are
        motion (BOS or a packet) and j <= i. Text queries (padded ones
        included, whose outputs nobody reads) therefore see valid text only.
        """
        b, ell = text_valid.shape
        s = ell + motion_len
        idx = torch.arange(s, device=text_valid.device)
        is_motion = idx >= ell
        causal_motion = is_motion[:, None] & is_motion[None, :] & (idx[None, :] <= idx[:, None])  # [S, S]
        key_text = torch.cat([text_valid, text_valid.new_zeros(b, motion_len)], dim=1)  # [B, S]
        return (causal_motion[None] | key_text[:, None, :]).unsqueeze(1)

    # --- incremental decoding ----------------------------------------------------------

    def new_cache(self, batch: int, capacity: int) -> TemporalCache:
        """An empty cache for ``batch`` rows and ``capacity`` slots (text + BOS + packets)."""
        c, p = self.config, self.bos
        if capacity > c.max_seq_len:
            raise ValueError(f"cache of {capacity} slots exceeds max_seq_len {c.max_seq_len}")
        layers = [KVCache(batch, c.kv_heads, capacity, c.head_dim, p.device, p.dtype) for _ in self.blocks]
        return TemporalCache(
            layers,
            torch.zeros(batch, capacity, dtype=torch.bool, device=p.device),
            torch.zeros(batch, dtype=torch.long, device=p.device),
        )

    def prefill(
        self,
        cache: TemporalCache,
        batch: int,
        text: Tensor | None = None,
        text_mask: Tensor | None = None,
        drop_text: Tensor | None = None,
    ) -> Tensor:
        """Run ``[text | BOS]`` into an empty cache; return ``h_0 [B, width]`` (the state at BOS)."""
        if cache.length:
            raise RuntimeError("prefill needs an empty cache")
        tokens, text_valid = self.embed_text(batch, text, text_mask, drop_text)
        ell = tokens.shape[1]
        x = torch.cat([tokens, self.bos.to(tokens.dtype).expand(batch, 1, -1)], dim=1)
        text_len = text_valid.sum(1)
        positions = torch.cat(
            [torch.arange(ell, device=x.device).expand(batch, ell), text_len[:, None]], dim=1
        )
        mask = self.attention_mask(text_valid, 1) if ell else None
        for block, layer_cache in zip(self.blocks, cache.layers, strict=True):
            x = block(x, self.rope, positions, mask=mask, is_causal=False, cache=layer_cache)
        cache.key_valid[:, :ell] = text_valid
        cache.key_valid[:, ell] = True
        cache.next_position = text_len + 1
        return self.norm(x[:, -1])

    def step(self, cache: TemporalCache, codes: Tensor) -> Tensor:
        """Append one packet per row (``codes [B, 16]``); return the state after it ``[B, width]``."""
        x = self.embed_packets(codes[:, None])  # [B, 1, W]
        slot = cache.length
        cache.key_valid[:, slot] = True
        mask = cache.key_valid[:, None, None, : slot + 1]  # [B, 1, 1, S]: valid text and all motion so far
        positions = cache.next_position[:, None]
        for block, layer_cache in zip(self.blocks, cache.layers, strict=True):
            x = block(x, self.rope, positions, mask=mask, cache=layer_cache)
        cache.next_position = cache.next_position + 1
        return self.norm(x[:, 0])
