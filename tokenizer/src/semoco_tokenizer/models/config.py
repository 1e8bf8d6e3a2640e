"""The codec's configuration: one typed dataclass with the paper's defaults.

Every number here comes from the paper's Sec. 3.2 ("Semantic-First Motion
Codec") and its appendix "SeMoCo Architecture and Training Details", as
collected in docs/reference.md ("SeMoCo codec"). ``CodecConfig.paper()`` is
the reported model; ``CodecConfig.tiny()`` keeps the topology (16 codes per
packet, stride 4, three dilated residual blocks) at a width that trains on
two CPU cores, for tests and demos.

The dictionary form (``to_dict`` / ``from_dict``) is plain JSON (numbers,
strings, booleans, lists): it is what an exported ``config.json`` holds, and
``SeMoCo(CodecConfig.from_dict(json.load(f)))`` rebuilds the module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from semoco_motion.typed_config import config_from_dict, config_to_dict

QuantizerKind = Literal["split", "single_chain"]
QUANTIZER_KINDS: tuple[str, ...] = ("split", "single_chain")
StraightThrough = Literal["code", "latent"]
STRAIGHT_THROUGH: tuple[str, ...] = ("code", "latent")

#: Version tag written into ``to_dict`` so that a future layout change is an error, not a silent misread.
CONFIG_FORMAT = "semoco-codec-config/1"


@dataclass(frozen=True)
class LossWeights:
    """The lambdas of eq. (reconstruction-objective) and eq. (sup-semoco-weights)."""

    joints: float = 1.0
    velocity: float = 0.5
    acceleration: float = 0.25
    foot_skate: float = 0.5
    commitment: float = 0.02
    semantic: float = 0.15
    #: L1 on the de-normalised root-rotation 6D channels (not in the paper: 0). The joint-space
    #: terms barely see a turn of a body near the vertical axis, so a codec trained on every
    #: heading (heading_augment) otherwise outputs one heading whatever the input.
    root_rotation: float = 0.0
    #: L1 on the normalised records themselves, every channel (not in the paper: 0). The
    #: joint-space terms reach a joint's rotation only through forward kinematics; this term
    #: gives each channel its own gradient.
    records: float = 0.0
    #: L1 on the pelvis-aligned joint positions (not in the paper: 0): the pose alone, as
    #: MPJPE measures it, without the window's integrated root path.
    local_joints: float = 0.0
    #: the same L1 on the 22 body joints only (the SMPL-22 joints MPJPE-22 reads; not in the paper: 0).
    #: Over all 77 joints the 48 finger joints, which ride on the arms, hold 62% of the pose's gradient
    #: and the legs 13%.
    body_joints: float = 0.0
    #: L1s on the first and second frame differences of the pelvis-aligned positions (not in the
    #: paper: 0): the pose's own velocity and acceleration terms, against a jittery pose.
    local_velocity: float = 0.0
    local_acceleration: float = 0.0
    #: L1 on the root joint's own path (position integrated over the window; not in the paper: 0),
    #: which the joint-space L1 sees only through the mean of 77 joints' error signs.
    root_path: float = 0.0
    #: the squared pelvis-aligned error on the 22 body joints (m^2, mean over joints and frames; not in
    #: the paper: 0). Every other term is an L1, which seeks the median: where the latent does not
    #: tell a rare pose from a common one the decoder outputs the common one; a squared term seeks
    #: the mean and weighs large misses more.
    body_joints_l2: float = 0.0


@dataclass(frozen=True)
class CodecConfig:
    """SeMoCo hyper-parameters (defaults = the paper's model).

    Attributes:
        input_dim: channels of a UMR record (499 on SOMA77 with 8 key joints).
        skeleton: skeleton name or JSON path the records were made on (the
            FK losses need it; the network itself does not).
        fps: record rate in Hz; packets come at ``fps / downsample``.
        width: channels of the encoder and decoder convolutions.
        latent_dim: channels of the encoder latent h_t (the decoder input).
        downsample: temporal stride of the encoder (50 Hz -> 12.5 Hz).
        down_kernel: kernel of the one strided convolution (8 = 2 x stride,
            so that each packet sees the frames of its neighbours' halves).
        dilations: dilations of the encoder's residual blocks (the decoder
            uses them reversed).
        dropout: dropout at the end of every residual block.
        quantizer: ``"split"`` (the paper's SeMoCo: semantic VQ + kinematic
            RVQ in parallel) or ``"single_chain"`` (one RVQ, the ablation).
        straight_through: split quantizer only: where its one
            straight-through step per branch is taken, ``"code"`` (in each
            branch's code space, before the output projections) or
            ``"latent"`` (on the latent itself, d(out)/d(h) = I); see
            ``quantizers.py`` for the trade-off. The single chain has no
            projections and both read the same.
        codebook_size: entries per codebook.
        code_dim: width of every code vector.
        kinematic_levels: residual levels after the semantic code. A packet
            has ``1 + kinematic_levels`` codes for both kinds; the single
            chain treats its level 0 as the "semantic" code.
        ema_decay: EMA coefficient of the codebook statistics.
        dead_code_threshold: a code whose EMA count falls below this is
            replaced by a latent of the current batch.
        quantizer_dropout: per-sample probability of truncating the
            kinematic levels during training (never the semantic code).
        semantic_loss: whether the semantic head G and its loss are built.
        semantic_levels: single chain only: the prefix of levels whose
            quantized sum the head reads, ``(0,)`` or ``(0, 1)``. The split
            quantizer always uses its semantic branch.
        semantic_hidden: hidden width of the head G.
        semantic_dim: width of the teacher descriptor (TMR latent, 256).
        output_smoothing: taps of a fixed low-pass filter over frames that ends the
            decoder, the same on every channel, normalised to sum 1; ``()`` (the paper's)
            for none. Not learned: it removes the frame-to-frame jitter of the nearest
            upsampling that the three frame-rate convolutions leave (``configs/tiny.yaml``
            uses ``[1, 2, 1]``; docs/experiments.md gives the measurement).
        loss: the loss weights.
    """

    input_dim: int = 499
    skeleton: str = "soma77"
    fps: float = 50.0
    width: int = 512
    latent_dim: int = 512
    downsample: int = 4
    down_kernel: int = 8
    dilations: tuple[int, ...] = (1, 3, 9)
    dropout: float = 0.2
    quantizer: QuantizerKind = "split"
    straight_through: StraightThrough = "code"
    codebook_size: int = 1024
    code_dim: int = 512
    kinematic_levels: int = 15
    ema_decay: float = 0.99
    dead_code_threshold: float = 1.0
    quantizer_dropout: float = 0.2
    semantic_loss: bool = True
    semantic_levels: tuple[int, ...] = (0,)
    semantic_hidden: int = 512
    semantic_dim: int = 256
    output_smoothing: tuple[float, ...] = ()
    loss: LossWeights = field(default_factory=LossWeights)

    def __post_init__(self) -> None:
        if self.quantizer not in QUANTIZER_KINDS:
            raise ValueError(f"quantizer {self.quantizer!r}: expected one of {QUANTIZER_KINDS}")
        if self.straight_through not in STRAIGHT_THROUGH:
            raise ValueError(
                f"straight_through {self.straight_through!r}: expected one of {STRAIGHT_THROUGH}"
            )
        for name in ("input_dim", "width", "latent_dim", "downsample", "down_kernel", "codebook_size",
                     "code_dim", "kinematic_levels", "semantic_hidden", "semantic_dim"):  # fmt: skip
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if (self.down_kernel - self.downsample) % 2 or self.down_kernel < self.downsample:
            # the strided conv pads (k - s) / 2 on each side so that T frames give exactly T / s packets
            raise ValueError(
                f"down_kernel {self.down_kernel} - downsample {self.downsample} must be even and >= 0"
            )
        if not 0.0 <= self.dropout < 1.0 or not 0.0 <= self.quantizer_dropout <= 1.0:
            raise ValueError("dropout must be in [0, 1) and quantizer_dropout in [0, 1]")
        if not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1), got {self.ema_decay}")
        levels = tuple(self.semantic_levels)
        if not levels or levels != tuple(range(len(levels))) or len(levels) > self.num_codes - 1:
            raise ValueError(
                f"semantic_levels {levels}: must be a prefix (0,), (0, 1), ... that leaves a kinematic level"
            )
        taps = tuple(float(x) for x in self.output_smoothing)
        if taps and (len(taps) % 2 == 0 or min(taps) < 0 or sum(taps) <= 0):
            raise ValueError(
                f"output_smoothing {list(taps)}: expected an odd number of non-negative taps, not all 0"
            )
        if self.quantizer == "single_chain" and self.code_dim != self.latent_dim:
            raise ValueError(
                f"single_chain quantizes the latent itself: code_dim ({self.code_dim}) must equal "
                f"latent_dim ({self.latent_dim})"
            )

    @property
    def num_codes(self) -> int:
        """Codes per packet: the semantic code plus the kinematic levels (16 in the paper)."""
        return 1 + self.kinematic_levels

    @property
    def packet_rate(self) -> float:
        """Packets per second (12.5 Hz in the paper)."""
        return self.fps / self.downsample

    @property
    def bitrate(self) -> float:
        """Bits per second of the packet stream (2,000 in the paper)."""
        return self.packet_rate * self.num_codes * (self.codebook_size - 1).bit_length()

    # --- presets -----------------------------------------------------------------

    @classmethod
    def paper(cls, **overrides: Any) -> CodecConfig:
        """The paper's SeMoCo (split quantizer, semantic loss on)."""
        return cls(**overrides)

    @classmethod
    def tiny(cls, **overrides: Any) -> CodecConfig:
        """Same topology at width 64 and 64 codes per codebook: for CPU tests."""
        base: dict[str, Any] = dict(width=64, latent_dim=64, codebook_size=64, code_dim=64,
                                    semantic_hidden=64, semantic_dim=32)  # fmt: skip
        base.update(overrides)
        return cls(**base)

    # --- JSON form -------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dictionary (tuples become lists); inverse of :meth:`from_dict`."""
        return config_to_dict(self, CONFIG_FORMAT)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "codec config") -> CodecConfig:
        """Rebuild from :meth:`to_dict` output; unknown keys are an error naming ``source``,
        missing ones take defaults."""
        return config_from_dict(cls, data, source, CONFIG_FORMAT)
