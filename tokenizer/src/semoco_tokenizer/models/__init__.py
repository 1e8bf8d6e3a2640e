"""SeMoCo codec model code: config, encoder/decoder, quantizers, semantic head."""

from semoco_tokenizer.models.codec import CodecOutput, Decoder, Encoder, ResidualBlock, SeMoCo, pad_to_packets
from semoco_tokenizer.models.config import CodecConfig, LossWeights
from semoco_tokenizer.models.heads import SemanticHead, semantic_loss
from semoco_tokenizer.models.quantizers import (
    EMACodebook,
    QuantizerOutput,
    ResidualVQ,
    RVQOutput,
    SingleChainQuantizer,
    SplitQuantizer,
    build_quantizer,
)

__all__ = [
    "CodecConfig",
    "CodecOutput",
    "Decoder",
    "EMACodebook",
    "Encoder",
    "LossWeights",
    "QuantizerOutput",
    "RVQOutput",
    "ResidualBlock",
    "ResidualVQ",
    "SeMoCo",
    "SemanticHead",
    "SingleChainQuantizer",
    "SplitQuantizer",
    "build_quantizer",
    "pad_to_packets",
    "semantic_loss",
]
