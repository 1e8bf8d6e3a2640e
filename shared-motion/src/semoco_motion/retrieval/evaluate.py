"""Text-to-motion and motion-to-text retrieval of a corpus split with an exported model.

Protocol (reference.md "Evaluation protocols"; ``metrics.retrieval``): every
(clip, caption) pair is one row, several captions of one motion staying
separate pairs. Galleries of 32 clips of distinct labels (1 true + 31 others;
the takes of a labelled source that share a content and style are one label,
so no "wrong" candidate is a take of the query's own label; any other clip is
its own label), as many galleries per repeat as the split fills, 30 repeats,
mean and sample std; the full split as one gallery, ranked among distinct
labels; chance levels of both. This is the retrieval model's own report: the
generator's evaluation draws the paper's 256 clips per repeat instead
(docs/metrics.md). A candidate
outranks the true item only when it scores strictly higher, so two captions
of one clip do not cost each other rank. Clips are embedded from their first
``max_frames`` (the model's training crop length).
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import torch
from torch import Tensor

from semoco_motion.atomic import atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics.retrieval import (
    DEFAULT_KS,
    chance_median_rank,
    chance_recall_at_k,
    gallery_retrieval,
    median_rank,
    plan_gallery_draw,
    recall_at_k,
    retrieval_ranks,
)
from semoco_motion.retrieval.data import load_clips
from semoco_motion.retrieval.features import motion_features
from semoco_motion.retrieval.model import RetrievalModel
from semoco_motion.text.store import TextFeatureStore

REPORT_FORMAT = "semoco-retrieval-report/1"


def _chance(gallery_size: int) -> dict[str, float]:
    out = {f"R@{k}": chance_recall_at_k(k, gallery_size) for k in DEFAULT_KS}
    out["MedR"] = chance_median_rank(gallery_size)
    return out


def pair_retrieval(
    text_emb: Tensor,
    motion_emb: Tensor,
    text_clip: Tensor,
    gallery_size: int = 32,
    repeats: int = 30,
    seed: int = 0,
    clip_labels: list[str] | None = None,
) -> dict:
    """Retrieval metrics of captions ``text_emb [Nt, D]`` paired with clips ``motion_emb [Nc, D]``.

    ``text_clip [Nt]`` is the clip index of each caption, ``clip_labels [Nc]`` the
    label of each clip (default: every clip its own). Returns ``{"gallery": {"t2m" |
    "m2t": {"R@k" | "MedR": {"mean", "std", "n"}}, "chance": ...} | None, "full": {"t2m" |
    "m2t": {...: float}, "chance": ...}, "gallery_draw": {...} | None}``; the gallery part
    is None when there are fewer distinct labels than ``gallery_size``. A gallery holds
    clips of distinct labels, each with one of its captions drawn at random per repeat.
    """
    motion_rows = motion_emb[text_clip]
    n = len(text_emb)
    clip_labels = clip_labels or [f"clip{i}" for i in range(len(motion_emb))]
    row_labels = [clip_labels[int(i)] for i in text_clip]
    captioned = sorted({int(i) for i in text_clip})
    n_labels = len({clip_labels[i] for i in captioned})
    draw = plan_gallery_draw([clip_labels[i] for i in captioned], gallery_size, None, repeats)
    if draw is not None and draw.whole_block:
        draw = None  # this report keeps its galleries of gallery_size; the full split covers the rest
    res = (
        gallery_retrieval(
            text_emb,
            motion_rows,
            gallery_size,
            seed=seed,
            full=False,
            groups=text_clip,
            labels=row_labels,
            draw=draw,
        )
        if draw is not None
        else {}
    )
    # the full split: ranks among distinct labels (clips of the query's label never outrank its pair)
    seen: dict[str, int] = {}
    label_ids = torch.tensor([seen.setdefault(x, len(seen)) for x in row_labels])
    for d in ("t2m", "m2t"):
        ranks = retrieval_ranks(text_emb, motion_rows, d, groups=label_ids)
        res.update({f"{d}_full_R@{k}": v for k, v in recall_at_k(ranks, DEFAULT_KS).items()})
        res[f"{d}_full_MedR"] = median_rank(ranks)
    out: dict = {
        "num_pairs": n,
        "num_labels": n_labels,
        "gallery": None,
        "gallery_draw": draw.to_dict() if draw is not None else None,
        "full": {"size": n_labels, "chance": _chance(n_labels)},
    }
    names = [f"R@{k}" for k in DEFAULT_KS] + ["MedR"]
    for d in ("t2m", "m2t"):
        out["full"][d] = {m: res[f"{d}_full_{m}"] for m in names}
    if draw is not None:
        out["gallery"] = {
            "size": gallery_size,
            "repeats": repeats,
            "seed": seed,
            "chance": _chance(gallery_size),
        }
        for d in ("t2m", "m2t"):
            out["gallery"][d] = {m: res[f"{d}_g{gallery_size}_{m}"]._asdict() for m in names}
    return out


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
    motion = torch.cat(
        [
            model.embed_features(
                [motion_features(c.joints30[:max_frames]) for c in clips[i : i + batch_size]]
            )
            for i in range(0, len(clips), batch_size)
        ]
    ).cpu()
    captions = [c for clip in clips for c in clip.captions]
    text_clip = torch.tensor([i for i, clip in enumerate(clips) for _ in clip.captions])
    text = torch.cat(
        [
            model.embed_text(*store.batch(captions[i : i + batch_size]))
            for i in range(0, len(captions), batch_size)
        ]
    ).cpu()
    report: dict = {
        "format": REPORT_FORMAT,
        "model_id": model.model_id,
        "text_encoder_id": model.config.text_encoder_id,
        "corpus": str(corpus),
        "split": split,
        "text_store": str(text_store),
        "num_clips": len(clips),
        "num_captions": len(captions),
        "num_unique_captions": len(set(captions)),
        "max_frames_30fps": max_frames,
        "similarity": "cosine",
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    labels = [c.label or c.key for c in clips]
    report.update(pair_retrieval(text, motion, text_clip, gallery_size, repeats, seed, labels))
    # the same protocol on each source's clips alone (a split of one source: the report above)
    sources = sorted({c.source for c in clips})
    report["per_source"] = {}
    for source in sources if len(sources) > 1 else []:
        keep = [i for i, c in enumerate(clips) if c.source == source]
        if len({labels[i] for i in keep}) < 2:
            continue
        index = {old: new for new, old in enumerate(keep)}
        rows = [k for k, i in enumerate(text_clip.tolist()) if i in index]
        block = pair_retrieval(
            text[rows],
            motion[keep],
            torch.tensor([index[int(text_clip[k])] for k in rows]),
            gallery_size,
            repeats,
            seed,
            [labels[i] for i in keep],
        )
        report["per_source"][source] = {"num_clips": len(keep), "num_captions": len(rows), **block}
    return report


def write_report(report: dict, out: str | Path) -> None:
    atomic_write_text(out, json.dumps(report, indent=1))
