"""Exported codec directories and the inference helpers every command uses.

``semoco-tokenizer export CKPT --out codec/`` writes::

    codec/
      model.safetensors   the codec's state dict (encoder, quantizer with its codebook
                          buffers, decoder), no pickle; the training-only semantic head G
                          is left out (paper Sec. 3.2: G is a training-only head)
      config.json         format, codec_id, weights_sha256, architecture (CodecConfig dict),
                          normalisation (train-split mean / std per channel), teacher
                          (id, dir), corpus (dir, manifest sha256), packet (rate, codes,
                          codebook sizes, bit rate), training (checkpoint, step)

The codec id is ``semoco-`` + the first 16 hex digits of the SHA-256 of
``model.safetensors``, so two exports of the same weights share an id and
any change of a weight changes it. :func:`load_codec` rebuilds the module
from these two files with torch and safetensors only (neither Lightning nor
pickle) and checks the id.

Inference helpers (used by ``cache``, ``encode``, ``decode``, ``evaluate``):
:func:`encode_records` normalises raw UMR records with the exported
statistics, pads them to a multiple of four by repeating the last record
(:func:`semoco_tokenizer.models.pad_to_packets`) and encodes them, giving
``ceil(records / 4)`` packets; :func:`decode_codes` inverts that and trims
the padding.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import Tensor

from semoco_motion.atomic import atomic_path, atomic_write_text
from semoco_motion.stats import NormStats
from semoco_tokenizer.models import CodecConfig, EMACodebook, SeMoCo, SplitQuantizer, pad_to_packets

EXPORT_FORMAT = "semoco-codec/1"
WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
HEAD_PREFIX = "semantic_head."


# --- the codec's codebooks -------------------------------------------------------------


def packet_codebooks(codec: SeMoCo) -> list[EMACodebook]:
    """The codebook of every packet column, in column order (column 0 = the semantic code)."""
    q = codec.quantizer
    if isinstance(q, SplitQuantizer):
        return [q.semantic, *q.kinematic.codebooks]
    return list(q.chain.codebooks)


def column_names(config: CodecConfig) -> list[str]:
    """Human names of the packet columns: ``semantic, kin1 .. kin15`` (single chain: ``level0 ..``)."""
    if config.quantizer == "split":
        return ["semantic", *(f"kin{i}" for i in range(1, config.num_codes))]
    return [f"level{i}" for i in range(config.num_codes)]


@torch.no_grad()
def semantic_embeddings(codec: SeMoCo, codes: Tensor) -> Tensor:
    """The quantized semantic embeddings z_sem that the head G reads, from packets.

    ``codes [B, T, >= 1]`` -> ``[B, T, latent]``: the projected semantic code
    (split), or the quantized sum of the ``semantic_levels`` prefix (single
    chain). Equal in value to ``CodecOutput.semantic`` of the same packets.
    """
    q = codec.quantizer
    if isinstance(q, SplitQuantizer):
        return q.sem_out(q.semantic.lookup(codes[..., 0].long()))
    n = len(codec.config.semantic_levels)
    return q.chain.decode(codes[..., :n].long())


# --- ids ------------------------------------------------------------------------------


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def codec_id_from_sha(sha256: str) -> str:
    """``semoco-`` + 16 hex digits of the weights' SHA-256."""
    return "semoco-" + sha256[:16]


# --- checkpoints -------------------------------------------------------------------------


def checkpoint_entry(path: str | Path) -> dict[str, Any]:
    """The codec part of a Lightning training checkpoint, read with torch only (``weights_only``).

    Returns:
        ``{"semoco": the module's checkpoint entry, "state_dict": codec tensors without
        the "codec." prefix (semantic head included), "global_step": int}``.
    """
    ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    if "semoco" not in ckpt:
        raise ValueError(f"{path}: not a SeMoCo training checkpoint (no 'semoco' entry)")
    state = {k[len("codec.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("codec.")}
    return {"semoco": ckpt["semoco"], "state_dict": state, "global_step": int(ckpt.get("global_step", 0))}


def export_checkpoint(checkpoint: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Write ``model.safetensors`` + ``config.json`` for a training checkpoint; return the config dict.

    Raises:
        ValueError: not a SeMoCo checkpoint, or one without normalisation statistics.
    """
    entry = checkpoint_entry(checkpoint)
    semoco = entry["semoco"]
    config = CodecConfig.from_dict(semoco["codec_config"])
    stats = semoco.get("stats")
    if stats is None:
        raise ValueError(
            f"{checkpoint}: no normalisation statistics (was it trained through CodecDataModule?)"
        )
    weights = {
        k: v.detach().cpu().contiguous()
        for k, v in entry["state_dict"].items()
        if not k.startswith(HEAD_PREFIX)
    }
    # check that the tensors rebuild the module before anything is written
    probe = SeMoCo(config)
    probe.semantic_head = None
    probe.load_state_dict(weights, strict=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / WEIGHTS_NAME, suffix=".safetensors") as tmp:
        save_file(weights, str(tmp), metadata={"format": EXPORT_FORMAT})
        # safetensors writes a fresh private file; give it the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
    sha = file_sha256(out_dir / WEIGHTS_NAME)
    meta = {
        "format": EXPORT_FORMAT,
        "codec_id": codec_id_from_sha(sha),
        "weights_sha256": sha,
        "architecture": config.to_dict(),
        "normalization": {
            "count": int(stats["count"]),
            "mean": [float(v) for v in stats["mean"].tolist()],
            "std": [float(v) for v in stats["std"].tolist()],
        },
        "teacher": semoco.get("teacher"),
        "corpus": semoco.get("corpus") or {},
        "packet": {
            "num_codes": config.num_codes,
            "columns": column_names(config),
            "codebook_sizes": [config.codebook_size] * config.num_codes,
            "packet_rate_hz": config.packet_rate,
            "record_fps": config.fps,
            "downsample": config.downsample,
            "bitrate_bps": config.bitrate,
        },
        "training": {"checkpoint": str(checkpoint), "global_step": entry["global_step"]},
        "semantic_head": "omitted (training only)",
    }
    atomic_write_text(out_dir / CONFIG_NAME, json.dumps(meta, indent=1) + "\n")
    return meta


def load_codec(directory: str | Path, device: str | torch.device = "cpu") -> tuple[SeMoCo, NormStats, dict]:
    """Load an exported codec: ``(SeMoCo in eval mode, NormStats, config.json dict)``.

    Needs neither Lightning nor pickle. The module has no semantic head
    (``semantic_head is None``): encode, decode and forward work, the
    semantic descriptor is None.

    Raises:
        FileNotFoundError: no ``config.json`` or ``model.safetensors``.
        ValueError: wrong format, or weights whose hash is not the recorded codec id.
    """
    directory = Path(directory)
    config_file, weights_file = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    if not config_file.is_file() or not weights_file.is_file():
        raise FileNotFoundError(
            f"{directory}: not an exported codec (needs {CONFIG_NAME} and {WEIGHTS_NAME})"
        )
    meta = json.loads(config_file.read_text())
    if meta.get("format") != EXPORT_FORMAT:
        raise ValueError(f"{config_file}: format {meta.get('format')!r}, expected {EXPORT_FORMAT!r}")
    sha = file_sha256(weights_file)
    if sha != meta.get("weights_sha256"):
        raise ValueError(f"{weights_file}: SHA-256 {sha[:16]} does not match codec id {meta.get('codec_id')}")
    config = CodecConfig.from_dict(meta["architecture"])
    codec = SeMoCo(config)
    codec.semantic_head = None
    codec.load_state_dict(load_file(str(weights_file)), strict=True)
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


@torch.no_grad()
def decode_codes(
    codec: SeMoCo,
    stats: NormStats,
    codes: np.ndarray | Tensor,
    levels: int | None = None,
    num_records: int | None = None,
) -> Tensor:
    """Raw records from one clip's packets: ``codes [T, n]`` -> ``[num_records or 4T, 499]`` float32 (CPU).

    Args:
        levels: kinematic levels used after the semantic code (0..15); None = all columns given.
        num_records: trim the decoded ``4T`` records to the clip's length (drops the padding).
    """
    device = next(codec.parameters()).device
    c = torch.as_tensor(np.asarray(codes)).long()[None].to(device)
    rec = denormalise(codec.decode(c, levels=levels)[0], stats).cpu()
    return rec if num_records is None else rec[: int(num_records)]
