"""Writing an exported codec folder from a training checkpoint.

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
any change of a weight changes it. The folder's format and its checked reader
are :mod:`semoco_tokenizer.codec_folder`; loading and running an exported codec is
:mod:`semoco_tokenizer.inference` (``load_codec``, ``encode_records``,
``decode_codes``), which needs neither Lightning nor pickle and checks the id.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from semoco_motion.atomic import atomic_path, atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.codec_folder import CONFIG_NAME, EXPORT_FORMAT, WEIGHTS_NAME, file_sha256
from semoco_tokenizer.models import CodecConfig, SeMoCo
from semoco_tokenizer.models.columns import column_names

HEAD_PREFIX = "semantic_head."


# --- ids ------------------------------------------------------------------------------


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
    if not Path(path).is_file():
        raise MotionInputError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:  # a file that is no checkpoint makes the unpickler fail in any way
        first = f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
        raise MotionInputError(f"{path}: not a readable Lightning checkpoint ({first})") from None
    if not isinstance(ckpt, dict) or "semoco" not in ckpt or "state_dict" not in ckpt:
        raise MotionInputError(f"{path}: not a SeMoCo training checkpoint (no 'semoco' entry)")
    state = {k[len("codec.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("codec.")}
    return {"semoco": ckpt["semoco"], "state_dict": state, "global_step": int(ckpt.get("global_step", 0))}


def export_checkpoint(checkpoint: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Write ``model.safetensors`` + ``config.json`` for a training checkpoint; return the config dict.

    Raises:
        MotionInputError: not a SeMoCo checkpoint, or one without normalisation statistics.
    """
    entry = checkpoint_entry(checkpoint)
    semoco = entry["semoco"]
    config = CodecConfig.from_dict(semoco["codec_config"])
    stats = semoco.get("stats")
    if stats is None:
        raise MotionInputError(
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
