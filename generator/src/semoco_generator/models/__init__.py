"""The dual-axis model: config, transformer blocks, temporal axis, code predictor (depth axis)."""

from semoco_generator.models.blocks import Attention, KVCache, RotaryEmbedding, SwiGLU, TransformerBlock
from semoco_generator.models.code_predictor import CodePredictor
from semoco_generator.models.config import GeneratorConfig
from semoco_generator.models.model import DualAxisInputs, DualAxisLM, DualAxisOutput
from semoco_generator.models.temporal import TemporalCache, TemporalTransformer

__all__ = [
    "Attention",
    "CodePredictor",
    "DualAxisInputs",
    "DualAxisLM",
    "DualAxisOutput",
    "GeneratorConfig",
    "KVCache",
    "RotaryEmbedding",
    "SwiGLU",
    "TemporalCache",
    "TemporalTransformer",
    "TransformerBlock",
]
