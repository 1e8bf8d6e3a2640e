"""Training data of the dual-axis generator: packet shards joined with caption features.

The generator reads what the tokenizer half exports: packet shards
(``packets/{split}/shard-r*.tar``, listed in ``packets/meta.json``; each
sample holds ``codes.npy`` int16 ``[T, 16]``, column 0 the semantic code, and
a ``json`` with the key, captions and codec id, see
:mod:`semoco_tokenizer.packets`) and the caption feature store
(:class:`semoco_motion.text.store.TextFeatureStore`). No codec and no text
encoder runs during training.

Rules:

- Text (``caption_sampling``): ``"pairs"`` (the default, the paper's: every
  caption of a clip is its own text-motion pair, so an epoch holds one example
  per (clip, caption) and a clip with k captions is seen k times, each with
  its own crop draw) or ``"per_clip"`` (one example per clip per epoch, its
  caption drawn afresh every epoch by a hash of ``(seed, epoch, key)``, so a
  clip with k captions gets 1/k of the exposure per caption); at most
  ``max_text_tokens`` (64) token features.
- Motion: at most ``max_packets`` (300, 24 s at 12.5 Hz). A longer clip is
  cropped at a random packet (a hash of ``(seed, epoch, key)``). The EOS
  target is 1 at temporal position ``len`` (the state at the last packet: the
  next packet would be the first after the clip) and 0 before it; a crop that
  cuts the clip's end has no EOS target at ``len`` (``eos_mask`` False there,
  reference.md "Pitfalls": truncated clips must not get an EOS target). A crop
  whose window happens to end at the clip's own last packet is not truncated
  and keeps its EOS target.
- Clips without captions (the real, uncaptioned mocap recordings):
  ``uncaptioned="null_text"`` (default) trains them as null-text examples
  (``has_text`` False: the module replaces their text with the learned
  null-text token, the unconditional branch of classifier-free guidance, so
  real motion still shapes the unconditional model); ``"skip"`` leaves them out.
- Batches are bucketed by length: ``bucket_batches`` batches' worth of
  samples (after a seeded shuffle buffer) are sorted by packet count, cut into
  batches, and the batches shuffled.
- Refusals (:class:`MotionInputError`, naming both ids): packets of another
  codec than ``codec_id`` (when None, the one ``meta.json`` names is taken and
  recorded), a sample whose ``codec_id`` differs from ``meta.json``'s, a text
  store of another encoder than ``text_encoder_id``, and a resumed checkpoint
  trained on another codec or text encoder. The test split is never read.

Shards are split by node (torch.distributed rank) and by DataLoader worker with
:func:`semoco_motion.corpus.reader.split_shards` after a per-epoch shuffle of the
shard list that is the same on every rank, so the readers of an epoch read
disjoint shards that together cover the split.

Validation reads the val split with the draws of epoch 0 (deterministic), no
shuffle; every rank plans the whole split and takes every W-th batch, padded
with a zero-weight batch so that all ranks run the same number of validation
steps (under DDP each one is a collective).

Resumable position (the approach of :mod:`semoco_tokenizer.train.data`): every
choice above is a hash of ``(seed, epoch, rank, worker, key)``, so an epoch's
sequence of batches is a pure function of the reader. Each training batch is
tagged with its reader (worker) and the reader's position after it: ``(epoch,
batches and samples consumed in that epoch)``. :class:`PacketDataModule`
records the position of every batch the training loop consumes (in
``on_after_batch_transfer``, so prefetched batches do not count), saves the
positions of all ranks and workers in the checkpoint and, on resume, restarts
each reader at its epoch and skips the batches it had consumed (the skipped
batches are planned but not collated: no text lookups). An exact resume needs
the same batch size, world size and number of workers; with other values each
reader restarts at the next epoch, with a warning.
"""

from __future__ import annotations

import random
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from semoco_motion.corpus.reader import buffer_shuffle
from semoco_motion.corpus.shard_source import SourceSpec, is_remote
from semoco_motion.corpus.stream import limited, reader_share
from semoco_motion.distributed import node_rank_world
from semoco_motion.errors import MotionInputError
from semoco_motion.text.store import TextFeatureStore
from semoco_motion.train.loop import validation_loader
from semoco_motion.train.resume import data_position_state, restore_data_position, stream_position
from semoco_tokenizer.packets import (
    META_FORMAT,
    iter_packets,
    meta_codec_id,
    packet_shard_urls,
    packet_shards,
    read_packet_meta,
)

#: Version of the data-position entry in a checkpoint.
POSITION_FORMAT = "semoco-generator-data-position/1"
#: What to do with clips that have no caption.
UNCAPTIONED_CHOICES = ("null_text", "skip")
#: How an epoch uses a clip's captions: one example per (clip, caption), or one per clip.
CAPTION_SAMPLING_CHOICES = ("pairs", "per_clip")
#: The paper's limits: 64 text tokens, 300 packets (reference.md: context 372 = 64 + 300 + margin).
MAX_TEXT_TOKENS = 64
MAX_PACKETS = 300


# --- packets ------------------------------------------------------------------------------


def split_packet_shards(packet_dir: SourceSpec, split: str, fmt: str = META_FORMAT) -> list[str]:
    """The shards of a packet split as ``meta.json`` (of format ``fmt``) lists them.

    Raises:
        MotionInputError: the cache has no shard of ``split``.
    """
    shards = packet_shard_urls(packet_dir, split, fmt)  # ShardURLs: they carry their sample counts
    if not shards:
        raise MotionInputError(f"{packet_dir}: no {split!r} packet shards listed in meta.json")
    return shards


def eos_targets(lengths: Tensor, truncated: Tensor, steps: int) -> tuple[Tensor, Tensor]:
    """EOS targets and their mask for a batch of clips.

    Args:
        lengths: long ``[B]``, packets per clip (after any crop).
        truncated: bool ``[B]``, clips whose end a crop cut off.
        steps: temporal positions ``T + 1`` (BOS and every packet of the longest clip).

    Returns:
        ``target`` float ``[B, T + 1]``: 1 at index ``len`` (the state at the last packet,
        whose next packet would be the first after the clip), 0 elsewhere; ``mask`` bool
        ``[B, T + 1]``: indices ``0 .. len`` valid, except ``len`` of a truncated clip.
    """
    idx = torch.arange(steps)[None]
    target = (idx == lengths[:, None]).float()
    mask = idx <= lengths[:, None]
    mask &= ~((idx == lengths[:, None]) & truncated[:, None])
    target = target * (~truncated[:, None]).float()
    return target, mask


# --- the stream -----------------------------------------------------------------------------


def _rng(*parts: object) -> random.Random:
    # a str seed goes through SHA-512 inside random.seed: the same stream on every process and run
    return random.Random(":".join(map(str, parts)))


class PacketTextStream(IterableDataset):
    """Batches of packets with caption features, bucketed by length (see the module docstring).

    Args:
        packet_dir: a packet cache (``meta.json`` + shards).
        split: ``train`` or ``val``.
        store: the caption feature store.
        batch_size: clips per batch.
        codec_id: the packets' expected codec id (``meta.json``'s).
        train: endless, shuffled epochs with per-epoch caption and crop draws and a resumable
            position; otherwise one pass in shard order with the draws of epoch 0.
        max_packets, max_text_tokens: the paper's 300 and 64.
        uncaptioned: ``"null_text"`` or ``"skip"``.
        caption_sampling: ``"pairs"`` (one example per caption) or ``"per_clip"`` (module docstring).
        seed: seed of every choice.
        shuffle_buffer: samples held by the shuffle buffer (training).
        bucket_batches: batches' worth of samples sorted together by length.
        start: ``{worker: (epoch, batches consumed in that epoch)}`` where each reader resumes.
        rank, world_size: override torch.distributed's (read when the stream is created).

    Yields:
        the batch dict of the generator interface: ``codes`` long ``[B, T, 16]``, ``code_mask``
        bool ``[B, T]``, ``eos_target`` float ``[B, T + 1]``, ``eos_mask`` bool ``[B, T + 1]``,
        ``text`` float ``[B, L, C]``, ``text_mask`` bool ``[B, L]`` (>= 1 valid token per row;
        a zero token for rows without text), ``has_text`` bool ``[B]``, ``lengths`` long ``[B]``,
        ``start`` long ``[B]`` (first packet of a crop), ``keys``, ``captions`` (``""`` for none);
        training batches also ``stream`` long ``[4]`` = (worker, epoch, batches, samples consumed
        in that epoch after this batch); validation batches ``weight`` (0 for a rank's padding
        batch, see :meth:`_validation_batches`).
    """

    #: the ``meta.json`` format of the cache it reads
    META_FORMAT = META_FORMAT

    def __init__(
        self,
        packet_dir: str | Path,
        split: str,
        store: TextFeatureStore,
        batch_size: int,
        codec_id: str,
        *,
        train: bool = True,
        max_packets: int = MAX_PACKETS,
        max_text_tokens: int = MAX_TEXT_TOKENS,
        uncaptioned: str = "null_text",
        caption_sampling: str = "pairs",
        seed: int = 3407,
        shuffle_buffer: int = 1000,
        bucket_batches: int = 16,
        start: dict[int, tuple[int, int]] | None = None,
        rank: int | None = None,
        world_size: int | None = None,
    ) -> None:
        super().__init__()
        if uncaptioned not in UNCAPTIONED_CHOICES:
            raise ValueError(f"uncaptioned={uncaptioned!r}: expected one of {UNCAPTIONED_CHOICES}")
        if caption_sampling not in CAPTION_SAMPLING_CHOICES:
            raise ValueError(
                f"caption_sampling={caption_sampling!r}: expected one of {CAPTION_SAMPLING_CHOICES}"
            )
        if batch_size < 1 or max_packets < 2 or max_text_tokens < 1:
            raise ValueError("batch_size, max_packets (>= 2) and max_text_tokens must be positive")
        self.packet_dir = str(packet_dir) if is_remote(packet_dir) else Path(packet_dir)
        self.split = split
        self.shards = split_packet_shards(packet_dir, split, self.META_FORMAT)
        self.store, self.batch_size, self.codec_id = store, batch_size, codec_id
        self.train = train
        self.max_packets, self.max_text_tokens = max_packets, max_text_tokens
        self.uncaptioned, self.seed = uncaptioned, seed
        self.caption_sampling = caption_sampling
        self.shuffle_buffer, self.bucket_batches = max(1, shuffle_buffer), max(1, bucket_batches)
        self.start = dict(start or {})
        # kept from the creating process: DataLoader workers may not see the process group
        node = node_rank_world()
        self.rank = node[0] if rank is None else rank
        self.world_size = node[1] if world_size is None else world_size

    # -- one epoch, as plans of batches

    def reader_shards(self, epoch: int, worker: int, num_workers: int) -> list[str]:
        """The shards reader (this rank, ``worker``) reads in ``epoch`` (validation: all of them)."""
        return self._share(epoch, worker, num_workers)[0]

    def _share(self, epoch: int, worker: int, num_workers: int) -> tuple[list[str], int | None]:
        """The reader's shards in ``epoch`` and how many clips it reads of them (``None``: all; under
        DDP every rank reads as many, :func:`~semoco_motion.corpus.stream.reader_share`)."""
        shards = list(self.shards)
        if not self.train:
            return shards, None  # every rank plans the whole split and takes its share of the batches
        _rng(self.seed, "shards", epoch).shuffle(shards)  # the same order on every rank
        return reader_share(shards, self.rank, self.world_size, worker, num_workers)

    def examples(
        self, key: str, codes: np.ndarray, info: dict[str, Any], shard: str, epoch: int
    ) -> list[dict]:
        """One clip's training examples before text lookup: one per caption (``pairs``), else one
        (``per_clip``, and an uncaptioned clip: none when it is skipped)."""
        if info.get("codec_id", self.codec_id) != self.codec_id:
            raise MotionInputError(
                f"{shard}: sample {key!r} holds packets of codec {info.get('codec_id')!r}, but the "
                f"generator trains on codec {self.codec_id!r}"
            )
        captions = [str(c) for c in info.get("captions", [])]
        if not captions:
            return [] if self.uncaptioned == "skip" else [self._example(key, codes, "", epoch, "")]
        if self.caption_sampling == "pairs":
            # each pair its own crop draw; the first pair keeps the per_clip stream's draw names
            return [self._example(key, codes, c, epoch, f":{k}" if k else "") for k, c in enumerate(captions)]
        caption = captions[_rng(self.seed, epoch, key, "caption").randrange(len(captions))]
        return [self._example(key, codes, caption, epoch, "")]

    def _example(self, key: str, codes: np.ndarray, caption: str, epoch: int, pair: str) -> dict:
        n = int(codes.shape[0])
        start = 0
        if n > self.max_packets:
            start = _rng(self.seed, epoch, key + pair, "crop").randrange(n - self.max_packets + 1)
        stop = min(n, start + self.max_packets)
        return {
            "key": key,
            "codes": codes[start:stop],
            "length": stop - start,
            "start": start,
            "truncated": stop < n,
            "caption": caption,
        }

    def _examples(self, epoch: int, worker: int, num_workers: int) -> Iterator[dict]:
        shards, clips = self._share(epoch, worker, num_workers)
        for sample in limited(iter_packets(shards), clips):  # one WebDataset pipeline
            yield from self.examples(sample["key"], sample["codes"], sample["meta"], sample["shard"], epoch)

    def plan_epoch(self, epoch: int, worker: int = 0, num_workers: int = 1) -> Iterator[list[dict]]:
        """The epoch's batches of examples for one reader, in order (before collation)."""
        items = self._examples(epoch, worker, num_workers)
        rng = _rng(self.seed, "buffer", epoch, self.rank, worker)
        if self.train:
            items = buffer_shuffle(items, self.shuffle_buffer, rng)
        pool_size = self.batch_size * self.bucket_batches
        pool: list[dict] = []

        def flush(pool: list[dict]) -> list[list[dict]]:
            pool.sort(key=lambda s: (s["length"], s["key"], s["caption"]))
            batches = [pool[i : i + self.batch_size] for i in range(0, len(pool), self.batch_size)]
            if self.train:
                rng.shuffle(batches)
            return batches

        for item in items:
            pool.append(item)
            if len(pool) >= pool_size:
                yield from flush(pool)
                pool = []
        if pool:
            yield from flush(pool)

    # -- collation

    def collate(self, examples: list[dict]) -> dict[str, Any]:
        """Pad a batch of examples and look up their caption features (see the class docstring)."""
        B = len(examples)
        lengths = torch.tensor([e["length"] for e in examples])
        T = int(lengths.max())
        codes = torch.zeros(B, T, examples[0]["codes"].shape[1], dtype=torch.long)
        for i, e in enumerate(examples):
            codes[i, : e["length"]] = torch.from_numpy(e["codes"].astype(np.int64))
        code_mask = torch.arange(T)[None] < lengths[:, None]
        truncated = torch.tensor([e["truncated"] for e in examples])
        eos_target, eos_mask = eos_targets(lengths, truncated, T + 1)
        has_text = torch.tensor([bool(e["caption"]) for e in examples])
        rows = [
            self.store.get(e["caption"])[: self.max_text_tokens].float()
            if e["caption"]
            else torch.zeros(1, self.store.width)  # a placeholder the null-text token replaces
            for e in examples
        ]
        L_ = max(r.shape[0] for r in rows)
        text = torch.zeros(B, L_, self.store.width)
        text_mask = torch.zeros(B, L_, dtype=torch.bool)
        for i, r in enumerate(rows):
            text[i, : r.shape[0]] = r
            text_mask[i, : r.shape[0]] = True
        return {
            "codes": codes,
            "code_mask": code_mask,
            "eos_target": eos_target,
            "eos_mask": eos_mask,
            "text": text,
            "text_mask": text_mask,
            "has_text": has_text,
            "lengths": lengths,
            "start": torch.tensor([e["start"] for e in examples]),
            "keys": [e["key"] for e in examples],
            "captions": [e["caption"] for e in examples],
        }

    def _validation_batches(self) -> Iterator[dict[str, Any]]:
        # Rank r takes batches r, r + W, ...; a rank short of a batch repeats batch 0 with weight 0.
        # Every rank runs the same number of steps: under DDP each validation step is a collective
        # (the wrapped forward broadcasts buffers), so uneven counts would hang the run.
        plans = list(self.plan_epoch(0))
        per_rank = -(-len(plans) // self.world_size)
        for i in range(per_rank):
            j = self.rank + i * self.world_size
            batch = self.collate(plans[j] if j < len(plans) else plans[0])
            batch["weight"] = torch.tensor(1.0 if j < len(plans) else 0.0)
            yield batch

    def __iter__(self) -> Iterator[dict[str, Any]]:
        info = get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        if not self.train:
            yield from self._validation_batches()
            return
        epoch, skip = self.start.get(worker, (0, 0))
        while True:
            batches = samples = 0
            for plan in self.plan_epoch(epoch, worker, num_workers):
                batches += 1
                samples += len(plan)
                if batches <= skip:
                    continue
                batch = self.collate(plan)
                batch["stream"] = torch.tensor([worker, epoch, batches, samples])
                yield batch
            if batches == 0:
                raise MotionInputError(
                    f"{self.packet_dir}: training reader (rank {self.rank}/{self.world_size}, worker "
                    f"{worker}) got no clip in epoch {epoch}: {len(self.shards)} {self.split!r} shards "
                    "for the readers; use fewer DataLoader workers or packets written as more shards"
                )
            epoch, skip = epoch + 1, 0


# --- the data module --------------------------------------------------------------------------


class PacketDataModule(L.LightningDataModule):
    """Generator training batches (train split) and validation batches (val split).

    Args:
        packet_dir: a packet cache written by ``semoco-tokenizer cache``: its folder, a URL of it,
            a ``pipe:`` command or a brace pattern (:mod:`semoco_motion.corpus.shard_source`;
            ``meta.json`` is read from the same place).
        text_store: the caption feature store (``semoco-motion text cache``).
        batch_size: clips per batch and process (paper: 32).
        val_batch_size: clips per validation batch (default ``batch_size``).
        num_workers: DataLoader workers per process (each reads its own shards).
        max_packets: longest motion in packets (paper: 300); longer clips are cropped.
        max_text_tokens: longest text in tokens (paper: 64).
        uncaptioned: ``null_text`` (train uncaptioned clips as null-text examples) or ``skip``.
        caption_sampling: ``pairs`` (the paper's: one example per (clip, caption) each epoch) or
            ``per_clip`` (one example per clip, its caption drawn per epoch).
        codec_id: the packets' codec; None takes (and records) the one ``meta.json`` names.
        text_encoder_id: the store's encoder; None takes (and records) the store's.
        shuffle_buffer, bucket_batches: see :class:`PacketTextStream`.
        seed: seed of every choice of the readers.
        train_split, val_split: split names (never the test split).
        allow_empty_val: train even when the packets have no validation shard (no best checkpoint).

    Attributes set here for the model: ``codebook_sizes`` (``meta.json``), ``text_dim``
    (the store's width), ``max_text_tokens``.
    """

    #: the command (and option) that writes the folder in smaller shards, for the too-few-shards error
    SHARDS_HINT = "`semoco-tokenizer cache --shard-mb`"
    #: the ``meta.json`` format of the cache it reads
    META_FORMAT = META_FORMAT

    def __init__(
        self,
        packet_dir: str,
        text_store: str,
        batch_size: int = 32,
        val_batch_size: int | None = None,
        num_workers: int = 0,
        max_packets: int = MAX_PACKETS,
        max_text_tokens: int = MAX_TEXT_TOKENS,
        uncaptioned: str = "null_text",
        caption_sampling: str = "pairs",
        codec_id: str | None = None,
        text_encoder_id: str | None = None,
        shuffle_buffer: int = 1000,
        bucket_batches: int = 16,
        seed: int = 3407,
        train_split: str = "train",
        val_split: str = "val",
        allow_empty_val: bool = False,
    ) -> None:
        super().__init__()
        if "test" in (train_split, val_split):
            raise MotionInputError("the generator never trains or selects on the test split")
        if uncaptioned not in UNCAPTIONED_CHOICES:
            raise MotionInputError(f"data.uncaptioned={uncaptioned!r}: expected one of {UNCAPTIONED_CHOICES}")
        if caption_sampling not in CAPTION_SAMPLING_CHOICES:
            raise MotionInputError(
                f"data.caption_sampling={caption_sampling!r}: expected one of {CAPTION_SAMPLING_CHOICES}"
            )
        self.caption_sampling = caption_sampling
        self.packet_dir, self.text_store = str(packet_dir), str(text_store)
        self.meta = read_packet_meta(packet_dir)
        found = meta_codec_id(self.meta)
        if codec_id is not None and codec_id != found:
            raise MotionInputError(
                f"{packet_dir}: packets of codec {found!r}, but the generator config names codec "
                f"{codec_id!r}; use packets cached with that codec (or set data.codec_id: null)"
            )
        self.codec_id = found
        self.store = TextFeatureStore(text_store)
        if text_encoder_id is not None:
            self.store.check_encoder(
                text_encoder_id, expected_by="the generator config (data.text_encoder_id)"
            )
        self.text_encoder_id = self.store.encoder_id
        self.codebook_sizes = [int(k) for k in self.meta["codebook_sizes"]]
        self.text_dim = int(self.store.width)
        self.max_text_tokens = min(int(max_text_tokens), int(self.store.max_tokens))
        self.batch_size = batch_size
        self.val_batch_size = val_batch_size or batch_size
        self.num_workers = num_workers
        self.max_packets, self.uncaptioned = max_packets, uncaptioned
        self.shuffle_buffer, self.bucket_batches, self.seed = shuffle_buffer, bucket_batches, seed
        self.train_split, self.val_split = train_split, val_split
        self.allow_empty_val = allow_empty_val
        split_packet_shards(packet_dir, train_split)  # refuse a cache without training packets now
        # this process's reader positions {worker: (epoch, batches, samples)}; resume positions
        self._positions: dict[int, tuple[int, int, int]] = {}
        self._resume: dict[int, tuple[int, int]] = {}
        self._batches = 0

    def has_split(self, split: str) -> bool:
        return bool(packet_shards(self.packet_dir, split, self.META_FORMAT))

    def packet_info(self) -> dict[str, Any]:
        """What an export records about the packets: codec id and the packet meta (no shard list)."""
        keep = ("format", "codec", "num_codes", "columns", "codebook_sizes", "packet_rate", "record_fps",
                "downsample", "dtype", "padding", "min_records", "corpus")  # fmt: skip
        return {"dir": self.packet_dir, **{k: self.meta[k] for k in keep if k in self.meta}}

    def _stream(self, split: str, train: bool, start: dict | None = None) -> PacketTextStream:
        return PacketTextStream(
            self.packet_dir, split, self.store, self.batch_size if train else self.val_batch_size,
            self.codec_id, train=train, max_packets=self.max_packets, max_text_tokens=self.max_text_tokens,
            uncaptioned=self.uncaptioned, caption_sampling=self.caption_sampling, seed=self.seed,
            shuffle_buffer=self.shuffle_buffer,
            bucket_batches=self.bucket_batches, start=start,
        )  # fmt: skip

    def setup(self, stage: str) -> None:
        """Refuse a validation split without packets unless ``allow_empty_val`` (the best checkpoint is
        chosen on validation), and a train split with fewer shards than readers."""
        if stage not in ("fit", "validate"):
            return
        if not self.has_split(self.val_split) and (stage == "validate" or not self.allow_empty_val):
            raise MotionInputError(
                f"{self.packet_dir}: no {self.val_split!r} packet shards, so no validation loss and no best "
                "checkpoint; cache the packets of a corpus with a validation split, or set the data module's "
                "allow_empty_val (data.allow_empty_val: true) to train without validation"
            )
        if stage != "fit":
            return
        _, world = node_rank_world()
        readers = world * max(1, self.num_workers)
        shards = split_packet_shards(self.packet_dir, self.train_split, self.META_FORMAT)
        if len(shards) < readers:
            raise MotionInputError(
                f"{self.packet_dir}: {len(shards)} {self.train_split!r} packet shards for {readers} readers "
                f"({world} processes x {max(1, self.num_workers)} workers): every reader needs one; use fewer "
                f"workers or write the packets into smaller shards ({self.SHARDS_HINT})"
            )

    def train_dataloader(self) -> DataLoader:
        stream = self._stream(self.train_split, True, self._resume)
        # batch_size=None: the stream yields whole batches (and the tags that make it resumable)
        return DataLoader(stream, batch_size=None, num_workers=self.num_workers)

    def val_dataloader(self) -> DataLoader | list:
        if not self.has_split(self.val_split):
            return []
        return validation_loader(self._stream(self.val_split, False), batch_size=None, num_workers=0)

    # --- data position ---------------------------------------------------------------------

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        tag = stream_position(batch, getattr(self, "trainer", None))
        if tag is not None:
            worker, (epoch, batches, samples) = tag
            self._positions[worker] = (epoch, batches, samples)
            self._batches += 1
        return batch

    def state_dict(self) -> dict[str, Any]:
        """The reader positions of every rank and worker (collective under DDP: all ranks call it)."""
        return data_position_state(
            POSITION_FORMAT, self._positions, self._batches, self.batch_size, self.num_workers,
            codec_id=self.codec_id, text_encoder_id=self.text_encoder_id, caption_sampling=self.caption_sampling,
        )  # fmt: skip

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("format") != POSITION_FORMAT:
            warnings.warn("checkpoint has no generator data position; the data stream restarts", stacklevel=2)
            return
        for what, mine in (("codec", self.codec_id), ("text encoder", self.text_encoder_id)):
            theirs = state_dict.get(f"{what.replace(' ', '_')}_id")
            if theirs is not None and theirs != mine:
                raise MotionInputError(
                    f"the checkpoint was trained with {what} {theirs!r}, but {self.packet_dir if what == 'codec' else self.text_store} "
                    f"holds {what} {mine!r}: resume on the data it was trained on"
                )
        theirs = state_dict.get("caption_sampling", self.caption_sampling)
        if theirs != self.caption_sampling:  # the epochs hold other examples: the positions mean nothing here
            warnings.warn(f"the checkpoint's data stream used caption_sampling {theirs!r}, this run "
                          f"{self.caption_sampling!r}; the data stream restarts", stacklevel=2)  # fmt: skip
            return
        # another layout of readers restarts every reader at a fresh epoch (with a warning)
        self._batches, mine = restore_data_position(state_dict, self.batch_size, self.num_workers, width=3)
        self._positions = {w: (p[0], p[1], p[2]) for w, p in mine.items()}
        self._resume = {w: (p[0], p[1]) for w, p in mine.items()}
