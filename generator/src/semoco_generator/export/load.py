"""Loading an exported generator for inference: the model, its ``config.json`` and its start anchor.

The file format and its checks are :mod:`semoco_generator.export.format`'s; this module adds
the model (:meth:`DualAxisLM.from_pretrained`). Neither Lightning nor pickle is involved.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from semoco_generator.export.format import CONFIG_NAME
from semoco_generator.models import DualAxisLM
from semoco_motion.atomic import read_json


def load_generator(
    directory: str | Path, device: str | torch.device = "cpu", precision: str = "reference"
) -> tuple[DualAxisLM, dict[str, Any]]:
    """Load an exported generator: ``(DualAxisLM in eval mode, config.json dict)``; no Lightning, no pickle.

    ``precision`` other than ``reference`` returns the fast sampling model of
    :func:`semoco_generator.infer.fast.fast_model` instead (cached sampling only).

    Raises:
        MotionInputError: see :meth:`DualAxisLM.from_pretrained`.
    """
    from semoco_generator.infer.fast import fast_model

    model = fast_model(DualAxisLM.from_pretrained(directory, device), precision)
    return model, read_json(Path(directory) / CONFIG_NAME)


def anchor_tensor(meta: dict[str, Any]) -> torch.Tensor:
    """The export's canonical start anchor ``[465]`` float32 (text-to-motion exports only)."""
    return torch.tensor(meta["canonical_anchor"]["values"], dtype=torch.float32)


__all__ = ["anchor_tensor", "load_generator"]
