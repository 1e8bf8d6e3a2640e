"""Reading a corpus: an iterable dataset of WebDataset-layout shards for training and a plain iterator for evaluation.

Training (:class:`CorpusDataset`, a :class:`torch.utils.data.IterableDataset`)::

    shard list (manifest order)
      -> shuffled per epoch with the seed (same order on every rank)
      -> split by node (torch.distributed rank / world size) and by DataLoader worker
      -> tar -> samples (:func:`~semoco_motion.corpus.shards.iter_shard`, which
         names the shard and member of a truncated or damaged tar and stops)
      -> decode, normalise records with the train statistics (NormStats)
      -> ``mode="windows"``: up to ``max_windows`` windows of ``window`` records
         at stride ``stride`` per clip, chosen per epoch from the seed;
         ``mode="clips"``: whole clips (optionally cropped to ``max_records``)
      -> seeded shuffle buffer
      -> optional batching: windows in fixed-size batches; clips bucketed by
         length, padded, with a mask

Shards are split by position: worker ``w`` of rank ``r`` (``W`` workers,
``R`` ranks) reads shards ``i`` with ``i % (R W) == r W + w`` of the epoch's
order, so the readers of one epoch see disjoint shards that together cover
the split. A corpus with fewer shards than readers leaves some idle: build
it with a smaller ``--shard-mb``.

Under DDP, ranks may get different numbers of samples per epoch (shards
differ in size); use ``repeat=True`` with a step budget (``max_steps``) so
that no rank runs out first and leaves the others waiting in a collective.

Every random choice is drawn from a hash of ``(seed, epoch, ...)``, so an
epoch's windows and order repeat exactly for the same seed, shards, rank and
worker count. Call :meth:`CorpusDataset.set_epoch` before each epoch (or use
``repeat=True`` for an endless stream whose epoch advances by itself).
"""

from __future__ import annotations

import hashlib
import io
import json
import random
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import IterableDataset, get_worker_info

from semoco_motion.atomic import read_json
from semoco_motion.augment.heading import rotate_anchor, rotate_points, rotate_records
from semoco_motion.augment.mirror import mirror_anchor, mirror_points, mirror_records
from semoco_motion.augment.pose_jitter import jitter_windows
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.corpus.shards import DamagedShardError, DamageLog, handle_damage, iter_shard
from semoco_motion.distributed import node_rank_world
from semoco_motion.errors import MotionInputError
from semoco_motion.stats import NormStats
from semoco_motion.umr import SOMA77_LAYOUT, UMRLayout

WINDOW = 64
STRIDE = 32
MAX_WINDOWS = 4
#: Shortest clip (in records) worth a padded window: two 4-record packets.
MIN_RECORDS = 8
#: Training windows augmented together (one batched pose jitter, :meth:`CorpusDataset._augmented`).
AUGMENT_CHUNK = 32


# --- shard lists and splitting ----------------------------------------------------------


def load_manifest(corpus_dir: str | Path) -> dict:
    """The corpus's ``manifest.json``.

    Raises:
        MotionInputError: no manifest, or invalid JSON.
    """
    path = Path(corpus_dir) / "manifest.json"
    return read_json(
        path, missing=f"{corpus_dir}: no manifest.json (is it a corpus built by `corpus build`?)"
    )


def corpus_shards(corpus_dir: str | Path, split: str) -> list[str]:
    """Paths of the shards of ``split``, in manifest order (sorted file names without a manifest)."""
    corpus_dir = Path(corpus_dir)
    if (corpus_dir / "manifest.json").is_file():
        manifest = load_manifest(corpus_dir)
        if split not in manifest.get("shards", {}):
            raise MotionInputError(f"{corpus_dir}: no split {split!r} (have {sorted(manifest['shards'])})")
        return [str(corpus_dir / s["path"]) for s in manifest["shards"][split]]
    shards = sorted((corpus_dir / split).glob("*.tar"))
    if not shards:
        raise MotionInputError(f"{corpus_dir / split}: no manifest.json and no *.tar shards")
    return [str(s) for s in shards]


def split_shards(shards: list[str], rank: int, world_size: int, worker: int, num_workers: int) -> list[str]:
    """The shards that worker ``worker`` of rank ``rank`` reads: every ``world_size * num_workers``-th one."""
    if not (0 <= rank < world_size and 0 <= worker < num_workers):
        raise ValueError(f"rank {rank} / {world_size}, worker {worker} / {num_workers} out of range")
    readers = world_size * num_workers
    me = rank * num_workers + worker
    return [s for i, s in enumerate(shards) if i % readers == me]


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


def _unit(*parts: object) -> float:
    """A uniform number in [0, 1) from a hash of ``parts`` (version-independent randomness)."""
    h = hashlib.blake2b(":".join(map(str, parts)).encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


def _rng(*parts: object) -> random.Random:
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


def _raw_samples(shards: list[str], damaged: DamageLog | None = None) -> Iterator[dict[str, Any]]:
    """``{"__key__", "__url__", "<ext>": bytes}`` for every sample of ``shards``, in order.

    Read with :func:`~semoco_motion.corpus.shards.iter_shard` (not webdataset's
    tar reader, which takes a shard cut between two members for a complete one).
    A damaged shard raises, or, with a ``damaged`` log, is recorded and the rest
    of that shard is skipped.
    """
    for url in shards:
        try:
            for key, members in iter_shard(url):
                yield {"__key__": key, "__url__": url, **members}
        except DamagedShardError as e:
            handle_damage(e, damaged)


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
    for raw in _raw_samples(shards, damaged):
        try:
            yield decode_sample(raw, with_joints)
        except DamagedShardError as e:
            handle_damage(e, damaged)


def iter_corpus_samples(
    corpus_dir: str | Path, split: str, with_joints: bool = True, damaged: DamageLog | None = None
) -> Iterator[dict]:
    """Every sample of ``split`` in shard order, decoded, unnormalised (for evaluation code).

    Damaged shards and samples: as :func:`iter_samples`.

    Yields:
        dicts with ``key``; ``records`` float32 ``[N-1, 499]``; ``anchor``
        float32 ``[465]``; ``joints`` float32 ``[N, 77, 3]`` (metres,
        canonical, y up); ``meta`` (the sample JSON); and, copied from it for
        convenience, ``captions``, ``group``, ``source``, ``split``, ``fps``.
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
        starts = sorted(sorted(starts, key=lambda s: _unit(seed, epoch, key, s))[:max_windows])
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
    return sorted(int(_unit(seed, epoch, key, "dense", i) * span) for i in range(count))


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


# --- the training dataset -----------------------------------------------------------------


class CorpusDataset(IterableDataset):
    """Windows or whole clips of one corpus split, normalised, for training.

    Args:
        corpus_dir: the corpus folder.
        split: ``train``, ``val`` or ``test``.
        mode: ``"windows"`` (codec training) or ``"clips"``.
        window, stride, max_windows: windowing (records); paper: 64, 32, 4.
        normalize: z-score records with ``stats`` (default: the corpus's
            ``stats.json``, from the train split; contact channels unchanged).
        stats: statistics to use instead of the corpus's.
        seed: seed of every random choice.
        shuffle: shuffle shard order and samples (off: manifest order, all windows in order).
        shuffle_buffer: samples held by the shuffle buffer.
        batch_size: when set, the dataset yields collated batches (use
            ``DataLoader(batch_size=None)``); otherwise single samples (use
            ``DataLoader(batch_size=B, collate_fn=collate)``).
        bucket_batches: in clips mode, batches collected before sorting by
            length into buckets (more = tighter padding, less randomness).
        drop_last: drop a final incomplete batch.
        pad_multiple: pad clip batches to a multiple of this many records
            (4 keeps whole packets).
        max_records: clips mode: crop longer clips to this many records (a
            window chosen per epoch), ``None`` keeps them whole.
        min_records: shorter clips are skipped.
        with_joints: also yield joint positions (``[records + 1, 77, 3]``, metres).
        heading_augment: windows mode: turn every window by its own random yaw
            about +y (uniform, from a hash of ``(seed, epoch, key, start)``;
            :mod:`semoco_motion.augment.heading`): records, anchor and joints. Give
            ``stats`` that describe the augmented data
            (:func:`semoco_motion.augment.heading.heading_symmetric_stats`).
        mirror_augment: windows mode: mirror every window left/right with
            probability 1/2 (from the same hash; :mod:`semoco_motion.augment.mirror`),
            before the yaw. Give ``stats`` that describe it
            (:func:`semoco_motion.augment.mirror.mirror_mixed_stats`).
        pose_augment: windows mode: the share of windows whose upper body is
            jittered (:mod:`semoco_motion.augment.pose_jitter`), before the mirror and
            the yaw; give ``stats`` that describe it
            (:func:`semoco_motion.augment.pose_jitter.jittered_stats`).
        pose_augment_scale: multiplies the jitter's angle limits.
        pose_augment_legs: the jitter turns the legs too and recomputes the foot
            contacts (``legs`` of :func:`semoco_motion.augment.pose_jitter.jitter_window`).
        oversample: windows mode: ``{source: n}`` gives each clip whose
            ``meta["source"]`` is ``source`` ``n`` windows per epoch at any start
            (:func:`dense_window_starts`) instead of ``max_windows`` at the stride,
            so that a few real recordings weigh beside many synthetic clips.
        repeat: loop over epochs forever (epoch advances at every pass).
        rank, world_size: override torch.distributed's.

    Samples (windows mode): ``records`` float32 ``[window, 499]`` (zero padded),
    ``mask`` bool ``[window]``, ``length``, ``anchor`` ``[465]`` (the
    window's start frame, :func:`window_anchor`), ``key``, ``start``.
    Samples (clips mode): ``records [R, 499]``, ``length`` R, ``anchor``,
    ``key``, ``captions``, ``start`` (0 unless cropped).
    """

    def __init__(
        self,
        corpus_dir: str | Path,
        split: str = "train",
        *,
        mode: str = "windows",
        window: int = WINDOW,
        stride: int = STRIDE,
        max_windows: int = MAX_WINDOWS,
        normalize: bool = True,
        stats: NormStats | None = None,
        seed: int = 3407,
        shuffle: bool = True,
        shuffle_buffer: int = 1000,
        batch_size: int | None = None,
        bucket_batches: int = 16,
        drop_last: bool = False,
        pad_multiple: int = 1,
        max_records: int | None = None,
        min_records: int = MIN_RECORDS,
        with_joints: bool = False,
        heading_augment: bool = False,
        mirror_augment: bool = False,
        pose_augment: float = 0.0,
        pose_augment_scale: float = 1.0,
        pose_augment_legs: bool = False,
        oversample: dict[str, int] | None = None,
        repeat: bool = False,
        rank: int | None = None,
        world_size: int | None = None,
    ) -> None:
        super().__init__()
        if mode not in ("windows", "clips"):
            raise ValueError(f"mode must be 'windows' or 'clips', got {mode!r}")
        if window < 1 or stride < 1 or max_windows < 1:
            raise ValueError("window, stride and max_windows must be positive")
        self.corpus_dir = Path(corpus_dir)
        self.split = split
        self.shards = corpus_shards(self.corpus_dir, split)
        self.mode = mode
        self.window, self.stride, self.max_windows = window, stride, max_windows
        self.stats = (stats or NormStats.load(self.corpus_dir / "stats.json")) if normalize else None
        self.seed = seed
        self.shuffle = shuffle
        self.shuffle_buffer = max(1, shuffle_buffer)
        self.batch_size = batch_size
        self.bucket_batches = max(1, bucket_batches)
        self.drop_last = drop_last
        self.pad_multiple = max(1, pad_multiple)
        self.max_records = max_records
        self.min_records = min_records
        self.with_joints = with_joints
        self.heading_augment = heading_augment
        self.mirror_augment = mirror_augment
        if not 0.0 <= pose_augment <= 1.0:
            raise ValueError(f"pose_augment is a probability in [0, 1], got {pose_augment}")
        self.pose_augment, self.pose_augment_scale = float(pose_augment), float(pose_augment_scale)
        self.pose_augment_legs = bool(pose_augment_legs)
        self.oversample = dict(oversample or {})
        if any(int(n) < 1 for n in self.oversample.values()):
            raise ValueError(f"oversample counts must be positive, got {self.oversample}")
        self.repeat = repeat
        self.epoch = 0
        self._rank, self._world = rank, world_size
        self._node = node_rank_world()

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch whose shard order, windows and shuffle the next iteration uses."""
        self.epoch = int(epoch)
        self._remember_node()

    def _remember_node(self) -> None:
        # DataLoader workers started with "spawn" do not inherit the process group, so the
        # rank seen in the main process (at creation or set_epoch) is kept for them
        live = node_rank_world()
        if live != (0, 1):
            self._node = live

    def rank_world(self) -> tuple[int, int]:
        """``(rank, world size)``: the explicit values, else torch.distributed's (live, or as seen
        in the main process when this dataset was created or last given an epoch), else ``(0, 1)``."""
        self._remember_node()
        rank = self._rank if self._rank is not None else self._node[0]
        world = self._world if self._world is not None else self._node[1]
        return rank, world

    def reader_shards(
        self, epoch: int | None = None, worker: int | None = None, num_workers: int | None = None
    ) -> list[str]:
        """The shards this reader (rank x DataLoader worker) reads in ``epoch``."""
        epoch = self.epoch if epoch is None else epoch
        if worker is None or num_workers is None:
            info = get_worker_info()
            worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        shards = list(self.shards)
        if self.shuffle:
            _rng(self.seed, "shards", epoch).shuffle(shards)
        rank, world = self.rank_world()
        return split_shards(shards, rank, world, worker, num_workers)

    # -- stages

    def _normalise(self, records: np.ndarray) -> np.ndarray:
        if self.stats is None:
            return records.astype(np.float32)
        return ((records - self.stats.mean) / self.stats.std).astype(np.float32)

    def _windows(self, s: dict, epoch: int) -> Iterator[dict]:
        rec = s["records"]
        n = rec.shape[0]
        augment = self.heading_augment or self.mirror_augment or self.pose_augment > 0
        norm = None if augment else self._normalise(rec)
        dense = self.oversample.get(str(s["meta"].get("source", "")))
        if dense is not None and n >= self.min_records:
            starts = dense_window_starts(n, dense, self.window, self.seed, epoch, s["key"])
        else:
            starts = window_starts(
                n, self.window, self.stride, self.max_windows, self.seed, epoch, s["key"], self.min_records
            )
        for start in starts:
            length = min(self.window, n - start)
            item = {"key": s["key"], "start": start, "length": length,
                    "anchor": window_anchor(rec, s["anchor"], start)}  # fmt: skip
            if norm is not None:
                item["records"] = norm[start : start + length]
                if self.with_joints:
                    item["joints"] = self._window_joints(s["joints"], start, length)
                yield item
                continue
            # augmented: planned here, carried out in chunks by _augmented (after the shuffle)
            item["raw"] = rec[start : start + length]
            item["fps"] = float(s["meta"].get("fps", CORPUS_FPS))
            if self.pose_augment and _unit(self.seed, epoch, s["key"], start, "pose") < self.pose_augment:
                item["jitter"] = int(_unit(self.seed, epoch, s["key"], start, "jitter") * 2**62)
            elif self.with_joints:  # a jittered window gets its joints from the jitter's own FK
                item["clip_joints"] = s["joints"][start : start + length + 1].copy()
            item["mirrored"] = bool(
                self.mirror_augment and _unit(self.seed, epoch, s["key"], start, "mirror") < 0.5
            )
            item["yaw"] = (
                2.0 * np.pi * _unit(self.seed, epoch, s["key"], start, "yaw") if self.heading_augment else 0.0
            )
            yield item

    def _augmented(self, items: Iterable[dict]) -> Iterator[dict]:
        """Windows as the model reads them: augmentations carried out, normalised, padded.

        The pose jitter runs on :data:`AUGMENT_CHUNK` consecutive windows at once
        (:func:`~semoco_motion.augment.pose_jitter.jitter_windows`: one materialisation and one
        FK instead of one per window); each window's offsets, mirror and yaw come from
        its own (seed, epoch, key, start) as planned by :meth:`_windows`, so a window is
        the same whatever it is batched with.
        """
        chunk: list[dict] = []
        for item in items:
            chunk.append(item)
            if len(chunk) == AUGMENT_CHUNK:
                yield from self._finish(chunk)
                chunk = []
        if chunk:
            yield from self._finish(chunk)

    def _jittered(self, items: list[dict]) -> dict[int, tuple]:
        """``{id(item): (records, anchor, joints)}`` for the items with a planned jitter, jittered
        together (per frame rate: the contacts' speed threshold is in m/s)."""
        by_fps: dict[float, list[dict]] = {}
        for item in items:
            if "jitter" in item:
                by_fps.setdefault(item["fps"], []).append(item)
        out: dict[int, tuple] = {}
        for fps, group in by_fps.items():
            results = jitter_windows(
                [item["raw"] for item in group],
                [item["anchor"] for item in group],
                [np.random.default_rng(item["jitter"]) for item in group],
                scale=self.pose_augment_scale,
                with_joints=self.with_joints,
                legs=self.pose_augment_legs,
                fps=fps,
            )
            out.update({id(item): result for item, result in zip(group, results, strict=True)})
        return out

    def _finish(self, chunk: list[dict]) -> Iterator[dict]:
        jittered = self._jittered(chunk)
        for item in chunk:
            length = item["length"]
            part, anchor, joints = item.get("records"), item["anchor"], item.get("joints")
            if "raw" in item:  # augmented: jitter, then mirror, then yaw, then normalise
                part, anchor, joints = jittered.get(id(item), (item["raw"], anchor, None))
                if item["mirrored"]:
                    part, anchor = mirror_records(part, SOMA77_LAYOUT), mirror_anchor(anchor)
                if item["yaw"]:
                    part, anchor = rotate_records(part, item["yaw"]), rotate_anchor(anchor, item["yaw"])
                part = self._normalise(part)
                if self.with_joints:  # the jittered window's own frames, else the clip's
                    frames = item["clip_joints"] if joints is None else joints
                    joints = self._window_joints(frames, 0, length, item["yaw"], item["mirrored"])
            r = np.zeros((self.window, part.shape[1]), np.float32)
            r[:length] = part
            mask = np.zeros(self.window, bool)
            mask[:length] = True
            out = {
                "records": torch.from_numpy(r),
                "mask": torch.from_numpy(mask),
                "length": length,
                "anchor": torch.from_numpy(np.asarray(anchor, np.float32)),
                "key": item["key"],
                "start": item["start"],
            }
            if joints is not None:
                out["joints"] = joints
            yield out

    def _window_joints(
        self, joints: np.ndarray, start: int, length: int, yaw: float = 0.0, mirrored: bool = False
    ) -> Tensor:
        j = np.zeros((self.window + 1, joints.shape[1], 3), np.float32)
        part = joints[start : start + length + 1].copy()
        part[..., 0] -= part[0, 0, 0]  # same origin as window_anchor: root x, z of the start frame at 0
        part[..., 2] -= part[0, 0, 2]
        if mirrored:
            part = mirror_points(part)
        if yaw:
            part = rotate_points(part, yaw)
        j[: part.shape[0]] = part
        return torch.from_numpy(j)

    def _clip(self, s: dict, epoch: int) -> Iterator[dict]:
        rec = s["records"]
        n = rec.shape[0]
        if n < self.min_records:
            return
        start = 0
        if self.max_records is not None and n > self.max_records:
            span = n - self.max_records
            start = int(_unit(self.seed, epoch, s["key"], "crop") * (span + 1)) if self.shuffle else 0
        stop = n if self.max_records is None else min(n, start + self.max_records)
        out = {
            "records": torch.from_numpy(self._normalise(rec[start:stop])),
            "length": stop - start,
            "anchor": torch.from_numpy(
                window_anchor(rec, s["anchor"], start) if start else s["anchor"].astype(np.float32)
            ),
            "key": s["key"],
            "start": start,
            "captions": list(s["meta"].get("captions", [])),
        }
        if self.with_joints:
            out["joints"] = torch.from_numpy(s["joints"][start : stop + 1].astype(np.float32))
        yield out

    def _shuffled(self, items: Iterable[dict], rng: random.Random) -> Iterator[dict]:
        if not self.shuffle or self.shuffle_buffer <= 1:
            yield from items
            return
        yield from buffer_shuffle(items, self.shuffle_buffer, rng)

    def _batched(self, items: Iterable[dict], rng: random.Random) -> Iterator[dict]:
        B = self.batch_size
        assert B is not None
        if self.mode == "windows":
            batch: list[dict] = []
            for item in items:
                batch.append(item)
                if len(batch) == B:
                    yield collate(batch)
                    batch = []
            if batch and not self.drop_last:
                yield collate(batch)
            return
        # clips: bucket by length so that a batch pads little
        pool: list[dict] = []

        def flush(pool: list[dict]) -> Iterator[dict]:
            pool.sort(key=lambda s: (s["length"], s["key"]))
            batches = [pool[i : i + B] for i in range(0, len(pool), B)]
            if self.shuffle:
                rng.shuffle(batches)
            for b in batches:
                if len(b) == B or not self.drop_last:
                    yield collate(b, self.pad_multiple)

        for item in items:
            pool.append(item)
            if len(pool) >= B * self.bucket_batches:
                yield from flush(pool)
                pool = []
        if pool:
            yield from flush(pool)

    def _epoch(self, epoch: int) -> Iterator[dict]:
        info = get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        rank, _ = self.rank_world()
        rng = _rng(self.seed, "buffer", epoch, rank, worker)
        expand = self._windows if self.mode == "windows" else self._clip
        decoded = (
            decode_sample(raw, self.with_joints)
            for raw in _raw_samples(self.reader_shards(epoch, worker, num_workers))
        )
        items = (x for s in decoded for x in expand(s, epoch))
        items = self._shuffled(items, rng)
        if self.mode == "windows":
            items = self._augmented(items)
        if self.batch_size is not None:
            items = self._batched(items, rng)
        yield from items

    def __iter__(self) -> Iterator[dict]:
        epoch = self.epoch
        while True:
            yield from self._epoch(epoch)
            if not self.repeat:
                return
            epoch += 1


__all__ = [
    "MAX_WINDOWS",
    "STRIDE",
    "WINDOW",
    "CorpusDataset",
    "buffer_shuffle",
    "collate",
    "corpus_shards",
    "decode_sample",
    "dense_window_starts",
    "iter_corpus_samples",
    "iter_samples",
    "load_manifest",
    "split_shards",
    "window_anchor",
    "window_starts",
]
