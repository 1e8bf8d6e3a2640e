"""Streaming decode: the look-ahead from the architecture, and streamed frames = the offline decode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from semoco_motion.skeleton import soma77
from semoco_motion.stats import NormStats
from semoco_motion.umr import canonical_anchor, materialize_motion
from semoco_tokenizer.inference import decode_codes
from semoco_tokenizer.models import CodecConfig, Decoder, SeMoCo
from semoco_tokenizer.streaming import StreamingDecoder, receptive_field


@pytest.fixture(scope="module")
def codec_and_stats() -> tuple[SeMoCo, NormStats]:
    torch.manual_seed(0)
    codec = SeMoCo(CodecConfig.tiny()).eval()
    for name, buf in codec.named_buffers():  # an untrained codebook is all zeros: give every code a vector
        if name.endswith(".embedding"):
            buf.normal_()
    rng = np.random.default_rng(0)
    dim = codec.config.input_dim
    # small physical scales so that the integrated root stays within metres
    stats = NormStats(rng.normal(0, 0.01, dim).astype(np.float32), np.full(dim, 0.02, np.float32), 1)
    return codec, stats


def _codes(codec: SeMoCo, packets: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, codec.config.codebook_size, (packets, codec.config.num_codes), generator=g)


def test_paper_decoder_lookahead_is_15_packets() -> None:
    with torch.device("meta"):
        paper = receptive_field(Decoder(CodecConfig.paper()))
    assert (paper.packet_reach, paper.frame_reach, paper.upsample) == (14, 3, 4)
    assert paper.lookahead_packets == 15 and paper.lookbehind_packets == 15
    assert paper.packets_of_frame(4 * 20 + 3) == (20 - 14, 20 + 15)
    tiny = receptive_field(Decoder(CodecConfig.tiny()))
    assert tiny.lookahead_packets == 15
    assert receptive_field(Decoder(CodecConfig.tiny(dilations=(1, 2)))).lookahead_packets == (1 + 1 + 2) + 1


def test_receptive_field_is_exactly_what_the_decoder_reads(codec_and_stats) -> None:
    """Changing one packet changes exactly the frames whose computed range contains it."""
    codec, _ = codec_and_stats
    field = receptive_field(codec.decoder)
    codes = _codes(codec, 48, 1)
    other = codes.clone()
    p = 24
    other[p] = (other[p] + 7) % codec.config.codebook_size
    with torch.no_grad():
        a, b = codec.decode(codes[None])[0], codec.decode(other[None])[0]
    changed = ((a - b).abs().amax(-1) > 0).nonzero()[:, 0].tolist()
    expected = [f for f in range(4 * 48) if field.packets_of_frame(f)[0] <= p <= field.packets_of_frame(f)[1]]
    assert changed == expected


def _offline(codec, stats, codes, anchor):
    records = decode_codes(codec, stats, codes)
    return materialize_motion(records, anchor, soma77(), codec.config.fps)


def _streamed(codec, stats, codes, anchor, chunks):
    stream = StreamingDecoder(codec, stats, anchor)
    parts, start = [], 0
    for k in chunks:
        parts.append(stream.push(codes[start : start + k]))
        start += k
        # nothing is emitted before every packet of its receptive field has arrived
        final = stream.field.final_frames(start)
        assert stream.frames_out == (final + 1 if final else 0)
    assert start == codes.shape[0]
    parts.append(stream.flush())
    root = torch.cat([m.root_translation for m in parts])
    rot = torch.cat([m.local_rotations for m in parts])
    return parts, root, rot


@pytest.mark.parametrize(
    ("packets", "chunks"),
    [
        (40, [1] * 40),
        (40, [3, 1, 16, 2, 18]),
        (40, [40]),
        (7, [1] * 7),
        (7, [2, 5]),
        (16, [1] * 16),
        (33, [5] * 6 + [3]),
    ],
)
def test_streamed_frames_equal_the_offline_decode(codec_and_stats, packets: int, chunks: list[int]) -> None:
    codec, stats = codec_and_stats
    anchor = canonical_anchor(soma77())
    codes = _codes(codec, packets, packets)
    offline = _offline(codec, stats, codes, anchor)
    parts, root, rot = _streamed(codec, stats, codes, anchor, chunks)
    assert root.shape == offline.root_translation.shape
    from semoco_motion.motion import Motion

    streamed = Motion(soma77(), offline.fps, root, rot)
    assert (streamed.joints() - offline.joints()).abs().max() < 1e-5
    assert (rot - offline.local_rotations).abs().max() < 1e-4  # float32 rounding of differently sized convs
    if packets <= 15:  # shorter than the look-ahead: everything comes at the flush
        assert all(m.num_frames == 0 for m in parts[:-1])


def test_frames_arrive_one_packet_after_the_lookahead(codec_and_stats) -> None:
    codec, stats = codec_and_stats
    stream = StreamingDecoder(codec, stats, canonical_anchor(soma77()))
    codes = _codes(codec, 30, 3)
    first_frames = None
    for t in range(30):
        if stream.push(codes[t]).num_frames and first_frames is None:
            first_frames = t
    # the first packet's four records (plus the anchor frame) are final when packet 0 + 15 arrives;
    # its first record needs one packet less
    assert first_frames == 14
    # packets 0..14 complete, plus the first record of packet 15 (it needs packets up to 15 + 14), plus the anchor
    assert stream.frames_out == 4 * 15 + 1 + 1
    rest = 4 * 30 + 1 - stream.frames_out
    assert stream.flush().num_frames == rest


def test_push_after_flush_and_bad_packets_are_refused(codec_and_stats) -> None:
    from semoco_motion.errors import MotionInputError

    codec, stats = codec_and_stats
    stream = StreamingDecoder(codec, stats, canonical_anchor(soma77()))
    with pytest.raises(MotionInputError, match="outside the codebook"):
        stream.push(torch.full((1, 16), 999))
    stream.push(_codes(codec, 2, 0))
    assert stream.flush().num_frames == 9
    with pytest.raises(RuntimeError):
        stream.push(_codes(codec, 1, 0))


def test_streaming_with_fewer_levels_equals_offline(codec_and_stats) -> None:
    codec, stats = codec_and_stats
    codes = _codes(codec, 24, 9)
    offline = decode_codes(codec, stats, codes, levels=2)
    stream = StreamingDecoder(codec, stats, canonical_anchor(soma77()), levels=2)
    parts = [stream.push(codes[i : i + 5]) for i in range(0, 24, 5)] + [stream.flush()]
    root = torch.cat([m.root_translation for m in parts])
    expected = materialize_motion(offline, canonical_anchor(soma77()), soma77(), codec.config.fps)
    assert (root - expected.root_translation).abs().max() < 1e-5


# --- the decoder's optional output smoothing ---------------------------------------------------


@pytest.fixture(scope="module")
def smoothed_codec(codec_and_stats) -> SeMoCo:
    """The fixture's codec with a [1, 2, 1] output filter (tiny.yaml's), the same weights."""
    codec, _ = codec_and_stats
    out = SeMoCo(CodecConfig.tiny(output_smoothing=(1.0, 2.0, 1.0))).eval()
    out.load_state_dict(codec.state_dict())  # the filter is not in the state dict
    return out


def test_output_smoothing_is_the_plain_decode_filtered_over_frames(codec_and_stats, smoothed_codec) -> None:
    codec, _ = codec_and_stats
    codes = _codes(codec, 12, 5)
    with torch.no_grad():
        plain, smooth = codec.decode(codes[None])[0], smoothed_codec.decode(codes[None])[0]
    padded = torch.nn.functional.pad(plain.T, (1, 1))  # zeros beyond the ends, as every decoder conv pads
    expected = (0.25 * padded[:, :-2] + 0.5 * padded[:, 1:-1] + 0.25 * padded[:, 2:]).T
    torch.testing.assert_close(smooth, expected, atol=1e-5, rtol=1e-5)
    field = receptive_field(smoothed_codec.decoder)
    assert field.frame_reach == receptive_field(codec.decoder).frame_reach + 1
    assert not any("smooth" in k for k in smoothed_codec.state_dict())
    assert all(p.requires_grad for p in smoothed_codec.parameters())  # nothing fixed among the parameters
    with pytest.raises(ValueError, match="output_smoothing"):
        CodecConfig.tiny(output_smoothing=(1.0, 1.0))


@pytest.mark.parametrize("chunks", [[1] * 20, [3, 9, 8]])
def test_streaming_with_output_smoothing_equals_offline(codec_and_stats, smoothed_codec, chunks) -> None:
    _, stats = codec_and_stats
    anchor = canonical_anchor(soma77())
    codes = _codes(smoothed_codec, 20, 2)
    offline = _offline(smoothed_codec, stats, codes, anchor)
    _, root, rot = _streamed(smoothed_codec, stats, codes, anchor, chunks)
    assert (root - offline.root_translation).abs().max() < 1e-5
    assert (rot - offline.local_rotations).abs().max() < 1e-4
