"""The codec's public inference API: load an exported codec, encode records to packets, decode packets.

This is what the generator half and every tokenizer command use; it needs
torch, numpy and safetensors only (no Lightning, no pickle, no training code)::

    from semoco_tokenizer.inference import load_codec, encode_records, decode_codes

    codec, stats, meta = load_codec("codec/")           # SeMoCo in eval mode, NormStats, config.json
    codes = encode_records(codec, stats, records)        # raw records [N-1, 499] -> codes [ceil((N-1)/4), 16]
    records = decode_codes(codec, stats, codes, num_records=n)   # -> raw records [n, 499]

:func:`encode_records` normalises raw UMR records with the exported
statistics, pads them to a multiple of four by repeating the last record
(:func:`semoco_tokenizer.models.pad_to_packets`) and encodes them, giving
``ceil(records / 4)`` packets; :func:`decode_codes` inverts that and trims
the padding. ``SeMoCo.from_pretrained(dir)`` is ``load_codec(dir)[0]``;
both read the export through :mod:`semoco_tokenizer.codec_folder`, which imports
neither, so the imports run one way (cli -> inference -> models -> codec_folder).
:func:`check_packets` validates packets (dtype, shape, codebook range) before
:func:`decode_codes` runs, naming the source, the column and the packet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.stats import NormStats
from semoco_tokenizer.codec_folder import read_export
from semoco_tokenizer.models import SeMoCo, pad_to_packets
from semoco_tokenizer.models.columns import column_names


def load_codec(directory: str | Path, device: str | torch.device = "cpu") -> tuple[SeMoCo, NormStats, dict]:
    """Load an exported codec: ``(SeMoCo in eval mode, NormStats, config.json dict)``.

    Needs neither Lightning nor pickle. The module has no semantic head
    (``semantic_head is None``): encode, decode and forward work, the
    semantic descriptor is None.

    Raises:
        MotionInputError: no such directory, a missing file, another format, weights whose
            hash is not the recorded codec id, or weights that do not fit the architecture.
    """
    meta, weights = read_export(directory)
    codec = SeMoCo.from_export(meta, weights, directory)
    norm = meta["normalization"]
    stats = NormStats(
        np.asarray(norm["mean"], dtype=np.float32),
        np.asarray(norm["std"], dtype=np.float32),
        int(norm["count"]),
    )
    return codec.to(device).eval(), stats, meta


# --- inference --------------------------------------------------------------------------


def normalise(records: np.ndarray | Tensor, stats: NormStats) -> Tensor:
    """Raw records ``[..., D]`` -> z-scored float32 tensor (contact channels have mean 0, std 1)."""
    x = torch.as_tensor(np.asarray(records, dtype=np.float32))
    return (x - torch.as_tensor(stats.mean)) / torch.as_tensor(stats.std)


def denormalise(records: Tensor, stats: NormStats) -> Tensor:
    """Normalised records ``[..., D]`` -> physical units (float32)."""
    return records.float() * torch.as_tensor(stats.std, device=records.device) + torch.as_tensor(
        stats.mean, device=records.device
    )


def num_packets(num_records: int, downsample: int = 4) -> int:
    """Packets of a clip of ``num_records`` records: ``ceil(num_records / downsample)``."""
    return -(-int(num_records) // downsample)


@torch.no_grad()
def encode_records(codec: SeMoCo, stats: NormStats, records: np.ndarray | Tensor) -> Tensor:
    """Packets of one clip: raw records ``[N-1, 499]`` -> codes ``[ceil((N-1)/4), 16]`` long (CPU).

    The records are padded to a multiple of four by repeating the last one.
    """
    device = next(codec.parameters()).device
    x = normalise(records, stats)[None].to(device)
    padded, _ = pad_to_packets(x, codec.config.downsample)
    return codec.encode(padded)[0].cpu()


def check_packets(
    codec: SeMoCo,
    codes: np.ndarray | Tensor,
    levels: int | None = None,
    num_records: int | None = None,
    source: str = "codes",
) -> None:
    """Refuse packets the codec cannot decode, before it runs: integer ``[T, n]`` codes, ``1 <= n <= 16``,
    every code inside its column's codebook, ``levels`` in range, ``num_records`` fitting ``T`` packets.

    Raises:
        MotionInputError: naming ``source`` (the file, or shard and key), and for a code outside
            its codebook the packet, the column and the code.
    """
    config = codec.config
    c = torch.as_tensor(codes) if isinstance(codes, Tensor) else torch.from_numpy(np.asarray(codes))
    if c.dtype.is_floating_point or c.dtype.is_complex or c.dtype == torch.bool:
        raise MotionInputError(f"{source}: codes of dtype {c.dtype}; packets hold integer codes (int16)")
    if c.ndim != 2 or not 1 <= c.shape[1] <= config.num_codes or c.shape[0] == 0:
        raise MotionInputError(
            f"{source}: codes of shape {tuple(c.shape)}; expected [packets >= 1, {config.num_codes}]"
        )
    if levels is not None and not 0 <= levels < c.shape[1]:
        raise MotionInputError(f"{source}: levels={levels}; these packets allow 0 .. {c.shape[1] - 1}")
    size = config.codebook_size
    bad = (c < 0) | (c >= size)
    if bool(bad.any()):
        t, col = (int(v) for v in bad.nonzero()[0])
        raise MotionInputError(
            f"{source}: packet {t}, column {col} ({column_names(config)[col]}): code {int(c[t, col])} "
            f"outside the codebook (0 .. {size - 1}); {int(bad.sum())} such codes"
        )
    if num_records is not None and num_packets(num_records, config.downsample) != c.shape[0]:
        raise MotionInputError(
            f"{source}: {num_records} records do not fit {c.shape[0]} packets "
            f"(expected {num_packets(num_records, config.downsample)})"
        )


@torch.no_grad()
def decode_codes(
    codec: SeMoCo,
    stats: NormStats,
    codes: np.ndarray | Tensor,
    levels: int | None = None,
    num_records: int | None = None,
    source: str = "codes",
) -> Tensor:
    """Raw records from one clip's packets: ``codes [T, n]`` -> ``[num_records or 4T, 499]`` float32 (CPU).

    Args:
        levels: kinematic levels used after the semantic code (0..15); None = all columns given.
        num_records: trim the decoded ``4T`` records to the clip's length (drops the padding).
        source: what the codes came from, for error messages.

    Raises:
        MotionInputError: packets the codec cannot decode (:func:`check_packets`).
    """
    check_packets(codec, codes, levels, num_records, source)
    device = next(codec.parameters()).device
    c = torch.as_tensor(np.asarray(codes) if not isinstance(codes, Tensor) else codes).long()[None].to(device)
    rec = denormalise(codec.decode(c, levels=levels)[0], stats).cpu()
    return rec if num_records is None else rec[: int(num_records)]
