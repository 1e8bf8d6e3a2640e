"""Text-to-motion evaluation of an exported generator (paper "Evaluation Metrics", reference.md
"Evaluation protocols").

Four rows, side by side, on one corpus split::

    real       the split's ground-truth motion (corpus joints)
    codec      its cached packets decoded with the clip's own anchor: the ceiling a
               generator on this codec can reach
    model      text -> packets with the ground-truth length forced, decoded from the
               model's canonical anchor (paper Sec. 3.1), SamplingConfig.evaluation()
    null text  the same sampling with the learned null-text token for every row
               (``drop_text`` all True): the floor that shows what the text adds

Metrics, all from :mod:`semoco_motion.metrics` in the frozen evaluator's space
(:func:`semoco_motion.retrieval.load_evaluator`; clips embedded from their
first ``max_frames`` at 30 fps, as ``semoco-motion retrieval evaluate`` does):

* FID against the real embeddings of the same clips (the real row is the
  reference and has none);
* text -> motion R@1/2/3/5 and MedR in galleries of 32 distinct labels (a
  labelled source's takes of one content and style are one label, any other
  clip its own; :mod:`semoco_motion.metrics.retrieval`);
* MM-Dist and Align of (caption, motion) pairs; Diversity over 300 random pairs;
* FootSkate (m/s) and Jerk (m/s^3) of world-space joints at 50 fps, pooled over
  clips (each contact and each jerk term counts once).

Protocol (the paper's, sup:evaluation "TMR-SOMA repeats"). Every block
(``overall``, ``source:NAME``, and ``content:SOURCE/CONTENT`` where clips carry
labels) is scored in 30 repeats; each repeat draws 256 of the block's clips as
8 galleries of 32 distinct labels, one caption per clip, and computes every
metric (FID and Diversity included) on those 256. A block that cannot fill
that draw (fewer than 256 captioned clips, fewer distinct labels than the
gallery size) uses one whole-block gallery of all its distinct labels, one
clip of each drawn per repeat: a content block's gallery is its styles. The
report's ``gallery_draw`` gives, per block, the clips per repeat, the gallery
size, the galleries, chance (1 / gallery size) and the repeats; the spread is
the sample standard deviation (``ddof = 1``) over the repeats.
:func:`score_block` is that scoring for any set of motions with their
captions against real clips in the evaluator's space.

Generation. ``mode="regenerate"`` (the paper's protocol) samples the model
and null-text rows afresh in every repeat; ``mode="once"`` (cheaper, for the
demo) samples each caption of each clip once and each clip once with the null
text before the repeats, and a repeat picks the samples of its drawn captions
(so its galleries are redrawn from those samples); the report says which.

Captions. Text metrics (R@k, MedR, MM-Dist, Align) and the model row need a
caption, so a block with captioned clips is scored on those (every row then
covers the same clips; ``overall`` holds the captioned clips). Uncaptioned
clips (the real mocap recordings) are not dropped: a source without captions
is a block of its own, where the real, codec and null-text rows get FID,
Diversity, FootSkate and Jerk (the null text is how the generator trains on
them) and the model row and text metrics are None.

Refusals (:class:`MotionInputError`, naming files and ids): a model trained on
another codec than ``--codec``, packets written by another codec, a text store
of another encoder than the model's (or the evaluator's), an evaluator that
is the codec's teacher, packet keys missing from the corpus, a split without
captioned clips.
"""

from __future__ import annotations

import datetime
import json
import random
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from semoco_generator.eval.scoring import MotionStats, motion_stats, score_block
from semoco_generator.eval.text_to_motion_report import (
    DEFINITIONS,
    MODE_NOTES,
    ROWS,
    UNCAPTIONED_NOTE,
    markdown_report,
)
from semoco_generator.export.format import require_task
from semoco_generator.export.load import anchor_tensor, load_generator
from semoco_generator.infer.fast import precision_of
from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.infer.text_to_motion import check_codes, check_pair, packets_to_motion
from semoco_generator.models import DualAxisLM
from semoco_generator.options import EvaluateOptions
from semoco_motion.atomic import atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics import plan_gallery_draw
from semoco_motion.retrieval import RetrievalModel, load_evaluator
from semoco_motion.retrieval.corpus import iter_clips
from semoco_motion.text.store import TextFeatureStore
from semoco_motion.train.progress import progress
from semoco_tokenizer.inference import load_codec
from semoco_tokenizer.packets import iter_packet_samples

REPORT_FORMAT = "semoco-generator-eval/2"


# --- per-clip records -----------------------------------------------------------------------


@dataclass
class EvalClip:
    """One clip of the split: the corpus's captions and source, the cache's packets."""

    key: str
    source: str
    captions: list[str]
    codes: Tensor  # long [T, 16]
    anchor: np.ndarray  # [465]
    records: int
    stats: dict[str, MotionStats] = field(default_factory=dict)  # "real", "codec"
    label: str = ""  # a labelled source's "content/style"; "" = the clip is its own label
    content: str = ""  # a labelled source's content ("walk"), else ""

    @property
    def gallery_label(self) -> str:
        """What a gallery holds once: the clip's label, or the clip itself."""
        return self.label or f"clip:{self.key}"


# --- inputs and their consistency -------------------------------------------------------------


def check_inputs(
    model_dir: str | Path,
    model_meta: dict[str, Any],
    codec_dir: str | Path,
    codec_meta: dict[str, Any],
    packets_dir: str | Path,
    packet_meta: dict[str, Any],
    evaluator: RetrievalModel,
    evaluator_dir: str | Path,
) -> None:
    """Refuse inputs that do not belong together (module docstring); every message names both sides."""
    check_pair(model_meta, codec_meta, model_dir, codec_dir)
    codec_id = codec_meta["codec_id"]
    packets_codec = str((packet_meta.get("codec") or {}).get("id"))
    if packets_codec != codec_id:
        raise MotionInputError(
            f"{packets_dir}/meta.json: packets written by codec {packets_codec}, but {codec_dir} is codec "
            f"{codec_id}"
        )
    require_task(model_meta, model_dir, "text-to-motion", "evaluate")
    if not model_meta.get("canonical_anchor"):
        raise MotionInputError(f"{model_dir}/config.json: no canonical_anchor (re-export the model)")
    sizes = [int(k) for k in packet_meta.get("codebook_sizes", [])]
    model_sizes = [int(k) for k in model_meta["architecture"]["codebook_sizes"]]
    if sizes != model_sizes:
        raise MotionInputError(
            f"{packets_dir}/meta.json: codebook sizes {sizes}, the model {model_dir} has {model_sizes}"
        )
    teacher = codec_meta.get("teacher") or {}
    if teacher.get("id") and teacher["id"] == evaluator.model_id:
        raise MotionInputError(
            f"evaluator {evaluator_dir} is the teacher the codec {codec_dir} was distilled from "
            f"({evaluator.model_id}); evaluate in an independently trained evaluator's space"
        )


def read_clips(
    corpus_dir: str | Path,
    packets_dir: str | Path,
    split: str,
    codec_id: str,
    codebook_sizes: Sequence[int],
    max_clips: int | None = None,
) -> tuple[list[EvalClip], dict[str, Tensor], list[dict[str, Any]]]:
    """Join the split's packets with the corpus (captions, source, ground-truth joints).

    Returns ``(clips, real joints by key, skipped)``: clips in packet order, the first
    ``max_clips`` when given; corpus clips without packets (the cache skips clips
    under two packets) are listed in ``skipped``.
    """
    corpus = {c["key"]: c for c in iter_clips(corpus_dir, split)}
    clips: list[EvalClip] = []
    joints: dict[str, Tensor] = {}
    for sample in iter_packet_samples(packets_dir, split):
        key, info = sample["key"], sample["meta"]
        if info.get("codec_id") not in (None, codec_id):
            raise MotionInputError(
                f"{sample['shard']} member {key}: packets of codec {info.get('codec_id')}, expected {codec_id}"
            )
        if key not in corpus:
            raise MotionInputError(
                f"{sample['shard']} member {key}: no clip {key!r} in {corpus_dir}/{split}; "
                "were these packets cached from another corpus?"
            )
        codes = torch.as_tensor(sample["codes"].astype(np.int64))
        check_codes(codes, codebook_sizes, f"{sample['shard']} member {key}")
        c = corpus[key]
        records = int(info.get("records", 4 * codes.shape[0]))
        if c["joints"].shape[0] != records + 1:
            raise MotionInputError(
                f"{sample['shard']} member {key}: {records} records, but the corpus clip has "
                f"{c['joints'].shape[0]} frames"
            )
        label = c["label"] if c["label"] != key else ""
        clips.append(
            EvalClip(key, c["source"] or "unknown", list(c["captions"]), codes, sample["anchor"], records,
                     label=label, content=str(c["labels"].get("content") or "") if label else "")
        )  # fmt: skip
        joints[key] = torch.from_numpy(c["joints"])
        if max_clips is not None and len(clips) >= max_clips:
            break
    cached = {c.key for c in clips}
    skipped = (
        [{"key": k, "reason": "no packets in the cache"} for k in corpus if k not in cached]
        if max_clips is None
        else []
    )
    return clips, joints, skipped


# --- generation -------------------------------------------------------------------------------


@dataclass
class GenerationJob:
    """One sample to generate: a clip, a caption (None = the null text) and where it goes."""

    clip: int
    caption: str | None
    slot: tuple  # (row, repeat or None, caption index or None)


class GenerationBatcher:
    """Batches generation jobs, decodes them from the canonical anchor and measures them."""

    def __init__(
        self,
        model: DualAxisLM,
        codec: Any,
        norm: Any,
        anchor: np.ndarray,
        store: TextFeatureStore,
        evaluator: RetrievalModel,
        settings: SamplingConfig,
        batch_size: int,
        seed: int,
        bar: Any,
    ) -> None:
        self.model, self.codec, self.norm, self.anchor = model, codec, norm, anchor
        self.store, self.evaluator, self.settings = store, evaluator, settings
        self.batch_size, self.seed, self.bar = batch_size, seed, bar
        self.fps = float(codec.config.fps)
        self.batches = 0

    def run(self, clips: list[EvalClip], jobs: list[GenerationJob]) -> dict[tuple, MotionStats]:
        """Generate every job (batched by similar length, ground-truth length forced)."""
        out: dict[tuple, MotionStats] = {}
        order = sorted(range(len(jobs)), key=lambda i: clips[jobs[i].clip].codes.shape[0])
        c = self.model.config
        for start in range(0, len(order), self.batch_size):
            batch = [jobs[i] for i in order[start : start + self.batch_size]]
            drop = torch.tensor([j.caption is None for j in batch])
            if bool(drop.all()):  # the null token replaces the text: one placeholder slot per row
                text = torch.zeros(len(batch), 1, c.text_dim)
                mask = torch.ones(len(batch), 1, dtype=torch.bool)
            else:
                fill = next(j.caption for j in batch if j.caption is not None)
                text, mask = self.store.batch([j.caption if j.caption is not None else fill for j in batch])
                text, mask = text[:, : c.max_text_tokens], mask[:, : c.max_text_tokens]
            lengths = [int(clips[j.clip].codes.shape[0]) for j in batch]
            # one generator per batch, seeded by (seed, batch number): reproducible for one job list
            g = torch.Generator(device=self.model.eos_head.weight.device).manual_seed(
                self.seed * 1_000_003 + self.batches
            )
            self.batches += 1
            packets = sample_packets(self.model, text, mask, self.settings, lengths=lengths, generator=g,
                                     drop_text=drop)  # fmt: skip
            joints = [
                packets_to_motion(self.codec, self.norm, p, self.anchor, clips[j.clip].records)
                .joints()
                .float()
                for p, j in zip(packets, batch, strict=True)
            ]
            for j, s in zip(batch, motion_stats(self.evaluator, joints, self.fps), strict=True):
                out[j.slot] = s
            self.bar.update(len(batch))
        return out


# --- blocks ----------------------------------------------------------------------------------


def eval_blocks(clips: Sequence[EvalClip], captioned: Sequence[int]) -> dict[str, list[int]]:
    """The report's blocks: ``overall`` (the captioned clips), ``source:NAME``, and
    ``content:SOURCE/CONTENT`` for the clips of a labelled source."""
    blocks: dict[str, list[int]] = {"overall": list(captioned)}
    by_source: dict[str, list[int]] = defaultdict(list)
    by_content: dict[str, list[int]] = defaultdict(list)
    for i, c in enumerate(clips):
        by_source[c.source].append(i)
        if c.content:
            by_content[f"{c.source}/{c.content}"].append(i)
    blocks.update({f"source:{s}": idx for s, idx in sorted(by_source.items())})
    blocks.update({f"content:{s}": idx for s, idx in sorted(by_content.items())})
    return blocks


def _no_galleries(clips: int, labels: int, repeats: int) -> dict[str, Any]:
    # a block without captions (or of one label): every clip in every repeat, no retrieval
    return {"clips_per_repeat": clips, "gallery_size": None, "galleries": 0, "chance": None,
            "repeats": repeats, "whole_block": True, "clips": clips, "labels": labels}  # fmt: skip


def block_results(
    clips: list[EvalClip],
    captioned: list[int],
    stats_of: Callable[[str, int, int], MotionStats],
    text_emb: dict[str, Tensor],
    draws: list[dict[int, int]],
    gallery_size: int,
    seed: int,
    clips_per_repeat: int | None = 256,
    row_names: Sequence[str] = ROWS,
) -> dict[str, Any]:
    """Every row's metrics (mean and sample std over the repeats) in every block
    (:func:`eval_blocks`), each with its ``gallery_draw``. ``stats_of(row, clip, repeat)`` gives a
    motion's stats, ``draws[r]`` the caption drawn for each captioned clip in repeat ``r``;
    ``clips_per_repeat`` None draws as many whole galleries as a block fills. ``row_names``: the
    rows (``real`` first, FID's reference; a ``model`` row needs captions)."""
    repeats = len(draws)
    results: dict[str, Any] = {}
    for name, idx in eval_blocks(clips, captioned).items():
        with_text = [i for i in idx if clips[i].captions]
        members = with_text or idx
        labels = [clips[i].gallery_label for i in members]
        draw = plan_gallery_draw(labels, gallery_size, clips_per_repeat, repeats) if with_text else None
        rows = {row: (lambda p, r, row=row, m=members: stats_of(row, m[p], r)) for row in row_names
                if with_text or row != "model"}  # fmt: skip

        def text_of(p: int, r: int, m: list[int] = members) -> Tensor:
            return text_emb[clips[m[p]].captions[draws[r][m[p]]]]

        scored = score_block(labels, rows, text_of if with_text else None, draw, repeats, seed, name)
        results[name] = {
            "clips": len(idx),
            "captioned_clips": len(with_text),
            "labels": len(set(labels)),
            "gallery_size": draw.gallery_size if draw else None,
            "gallery_draw": draw.to_dict()
            if draw
            else _no_galleries(len(members), len(set(labels)), repeats),
            "rows": {row: scored.get(row) for row in row_names},
        }
    return results


# --- the evaluation ---------------------------------------------------------------------------


def evaluate_generator(
    options: EvaluateOptions, model: DualAxisLM | None = None, model_meta: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Evaluate the model of ``options.model_dir``; write ``options.out_path`` (JSON) and the markdown
    table beside it (``.md``); return the report.

    Args:
        options: what to evaluate and how (ranges checked by :class:`~semoco_generator.options.EvaluateOptions`).
        model, model_meta: the model already loaded, with its export's config.json
            (:func:`semoco_generator.export.load.load_generator`: ``codec.id``, ``text_encoder.id``,
            ``canonical_anchor``, ``architecture``, ``model_id``, ``training``); default: loaded from
            ``options.model_dir``.
    """
    from semoco_tokenizer.packets import read_packet_meta

    o = options
    model_dir, codec_dir, evaluator_dir = o.model_dir, o.codec_dir, o.evaluator_dir
    packets_dir, corpus_dir, text_store = o.packets_dir, o.corpus_dir, o.text_store
    split, out_path, repeats, mode = o.split, o.out_path, o.repeats, o.mode
    max_clips, captions_per_clip, gallery_size = o.max_clips, o.captions_per_clip, o.gallery_size
    clips_per_repeat = o.clips_per_repeat
    batch_size, seed, evaluator_text_store = o.batch_size, o.seed, o.evaluator_text_store
    settings, device, show_progress = o.sampling, o.device, o.show_progress
    if model is None:
        model, model_meta = load_generator(model_dir, device, o.precision)
    # before anything is read: a predictor would only fail later, on its missing start anchor
    require_task(model_meta, model_dir, "text-to-motion", "evaluate")
    started = time.monotonic()
    codec, norm, codec_meta = load_codec(codec_dir, device)
    packet_meta = read_packet_meta(packets_dir)
    teacher_dir = (codec_meta.get("teacher") or {}).get("dir")
    teacher = teacher_dir if teacher_dir and Path(teacher_dir, "config.json").is_file() else None
    evaluator = load_evaluator(evaluator_dir, device, teacher=teacher)
    check_inputs(
        model_dir, model_meta, codec_dir, codec_meta, packets_dir, packet_meta, evaluator, evaluator_dir
    )
    encoder_id = model_meta["text_encoder"]["id"]
    store = TextFeatureStore(text_store, encoder_id, expected_by=f"the model {model_dir}")
    eval_store = (
        store
        if evaluator_text_store is None and evaluator.config.text_encoder_id == store.encoder_id
        else TextFeatureStore(
            evaluator_text_store or text_store,
            evaluator.config.text_encoder_id,
            expected_by=f"the evaluator {evaluator_dir}",
        )
    )
    anchor = anchor_tensor(model_meta).numpy()
    model = model.to(device).eval()

    clips, real_joints, skipped = read_clips(corpus_dir, packets_dir, split, codec_meta["codec_id"],
                                             model.config.codebook_sizes, max_clips)  # fmt: skip
    captioned = [i for i, c in enumerate(clips) if c.captions]
    if not captioned:
        raise MotionInputError(
            f"{corpus_dir}/{split}: no captioned clip with packets in {packets_dir} (text-to-motion needs captions)"
        )
    missing = [cap for i in captioned for cap in clips[i].captions if cap not in store]
    if missing:
        raise MotionInputError(
            f"text store {text_store}: {len(missing)} captions of {corpus_dir}/{split} are missing "
            f"(first: {missing[0]!r}); run `semoco-motion text cache --corpus {corpus_dir} ...`"
        )
    fps = float(codec.config.fps)

    # real and codec rows: once, they do not depend on the draw
    for start in range(0, len(clips), batch_size):
        part = clips[start : start + batch_size]
        recon = [packets_to_motion(codec, norm, c.codes, c.anchor, c.records).joints().float() for c in part]
        for kind, joints in (("real", [real_joints[c.key].float() for c in part]), ("codec", recon)):
            for c, s in zip(part, motion_stats(evaluator, joints, fps), strict=True):
                c.stats[kind] = s
    del real_joints

    captions = sorted({cap for i in captioned for cap in clips[i].captions})
    text_emb = {}
    for start in range(0, len(captions), 64):
        chunk = captions[start : start + 64]
        for cap, e in zip(chunk, evaluator.embed_text(*eval_store.batch(chunk)).cpu(), strict=True):
            text_emb[cap] = e

    rng = random.Random(seed)
    # once mode with captions_per_clip = k samples the first k captions of a clip, and every repeat
    # (all rows alike, so they stay comparable) draws among those k
    usable = {i: len(clips[i].captions) if captions_per_clip is None else min(captions_per_clip,
              len(clips[i].captions)) for i in captioned}  # fmt: skip
    draws = [{i: rng.randrange(usable[i]) for i in captioned} for _ in range(repeats)]
    if mode == "once":
        jobs = [
            GenerationJob(i, cap, ("model", None, i, k))
            for i in captioned
            for k, cap in enumerate(clips[i].captions[: usable[i]])
        ]
        jobs += [GenerationJob(i, None, ("null_text", None, i, None)) for i in range(len(clips))]
    else:
        jobs = [
            GenerationJob(i, clips[i].captions[k], ("model", r, i, None))
            for r, d in enumerate(draws)
            for i, k in d.items()
        ]
        jobs += [
            GenerationJob(i, None, ("null_text", r, i, None))
            for r in range(repeats)
            for i in range(len(clips))
        ]
    with progress(len(jobs), f"evaluate {split}: generate", "sample", enabled=show_progress) as bar:
        gen = GenerationBatcher(model, codec, norm, anchor, store, evaluator, settings, batch_size, seed, bar)
        samples = gen.run(clips, jobs)

    def stats_of(row: str, i: int, r: int) -> MotionStats:
        if row in ("real", "codec"):
            return clips[i].stats[row]
        if mode == "once":
            return samples[(row, None, i, draws[r][i] if row == "model" else None)]
        return samples[(row, r, i, None)]

    results = block_results(clips, captioned, stats_of, text_emb, draws, gallery_size, seed, clips_per_repeat)

    out_path = Path(out_path)
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "mode": mode,
        "captions_per_clip": captions_per_clip,
        "mode_note": MODE_NOTES[mode],
        "repeats": repeats,
        "protocol": {
            "clips_per_repeat": clips_per_repeat,
            "gallery_size": gallery_size,
            "repeats": repeats,
            "galleries": "distinct labels; a block that cannot fill the draw uses one whole-block gallery",
            "std": "sample standard deviation over the repeats (ddof = 1)",
        },
        "gallery_draw": {name: block["gallery_draw"] for name, block in results.items()},
        "seed": seed,
        "split": split,
        "model": {
            "dir": str(model_dir),
            "model_id": model_meta.get("model_id"),
            "training": model_meta.get("training"),
            "checkpoint": (model_meta.get("training") or {}).get("checkpoint"),
        },
        "codec": {"dir": str(codec_dir), "codec_id": codec_meta["codec_id"]},
        "evaluator": {
            "dir": str(evaluator_dir),
            "evaluator_id": evaluator.model_id,
            "text_encoder_id": evaluator.config.text_encoder_id,
            "max_frames_30fps": evaluator.config.max_frames,
        },
        "text_encoder_id": encoder_id,
        "packets": str(packets_dir),
        "corpus": str(corpus_dir),
        "text_store": str(text_store),
        "sampling": {
            **settings.to_dict(),
            "precision": precision_of(model),
            "lengths": "ground truth (forced)",
            "anchor": "the model's canonical anchor",
            "batch_size": batch_size,
        },
        "counts": {
            "clips": len(clips),
            "captioned_clips": len(captioned),
            "uncaptioned_clips": len(clips) - len(captioned),
            "captions": sum(len(clips[i].captions) for i in captioned),
            "generated_samples": len(jobs),
            "skipped": skipped,
        },
        "uncaptioned": UNCAPTIONED_NOTE,
        "results": results,
        "definitions": DEFINITIONS,
        "seconds": round(time.monotonic() - started, 1),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    md = markdown_report(report)
    atomic_write_text(out_path, json.dumps(report, indent=1) + "\n")
    atomic_write_text(out_path.with_suffix(".md"), md)
    report["files"] = {"report": str(out_path), "table": str(out_path.with_suffix(".md"))}
    return report
