"""Text-to-motion and motion-to-text retrieval of a corpus split with an exported model.

Protocol (reference.md "Evaluation protocols"): every (clip, caption) pair
stays a separate pair. Galleries of 32 distinct clips with one random caption
each, 30 repeats, mean and std; and the full split (every caption against
every clip). Captions equal after normalisation count as the same text, so a
query is also right on a clip that has its exact caption. Chance levels are
computed for the same galleries. Clips are embedded from their first
``max_frames`` (the model's training crop length).
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import torch

from semoco_motion.atomic import atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.data import load_clips
from semoco_motion.retrieval.features import motion_features
from semoco_motion.retrieval.losses import normalize_caption
from semoco_motion.retrieval.metrics import DEFAULT_KS, full_split_retrieval, gallery_retrieval, pair_positives
from semoco_motion.retrieval.model import RetrievalModel
from semoco_motion.text.store import TextFeatureStore

REPORT_FORMAT = "semoco-retrieval-report/1"


def evaluate_retrieval(
    model: RetrievalModel,
    corpus: str | Path,
    split: str,
    text_store: str | Path,
    gallery_size: int = 32,
    repeats: int = 30,
    seed: int = 0,
    batch_size: int = 64,
) -> dict:
    """The retrieval report of ``model`` on ``corpus/split`` (a JSON-ready dict)."""
    if model.model_id is None:
        raise MotionInputError("evaluate an exported model (RetrievalModel.from_pretrained), so it has an id")
    store = TextFeatureStore(text_store, model.config.text_encoder_id, expected_by=f"model {model.model_id}")
    clips = load_clips(corpus, split)
    if not clips:
        raise MotionInputError(f"{corpus}: no captioned clips in split {split!r}")
    max_frames = model.config.max_frames
    motion = torch.cat([
        model.embed_features([motion_features(c.joints30[:max_frames]) for c in clips[i : i + batch_size]])
        for i in range(0, len(clips), batch_size)
    ]).cpu()  # fmt: skip
    captions = [c for clip in clips for c in clip.captions]
    text_clip = torch.tensor([i for i, clip in enumerate(clips) for _ in clip.captions])
    text = torch.cat([model.embed_text(*store.batch(captions[i : i + batch_size]))
                      for i in range(0, len(captions), batch_size)]).cpu()  # fmt: skip
    groups: dict[str, int] = {}
    text_group = torch.tensor([groups.setdefault(normalize_caption(c), len(groups)) for c in captions])
    positives = pair_positives(text_clip, text_group, len(clips))
    report: dict = {
        "format": REPORT_FORMAT,
        "model_id": model.model_id,
        "text_encoder_id": model.config.text_encoder_id,
        "corpus": str(corpus),
        "split": split,
        "text_store": str(text_store),
        "num_clips": len(clips),
        "num_captions": len(captions),
        "num_unique_captions": len(groups),
        "max_frames_30fps": max_frames,
        "ks": list(DEFAULT_KS),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    if len(clips) >= gallery_size:
        report["gallery"] = gallery_retrieval(text, motion, text_clip, positives, gallery_size, repeats, seed)
    else:
        report["gallery"] = None
        report["gallery_skipped"] = f"{len(clips)} clips < gallery size {gallery_size}"
    report["full"] = full_split_retrieval(text, motion, positives)
    return report


def write_report(report: dict, out: str | Path) -> None:
    atomic_write_text(out, json.dumps(report, indent=1))
