"""Reading a corpus: its manifest and shard lists, decoded samples, windows and batches.

A corpus is a folder of WebDataset-layout tar shards per split, listed in ``manifest.json``
(:func:`load_manifest`, :func:`corpus_shards`), on local disk or anywhere WebDataset reads from
(a URL, a ``pipe:`` command, a brace pattern: :mod:`semoco_motion.corpus.shard_source`); the shards
are read by the WebDataset pipeline of :mod:`semoco_motion.corpus.stream`. Evaluation code iterates a split's decoded samples
in shard order (:func:`iter_corpus_samples`); training reads it through
:class:`~semoco_motion.corpus.dataset.CorpusDataset`, which splits shards between readers
(:func:`split_shards`), cuts windows (:func:`window_starts`, :func:`dense_window_starts`) and batches
them (:func:`collate`) with the helpers here.

Shards are split by position: worker ``w`` of rank ``r`` (``W`` workers, ``R`` ranks) reads shards
``i`` with ``i % (R W) == r W + w`` of the epoch's order, so the readers of one epoch see disjoint
shards that together cover the split. A corpus with fewer shards than readers leaves some idle:
build it with a smaller shard size.

Every random choice is drawn from a hash of ``(seed, epoch, ...)`` (:func:`hashed_unit`,
:func:`hashed_rng`), so an epoch's windows and order repeat exactly for the same seed.
"""

from __future__ import annotations

import hashlib
import io
import json
import random
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
import torch
from torch import Tensor

from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.corpus.shard_source import ShardURL, SourceSpec, as_source
from semoco_motion.corpus.shards import DamagedShardError, DamageLog
from semoco_motion.corpus.stream import DamageHandler, map_samples, split_shards, tar_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.umr import SOMA77_LAYOUT, UMRLayout

WINDOW = 64
STRIDE = 32
MAX_WINDOWS = 4
#: Shortest clip (in records) worth a padded window: two 4-record packets.
MIN_RECORDS = 8


# --- shard lists and splitting ----------------------------------------------------------


def load_manifest(corpus_dir: SourceSpec) -> dict:
    """The corpus's ``manifest.json``, from wherever the corpus lives (a folder, a URL, a ``pipe:``).

    Raises:
        MotionInputError: no manifest, or invalid JSON.
    """
    return as_source(corpus_dir).read_json(
        "manifest.json", missing=f"{corpus_dir}: no manifest.json (is it a corpus built by `corpus build`?)"
    )


def corpus_shards(corpus_dir: SourceSpec, split: str) -> list[str]:
    """The shards of ``split`` (:class:`~semoco_motion.corpus.shard_source.ShardURL`: what WebDataset
    opens, with the sample count the manifest lists), in manifest order; a local folder without a
    manifest gives its ``<split>/*.tar``, sorted."""
    source = as_source(corpus_dir)
    if source.root is None or (source.root / "manifest.json").is_file():
        manifest = load_manifest(source)
        if split not in manifest.get("shards", {}):
            raise MotionInputError(f"{corpus_dir}: no split {split!r} (have {sorted(manifest['shards'])})")
        return list(source.shard_urls(split, manifest["shards"][split]))
    shards = sorted((source.root / split).glob("*.tar"))
    if not shards:
        raise MotionInputError(f"{source.root / split}: no manifest.json and no *.tar shards")
    return [ShardURL(str(s)) for s in shards]


def corpus_stats(corpus_dir: SourceSpec):
    """The corpus's ``stats.json`` (the train split's :class:`~semoco_motion.stats.NormStats`)."""
    from semoco_motion.stats import NormStats

    source = as_source(corpus_dir)
    where = source.locate("stats.json")
    data = source.read_json("stats.json", missing=f"{where}: statistics file not found")
    return NormStats.from_dict(data, source=where)


def buffer_shuffle(items: Iterable[Any], size: int, rng: random.Random) -> Iterator[Any]:
    """``items`` in a shuffled order, holding at most ``size`` of them (a streaming shuffle buffer).

    Each item past the first ``size`` swaps with a random held one, which is
    yielded; the held ones come last, shuffled. The order depends only on
    ``items`` and ``rng``'s state, so a reader that re-seeds ``rng`` replays it.
    """
    buf: list[Any] = []
    for item in items:
        if len(buf) < size:
            buf.append(item)
            continue
        i = rng.randrange(len(buf))
        buf[i], item = item, buf[i]
        yield item
    rng.shuffle(buf)
    yield from buf


def hashed_unit(*parts: object) -> float:
    """A uniform number in [0, 1) from a hash of ``parts`` (version-independent randomness)."""
    h = hashlib.blake2b(":".join(map(str, parts)).encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


def hashed_rng(*parts: object) -> random.Random:
    return random.Random(hashlib.sha256(":".join(map(str, parts)).encode()).hexdigest())


# --- decoding ---------------------------------------------------------------------------


def _npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


#: What a member that does not decode raises (bad .npy header or size, bad JSON or UTF-8).
DECODE_ERRORS = (ValueError, EOFError, OSError, UnicodeDecodeError)


def decode_member(raw: dict[str, Any], ext: str) -> Any:
    """One member of a raw sample decoded by its extension (``.npy`` -> array, ``json`` -> dict).

    Raises:
        DamagedShardError: the member is missing or does not decode; names shard, sample and member.
    """
    url, key = raw.get("__url__"), raw.get("__key__")
    member = f"{key}.{ext}"
    if ext not in raw:
        raise DamagedShardError(f"{url}: sample {key!r} lacks member {member}", url, member)
    try:
        if ext == "json" or ext.endswith(".json"):
            value = json.loads(raw[ext])
            if not isinstance(value, dict):
                raise ValueError(f"a JSON {type(value).__name__}, not an object")
            return value
        if ext.endswith(".npy"):
            return _npy(raw[ext])
        return raw[ext]
    except DECODE_ERRORS as e:
        raise DamagedShardError(f"{url}: member {member} does not decode ({e})", url, member) from None


def raw_samples(shards: list[str], damaged: DamageLog | None = None) -> Iterator[dict[str, Any]]:
    """``{"__key__", "__url__", "<ext>": bytes}`` for every sample of ``shards``, in order.

    Read by the WebDataset pipeline :func:`~semoco_motion.corpus.stream.tar_samples` (local paths,
    URLs, ``pipe:`` commands), which checks that each shard ends with its end-of-archive marker and
    gives the sample count its manifest lists. A damaged shard raises, or, with a ``damaged`` log,
    is recorded and the rest of that shard is skipped.
    """
    return tar_samples(shards, damaged)


def decode_sample(raw: dict[str, Any], with_joints: bool = True) -> dict:
    """Decode a raw WebDataset sample into ``records [N-1, 499]``, ``anchor [465]``, ``joints [N, 77, 3]``
    (float32 numpy, metres), ``meta`` (the sample's JSON), ``key`` and ``shard`` (its path).

    Raises:
        DamagedShardError: a member is missing or does not decode (names shard and member).
    """
    out = {
        "key": str(raw["__key__"]).rsplit("/", 1)[-1],
        "shard": str(raw.get("__url__", "")),
        "records": decode_member(raw, "records.npy"),
        "anchor": decode_member(raw, "anchor.npy"),
        "meta": decode_member(raw, "json"),
    }
    if with_joints:
        out["joints"] = decode_member(raw, "joints.npy")
    return out


def iter_samples(
    shards: list[str], with_joints: bool = True, damaged: DamageLog | None = None
) -> Iterator[dict]:
    """Every sample of ``shards`` in order, decoded (:func:`decode_sample`).

    A damaged shard or sample raises :class:`~semoco_motion.corpus.shards.DamagedShardError`
    (naming shard and member); with a ``damaged`` log it is recorded there and
    skipped (the rest of a truncated shard, or the one sample that does not decode).
    """
    handler = DamageHandler(damaged)
    yield from map_samples(
        tar_samples(shards, handler=handler), lambda raw: decode_sample(raw, with_joints), handler
    )


def iter_corpus_samples(
    corpus_dir: SourceSpec, split: str, with_joints: bool = True, damaged: DamageLog | None = None
) -> Iterator[dict]:
    """Every sample of ``split`` in shard order, decoded, unnormalised (for evaluation code).

    Damaged shards and samples: as :func:`iter_samples`.

    Yields:
        dicts with ``key``; ``records`` float32 ``[N-1, 499]``; ``anchor``
        float32 ``[465]``; ``joints`` float32 ``[N, 77, 3]`` (metres,
        canonical, y up); ``meta`` (the sample JSON); and, copied from it for
        convenience, ``captions``, ``group``, ``source``, ``split``, ``fps``, and
        ``labels`` / ``label`` for a labelled source's clips (absent for the others).
    """
    for s in iter_samples(corpus_shards(corpus_dir, split), with_joints, damaged):
        meta = s["meta"]
        s.update(
            captions=list(meta.get("captions", [])),
            group=meta.get("group", ""),
            source=meta.get("source", ""),
            split=meta.get("split", split),
            fps=float(meta.get("fps", CORPUS_FPS)),
        )
        if "labels" in meta:
            s.update(labels=dict(meta["labels"]), label=str(meta.get("label", "")))
        yield s


# --- windows ----------------------------------------------------------------------------


def window_starts(
    num_records: int,
    window: int = WINDOW,
    stride: int = STRIDE,
    max_windows: int = MAX_WINDOWS,
    seed: int = 0,
    epoch: int = 0,
    key: str = "",
    min_records: int = MIN_RECORDS,
) -> list[int]:
    """Start records of the windows a clip of ``num_records`` records gives in one epoch.

    Candidates are ``0, stride, 2 stride, ...`` while a full window fits; a
    clip shorter than one window (but at least ``min_records``) gives one
    window at 0 (padded by the reader). When there are more than
    ``max_windows`` candidates, ``max_windows`` of them are chosen by a hash of
    ``(seed, epoch, key, start)``: fixed for an epoch, different across epochs.
    """
    if num_records < min_records:
        return []
    if num_records <= window:
        return [0]
    starts = list(range(0, num_records - window + 1, stride))
    if len(starts) > max_windows:
        starts = sorted(sorted(starts, key=lambda s: hashed_unit(seed, epoch, key, s))[:max_windows])
    return starts


def dense_window_starts(
    num_records: int, count: int, window: int = WINDOW, seed: int = 0, epoch: int = 0, key: str = ""
) -> list[int]:
    """``count`` window starts at any record (overlapping, drawn from a hash of
    ``(seed, epoch, key, i)``): every window of a clip is reachable, not only
    multiples of the stride. A clip no longer than one window gives ``[0]``."""
    if num_records <= window:
        return [0]
    span = num_records - window + 1
    return sorted(int(hashed_unit(seed, epoch, key, "dense", i) * span) for i in range(count))


def window_anchor(
    records: np.ndarray, anchor: np.ndarray, start: int, layout: UMRLayout = SOMA77_LAYOUT
) -> np.ndarray:
    """The anchor ``[465]`` of a window starting at record ``start`` (unnormalised records).

    It is the state of frame ``start``: root height and all rotations from
    record ``start - 1`` (the transition into that frame), or the clip anchor
    for ``start == 0``; the root's x and z are put at 0, the window's own
    origin (the heading is kept).
    """
    if start == 0:
        out = anchor.astype(np.float32).copy()
    else:
        r = records[start - 1]
        out = np.concatenate(
            [[0.0], r[layout.root_height], [0.0], r[layout.root_rotation], r[layout.joint_rotations]]
        )
        out = out.astype(np.float32)
    out[0] = out[2] = 0.0
    return out


# --- collation --------------------------------------------------------------------------


def collate(samples: list[dict], pad_multiple: int = 1) -> dict:
    """Stack samples into a batch, padding variable-length ``records`` with zeros.

    Returns:
        ``records [B, L, D]`` (L = longest, rounded up to ``pad_multiple``),
        ``mask [B, L]`` bool (True on real records), ``lengths [B]`` int64,
        ``anchor [B, 465]``, ``joints [B, L + 1, J, 3]`` when the samples carry
        joints, other tensor fields stacked, and lists for everything else
        (``key``, ``captions``, ...).
    """
    if not samples:
        raise ValueError("cannot collate an empty batch")
    lengths = [int(s["length"]) for s in samples]
    L = max(int(s["records"].shape[0]) for s in samples)
    L = -(-L // pad_multiple) * pad_multiple
    D = samples[0]["records"].shape[1]
    records = torch.zeros(len(samples), L, D)
    mask = torch.zeros(len(samples), L, dtype=torch.bool)
    for i, s in enumerate(samples):
        r = torch.as_tensor(s["records"])
        records[i, : r.shape[0]] = r
        mask[i, : lengths[i]] = True
    batch: dict[str, Any] = {"records": records, "mask": mask, "lengths": torch.tensor(lengths)}
    if "joints" in samples[0]:
        J = samples[0]["joints"].shape[1]
        joints = torch.zeros(len(samples), L + 1, J, 3)
        for i, s in enumerate(samples):
            j = torch.as_tensor(s["joints"])
            joints[i, : j.shape[0]] = j
        batch["joints"] = joints
    for k in samples[0]:
        if k in batch or k in ("length",):
            continue
        values = [s[k] for s in samples]
        if isinstance(values[0], Tensor):
            batch[k] = torch.stack(values)
        elif isinstance(values[0], np.ndarray):
            batch[k] = torch.as_tensor(np.stack(values))
        else:
            batch[k] = values
    return batch


__all__ = [
    "DECODE_ERRORS",
    "MAX_WINDOWS",
    "MIN_RECORDS",
    "STRIDE",
    "WINDOW",
    "buffer_shuffle",
    "collate",
    "corpus_shards",
    "corpus_stats",
    "decode_member",
    "decode_sample",
    "dense_window_starts",
    "hashed_rng",
    "hashed_unit",
    "iter_corpus_samples",
    "iter_samples",
    "load_manifest",
    "raw_samples",
    "split_shards",
    "window_anchor",
    "window_starts",
]
