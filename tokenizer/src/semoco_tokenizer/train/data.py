"""Training data for the codec: 64-record windows of the corpus, with a resumable position.

Paper appendix "SeMoCo Architecture and Training Details": training uses
64-frame windows (16 packets), sampled with stride 32, at most four windows
per clip per sample. The windows come from
:class:`semoco_motion.corpus.reader.CorpusDataset` (``mode="windows"``:
normalised records ``[64, 499]``, a mask, and, when asked, the joint
positions ``[65, 77, 3]`` of frames ``start .. start + 64``).

Which frames the teacher sees. Record ``t`` describes the transition into
frame ``t + 1`` (it carries that frame's rotations and root height), so the
64 records ``start .. start + 63`` of a window describe frames
``start + 1 .. start + 64``; the loss materialises exactly those frames.
The teacher therefore reads ``joints[1:65]`` of the window, the 64 frames
the records encode, with the root's x and z at the window's start frame at
0 (the reader's window origin). A window cut short by the end of its clip
(fewer than 64 records) has no 64-frame teacher input: it keeps its
reconstruction loss but gets weight 0 in the semantic loss.

Resumable position. :class:`WindowStream` batches the reader's window
stream itself and tags every batch with the reader (DataLoader worker) it
came from and that reader's position after it: ``(epoch, windows consumed
in that epoch)``. Batches carry over epoch boundaries (no window is dropped
and every batch is full). :class:`CodecDataModule` records the position of
every batch the training loop actually consumes (in
``on_after_batch_transfer``, so prefetched batches do not count), saves the
positions of all ranks and workers in the checkpoint (its ``state_dict``)
and, on resume, restarts each reader at its epoch and skips the windows it
had consumed. Every choice of the reader is a hash of ``(seed, epoch,
rank, worker, ...)``, so the skipped stream is the same stream and the
resumed run sees exactly the batches the uninterrupted run would have.
Skipping replays at most one epoch of the reader's shards (decoding, no
model work). An exact resume needs the same batch size, world size and
number of workers; with other values the run restarts each reader at the
next epoch and warns.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from typing import Any

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from semoco_motion.augment.heading import heading_symmetric_stats
from semoco_motion.augment.mirror import mirror_mixed_stats
from semoco_motion.augment.pose_jitter import jittered_stats
from semoco_motion.corpus.dataset import CorpusDataset
from semoco_motion.corpus.reader import collate, corpus_stats, load_manifest
from semoco_motion.corpus.shard_source import as_source
from semoco_motion.errors import MotionInputError
from semoco_motion.train.loop import validation_loader
from semoco_motion.train.resume import data_position_state, restore_data_position, stream_position
from semoco_motion.umr import SOMA77_LAYOUT
from semoco_tokenizer.corpus_pass import manifest_sha256

#: Version of the data-position entry in a checkpoint.
POSITION_FORMAT = "semoco-codec-data-position/1"
#: Windows of this many records have a teacher input (the paper's 64 frames).
TEACHER_FRAMES = 64


def teacher_inputs(batch: dict[str, Any], frames: int = TEACHER_FRAMES) -> tuple[Tensor, Tensor]:
    """The teacher's input and weight for a batch of windows (see the module docstring).

    Args:
        batch: a window batch with ``joints [B, W + 1, J, 3]`` (frames start .. start + W, metres)
            and ``lengths [B]`` (real records per window).
        frames: frames the teacher reads (64).

    Returns:
        ``joints [B, frames, J, 3]`` (frames start + 1 .. start + frames) and ``weight [B]``
        float, 1 for windows with ``frames`` real records, else 0.
    """
    if "joints" not in batch:
        raise KeyError("the batch has no joints: build the data module with with_joints=True")
    joints = batch["joints"]
    if joints.shape[1] < frames + 1:
        raise ValueError(f"windows of {joints.shape[1] - 1} records; the teacher reads {frames} frames")
    weight = (batch["lengths"].to(joints.device) >= frames).to(joints.dtype)
    return joints[:, 1 : frames + 1], weight


def target_joints(batch: dict[str, Any]) -> Tensor | None:
    """The loss's target joints ``[B, W, J, 3]`` (frames start + 1 .. start + W, planar root of the
    start frame at the origin) from a window batch's ``joints``, or None when it has none."""
    joints = batch.get("joints")
    if joints is None:
        return None
    if joints.shape[1] != batch["records"].shape[1] + 1:
        raise ValueError(
            f"joints of {joints.shape[1]} frames for windows of {batch['records'].shape[1]} records"
        )
    return joints[:, 1:]


class WindowStream(IterableDataset):
    """Endless, resumable batches of training windows (see the module docstring).

    Args:
        dataset: a windows-mode :class:`CorpusDataset` with ``batch_size=None`` and
            ``repeat=False``; this class sets its epoch and batches its samples.
        batch_size: windows per batch.
        start: ``{worker: (epoch, windows consumed in that epoch)}`` where each reader
            resumes; readers not named start at ``(0, 0)``.

    Yields:
        collated batches (:func:`semoco_motion.corpus.reader.collate`) with an extra
        ``stream`` entry: long ``[3]`` = (worker, epoch, windows consumed in that epoch
        after this batch).
    """

    def __init__(
        self,
        dataset: CorpusDataset,
        batch_size: int,
        start: dict[int, tuple[int, int]] | None = None,
    ) -> None:
        super().__init__()
        if dataset.batch_size is not None or dataset.repeat:
            raise ValueError("WindowStream batches and repeats itself: give it batch_size=None, repeat=False")
        if batch_size < 1:
            raise ValueError(f"batch_size must be positive, got {batch_size}")
        self.dataset = dataset
        self.batch_size = batch_size
        self.start = dict(start or {})

    def __iter__(self) -> Iterator[dict[str, Any]]:
        info = get_worker_info()
        worker = info.id if info is not None else 0
        epoch, skip = self.start.get(worker, (0, 0))
        pending: list[dict] = []
        while True:
            self.dataset.set_epoch(epoch)
            seen = 0
            for item in self.dataset:
                seen += 1
                if seen <= skip:
                    continue
                pending.append(item)
                if len(pending) == self.batch_size:
                    batch = collate(pending)
                    batch["stream"] = torch.tensor([worker, epoch, seen])
                    pending = []
                    yield batch
            if seen == 0:
                rank, world = self.dataset.rank_world()
                raise RuntimeError(
                    f"training reader (rank {rank}/{world}, worker {worker}) got no window in epoch {epoch}: "
                    f"the split has fewer shards ({len(self.dataset.shards)}) than readers; use fewer "
                    "DataLoader workers or rebuild the corpus with smaller shards"
                )
            epoch, skip = epoch + 1, 0


class CodecDataModule(L.LightningDataModule):
    """Codec training windows (train split) and validation windows (val split) of a corpus.

    Args:
        corpus_dir: a corpus built by ``semoco-motion corpus build``: its folder, a URL of it, a
            ``pipe:`` command or a brace pattern (:mod:`semoco_motion.corpus.shard_source`); the
            manifest and statistics are read from the same place.
        batch_size: windows per batch and process (paper: 1,024 on each of 8 processes).
        num_workers: DataLoader workers per process (each reads its own shards).
        window, stride, max_windows: windowing in records (paper: 64, 32, 4).
        shuffle_buffer: windows held by the reader's shuffle buffer.
        val_batch_size: windows per validation batch (default ``batch_size``).
        with_joints: also read joint positions for the teacher; ``None`` lets the
            model decide (it sets :attr:`with_joints` in its ``setup`` when its
            semantic loss needs a teacher).
        seed: seed of every choice of the reader (window choice, shard order, shuffle).
        train_split, val_split: split names.
        allow_empty_val: train even when the corpus has no validation shard (no
            validation loss, no ``best-*.ckpt``); off, ``fit`` refuses such a corpus.
        heading_augment: turn every training window by a random yaw about +y
            (:mod:`semoco_motion.augment.heading`; not in the paper, whose corpus covers
            every heading). The statistics (:attr:`stats`, saved with the
            codec) are then the corpus's made heading-symmetric, so that they
            describe the augmented data; validation windows are not turned.
        mirror_augment: mirror every training window left/right with probability
            1/2 (:mod:`semoco_motion.augment.mirror`; doubles every source); the
            statistics become those of the mixture.
        pose_augment: the share of training windows whose upper body (spine,
            neck, head, arms, hands) is turned by smooth random offsets
            (:mod:`semoco_motion.augment.pose_jitter`; not in the paper: the
            synthetic corpus does not cover the poses of real recordings); the
            statistics mix in moments measured on ``pose_stats_windows`` jittered
            training windows, so that they describe the augmented data.
        pose_augment_scale: multiplies the jitter's angle limits.
        pose_augment_legs: the jitter turns the legs too (hips, knees, ankles,
            toes) and recomputes the foot contacts.
        pose_stats_windows: jittered windows the statistics are measured on.
        rotation_std_floor: raise the normalisation spread of every 6D rotation
            channel (root and joints) to at least this (0: the paper's plain
            z-score; :meth:`~semoco_motion.stats.NormStats.with_std_floor`), after
            the augmentations' statistics. Saved with the codec like the rest.
        oversample: ``{source: n}``: training clips of that source give ``n``
            windows per epoch at any start (overlapping) instead of
            ``max_windows`` at the stride (e.g. ``{"mocap": 48}``: a few real
            recordings beside hundreds of synthetic clips).

    Batches: ``records [B, 64, 499]`` normalised with the corpus's training
    statistics, ``mask [B, 64]``, ``lengths [B]``, ``anchor [B, 465]``,
    ``joints [B, 65, 77, 3]`` (when read), ``key``, ``start``; training batches
    also ``stream`` (see :class:`WindowStream`).
    """

    def __init__(
        self,
        corpus_dir: str,
        batch_size: int = 1024,
        num_workers: int = 0,
        window: int = 64,
        stride: int = 32,
        max_windows: int = 4,
        shuffle_buffer: int = 4096,
        val_batch_size: int | None = None,
        with_joints: bool | None = None,
        seed: int = 3407,
        train_split: str = "train",
        val_split: str = "val",
        allow_empty_val: bool = False,
        heading_augment: bool = False,
        mirror_augment: bool = False,
        pose_augment: float = 0.0,
        pose_augment_scale: float = 1.0,
        pose_augment_legs: bool = False,
        pose_stats_windows: int = 512,
        rotation_std_floor: float = 0.0,
        oversample: dict[str, int] | None = None,
    ) -> None:
        super().__init__()
        if window % 4:
            raise ValueError(f"window {window}: the codec needs a multiple of 4 records")
        self.corpus_dir = str(corpus_dir)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.window, self.stride, self.max_windows = window, stride, max_windows
        self.shuffle_buffer = shuffle_buffer
        self.val_batch_size = val_batch_size or batch_size
        self.with_joints = with_joints
        self.seed = seed
        self.train_split, self.val_split = train_split, val_split
        self.allow_empty_val = allow_empty_val
        if not as_source(corpus_dir).is_folder():
            raise MotionInputError(
                f"{corpus_dir}: no such corpus directory (make one with `semoco-motion corpus build`)"
            )
        if rotation_std_floor < 0:  # before the jittered statistics' windows are read, not after
            raise ValueError(f"rotation_std_floor must be >= 0, got {rotation_std_floor}")
        self.manifest = load_manifest(corpus_dir)
        self.heading_augment, self.mirror_augment = heading_augment, mirror_augment
        self.oversample = dict(oversample or {})
        self.pose_augment, self.pose_augment_scale = float(pose_augment), float(pose_augment_scale)
        self.pose_augment_legs = bool(pose_augment_legs)
        self.stats = corpus_stats(corpus_dir)
        # the jitter comes first in the reader, then the mirror, then the yaw
        if self.pose_augment > 0:
            self.stats = jittered_stats(
                self.stats,
                self._jittered_samples(pose_stats_windows),
                self.pose_augment,
                legs=self.pose_augment_legs,
            )
        # the yaw is applied after the mirror, so its symmetrisation comes last
        if mirror_augment:
            self.stats = mirror_mixed_stats(self.stats, SOMA77_LAYOUT)
        if heading_augment:
            self.stats = heading_symmetric_stats(self.stats)
        if rotation_std_floor > 0:
            self.stats = self.stats.with_std_floor(SOMA77_LAYOUT.rotations, rotation_std_floor)
        self.corpus_manifest_sha256 = manifest_sha256(corpus_dir)
        # this process's reader positions {worker: (epoch, windows consumed)}; resume positions
        self._positions: dict[int, tuple[int, int]] = {}
        self._resume: dict[int, tuple[int, int]] = {}
        self._batches = 0

    # --- datasets ------------------------------------------------------------------

    def _jittered_samples(self, count: int) -> list:
        """Unnormalised records of the first ``count`` training windows, every one jittered."""
        reader = CorpusDataset(self.corpus_dir, self.train_split, mode="windows", window=self.window,
                               stride=self.stride, max_windows=self.max_windows, normalize=False, seed=self.seed,
                               shuffle=False, pose_augment=1.0, pose_augment_scale=self.pose_augment_scale,
                               pose_augment_legs=self.pose_augment_legs)  # fmt: skip
        samples = []
        for item in reader:
            samples.append(item["records"][: item["length"]].numpy())
            if len(samples) >= count:
                break
        if not samples:
            raise MotionInputError(
                f"{self.corpus_dir}: the {self.train_split!r} split has no window to jitter"
            )
        return samples

    def has_split(self, split: str) -> bool:
        """Whether the corpus has at least one shard of ``split``."""
        return bool(self.manifest.get("shards", {}).get(split))

    def setup(self, stage: str) -> None:
        """Refuse to fit without validation data unless ``allow_empty_val`` (the best checkpoint is
        chosen on validation)."""
        if stage not in ("fit", "validate"):
            return
        if not self.has_split(self.train_split) and stage == "fit":
            raise MotionInputError(f"{self.corpus_dir}: the {self.train_split!r} split has no shard")
        if not self.has_split(self.val_split) and (stage == "validate" or not self.allow_empty_val):
            raise MotionInputError(
                f"{self.corpus_dir}: the {self.val_split!r} split is empty, so no validation loss and no "
                "best checkpoint; rebuild the corpus with more groups or other split ratios, or set "
                "data.allow_empty_val: true to train without validation"
            )

    def _dataset(self, split: str, train: bool) -> CorpusDataset:
        return CorpusDataset(
            self.corpus_dir,
            split,
            mode="windows",
            window=self.window,
            stride=self.stride,
            max_windows=self.max_windows,
            stats=self.stats,
            seed=self.seed,
            shuffle=train,
            shuffle_buffer=self.shuffle_buffer,
            batch_size=None if train else self.val_batch_size,
            with_joints=bool(self.with_joints),
            heading_augment=train and self.heading_augment,
            mirror_augment=train and self.mirror_augment,
            pose_augment=self.pose_augment if train else 0.0,
            pose_augment_scale=self.pose_augment_scale,
            pose_augment_legs=self.pose_augment_legs,
            oversample=self.oversample if train else None,
        )

    def train_dataloader(self) -> DataLoader:
        stream = WindowStream(self._dataset(self.train_split, True), self.batch_size, self._resume)
        # batch_size=None: the stream yields whole batches (and the tags that make it resumable)
        return DataLoader(stream, batch_size=None, num_workers=self.num_workers)

    def val_dataloader(self) -> DataLoader | list:
        if not self.has_split(self.val_split):
            return []
        return validation_loader(self._dataset(self.val_split, False), batch_size=None, num_workers=0)

    # --- data position ------------------------------------------------------------------

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        tag = stream_position(batch, getattr(self, "trainer", None))
        if tag is not None:
            worker, (epoch, seen) = tag
            self._positions[worker] = (epoch, seen)
            self._batches += 1
        return batch

    def state_dict(self) -> dict[str, Any]:
        """The reader positions of every rank and worker (collective under DDP: all ranks call it)."""
        return data_position_state(
            POSITION_FORMAT, self._positions, self._batches, self.batch_size, self.num_workers
        )

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("format") != POSITION_FORMAT:
            warnings.warn(
                "checkpoint has no codec data position; training restarts the data stream", stacklevel=2
            )
            return
        # another layout of readers restarts every reader at a fresh epoch (with a warning)
        self._batches, mine = restore_data_position(state_dict, self.batch_size, self.num_workers, width=2)
        self._positions = {w: (p[0], p[1]) for w, p in mine.items()}
        self._resume = dict(self._positions)
