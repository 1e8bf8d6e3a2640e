"""Lightning checkpoint -> exported model directory (``model.safetensors`` + ``config.json``)."""

from __future__ import annotations

import pickle
from pathlib import Path

import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.model import RetrievalConfig, RetrievalModel


def export_checkpoint(checkpoint: str | Path, out_dir: str | Path) -> RetrievalModel:
    """Rebuild the model of a training checkpoint and save it with ``save_pretrained``.

    The checkpoint is read with ``weights_only=True`` (no code runs from it).
    Returns the exported model with its ``model_id`` set.
    """
    checkpoint = Path(checkpoint)
    try:
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise MotionInputError(f"{checkpoint}: checkpoint not found") from None
    except (pickle.UnpicklingError, RuntimeError) as e:
        raise MotionInputError(f"{checkpoint}: not a readable retrieval checkpoint ({e})") from None
    try:
        hparams = ckpt["hyper_parameters"]
        state = ckpt["state_dict"]
    except (KeyError, TypeError):
        raise MotionInputError(
            f"{checkpoint}: no hyper_parameters / state_dict (not a Lightning checkpoint)"
        ) from None
    model = RetrievalModel(RetrievalConfig.from_dict(hparams["model"]))
    weights = {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if missing or unexpected:
        raise MotionInputError(f"{checkpoint}: missing tensors {missing}, unexpected {unexpected}")
    if not model.has_feature_stats:
        raise MotionInputError(f"{checkpoint}: the model has no feature statistics (was it trained?)")
    extra = {
        "training": {
            "checkpoint": checkpoint.name,
            "global_step": int(ckpt.get("global_step", 0)),
            "epoch": int(ckpt.get("epoch", 0)),
            "seed": hparams.get("seed"),
            "loss": hparams.get("loss"),
            "optim": hparams.get("optim"),
        }
    }
    model.save_pretrained(out_dir, extra=extra)
    return model.freeze()
