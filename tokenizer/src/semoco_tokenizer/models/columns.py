"""The packet's columns: their names, their codebooks, and the semantic embeddings read from them.

A packet holds one code per column, column 0 the semantic code (split
quantizer) or the first level of the single chain (paper Sec. 3.2).
"""

from __future__ import annotations

import torch
from torch import Tensor

from semoco_tokenizer.models.codec import SeMoCo
from semoco_tokenizer.models.config import CodecConfig
from semoco_tokenizer.models.quantizers import EMACodebook, SplitQuantizer


def packet_codebooks(codec: SeMoCo) -> list[EMACodebook]:
    """The codebook of every packet column, in column order (column 0 = the semantic code)."""
    q = codec.quantizer
    if isinstance(q, SplitQuantizer):
        return [q.semantic, *q.kinematic.codebooks]
    return list(q.chain.codebooks)


def column_names(config: CodecConfig) -> list[str]:
    """Human names of the packet columns: ``semantic, kin1 .. kin15`` (single chain: ``level0 ..``)."""
    if config.quantizer == "split":
        return ["semantic", *(f"kin{i}" for i in range(1, config.num_codes))]
    return [f"level{i}" for i in range(config.num_codes)]


@torch.no_grad()
def semantic_embeddings(codec: SeMoCo, codes: Tensor) -> Tensor:
    """The quantized semantic embeddings z_sem that the head G reads, from packets.

    ``codes [B, T, >= 1]`` -> ``[B, T, latent]``: the projected semantic code
    (split), or the quantized sum of the ``semantic_levels`` prefix (single
    chain). Equal in value to ``CodecOutput.semantic`` of the same packets.
    """
    q = codec.quantizer
    if isinstance(q, SplitQuantizer):
        return q.sem_out(q.semantic.lookup(codes[..., 0].long()))
    n = len(codec.config.semantic_levels)
    return q.chain.decode(codes[..., :n].long())
