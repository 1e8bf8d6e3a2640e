"""The SeMoCo codec: 50 Hz UMR records -> 12.5 Hz packets of 16 codes -> records (paper Sec. 3.2).

Encoder E (eq. motion-encoding), non-causal:

    Conv1d k3 (499 -> W) + ReLU
    Conv1d k8 stride 4, padding 2            T frames -> T/4 packets
    3 residual blocks, dilations 1, 3, 9     (ReLU, conv k3 dilated, ReLU, conv k1, dropout)
    Conv1d k3 (W -> latent)

Decoder D, the mirror:

    Conv1d k3 (latent -> W) + ReLU
    3 residual blocks, dilations 9, 3, 1
    nearest upsampling x4 + Conv1d k3
    Conv1d k3 + ReLU
    Conv1d k3 (W -> 499)
    (not the paper's, off by default: a fixed low-pass filter over frames, OutputSmoothing)

The strided convolution pads (k - s) / 2 = 2 frames on each side: its output
length is floor((T + 4 - 8) / 4) + 1 = T / 4 for T divisible by 4, and packet
t then covers frames 4t - 2 .. 4t + 5, centred on its own four frames
4t .. 4t + 3. Inputs whose length is not a multiple of 4 are refused;
:func:`pad_to_packets` pads them.

Between the two sits the packet quantizer (split or single chain, see
``quantizers.py``) and, for training only, the semantic head G.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_motion.errors import MotionInputError
from semoco_tokenizer.models.config import CodecConfig
from semoco_tokenizer.models.heads import SemanticHead
from semoco_tokenizer.models.quantizers import SingleChainQuantizer, SplitQuantizer, build_quantizer


def _conv(c_in: int, c_out: int, kernel: int, dilation: int = 1) -> nn.Conv1d:
    """A length-preserving ("same") convolution for odd kernels."""
    return nn.Conv1d(c_in, c_out, kernel, padding=dilation * (kernel - 1) // 2, dilation=dilation)


class ResidualBlock(nn.Module):
    """``x + Dropout(Conv_k1(ReLU(Conv_k3,dilated(ReLU(x)))))``, length-preserving."""

    def __init__(self, width: int, dilation: int, dropout: float) -> None:
        super().__init__()
        self.conv = _conv(width, width, 3, dilation)
        self.proj = nn.Conv1d(width, width, 1)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        """``[B, W, T] -> [B, W, T]``."""
        return x + self.dropout(self.proj(F.relu(self.conv(F.relu(x)))))


class Encoder(nn.Module):
    """Records ``[B, T, 499]`` -> latents ``[B, T/4, latent]`` (eq. motion-encoding)."""

    def __init__(self, config: CodecConfig) -> None:
        super().__init__()
        c = config
        self.downsample = c.downsample
        self.conv_in = _conv(c.input_dim, c.width, 3)
        self.down = nn.Conv1d(c.width, c.width, c.down_kernel, stride=c.downsample,
                              padding=(c.down_kernel - c.downsample) // 2)  # fmt: skip
        self.blocks = nn.Sequential(*(ResidualBlock(c.width, d, c.dropout) for d in c.dilations))
        self.conv_out = _conv(c.width, c.latent_dim, 3)

    def forward(self, records: Tensor) -> Tensor:
        x = F.relu(self.conv_in(records.transpose(1, 2)))
        x = self.blocks(self.down(x))
        return self.conv_out(x).transpose(1, 2)


class OutputSmoothing(nn.Conv1d):
    """A fixed (not learned) low-pass filter over frames, the same taps on every channel: ``[B, C, T]``.

    A depthwise "same" ``Conv1d`` without bias, zero-padded as the decoder's convolutions are (so
    that the receptive field and the streaming decoder treat it as one of them), whose weight is
    a buffer outside the state dict: the taps come from the config, normalised to sum 1.
    """

    def __init__(self, channels: int, taps: tuple[float, ...]) -> None:
        k = len(taps)
        super().__init__(channels, channels, k, padding=(k - 1) // 2, groups=channels, bias=False)
        kernel = torch.tensor(taps, dtype=torch.float32)
        del self.weight
        self.register_buffer(
            "weight", (kernel / kernel.sum()).expand(channels, 1, -1).clone(), persistent=False
        )

    def extra_repr(self) -> str:
        return f"channels={self.groups}, taps={self.weight[0, 0].tolist()}"


class Decoder(nn.Module):
    """Latents ``[B, T/4, latent]`` -> records ``[B, T, 499]`` (the encoder's mirror)."""

    def __init__(self, config: CodecConfig) -> None:
        super().__init__()
        c = config
        self.conv_in = _conv(c.latent_dim, c.width, 3)
        self.blocks = nn.Sequential(*(ResidualBlock(c.width, d, c.dropout) for d in reversed(c.dilations)))
        self.up = nn.Upsample(scale_factor=c.downsample, mode="nearest")
        self.conv_up = _conv(c.width, c.width, 3)
        self.conv_mid = _conv(c.width, c.width, 3)
        self.conv_out = _conv(c.width, c.input_dim, 3)
        taps = tuple(c.output_smoothing)
        self.smooth = OutputSmoothing(c.input_dim, taps) if taps else None

    def forward(self, latents: Tensor) -> Tensor:
        x = F.relu(self.conv_in(latents.transpose(1, 2)))
        x = self.conv_up(self.up(self.blocks(x)))
        x = F.relu(self.conv_mid(x))
        x = self.conv_out(x)
        return (x if self.smooth is None else self.smooth(x)).transpose(1, 2)


class CodecOutput(NamedTuple):
    """Result of :meth:`SeMoCo.forward`.

    Attributes:
        reconstruction: ``[B, T, 499]`` normalised records.
        codes: ``[B, T/4, 16]`` long, column 0 semantic.
        quantized: ``[B, T/4, latent]`` decoder input.
        latents: ``[B, T/4, latent]`` encoder output h.
        semantic: ``[B, T/4, latent]`` quantized semantic embeddings (input of G).
        semantic_descriptor: ``[B, semantic_dim]`` unit vectors from G, or None
            when the config has no semantic loss.
        commitment: scalar L_VQ, unweighted.
        packet_mask: ``[B, T/4]`` bool, packets with at least one real frame.
        active_levels: ``[B]`` kinematic levels the decoder saw per sample.
        metrics: detached scalars per packet column (perplexity, residual
            error, dead codes) and per commitment term.
    """

    reconstruction: Tensor
    codes: Tensor
    quantized: Tensor
    latents: Tensor
    semantic: Tensor
    semantic_descriptor: Tensor | None
    commitment: Tensor
    packet_mask: Tensor | None
    active_levels: Tensor
    metrics: dict[str, Tensor]


def pad_to_packets(records: Tensor, downsample: int = 4) -> tuple[Tensor, Tensor]:
    """Repeat the last record so that the length is a multiple of ``downsample``.

    Args:
        records: ``[B, T, D]``.

    Returns:
        ``(padded [B, T', D], mask [B, T'] bool)``, T' = ceil(T / downsample) x downsample;
        the mask is false at the added frames.
    """
    b, t, _ = records.shape
    pad = (-t) % downsample
    mask = torch.ones(b, t + pad, dtype=torch.bool, device=records.device)
    if pad:
        records = torch.cat([records, records[:, -1:].expand(b, pad, -1)], dim=1)
        mask[:, t:] = False
    return records, mask


class SeMoCo(nn.Module):
    """The semantic-first motion codec.

    ``SeMoCo(config)`` builds everything from the config; the state dict
    holds all parameters and the codebooks' EMA buffers (embedding,
    cluster_size, embed_sum, initialised), so ``load_state_dict`` restores
    codes exactly and resumes codebook training where it stopped.
    """

    def __init__(self, config: CodecConfig | None = None) -> None:
        super().__init__()
        self.config = config or CodecConfig.paper()
        c = self.config
        self.encoder = Encoder(c)
        self.quantizer: SplitQuantizer | SingleChainQuantizer = build_quantizer(c)
        self.decoder = Decoder(c)
        self.semantic_head = (
            SemanticHead(c.latent_dim, c.semantic_hidden, c.semantic_dim) if c.semantic_loss else None
        )

    @property
    def num_codes(self) -> int:
        return self.config.num_codes

    def _check_records(self, records: Tensor) -> None:
        c = self.config
        if records.ndim != 3 or records.shape[-1] != c.input_dim:
            raise ValueError(f"records of shape {tuple(records.shape)}; expected [B, T, {c.input_dim}]")
        if records.shape[1] == 0 or records.shape[1] % c.downsample:
            raise ValueError(
                f"{records.shape[1]} frames: the codec needs a positive multiple of {c.downsample} "
                "(pad with semoco_tokenizer.models.pad_to_packets)"
            )

    def packet_mask(self, mask: Tensor | None) -> Tensor | None:
        """Frame mask ``[B, T]`` -> packet mask ``[B, T/4]``: a packet is real if any of its frames is."""
        if mask is None:
            return None
        b, t = mask.shape
        return mask.reshape(b, t // self.config.downsample, self.config.downsample).any(-1)

    @torch.no_grad()
    def encode(self, records: Tensor) -> Tensor:
        """Packets of normalised records: ``[B, T, 499] -> codes [B, T/4, 16]`` long.

        Column 0 is the semantic code, columns 1..15 the kinematic levels
        (single chain: levels 0..15). Never updates the codebooks; call
        ``eval()`` first for deterministic codes (the encoder has dropout).
        """
        self._check_records(records)
        return self.quantizer.encode(self.encoder(records))

    def decode(self, codes: Tensor, levels: int | None = None) -> Tensor:
        """Normalised records from packets: ``codes [B, T', n] -> [B, 4 T', 499]``.

        Args:
            codes: ``[B, T', n]`` long, n >= 1 packet columns.
            levels: decode from the semantic code plus the first ``levels``
                kinematic levels, i.e. from exactly ``levels + 1`` columns
                (single chain: its first ``levels + 1`` levels); None uses all
                n columns given.
        """
        if codes.ndim != 3:
            raise ValueError(f"codes of shape {tuple(codes.shape)}; expected [B, T', n]")
        n = codes.shape[-1] if levels is None else levels + 1
        if not 1 <= n <= min(codes.shape[-1], self.num_codes):
            raise ValueError(
                f"levels={levels}: needs 0 <= levels <= {min(codes.shape[-1], self.num_codes) - 1} "
                f"for codes with {codes.shape[-1]} columns"
            )
        return self.decoder(self.quantizer.decode(codes[..., :n].long()))

    def forward(self, records: Tensor, mask: Tensor | None = None) -> CodecOutput:
        """Encode, quantize (updating the codebooks in training mode) and decode.

        Args:
            records: ``[B, T, 499]`` normalised records, T a multiple of 4.
            mask: ``[B, T]`` bool, true at real frames; packets without a real
                frame neither update the codebooks nor enter the head's mean.
        """
        self._check_records(records)
        if mask is not None and mask.shape != records.shape[:2]:
            raise ValueError(f"mask of shape {tuple(mask.shape)} for records {tuple(records.shape)}")
        packet_mask = self.packet_mask(mask)
        latents = self.encoder(records)
        q = self.quantizer(latents, packet_mask)
        reconstruction = self.decoder(q.quantized)
        descriptor = self.semantic_head(q.semantic, packet_mask) if self.semantic_head is not None else None
        return CodecOutput(reconstruction, q.codes, q.quantized, latents, q.semantic, descriptor,
                           q.commitment, packet_mask, q.active_levels, q.metrics)  # fmt: skip

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> SeMoCo:
        """A codec exported by ``semoco-tokenizer export`` (safetensors + config.json; no pickle), in eval mode.

        Without the semantic head (training only). The normalisation statistics
        and the packet metadata come with :func:`semoco_tokenizer.inference.load_codec`.
        """
        from semoco_tokenizer.codec_folder import read_export

        meta, weights = read_export(directory)
        return cls.from_export(meta, weights, Path(directory)).to(device).eval()

    @classmethod
    def from_export(cls, meta: dict, weights: dict[str, Tensor], source: str | Path = "codec") -> SeMoCo:
        """The codec of an export's ``config.json`` dict and state dict (no semantic head).

        Raises:
            MotionInputError: the weights do not fit the recorded architecture.
        """
        try:
            codec = cls(CodecConfig.from_dict(meta["architecture"]))
            codec.semantic_head = None
            codec.load_state_dict(weights, strict=True)
        except (RuntimeError, TypeError, ValueError, KeyError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise MotionInputError(
                f"{source}: weights do not fit the recorded architecture ({first})"
            ) from None
        return codec

    def count_parameters(self, include_codebooks: bool = True, include_head: bool = True) -> int:
        """Trainable parameters, plus the ``[K, D]`` code vectors of every codebook when asked.

        The EMA statistics (counts, sums, flags) are not counted: they are
        training state, not part of the model that maps records to codes.
        """
        total = sum(
            p.numel()
            for name, p in self.named_parameters()
            if include_head or not name.startswith("semantic_head.")
        )
        if include_codebooks:
            total += sum(b.numel() for name, b in self.named_buffers() if name.endswith(".embedding"))
        return total
