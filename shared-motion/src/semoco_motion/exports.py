"""Reading an export folder (``model.safetensors`` + ``config.json``), checked, without a model.

The codec (``semoco-tokenizer export``) and the generator (``semoco-generator
export``) write the same layout: the weights, and a ``config.json`` with a
``format`` string, the weights' SHA-256 and the entries a model needs. Every
problem is a :class:`~semoco_motion.errors.MotionInputError` that names the file.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.atomic import read_json
from semoco_motion.errors import MotionInputError

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_export_folder(
    directory: str | Path,
    export_format: str,
    required: Sequence[str],
    id_field: str,
    folder_noun: str,
    kind: str,
    command: str,
) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """``(config.json dict, state dict)`` of an export folder, with format, entries and weights hash checked.

    Args:
        export_format: the ``format`` that ``config.json`` must carry.
        required: entries ``config.json`` must have (``weights_sha256`` is checked anyway).
        id_field: the entry that names the model in the hash-mismatch message (``codec_id``).
        folder_noun, kind, command: wording of the messages ("no such {folder_noun} directory
            (make one with `{command}`)", "{dir} is not an exported {kind}").

    Raises:
        MotionInputError: no such directory, a missing or unreadable file, another format,
            a missing entry, or weights whose SHA-256 is not the recorded one.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    if not directory.is_dir():
        raise MotionInputError(f"{directory}: no such {folder_noun} directory (make one with `{command}`)")
    config_file, weights_file = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    for f in (config_file, weights_file):
        if not f.is_file():
            raise MotionInputError(f"{f}: file not found; {directory} is not an exported {kind}")
    meta = read_json(config_file, fmt=export_format)
    for field in (*required, *(() if "weights_sha256" in required else ("weights_sha256",))):
        if field not in meta:
            raise MotionInputError(f"{config_file}: no {field!r} entry")
    sha = file_sha256(weights_file)
    if sha != meta["weights_sha256"]:
        raise MotionInputError(
            f"{weights_file}: SHA-256 {sha[:16]} does not match {id_field.replace('_', ' ')} {meta.get(id_field)}"
        )
    try:
        weights = load_file(str(weights_file))
    except (SafetensorError, OSError, ValueError) as e:
        raise MotionInputError(f"{weights_file}: not a readable safetensors file ({e})") from None
    return meta, weights


__all__ = ["CONFIG_NAME", "WEIGHTS_NAME", "file_sha256", "read_export_folder"]
