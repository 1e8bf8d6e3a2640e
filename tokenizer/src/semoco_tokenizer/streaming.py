"""Streaming decode: packets in one at a time (or in chunks), motion frames out as soon as they are final.

The decoder is non-causal: every convolution pads its input with zeros on
both sides ("same" padding), so a decoded frame depends on packets before
and after it. Its receptive field is a property of the architecture
(:func:`receptive_field`): for the paper's decoder a frame of packet ``p``
depends on packets ``p - 14 .. p + 15`` at most::

    packet rate   conv_in k3 (+-1), residual convs k3 at dilations 9, 3, 1 (+-13)   -> +-14 packets
    nearest upsampling x4
    frame rate    conv_up, conv_mid, conv_out k3 (+-1 frame each)                   -> +-3 frames
                  (the optional OutputSmoothing of k taps adds +-(k - 1) / 2 frames)

so frame ``f`` needs packets ``floor((f - 3) / 4) - 14 .. floor((f + 3) / 4) + 14``
and the last frame of packet ``p`` (``f = 4p + 3``) is final once packet
``p + 15`` has arrived: 15 packets (1.2 s at 12.5 Hz) of look-ahead.

:class:`StreamingDecoder` runs the decoder layer by layer on what has
arrived, each layer keeping its own state (:class:`_StreamingConv`): a
layer of reach ``r`` computes output position ``i`` once its input
positions up to ``i + r`` exist, from a buffer of its last ``2r`` inputs,
with zeros before position 0 exactly where the offline decoder pads. Each
position of each layer is computed once, so a packet costs what the
offline decode spends per packet. :meth:`StreamingDecoder.flush` ends the
sequence: every layer then pads with zeros after its last position, as the
offline decode of the whole sequence does. Hence the concatenated frames
equal the offline decode (to float rounding, tested for every chunking),
and the frames come out as soon as the receptive field allows
(:meth:`ReceptiveField.final_frames`, tested against what the layers emit).

The UMR root trajectory is integrated incrementally from the anchor with
:func:`semoco_motion.umr.materialize_root_and_rotations`: the first chunk
from the anchor, every later chunk from the origin plus the last root
position emitted (paper eq. umr-materialization; the planar root is a
cumulative sum, so the chunks add up to the whole clip's trajectory)::

    stream = StreamingDecoder(codec, stats, anchor)
    for packet in packets:                      # [16] or [k, 16] long
        motion = stream.push(packet)            # Motion of the frames that became final (maybe none)
    motion = stream.flush()                     # the rest
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_motion.motion import Motion
from semoco_motion.skeleton import get_skeleton
from semoco_motion.stats import NormStats
from semoco_motion.umr import UMRLayout, materialize_root_and_rotations
from semoco_tokenizer.inference import check_packets, denormalise
from semoco_tokenizer.models import Decoder, SeMoCo


@dataclass(frozen=True)
class ReceptiveField:
    """How far a decoded frame reaches, from the decoder's layers.

    Attributes:
        packet_reach: packets either side from the convolutions before upsampling.
        frame_reach: frames either side from the convolutions after upsampling.
        upsample: frames per packet.
    """

    packet_reach: int
    frame_reach: int
    upsample: int

    def packets_of_frame(self, frame: int) -> tuple[int, int]:
        """First and last packet (before clipping to the sequence) that decoded frame ``frame`` depends on."""
        s = self.upsample
        return (frame - self.frame_reach) // s - self.packet_reach, (
            frame + self.frame_reach
        ) // s + self.packet_reach

    @property
    def lookahead_packets(self) -> int:
        """Packets after packet ``p`` that must arrive before all of ``p``'s frames are final."""
        return self.packets_of_frame(self.upsample - 1)[1]

    @property
    def lookbehind_packets(self) -> int:
        """Packets before packet ``p`` that its first frame depends on."""
        return -self.packets_of_frame(0)[0]

    def final_frames(self, packets: int) -> int:
        """Frames of a sequence that has ``packets`` packets so far whose every packet has arrived."""
        s = self.upsample
        ready = s * (packets - self.packet_reach) - self.frame_reach
        return max(0, min(s * packets, ready))


def receptive_field(decoder: Decoder) -> ReceptiveField:
    """The receptive field of ``decoder``, walking its layers in forward order.

    Every convolution must be a stride-1 "same" convolution (padding
    ``dilation (k - 1) / 2``) and there must be exactly one upsampling layer;
    residual skips add no reach. Anything else is refused rather than guessed.
    """
    packet_reach, frame_reach, upsample = 0, 0, None
    for name, m in decoder.named_modules():
        if isinstance(m, nn.Conv1d):
            (k,), (d,), (stride,), (pad,) = m.kernel_size, m.dilation, m.stride, m.padding
            reach = d * (k - 1) // 2
            if stride != 1 or pad != reach or (k - 1) % 2:
                raise ValueError(f"decoder layer {name}: not a stride-1 'same' convolution")
            if upsample is None:
                packet_reach += reach
            else:
                frame_reach += reach
        elif isinstance(m, nn.Upsample):
            if upsample is not None or m.mode != "nearest" or float(m.scale_factor) != int(m.scale_factor):
                raise ValueError(f"decoder layer {name}: expected one integer nearest upsampling")
            upsample = int(m.scale_factor)
    if upsample is None:
        raise ValueError("decoder has no upsampling layer")
    return ReceptiveField(packet_reach, frame_reach, upsample)


class _StreamingConv:
    """One stride-1 "same" ``Conv1d`` (grouped ones too) over a growing sequence: each output
    position computed once.

    ``push(x [1, C, m])`` returns the outputs whose inputs have all arrived;
    ``push(x, final=True)`` also the rest, with the right zero padding.
    """

    def __init__(self, conv: nn.Conv1d) -> None:
        self.conv = conv
        self.reach = conv.dilation[0] * (conv.kernel_size[0] - 1) // 2
        self.buffer: Tensor | None = None  # inputs from position self.start to self.received
        self.start = self.received = self.done = 0

    def push(self, x: Tensor, final: bool = False) -> Tensor:
        r = self.reach
        self.buffer = x if self.buffer is None else torch.cat([self.buffer, x], dim=-1)
        self.received += x.shape[-1]
        upto = self.received if final else self.received - r
        if upto <= self.done:
            return x.new_zeros(1, self.conv.out_channels, 0)
        lo, hi = self.done - r, upto + r  # inputs of outputs [done, upto)
        window = self.buffer[..., max(lo, 0) - self.start : min(hi, self.received) - self.start]
        window = F.pad(window, (max(0, -lo), max(0, hi - self.received)))  # the offline zero padding
        y = F.conv1d(
            window, self.conv.weight, self.conv.bias, dilation=self.conv.dilation, groups=self.conv.groups
        )
        self.done = upto
        keep = max(self.start, upto - r)  # the next outputs' first input
        self.buffer, self.start = self.buffer[..., keep - self.start :], keep
        return y


class _StreamingResidual:
    """``x + proj(ReLU(conv(ReLU(x))))`` of a :class:`~semoco_tokenizer.models.codec.ResidualBlock`, streamed."""

    def __init__(self, block: nn.Module) -> None:
        self.conv, self.proj = _StreamingConv(block.conv), block.proj
        self.skip: Tensor | None = None  # inputs whose output is not out yet

    def push(self, x: Tensor, final: bool = False) -> Tensor:
        self.skip = x if self.skip is None else torch.cat([self.skip, x], dim=-1)
        y = self.conv.push(F.relu(x), final)
        if y.shape[-1] == 0:
            return y
        y = self.proj(F.relu(y))
        out, self.skip = self.skip[..., : y.shape[-1]] + y, self.skip[..., y.shape[-1] :]
        return out


class _StreamingDecoderLayers:
    """The decoder's forward pass (:class:`~semoco_tokenizer.models.codec.Decoder`), layer by layer on a
    growing sequence: latents ``[1, latent, m]`` in, records ``[1, 499, m']`` out.

    It mirrors ``Decoder.forward`` layer for layer; the exactness tests
    (tests/tokenizer/test_streaming.py) keep the two from drifting apart.
    """

    def __init__(self, decoder: Decoder) -> None:
        self.conv_in = _StreamingConv(decoder.conv_in)
        self.blocks = [_StreamingResidual(b) for b in decoder.blocks]
        self.scale = int(decoder.up.scale_factor)
        self.conv_up, self.conv_mid = _StreamingConv(decoder.conv_up), _StreamingConv(decoder.conv_mid)
        self.conv_out = _StreamingConv(decoder.conv_out)
        self.smooth = None if decoder.smooth is None else _StreamingConv(decoder.smooth)

    def push(self, latents: Tensor, final: bool = False) -> Tensor:
        x = F.relu(self.conv_in.push(latents, final))
        for block in self.blocks:
            x = block.push(x, final)
        x = self.conv_up.push(x.repeat_interleave(self.scale, dim=-1), final)  # nearest upsampling
        x = F.relu(self.conv_mid.push(x, final))
        x = self.conv_out.push(x, final)
        return x if self.smooth is None else self.smooth.push(x, final)


class StreamingDecoder:
    """Packets -> motion frames, emitted as soon as they equal the offline decode (see the module docstring).

    Args:
        codec: the codec (eval mode; e.g. from :func:`semoco_tokenizer.inference.load_codec`).
        stats: its normalisation statistics.
        anchor: ``[3 + 6J]`` frame-0 anchor the root is integrated from.
        levels: decode from the semantic code plus the first ``levels`` kinematic levels (None: all).
        source: names the packets in error messages.
    """

    def __init__(
        self,
        codec: SeMoCo,
        stats: NormStats,
        anchor: Tensor | np.ndarray,
        levels: int | None = None,
        source: str = "packets",
    ) -> None:
        self.codec, self.stats, self.levels, self.source = codec, stats, levels, source
        self.field = receptive_field(codec.decoder)
        self.skeleton = get_skeleton(codec.config.skeleton)
        self.layout = UMRLayout.for_skeleton(self.skeleton)
        self.fps = float(codec.config.fps)
        self.anchor = torch.as_tensor(np.asarray(anchor, dtype=np.float32))
        self._device = next(codec.parameters()).device
        self._layers = _StreamingDecoderLayers(codec.decoder)
        self._packets = 0
        self._records_out = 0
        self._last_root_xz: Tensor | None = None
        self._finished = False

    @property
    def lookahead_packets(self) -> int:
        """Packets of look-ahead (15 for the paper's decoder)."""
        return self.field.lookahead_packets

    @property
    def packets(self) -> int:
        """Packets pushed so far."""
        return self._packets

    @property
    def frames_out(self) -> int:
        """Motion frames emitted so far (the anchor frame included)."""
        return self._records_out + (1 if self._records_out else 0)

    @torch.no_grad()
    def push(self, codes: Tensor | np.ndarray) -> Motion:
        """Add packets ``[16]`` or ``[k, 16]``; return the frames that became final (a Motion, maybe empty)."""
        if self._finished:
            raise RuntimeError("push after flush")
        c = torch.as_tensor(np.asarray(codes) if not isinstance(codes, Tensor) else codes)
        if c.ndim == 1:
            c = c[None]
        if c.shape[0] == 0:
            return self._emit(None)
        check_packets(self.codec, c, self.levels, source=self.source)
        n = c.shape[-1] if self.levels is None else self.levels + 1
        latents = self.codec.quantizer.decode(c[..., :n].long()[None].to(self._device))
        self._packets += int(c.shape[0])
        return self._emit(self._layers.push(latents.transpose(1, 2)))

    @torch.no_grad()
    def flush(self) -> Motion:
        """End the sequence: return every frame not yet emitted (the zero padding after the last packet applies)."""
        if self._finished:
            raise RuntimeError("flush called twice")
        empty = torch.zeros(1, self.codec.config.latent_dim, 0, device=self._device)
        out = self._emit(self._layers.push(empty, final=True)) if self._packets else self._emit(None)
        self._finished = True
        return out

    def _emit(self, records: Tensor | None) -> Motion:
        """Normalised records ``[1, 499, m]`` from the layers -> the Motion of those frames."""
        if records is None or records.shape[-1] == 0:
            return self._motion(torch.zeros(0, self.layout.dim))
        self._records_out += int(records.shape[-1])
        return self._motion(denormalise(records[0].transpose(0, 1), self.stats).cpu())

    def _motion(self, records: Tensor) -> Motion:
        """Materialise records: the first chunk from the anchor, later chunks from the last root position."""
        if records.shape[0] == 0:
            J = self.skeleton.num_joints
            return Motion(self.skeleton, self.fps, torch.zeros(0, 3), torch.zeros(0, J, 3, 3))
        if self._last_root_xz is None:
            root, rot = materialize_root_and_rotations(records[None], self.layout, self.anchor[None])
        else:
            root, rot = materialize_root_and_rotations(records[None], self.layout)
            root = root.clone()
            root[..., [0, 2]] += self._last_root_xz
        self._last_root_xz = root[0, -1, [0, 2]].clone()
        return Motion(self.skeleton, self.fps, root[0], rot[0])


__all__ = ["ReceptiveField", "StreamingDecoder", "receptive_field"]
