"""The exported codec folder (``model.safetensors`` + ``config.json``): its format and its checked reader.

The file format of ``semoco-tokenizer export`` (:mod:`semoco_tokenizer.export`
writes it). This module imports nothing else of the package, so that both the
model (``SeMoCo.from_pretrained``) and the inference API
(:func:`semoco_tokenizer.inference.load_codec`) can read exports without an
import circle. The checks are :func:`semoco_motion.exports.read_export_folder`'s;
every problem is a :class:`~semoco_motion.errors.MotionInputError` that names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.exports import CONFIG_NAME, WEIGHTS_NAME, file_sha256, read_export_folder

EXPORT_FORMAT = "semoco-codec/1"


def read_export(directory: str | Path) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """``(config.json dict, state dict)`` of an exported codec, with format and weights hash checked.

    Raises:
        MotionInputError: no such directory, a missing or unreadable file, another format,
            or weights whose SHA-256 is not the recorded one.
    """
    return read_export_folder(
        directory, EXPORT_FORMAT, ("architecture", "normalization", "codec_id", "weights_sha256"),
        id_field="codec_id", folder_noun="codec", kind="codec", command="semoco-tokenizer export",
    )  # fmt: skip


__all__ = ["CONFIG_NAME", "EXPORT_FORMAT", "WEIGHTS_NAME", "file_sha256", "read_export"]
