"""The training dataset of a corpus: windows or whole clips of one split, normalised, as an iterable dataset.

:class:`CorpusDataset` (a :class:`torch.utils.data.IterableDataset`)::

    shard list (manifest order; local, http(s), pipe: or a brace pattern:
                :mod:`semoco_motion.corpus.shard_source`)
      -> shuffled per epoch with the seed (same order on every rank)
      -> split by node (torch.distributed rank / world size) and by DataLoader worker,
         every rank of a training pass cut to the same number of samples
         (:func:`~semoco_motion.corpus.stream.reader_share`)
      -> tar -> samples (the WebDataset pipeline :func:`~semoco_motion.corpus.stream.tar_samples`,
         which names the shard and member of a truncated or damaged tar and stops)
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
it with a smaller shard size.

Under DDP every rank reads the same number of clips per training epoch (the
smallest share, from the manifest's per-shard sample counts; the rest of that
epoch is dropped, other clips each epoch as the shard order changes); an
unshuffled (validation) pass reads every clip of its shards once. Windows per clip
still differ, so training streams chain epochs (``repeat=True`` or the codec's
window stream) under a step budget (``max_steps``): no rank runs out first and
leaves the others waiting in a collective.

Every random choice is drawn from a hash of ``(seed, epoch, ...)``, so an
epoch's windows and order repeat exactly for the same seed, shards, rank and
worker count. Call :meth:`CorpusDataset.set_epoch` before each epoch (or use
``repeat=True`` for an endless stream whose epoch advances by itself).
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Iterator

import numpy as np
import torch
import webdataset as wds
from torch import Tensor
from torch.utils.data import IterableDataset, get_worker_info

from semoco_motion.augment.heading import rotate_anchor, rotate_points, rotate_records
from semoco_motion.augment.mirror import mirror_anchor, mirror_points, mirror_records
from semoco_motion.augment.pose_jitter import jitter_windows
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.corpus.reader import (
    MAX_WINDOWS,
    MIN_RECORDS,
    STRIDE,
    WINDOW,
    buffer_shuffle,
    collate,
    corpus_shards,
    corpus_stats,
    decode_sample,
    dense_window_starts,
    hashed_rng,
    hashed_unit,
    window_anchor,
    window_starts,
)
from semoco_motion.corpus.shard_source import SourceSpec, as_source
from semoco_motion.corpus.stream import (
    DamageHandler,
    limited,
    map_samples,
    reader_share,
    split_shards,
    tar_samples,
)
from semoco_motion.distributed import node_rank_world
from semoco_motion.stats import NormStats
from semoco_motion.umr import SOMA77_LAYOUT

#: Training windows augmented together (one batched pose jitter, :meth:`CorpusDataset._augmented`).
AUGMENT_CHUNK = 32

__all__ = ["AUGMENT_CHUNK", "CorpusDataset"]


class CorpusDataset(IterableDataset):
    """Windows or whole clips of one corpus split, normalised, for training.

    Args:
        corpus_dir: the corpus: a folder, a URL of one, a ``pipe:`` command or a brace
            pattern (:mod:`semoco_motion.corpus.shard_source`).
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
        corpus_dir: SourceSpec,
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
        self.source = as_source(corpus_dir)
        self.corpus_dir = self.source.root if self.source.local else self.source
        self.split = split
        self.shards = corpus_shards(self.source, split)
        self.mode = mode
        self.window, self.stride, self.max_windows = window, stride, max_windows
        self.stats = (stats or corpus_stats(self.source)) if normalize else None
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
        return self._share(epoch, worker, num_workers)[0]

    def _share(
        self, epoch: int | None = None, worker: int | None = None, num_workers: int | None = None
    ) -> tuple[list[str], int | None]:
        """This reader's shards in ``epoch`` and the clips it reads of them (``None``: all)."""
        epoch = self.epoch if epoch is None else epoch
        if worker is None or num_workers is None:
            info = get_worker_info()
            worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        shards = list(self.shards)
        if self.shuffle:
            hashed_rng(self.seed, "shards", epoch).shuffle(shards)
        rank, world = self.rank_world()
        if not self.shuffle:
            # a validation pass reads every clip of its shards once: dropping clips would change
            # the validation loss with the world size (the validation loop weighs the ranks' losses)
            return split_shards(shards, rank, world, worker, num_workers), None
        return reader_share(shards, rank, world, worker, num_workers)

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
            if (
                self.pose_augment
                and hashed_unit(self.seed, epoch, s["key"], start, "pose") < self.pose_augment
            ):
                item["jitter"] = int(hashed_unit(self.seed, epoch, s["key"], start, "jitter") * 2**62)
            elif self.with_joints:  # a jittered window gets its joints from the jitter's own FK
                item["clip_joints"] = s["joints"][start : start + length + 1].copy()
            item["mirrored"] = bool(
                self.mirror_augment and hashed_unit(self.seed, epoch, s["key"], start, "mirror") < 0.5
            )
            item["yaw"] = (
                2.0 * np.pi * hashed_unit(self.seed, epoch, s["key"], start, "yaw")
                if self.heading_augment
                else 0.0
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
            start = int(hashed_unit(self.seed, epoch, s["key"], "crop") * (span + 1)) if self.shuffle else 0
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
        rng = hashed_rng(self.seed, "buffer", epoch, rank, worker)
        expand = self._windows if self.mode == "windows" else self._clip
        shards, clips = self._share(epoch, worker, num_workers)
        handler = DamageHandler()  # no log: a damaged shard stops training, naming shard and member

        def decode(raw: dict) -> dict:
            return decode_sample(raw, self.with_joints)

        # a WebDataset pipeline: shards -> samples -> decoded clips -> windows -> shuffle -> batches
        stages = [
            lambda: iter(shards),
            lambda urls: tar_samples(urls, handler=handler),
            lambda raws: limited(raws, clips),
            lambda raws: map_samples(raws, decode, handler),
            lambda clips_: (x for s in clips_ for x in expand(s, epoch)),
            lambda items: self._shuffled(items, rng),
        ]
        if self.mode == "windows":
            stages.append(self._augmented)
        if self.batch_size is not None:
            stages.append(lambda items: self._batched(items, rng))
        yield from wds.DataPipeline(*stages)

    def __iter__(self) -> Iterator[dict]:
        epoch = self.epoch
        while True:
            yield from self._epoch(epoch)
            if not self.repeat:
                return
            epoch += 1
