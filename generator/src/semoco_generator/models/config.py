"""The dual-axis model's configuration: one typed dataclass with the paper's defaults.

Numbers from the paper's "Dual-axis motion language model" section and its
supplementary generator tables, as collected in docs/reference.md
("Dual-axis generator"):

    ============================  ==========  ==========
    preset                        Lite        Base
    temporal layers / width       12 / 768    24 / 1,024
    query / KV heads (dim 128)    6 / 3       8 / 4
    temporal FFN (SwiGLU)         2,048       2,730
    code predictor                1,024 wide, 5 layers, 8 / 4 heads, FFN 3,072
    bridge into the predictor     768 -> 1,024  identity
    ============================  ==========  ==========

The embedding tables take their sizes from the packet cache
(``packets/meta.json`` ``codebook_sizes``; the paper's codec has 16 x 1,024,
the demo codec 16 x 64) and the text projection from the text features'
width (2,048 for the paper's Flan-T5-XL). ``text_conditioned=False`` is the
motion predictor: the same two axes with no text path at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from semoco_motion.typed_config import config_from_dict, config_to_dict

#: Version tag of ``to_dict`` so that a future layout change is an error, not a silent misread.
CONFIG_FORMAT = "semoco-generator-config/1"


@dataclass(frozen=True)
class GeneratorConfig:
    """Dual-axis model hyper-parameters (defaults = the paper's Lite with Flan-T5-XL features).

    Attributes:
        codebook_sizes: entries of each packet column; column 0 is the semantic
            code q_sem, columns 1.. the kinematic levels q_kin1 .. q_kin15.
        text_dim: width of the frozen text encoder's token features.
        max_text_tokens: text tokens kept per caption (paper: 64).
        text_conditioned: False for the motion predictor (no text, no null token).
        width, layers, heads, kv_heads, head_dim, ffn: the temporal transformer
            (grouped-query attention: ``heads / kv_heads`` query heads per KV head).
        depth_width, depth_layers, depth_heads, depth_kv_heads, depth_ffn: the
            code predictor on the depth axis (its head dim is ``depth_width /
            depth_heads``).
        rope_base: rotary embedding base (1e6 on both axes).
        max_seq_len: longest temporal sequence (text + BOS + packets).
        norm_eps: RMSNorm epsilon.
        null_text_prob: probability with which training replaces a caption by
            the learned null-text token (classifier-free guidance).
        init_std: standard deviation of the weight initialisation.
        dropout: residual dropout in every block of both axes, training only
            (the paper: none; see ``blocks.py``).
    """

    codebook_sizes: tuple[int, ...] = (1024,) * 16
    text_dim: int = 2048
    max_text_tokens: int = 64
    text_conditioned: bool = True
    width: int = 768
    layers: int = 12
    heads: int = 6
    kv_heads: int = 3
    head_dim: int = 128
    ffn: int = 2048
    depth_width: int = 1024
    depth_layers: int = 5
    depth_heads: int = 8
    depth_kv_heads: int = 4
    depth_ffn: int = 3072
    rope_base: float = 1e6
    max_seq_len: int = 4096
    norm_eps: float = 1e-6
    null_text_prob: float = 0.1
    init_std: float = 0.02
    dropout: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "codebook_sizes", tuple(int(k) for k in self.codebook_sizes))
        if len(self.codebook_sizes) < 2:
            raise ValueError(
                f"need a semantic and at least one kinematic codebook, got {self.codebook_sizes}"
            )
        if len(set(self.codebook_sizes[1:])) != 1:
            raise ValueError(f"kinematic codebooks must share one size, got {self.codebook_sizes[1:]}")
        for name, heads, kv in (
            ("", self.heads, self.kv_heads),
            ("depth_", self.depth_heads, self.depth_kv_heads),
        ):
            if heads % kv:
                raise ValueError(f"{name}heads={heads} is not a multiple of {name}kv_heads={kv}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.depth_width % self.depth_heads:
            raise ValueError(
                f"depth_width={self.depth_width} is not a multiple of depth_heads={self.depth_heads}"
            )

    @property
    def num_codes(self) -> int:
        """Codes per packet (16: q_sem + 15 kinematic levels)."""
        return len(self.codebook_sizes)

    @property
    def num_kinematic(self) -> int:
        """Kinematic levels the code predictor emits (15)."""
        return self.num_codes - 1

    @property
    def depth_head_dim(self) -> int:
        return self.depth_width // self.depth_heads

    @property
    def text_positions(self) -> int:
        """Temporal positions reserved for text (0 for the predictor)."""
        return self.max_text_tokens if self.text_conditioned else 0

    @property
    def max_packets(self) -> int:
        """The most packets one sequence can hold after the text block and BOS."""
        return self.max_seq_len - self.text_positions - 1

    # --- presets -----------------------------------------------------------------------

    @classmethod
    def lite(cls, **overrides: Any) -> GeneratorConfig:
        """The paper's Lite (188.0M trainable parameters with 2,048-D text and 16 x 1,024 codes)."""
        return cls(**overrides)

    @classmethod
    def base(cls, **overrides: Any) -> GeneratorConfig:
        """The paper's Base (391.1M): a 24 x 1,024 temporal axis, no bridge."""
        fields = dict(width=1024, layers=24, heads=8, kv_heads=4, ffn=2730)
        return cls(**{**fields, **overrides})

    @classmethod
    def tiny(cls, **overrides: Any) -> GeneratorConfig:
        """Test scale: both axes kept, widths of tens."""
        fields = dict(width=64, layers=2, heads=4, kv_heads=2, head_dim=16, ffn=128,
                      depth_width=64, depth_layers=2, depth_heads=4, depth_kv_heads=2, depth_ffn=128)  # fmt: skip
        return cls(**{**fields, **overrides})

    # --- plain-JSON form ---------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dictionary (tuples become lists); inverse of :meth:`from_dict`."""
        return config_to_dict(self, CONFIG_FORMAT)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "generator config") -> GeneratorConfig:
        """Rebuild from :meth:`to_dict` output; unknown keys are an error naming ``source``,
        missing ones take defaults."""
        return config_from_dict(cls, data, source, CONFIG_FORMAT)
