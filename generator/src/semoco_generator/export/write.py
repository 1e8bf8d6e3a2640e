"""Writing an exported generator directory: ``semoco-generator export``.

``semoco-generator export CKPT --out model/`` writes::

    model/
      model.safetensors   the DualAxisLM state dict, no pickle
      config.json         format, model_id (semoco-gen- + 16 hex digits of the weights' SHA-256),
                          weights_sha256, task ("text-to-motion"; "prediction" for a model
                          without text), architecture (GeneratorConfig.to_dict()), codec (id
                          and the packet meta: codebook sizes, packet rate, columns, ...),
                          text_encoder (id, width, max tokens), canonical_anchor, training
                          (checkpoint, global step, loss weights, data rules)

The canonical start anchor. Text-to-motion has no observed motion to take an
anchor from (paper Sec. 3.1: "text-conditioned generation starts from a fixed
canonical anchor"). The export stores the mean of the anchors of every clip
of the TRAIN split of the packets the model was trained on: clips are
canonicalised (frame-0 root at the origin of the floor plane, facing +Z), so
the mean is a standing root height, the canonical heading and the average
frame-0 pose; its 6D rotations are means of unit columns, which the decoder's
Gram-Schmidt step turns back into rotations (the chordal mean). Validation and
test clips play no part in it.

:func:`semoco_generator.export.load.load_generator` (and ``DualAxisLM.from_pretrained``)
reads an export with neither Lightning nor pickle, through :mod:`semoco_generator.export.format`.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save

from semoco_generator.export.format import CONFIG_NAME, EXPORT_FORMAT, WEIGHTS_NAME, model_id_from_sha
from semoco_generator.models import DualAxisLM, GeneratorConfig
from semoco_motion.atomic import atomic_write_bytes, atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_motion.exports import file_sha256

ANCHOR_RULE = (
    "mean of the clip anchors of the train split of the packets (paper Sec. 3.1: a fixed canonical anchor)"
)


def checkpoint_entry(path: str | Path) -> dict[str, Any]:
    """The generator part of a Lightning checkpoint, read with torch only (``weights_only``).

    Returns:
        ``{"entry": the module's checkpoint entry, "state_dict": model tensors without the
        "model." prefix, "global_step": int}``.

    Raises:
        MotionInputError: not a readable checkpoint, or not one of ``semoco-generator fit``.
    """
    path = Path(path)
    if not path.is_file():
        raise MotionInputError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError) as e:
        raise MotionInputError(f"{path}: not a readable checkpoint ({str(e).splitlines()[0]})") from None
    if not isinstance(ckpt, dict) or "semoco_generator" not in ckpt:
        raise MotionInputError(
            f"{path}: not a checkpoint of `semoco-generator fit` (no 'semoco_generator' entry)"
        )
    state = {k[len("model.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    return {
        "entry": ckpt["semoco_generator"],
        "state_dict": state,
        "global_step": int(ckpt.get("global_step", 0)),
    }


def canonical_anchor(packet_dir: str | Path, codec_id: str) -> tuple[np.ndarray, int]:
    """The mean anchor ``[465]`` float32 of the train split's clips and the number of clips.

    Raises:
        MotionInputError: packets of another codec, or no train clips.
    """
    from semoco_generator.train.data import split_packet_shards
    from semoco_tokenizer.packets import iter_packet_samples, meta_codec_id, read_packet_meta

    found = meta_codec_id(read_packet_meta(packet_dir))
    if found != codec_id:
        raise MotionInputError(
            f"{packet_dir}: packets of codec {found!r}, but the model was trained on codec {codec_id!r}"
        )
    split_packet_shards(packet_dir, "train")
    total: np.ndarray | None = None
    n = 0
    for sample in iter_packet_samples(packet_dir, "train"):
        a = sample["anchor"].astype(np.float64)
        total = a if total is None else total + a
        n += 1
    if total is None:
        raise MotionInputError(f"{packet_dir}: the train split holds no clip")
    return (total / n).astype(np.float32), n


def export_checkpoint(
    checkpoint: str | Path, out_dir: str | Path, packet_dir: str | Path | None = None
) -> dict[str, Any]:
    """Write ``model.safetensors`` + ``config.json`` for a training checkpoint; return the config dict.

    Args:
        packet_dir: the packets whose train split gives the canonical anchor (default: the
            directory the checkpoint was trained on).
    """
    ckpt = checkpoint_entry(checkpoint)
    entry = ckpt["entry"]
    config = GeneratorConfig.from_dict(entry["generator_config"])
    data = entry.get("data") or {}
    if not data.get("codec_id"):
        raise MotionInputError(f"{checkpoint}: no data record (was it trained through PacketDataModule?)")
    weights = {k: v.detach().cpu().contiguous() for k, v in ckpt["state_dict"].items()}
    # check that the tensors rebuild the model before anything is written
    probe = DualAxisLM(config)
    probe.load_state_dict(weights, strict=True)
    packet_dir = packet_dir if packet_dir is not None else data["packets"]["dir"]
    start_anchor = None  # the motion predictor decodes from the observed anchor (paper Sec. 3.1)
    if config.text_conditioned:
        anchor, clips = canonical_anchor(packet_dir, data["codec_id"])
        start_anchor = {"values": [float(v) for v in anchor], "rule": ANCHOR_RULE, "packets": str(packet_dir),
                        "clips": clips}  # fmt: skip

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # serialised in memory, then written under a temporary name and renamed (semoco_motion.atomic)
    atomic_write_bytes(out_dir / WEIGHTS_NAME, save(weights, metadata={"format": EXPORT_FORMAT}))
    sha = file_sha256(out_dir / WEIGHTS_NAME)
    packets = {k: v for k, v in data["packets"].items() if k != "dir"}
    meta = {
        "format": EXPORT_FORMAT,
        "model_id": model_id_from_sha(sha),
        "weights_sha256": sha,
        "task": "text-to-motion" if config.text_conditioned else "prediction",
        "architecture": config.to_dict(),
        "trainable_parameters": probe.count_parameters(),
        "codec": {"id": data["codec_id"], "packets": packets},
        "text_encoder": dict(data["text_encoder"]),
        "canonical_anchor": start_anchor,
        "training": {
            "checkpoint": str(checkpoint),
            "global_step": ckpt["global_step"],
            "loss_weights": entry.get("loss_weights"),
            "max_packets": data.get("max_packets"),
            "uncaptioned": data.get("uncaptioned"),
            "packets": data["packets"].get("dir"),
        },
    }
    atomic_write_text(out_dir / CONFIG_NAME, json.dumps(meta, indent=1) + "\n")
    return meta


__all__ = ["ANCHOR_RULE", "canonical_anchor", "checkpoint_entry", "export_checkpoint"]
