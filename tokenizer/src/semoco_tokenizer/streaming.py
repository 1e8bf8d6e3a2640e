"""Streaming decode: packets in one at a time (or in chunks), motion frames out as soon as they are final.

The decoder is non-causal: every convolution pads its input with zeros on
both sides ("same" padding), so a decoded frame depends on packets before
and after it. Its receptive field is a property of the architecture
(:func:`receptive_field`): for the paper's decoder a frame of packet ``p``
depends on packets ``p - 14 .. p + 15`` at most::

    packet rate   conv_in k3 (+-1), residual convs k3 at dilations 9, 3, 1 (+-13)   -> +-14 packets
    nearest upsampling x4
    frame rate    conv_up, conv_mid, conv_out k3 (+-1 frame each)                   -> +-3 frames

so frame ``f`` needs packets ``floor((f - 3) / 4) - 14 .. floor((f + 3) / 4) + 14``
and the last frame of packet ``p`` (``f = 4p + 3``) is final once packet
``p + 15`` has arrived: 15 packets (1.2 s at 12.5 Hz) of look-ahead.

:class:`StreamingDecoder` keeps the decoder inputs (quantized packet
latents) and, when packets arrive, runs the offline decoder over the window
of packets that the newly final frames depend on. Inside that window every
intermediate activation a final frame reads is the one the offline decoder
computes: at the start of the sequence both pad with zeros at the same
place; everywhere else the window reaches as far as the receptive field.
:meth:`StreamingDecoder.flush` ends the sequence, so the last frames see the
zero padding after the last packet exactly as the offline decode of the whole
sequence does. Hence the concatenated frames equal the offline decode (to
float rounding, tested for every chunking) at a constant cost per packet.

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
        self._latents: list[Tensor] = []  # [k, latent] per pushed chunk, from packet self._base on
        self._base = 0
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
            return self._emit(self._records_out)
        check_packets(self.codec, c, self.levels, source=self.source)
        n = c.shape[-1] if self.levels is None else self.levels + 1
        latents = self.codec.quantizer.decode(c[..., :n].long()[None].to(self._device))[0]
        self._latents.append(latents)
        self._packets += int(c.shape[0])
        return self._emit(self.field.final_frames(self._packets))

    @torch.no_grad()
    def flush(self) -> Motion:
        """End the sequence: return every frame not yet emitted (the zero padding after the last packet applies)."""
        if self._finished:
            raise RuntimeError("flush called twice")
        out = self._emit(self.field.upsample * self._packets)
        self._finished = True
        return out

    def _emit(self, ready: int) -> Motion:
        """Decode records ``[records_out, ready)`` over the window of packets they depend on."""
        start = self._records_out
        if ready <= start:
            return self._motion(torch.zeros(0, self.layout.dim))
        s = self.field.upsample
        first = max(0, self.field.packets_of_frame(start)[0])
        latents = torch.cat(self._latents) if len(self._latents) > 1 else self._latents[0]
        window = self.codec.decoder(latents[first - self._base :][None])[0]  # frames [s first, s packets)
        records = denormalise(window[start - s * first : ready - s * first], self.stats).cpu()
        self._records_out = ready
        # keep only the latents that a frame not yet emitted can still depend on
        keep = max(self._base, self.field.packets_of_frame(ready)[0])
        self._latents = [latents[keep - self._base :]]
        self._base = keep
        return self._motion(records)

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
