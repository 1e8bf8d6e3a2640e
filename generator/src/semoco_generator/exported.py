"""Reading an exported generator directory (``model.safetensors`` + ``config.json``), checked, without a model.

The file format of ``semoco-generator export`` (:mod:`semoco_generator.export`
writes it). This module imports nothing else of the package, so that the
model (``DualAxisLM.from_pretrained``) and :func:`semoco_generator.export.load_generator`
can both read exports without an import circle. Neither Lightning nor pickle
is involved. The checks are :func:`semoco_motion.exports.read_export_folder`'s;
every problem is a :class:`~semoco_motion.errors.MotionInputError` that names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.exports import CONFIG_NAME, WEIGHTS_NAME, read_export_folder

EXPORT_FORMAT = "semoco-generator/1"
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
    return read_export_folder(
        directory, EXPORT_FORMAT, REQUIRED, id_field="model_id", folder_noun="model", kind="generator",
        command="semoco-generator export",
    )  # fmt: skip


__all__ = ["CONFIG_NAME", "EXPORT_FORMAT", "WEIGHTS_NAME", "model_id_from_sha", "read_export"]
