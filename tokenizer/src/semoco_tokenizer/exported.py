"""Reading an exported codec directory (``model.safetensors`` + ``config.json``), checked, without a model.

The file format of ``semoco-tokenizer export`` (:mod:`semoco_tokenizer.export`
writes it). This module imports nothing else of the package, so that both the
model (``SeMoCo.from_pretrained``) and the inference API
(:func:`semoco_tokenizer.inference.load_codec`) can read exports without an
import circle. Every problem is a :class:`~semoco_motion.errors.MotionInputError`
that names the file.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.atomic import read_json
from semoco_motion.errors import MotionInputError

EXPORT_FORMAT = "semoco-codec/1"
WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_export(directory: str | Path) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """``(config.json dict, state dict)`` of an exported codec, with format and weights hash checked.

    Raises:
        MotionInputError: no such directory, a missing or unreadable file, another format,
            or weights whose SHA-256 is not the recorded one.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    if not directory.is_dir():
        raise MotionInputError(
            f"{directory}: no such codec directory (make one with `semoco-tokenizer export`)"
        )
    config_file, weights_file = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    for f in (config_file, weights_file):
        if not f.is_file():
            raise MotionInputError(f"{f}: file not found; {directory} is not an exported codec")
    meta = read_json(config_file)
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise MotionInputError(f"{config_file}: format {got!r}, expected {EXPORT_FORMAT!r}")
    for field in ("architecture", "normalization", "codec_id", "weights_sha256"):
        if field not in meta:
            raise MotionInputError(f"{config_file}: no {field!r} entry")
    sha = file_sha256(weights_file)
    if sha != meta["weights_sha256"]:
        raise MotionInputError(
            f"{weights_file}: SHA-256 {sha[:16]} does not match codec id {meta.get('codec_id')}"
        )
    try:
        weights = load_file(str(weights_file))
    except (SafetensorError, OSError, ValueError) as e:
        raise MotionInputError(f"{weights_file}: not a readable safetensors file ({e})") from None
    return meta, weights


__all__ = ["CONFIG_NAME", "EXPORT_FORMAT", "WEIGHTS_NAME", "file_sha256", "read_export"]
