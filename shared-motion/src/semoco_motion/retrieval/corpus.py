"""Reading corpus shards for the text cache and the retrieval model.

The corpus package's ``iter_corpus_samples(corpus_dir, split)`` is used when
it exists; until then (and for stripped-down test corpora) a small reader
walks ``corpus_dir/split/*.tar`` in WebDataset layout: members named
``<key>.<field>``, grouped by key, with ``joints.npy`` and ``json`` read.
Either way the caller gets the same normalised dict.
"""

from __future__ import annotations

import io
import json
import tarfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from semoco_motion.errors import MotionInputError

#: The corpus's frame rate (architecture.md: every clip is resampled to 50 fps).
CORPUS_FPS = 50.0


def _tar_samples(corpus_dir: Path, split: str) -> Iterator[dict]:
    shards = sorted((corpus_dir / split).glob("*.tar"))
    if not shards:
        raise MotionInputError(f"{corpus_dir / split}: no *.tar shards (is {corpus_dir} a corpus?)")
    for shard in shards:
        current: dict | None = None
        with tarfile.open(shard) as tar:
            for member in tar:
                if not member.isfile():
                    continue
                base = member.name.rsplit("/", 1)[-1]
                key, _, field = base.partition(".")
                if field not in ("joints.npy", "json"):
                    continue
                if current is not None and current["__key__"] != key:
                    yield current
                    current = None
                if current is None:
                    current = {"__key__": key, "__url__": str(shard)}
                data = tar.extractfile(member).read()
                if field == "json":
                    current["json"] = json.loads(data)
                else:
                    current["joints.npy"] = np.load(io.BytesIO(data), allow_pickle=False)
        if current is not None:
            yield current


def _normalise(sample: dict) -> dict:
    meta = sample.get("json") or {}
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
        "fps": float(sample.get("fps") or meta.get("fps") or CORPUS_FPS),
    }


def iter_clips(corpus_dir: str | Path, split: str) -> Iterator[dict]:
    """Clips of one split as dicts: ``key``, ``joints`` float32 ``[N, J, 3]`` (metres,
    canonical, y up), ``captions`` list[str], ``group``, ``source``, ``fps``."""
    corpus_dir = Path(corpus_dir)
    try:
        from semoco_motion.corpus import iter_corpus_samples
    except ImportError:
        samples = _tar_samples(corpus_dir, split)
    else:
        samples = iter_corpus_samples(corpus_dir, split)
    for sample in samples:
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
