"""From prompts to motion: encode captions, sample packets, decode them with the codec.

The generator only uses the tokenizer's public inference API
(:mod:`semoco_tokenizer.inference`): packets are decoded to UMR records and
materialised from an anchor (paper Sec. 3.1: text-conditioned generation
starts from a fixed canonical anchor; the export stores which one).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semoco_generator.infer.fast import precision_of
from semoco_generator.options import SampleOptions
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.skeleton import get_skeleton
from semoco_motion.stats import NormStats
from semoco_motion.text.encoders import TextEncoder
from semoco_motion.umr import materialize_motion
from semoco_tokenizer.inference import decode_codes
from semoco_tokenizer.models import SeMoCo


def encode_prompts(encoder: TextEncoder, prompts: Sequence[str], max_tokens: int) -> tuple[Tensor, Tensor]:
    """Captions -> token features ``[B, L, C]`` float32 and prefix mask ``[B, L]``, at most ``max_tokens``.

    The encoder keeps at most its own ``max_tokens`` (64) tokens, as it did
    when the caption store the model trained on was built.
    """
    for i, p in enumerate(prompts):
        if not str(p).strip():
            raise MotionInputError(f"prompt {i + 1} is empty")
    features, mask = encoder.encode([str(p) for p in prompts])
    return features[:, :max_tokens].float(), mask[:, :max_tokens].bool()


def text_encoder_spec(encoder_id: str, spec: str | None = None) -> str:
    """The spec that rebuilds the encoder a model was trained with (``minilm``, ``hash:W``), or ``spec``.

    Encoders whose weights live in a user's folder (``t5:/path`` ...) cannot
    be rebuilt from their id: the user names the folder.
    """
    if spec:
        return spec
    family, _, rest = encoder_id.partition(":")
    if family == "minilm":
        return "minilm"
    if family == "hash":
        return "hash:" + rest.split("@", 1)[0]
    raise MotionInputError(
        f"the model was trained with text encoder {encoder_id}; name its weights' folder as the text encoder "
        f"spec ({family}:/path/to/its/weights)"
    )


def check_codes(codes: Tensor, codebook_sizes: Sequence[int], what: str) -> None:
    """Refuse packets ``[T, n]`` whose codes fall outside the codebooks (names the column and packet)."""
    if codes.ndim != 2 or codes.shape[1] != len(codebook_sizes):
        raise MotionInputError(
            f"{what}: packets of shape {tuple(codes.shape)}, expected [T, {len(codebook_sizes)}]"
        )
    sizes = torch.as_tensor(list(codebook_sizes))
    bad = (codes < 0) | (codes >= sizes)
    if bool(bad.any()):
        t, col = (int(x) for x in bad.nonzero()[0])
        raise MotionInputError(
            f"{what}: code {int(codes[t, col])} at packet {t}, column {col} is outside its codebook of {int(sizes[col])}"
        )


def packets_to_motion(
    codec: SeMoCo,
    stats: NormStats,
    codes: Tensor,
    anchor: Tensor | np.ndarray,
    num_records: int | None = None,
) -> Motion:
    """Packets ``[T, 16]`` + anchor ``[465]`` -> a Motion of ``num_records + 1`` frames (default ``4T + 1``)."""
    records = decode_codes(codec, stats, codes, num_records=num_records)
    anchor = torch.as_tensor(np.asarray(anchor, dtype=np.float32))
    return materialize_motion(records, anchor, get_skeleton(codec.config.skeleton), codec.config.fps)


def check_pair(model_meta: dict, codec_meta: dict, model_dir: str | Path, codec_dir: str | Path) -> None:
    """Refuse a model and a codec that do not belong together (names both ids)."""
    want, have = model_meta["codec"]["id"], codec_meta["codec_id"]
    if want != have:
        raise MotionInputError(
            f"{model_dir}: the model was trained on packets of codec {want}, but {codec_dir} is codec {have}"
        )


def seconds_to_packets(seconds: float, packet_rate: float, min_packets: int, max_packets: int) -> int:
    """Forced length in packets for ``seconds`` of motion; a user error outside what the model can produce."""
    packets = round(float(seconds) * packet_rate)
    if not min_packets <= packets <= max_packets:
        raise MotionInputError(
            f"seconds {seconds:g} is {packets} packets; the model produces {min_packets} to {max_packets} "
            f"({min_packets / packet_rate:g} to {max_packets / packet_rate:g} s)"
        )
    return packets


def write_samples(
    out_dir: str | Path,
    prompts: Sequence[str],
    samples: Sequence[Tensor],
    motions: Sequence[Motion],
    anchor: np.ndarray,
    *,
    codec_id: str,
    packet_rate: float,
    settings: dict,
    model_id: str,
    num_samples: int,
) -> dict:
    """Write per sample ``packets.npz`` (readable by ``semoco-tokenizer decode``), ``.npz`` motion, ``.bvh``,
    ``.gif``, and ``index.json``, into a staging folder renamed into place when complete."""
    from semoco_motion.atomic import atomic_write_text, staged_dir
    from semoco_motion.io.bvh import write_bvh
    from semoco_motion.io.npz import save_motion
    from semoco_motion.render import render_motions
    from semoco_tokenizer.packets import NPZ_FORMAT

    entries = []
    with staged_dir(out_dir) as staging:
        for i, (codes, motion) in enumerate(zip(samples, motions, strict=True)):
            prompt = prompts[i // num_samples]
            stem = f"sample-{i // num_samples:03d}-{i % num_samples:02d}"
            np.savez(
                staging / f"{stem}.packets.npz",
                format=np.array(NPZ_FORMAT),
                codes=codes.numpy().astype(np.int16),
                anchor=np.asarray(anchor, dtype=np.float32),
                records=np.array(4 * int(codes.shape[0])),
                fps=np.array(float(motion.fps)),
                packet_rate=np.array(float(packet_rate)),
                codec_id=np.array(codec_id),
                captions=np.array([prompt]),
                source=np.array(f"semoco-generator sample ({model_id})"),
            )
            motion.captions = [prompt]
            motion.source = f"semoco-generator sample ({model_id}, seed row {i})"
            save_motion(motion, staging / f"{stem}.npz")
            write_bvh(motion, staging / f"{stem}.bvh")
            render_motions([motion], staging / f"{stem}.gif", title=prompt)
            entries.append({"prompt": prompt, "sample": i % num_samples, "packets": int(codes.shape[0]),
                            "frames": int(motion.num_frames), "seconds": round(motion.num_frames / motion.fps, 3),
                            "files": {k: f"{stem}{ext}" for k, ext in (("packets", ".packets.npz"), ("motion", ".npz"),
                                                                       ("bvh", ".bvh"), ("gif", ".gif"))}})  # fmt: skip
        index = {"format": "semoco-samples/1", "model_id": model_id, "codec_id": codec_id,
                 "sampling": settings, "samples": entries}  # fmt: skip
        atomic_write_text(staging / "index.json", json.dumps(index, indent=1) + "\n")
    return index


def sample_to_dir(options: SampleOptions) -> dict:
    """``semoco-generator sample``: prompts -> packets -> motion files under ``options.out_dir``
    (see :func:`write_samples`).

    Every input is checked before anything is sampled: the options' ranges
    (:class:`~semoco_generator.options.SampleOptions`), the model is a
    text-to-motion model, the codec is the one its packets came from, the
    text encoder is the one it trained with, the length is one the model can
    produce.
    """
    from semoco_generator.export.format import require_task
    from semoco_generator.export.load import anchor_tensor, load_generator
    from semoco_generator.infer.sampling import sample_packets
    from semoco_motion.text.encoders import get_text_encoder
    from semoco_tokenizer.inference import load_codec

    o = options
    model_dir, codec_dir, out_dir, device = o.model_dir, o.codec_dir, o.out_dir, o.device
    prompts, seconds, num_samples, seed = o.prompts, o.seconds, o.num_samples, o.seed
    text_encoder, settings = o.text_encoder, o.sampling
    model, meta = load_generator(model_dir, device, o.precision)
    require_task(meta, model_dir, "text-to-motion", "sample")
    if not Path(codec_dir).is_dir():
        raise MotionInputError(f"{codec_dir}: no such codec directory")
    codec, stats, codec_meta = load_codec(codec_dir, device)
    check_pair(meta, codec_meta, model_dir, codec_dir)
    config = model.config
    rate = float(codec.config.packet_rate)
    trained_max = int(meta["training"].get("max_packets") or config.max_packets)
    lengths = None
    if seconds is not None:
        n = seconds_to_packets(seconds, rate, 2, min(trained_max, config.max_packets))
        lengths = [n] * (len(prompts) * num_samples)
    want = meta["text_encoder"]["id"]
    encoder = get_text_encoder(text_encoder_spec(want, text_encoder), device)
    if encoder.encoder_id != want:
        raise MotionInputError(
            f"text encoder {encoder.encoder_id} is not the one {model_dir} trained with ({want})"
        )
    text, mask = encode_prompts(encoder, prompts, config.max_text_tokens)
    text = text.repeat_interleave(num_samples, dim=0)
    mask = mask.repeat_interleave(num_samples, dim=0)
    settings = dataclasses.replace(settings, max_packets=trained_max)
    generator = torch.Generator(device=device).manual_seed(int(seed))
    samples = sample_packets(model, text, mask, settings, lengths=lengths, generator=generator)
    anchor = anchor_tensor(meta)
    motions = [packets_to_motion(codec, stats, codes, anchor) for codes in samples]
    return write_samples(out_dir, prompts, samples, motions, anchor.numpy(), codec_id=codec_meta["codec_id"],
                         packet_rate=rate, settings={**settings.to_dict(), "precision": precision_of(model), "seed": int(seed),
                         "forced_packets": lengths[0] if lengths else None}, model_id=meta["model_id"],
                         num_samples=num_samples)  # fmt: skip
