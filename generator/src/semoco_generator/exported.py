"""Reading an exported generator directory (``model.safetensors`` + ``config.json``), checked, without a model.

The file format of ``semoco-generator export`` (:mod:`semoco_generator.export`
writes it). This module imports nothing else of the package, so that the
model (``DualAxisLM.from_pretrained``) and :func:`semoco_generator.export.load_generator`
can both read exports without an import circle. Neither Lightning nor pickle
is involved. Every problem is a :class:`~semoco_motion.errors.MotionInputError`
that names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.atomic import read_json
from semoco_motion.errors import MotionInputError

EXPORT_FORMAT = "semoco-generator/1"
WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
#: Entries every export's config.json has.
REQUIRED = ("architecture", "model_id", "weights_sha256", "codec", "text_encoder", "task", "canonical_anchor")


def model_id_from_sha(sha256: str) -> str:
    """``semoco-gen-`` + 16 hex digits of the weights' SHA-256."""
    return "semoco-gen-" + sha256[:16]


def read_export(directory: str | Path) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """``(config.json dict, state dict)`` of an exported generator, with format and weights hash checked.

    Raises:
        MotionInputError: no such directory, a missing or unreadable file, another format, a
            missing entry, or weights whose SHA-256 is not the recorded one.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from semoco_tokenizer.exported import file_sha256

    directory = Path(directory)
    if not directory.is_dir():
        raise MotionInputError(
            f"{directory}: no such model directory (make one with `semoco-generator export`)"
        )
    config_file, weights_file = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    for f in (config_file, weights_file):
        if not f.is_file():
            raise MotionInputError(f"{f}: file not found; {directory} is not an exported generator")
    meta = read_json(config_file)
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise MotionInputError(f"{config_file}: format {got!r}, expected {EXPORT_FORMAT!r}")
    for field in REQUIRED:
        if field not in meta:
            raise MotionInputError(f"{config_file}: no {field!r} entry")
    sha = file_sha256(weights_file)
    if sha != meta["weights_sha256"]:
        raise MotionInputError(
            f"{weights_file}: SHA-256 {sha[:16]} does not match model id {meta['model_id']}"
        )
    try:
        weights = load_file(str(weights_file))
    except (SafetensorError, OSError, ValueError) as e:
        raise MotionInputError(f"{weights_file}: not a readable safetensors file ({e})") from None
    return meta, weights


__all__ = ["CONFIG_NAME", "EXPORT_FORMAT", "WEIGHTS_NAME", "model_id_from_sha", "read_export"]
