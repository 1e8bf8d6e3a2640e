"""The two frozen roles of an exported retrieval model: SeMoCo teacher and evaluator.

Paper sup:tmr-soma: one frozen motion encoder gives the semantic teacher
descriptors SeMoCo distils into; a separately trained frozen copy defines the
evaluation space. Every report that uses an evaluator records its id.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.model import CONFIG_NAME, RetrievalModel


def load_teacher(directory: str | Path, device: str | torch.device = "cpu") -> RetrievalModel:
    """A frozen model for :meth:`RetrievalModel.window_descriptor` (``[B, 64, 77, 3]`` -> ``[B, 256]``)."""
    return RetrievalModel.from_pretrained(directory, device)


def training_seed(directory: str | Path) -> int | None:
    """The seed of the run that produced an exported model, when it was recorded."""
    meta = json.loads((Path(directory) / CONFIG_NAME).read_text())
    return (meta.get("training") or {}).get("seed")


def load_evaluator(
    directory: str | Path, device: str | torch.device = "cpu", teacher: str | Path | None = None
) -> RetrievalModel:
    """A frozen model for :meth:`RetrievalModel.embed_motion` / :meth:`RetrievalModel.embed_text`.

    With ``teacher`` (the teacher's export directory), refuse an evaluator that
    is the teacher itself or came from a run with the same seed: evaluating a
    distilled model in its own teacher's space would flatter it.
    """
    model = RetrievalModel.from_pretrained(directory, device)
    if teacher is not None:
        teacher_model = RetrievalModel.from_pretrained(teacher)
        if teacher_model.model_id == model.model_id:
            raise MotionInputError(f"evaluator {directory} is the teacher {teacher} ({model.model_id})")
        seed_t, seed_e = training_seed(teacher), training_seed(directory)
        if seed_t is not None and seed_t == seed_e:
            raise MotionInputError(
                f"evaluator {directory} and teacher {teacher} were trained with the same seed {seed_e}; "
                "train the evaluator in its own run with another seed"
            )
    return model


def evaluator_record(model: RetrievalModel) -> dict:
    """What a report must say about the evaluator it used."""
    if model.model_id is None:
        raise MotionInputError("the evaluator has no id: load it with RetrievalModel.from_pretrained")
    return {"evaluator_id": model.model_id, "text_encoder_id": model.config.text_encoder_id}
