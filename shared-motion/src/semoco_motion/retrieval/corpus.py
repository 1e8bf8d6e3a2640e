"""Reading corpus shards for the text cache and the retrieval model.

Clips come from the corpus package's ``iter_corpus_samples(corpus_dir, split)``
(which names the shard and member of a damaged shard), normalised to one dict.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.corpus.reader import iter_corpus_samples
from semoco_motion.errors import MotionInputError


def _normalise(sample: dict) -> dict:
    # the corpus reader's samples carry the member's JSON as ``meta`` and its fields lifted to the
    # top level; a raw WebDataset sample carries it undecoded as ``json``
    meta = sample.get("meta") or sample.get("json") or {}
    if isinstance(meta, bytes | str):
        meta = json.loads(meta)
    joints = sample.get("joints", sample.get("joints.npy"))
    if joints is None:
        raise MotionInputError(f"corpus sample {sample.get('__key__')!r} has no joints")
    key = str(sample.get("key") or meta.get("key") or sample.get("__key__"))
    captions = sample.get("captions", meta.get("captions", []))
    return {
        "key": key,
        "joints": np.asarray(joints, dtype=np.float32),
        "captions": [str(c) for c in captions],
        "group": str(sample.get("group") or meta.get("group") or key),
        "source": str(sample.get("source") or meta.get("source") or ""),
        # a labelled source's "content/style"; any other clip is its own label (its key)
        "label": str(sample.get("label") or meta.get("label") or key),
        "labels": dict(sample.get("labels") or meta.get("labels") or {}),
        "fps": float(sample.get("fps") or meta.get("fps") or CORPUS_FPS),
    }


def iter_clips(corpus_dir: str | Path, split: str) -> Iterator[dict]:
    """Clips of one split as dicts: ``key``, ``joints`` float32 ``[N, J, 3]`` (metres,
    canonical, y up), ``captions`` list[str], ``group``, ``source``, ``label`` (a labelled
    source's ``"content/style"``, else the key), ``labels`` (``{"content", "style"}`` or empty),
    ``fps``."""
    for sample in iter_corpus_samples(corpus_dir, split):
        yield _normalise(sample)


def corpus_captions(corpus_dir: str | Path, splits: tuple[str, ...] = ("train", "val", "test")) -> list[str]:
    """Every caption of the given splits (with repeats), in corpus order; missing splits are skipped."""
    captions: list[str] = []
    for split in splits:
        if not (Path(corpus_dir) / split).is_dir():
            continue
        for clip in iter_clips(corpus_dir, split):
            captions.extend(clip["captions"])
    return captions
