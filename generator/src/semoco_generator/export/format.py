"""Reading an exported generator directory (``model.safetensors`` + ``config.json``), checked, without a model.

The file format of ``semoco-generator export`` (:mod:`semoco_generator.export.write`
writes it). This module imports nothing else of the package, so that the
model (``DualAxisLM.from_pretrained``) and :func:`semoco_generator.export.load.load_generator`
can both read exports without an import circle. Neither Lightning nor pickle
is involved. The checks are :func:`semoco_motion.exports.read_export_folder`'s;
every problem is a :class:`~semoco_motion.errors.MotionInputError` that names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.exports import CONFIG_NAME, WEIGHTS_NAME, read_export_folder

EXPORT_FORMAT = "semoco-generator/1"
#: Entries every export's config.json has.
REQUIRED = ("architecture", "model_id", "weights_sha256", "codec", "text_encoder", "task", "canonical_anchor")
#: The tasks an export records (config.json's ``task``), as a refusal names them.
TASK_NOUNS = {"text-to-motion": "text-to-motion", "prediction": "motion-prediction"}
#: The other task's command for the same job, named in a refusal.
COUNTERPART = {"sample": "predict", "predict": "sample", "evaluate": "evaluate-prediction",
               "evaluate-prediction": "evaluate", "serve --model": "serve --predictor",
               "serve --predictor": "serve --model"}  # fmt: skip


def require_task(meta: dict[str, Any], model_dir: str | Path, task: str, command: str) -> None:
    """Refuse a model exported for another task than ``command``'s.

    Raises:
        MotionInputError: one line naming ``model_dir``, the model's task and the command to use instead.
    """
    got = meta.get("task")
    if got == task:
        return
    noun = TASK_NOUNS.get(str(got), repr(got))
    instead = COUNTERPART.get(command) if got in TASK_NOUNS else None
    hint = f": use `semoco-generator {instead}`" if instead else ""
    raise MotionInputError(
        f"{model_dir}: a {noun} model (task {got!r}); `semoco-generator {command}` needs a {TASK_NOUNS[task]} "
        f"model{hint}"
    )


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


__all__ = ["CONFIG_NAME", "EXPORT_FORMAT", "TASK_NOUNS", "WEIGHTS_NAME", "model_id_from_sha", "read_export",
           "require_task"]  # fmt: skip
