"""The packet cache: every corpus clip encoded once (paper appendix: "the selected tokenizer is then
frozen and every corpus clip is encoded once into a cached packet sequence").

``semoco-tokenizer cache --codec codec/ --corpus corpus/ --out packets/`` writes a packet
folder in the format of :mod:`semoco_tokenizer.packets` (shards per split, ``meta.json``).

Clips with fewer than 8 records (two packets) are skipped and counted, as
the corpus reader does. Each clip is encoded on its own (batch of one): the
encoder is non-causal with a receptive field of about 14 packets, so
batching clips padded to a common length would change the codes near a
clip's end.

Ranks. ``CacheOptions.rank`` / ``world_size`` (or torchrun's ``RANK`` /
``WORLD_SIZE``, or an initialised ``torch.distributed``) give rank R the
corpus shards ``i`` with ``i % W == R`` of every split, so ranks read
disjoint shards that together cover the corpus. Each rank writes its own
shards (``shard-r{R}-NNNNNN.tar``) into a hidden staging folder and renames
each into place only when complete, then writes ``.meta-r{R}.json``;
whichever rank finds all W of them merges them into ``meta.json``
(atomically; two ranks finishing together write the same file).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semoco_motion.atomic import atomic_write_text
from semoco_motion.corpus.reader import MIN_RECORDS, corpus_shards, iter_samples, load_manifest, split_shards
from semoco_motion.corpus.shards import DamageLog
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.corpus_pass import clip_progress, manifest_sha256, shard_samples
from semoco_tokenizer.inference import encode_records, load_codec, num_packets
from semoco_tokenizer.packets import (
    META_FORMAT,
    PADDING_RULE,
    SPLITS,
    PacketShardWriter,
    merge_partials,
    partial_name,
    sample_json,
    staging_dir,
)


@dataclass(frozen=True)
class CacheOptions:
    """What :func:`cache_packets` reads, writes and how.

    Args:
        codec_dir: exported codec folder (reads).
        corpus_dir: corpus folder (reads).
        out_dir: packet folder (writes).
        rank, world_size: this process's share of the corpus (None: from the environment,
            see :func:`resolve_rank`).
        splits: splits to encode (None: every split the corpus has).
        shard_mb: packet shard size cap in MiB (> 0).
        overwrite: replace this rank's shards of an earlier run.
        device: where the codec runs.
        skip_damaged: skip a damaged corpus shard or sample and list it, instead of stopping.
    """

    codec_dir: str | Path
    corpus_dir: str | Path
    out_dir: str | Path
    rank: int | None = None
    world_size: int | None = None
    splits: tuple[str, ...] | None = None
    shard_mb: float = 64.0
    overwrite: bool = False
    device: str = "cpu"
    skip_damaged: bool = False

    def __post_init__(self) -> None:
        if self.splits is not None:
            object.__setattr__(self, "splits", tuple(self.splits))
        if not self.shard_mb > 0:
            raise MotionInputError(f"shard size {self.shard_mb} MiB: must be positive")
        if self.rank is not None and self.rank < 0:
            raise MotionInputError(f"rank {self.rank}: must be at least 0")
        if self.world_size is not None and self.world_size < 1:
            raise MotionInputError(f"world size {self.world_size}: must be at least 1")


def resolve_rank(rank: int | None = None, world_size: int | None = None) -> tuple[int, int]:
    """``(rank, world size)``: the explicit values, else ``RANK`` / ``WORLD_SIZE``, else torch.distributed, else (0, 1)."""
    if rank is None and "RANK" in os.environ:
        rank = int(os.environ["RANK"])
    if world_size is None and "WORLD_SIZE" in os.environ:
        world_size = int(os.environ["WORLD_SIZE"])
    if (
        (rank is None or world_size is None)
        and torch.distributed.is_available()
        and torch.distributed.is_initialized()
    ):
        rank = torch.distributed.get_rank() if rank is None else rank
        world_size = torch.distributed.get_world_size() if world_size is None else world_size
    rank, world_size = (0 if rank is None else rank), (1 if world_size is None else world_size)
    if not 0 <= rank < world_size:
        raise MotionInputError(f"rank {rank} outside world size {world_size}")
    return rank, world_size


def cache_packets(options: CacheOptions, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Encode this rank's share of the corpus into packet shards (see the module docstring).

    A damaged corpus shard or sample stops the run (nothing of this call is
    left behind); with ``skip_damaged`` it is skipped and listed under
    ``damaged`` in the partial meta and ``meta.json``.

    Args:
        options: the folders and settings.
        log: called with one line per split done.

    Returns:
        this rank's partial meta (``rank``, ``world_size``, ``counts``, ``shards``, ``skipped``,
        ``damaged``) with ``merged`` = whether ``meta.json`` was written by this call.

    Raises:
        FileExistsError: this rank's shards exist already and ``overwrite`` is off.
        DamagedShardError: a damaged corpus shard or sample, without ``skip_damaged``.
    """
    o = options
    codec_dir, corpus_dir = o.codec_dir, o.corpus_dir
    rank, world = resolve_rank(o.rank, o.world_size)
    say = log or (lambda msg: None)
    codec, stats, meta = load_codec(codec_dir, o.device)
    config = codec.config
    if config.codebook_size > np.iinfo(np.int16).max + 1:
        raise ValueError(f"codebooks of {config.codebook_size} entries do not fit the int16 packet format")
    manifest = load_manifest(corpus_dir)
    splits = list(o.splits or [s for s in SPLITS if manifest.get("shards", {}).get(s)])
    out = Path(o.out_dir)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    for split in splits:
        mine = sorted((out / split).glob(f"shard-r{rank}-*.tar"))
        if mine and not o.overwrite:
            raise FileExistsError(
                f"{out / split}: rank {rank} shards exist ({mine[0].name}, ...); the overwrite option "
                "replaces them"
            )
        for p in mine:
            p.unlink()
    (out / partial_name(rank)).unlink(missing_ok=True)

    codec_id = meta["codec_id"]
    counts: dict[str, dict[str, int]] = {}
    shards: dict[str, list[dict]] = {}
    skipped: list[dict] = []
    damaged = DamageLog() if o.skip_damaged else None
    written: list[Path] = []
    try:
        for split in splits:
            counts[split], shards[split] = _encode_split(
                codec,
                stats,
                corpus_dir,
                out,
                split,
                rank,
                world,
                o.shard_mb,
                codec_id,
                damaged,
                skipped,
                written,
            )
            c = counts[split]
            say(f"rank {rank}/{world} {split}: {c['clips']} clips, {c['packets']} packets, "
                f"{c['skipped']} skipped, {c['damaged']} damaged")  # fmt: skip
    except BaseException:
        # nothing half-written: this call's shards go, and the folder when this call made it
        for p in written:
            p.unlink(missing_ok=True)
        for split in splits:
            shutil.rmtree(staging_dir(out, split, rank), ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise

    partial = {
        "rank": rank,
        "world_size": world,
        "codec_id": codec_id,
        "splits": splits,
        "counts": counts,
        "shards": shards,
        "skipped": skipped,
        "damaged": [] if damaged is None else damaged.items,
    }
    atomic_write_text(out / partial_name(rank), json.dumps(partial, indent=1))
    base = {
        "format": META_FORMAT,
        "codec": {"id": codec_id, "weights_sha256": meta["weights_sha256"], "dir": str(codec_dir)},
        "corpus": {"dir": str(corpus_dir), "manifest_sha256": manifest_sha256(corpus_dir)},
        "num_codes": config.num_codes,
        "columns": meta["packet"]["columns"],
        "codebook_sizes": [config.codebook_size] * config.num_codes,
        "packet_rate": config.packet_rate,
        "record_fps": config.fps,
        "downsample": config.downsample,
        "dtype": "int16",
        "padding": PADDING_RULE,
        "min_records": MIN_RECORDS,
    }
    partial["merged"] = merge_partials(out, world, base)
    return partial


def _encode_split(
    codec: Any, stats: Any, corpus_dir: str | Path, out: Path, split: str, rank: int, world: int,
    shard_mb: float, codec_id: str, damaged: DamageLog | None, skipped: list[dict], written: list[Path],
) -> tuple[dict[str, int], list[dict]]:  # fmt: skip
    """Encode this rank's shards of one split; returns its counts and shard list (appends to
    ``skipped`` and ``written``)."""
    config = codec.config
    todo = split_shards(corpus_shards(corpus_dir, split), rank, world, 0, 1)
    n_clips = n_packets = n_skipped = 0
    n_damaged = len(damaged or [])
    bar = clip_progress(shard_samples(corpus_dir, todo), f"cache {split}")
    writer = PacketShardWriter(out, split, rank, shard_mb)
    with bar, writer:
        for sample in iter_samples(todo, with_joints=False, damaged=damaged):
            bar.update()
            records = sample["records"]
            n = int(records.shape[0])
            if n < MIN_RECORDS:
                n_skipped += 1
                skipped.append({"split": split, "key": sample["key"], "records": n,
                                "reason": f"fewer than {MIN_RECORDS} records (two packets)"})  # fmt: skip
                continue
            codes = encode_records(codec, stats, records).numpy().astype(np.int16)
            assert codes.shape[0] == num_packets(n, config.downsample)
            info = sample_json(sample, split, n, int(codes.shape[0]), codec_id, config)
            writer.write(sample["key"], codes, sample["anchor"].astype(np.float32), info)
            n_clips += 1
            n_packets += int(codes.shape[0])
    listed = writer.publish(written)
    counts = {"clips": n_clips, "packets": n_packets, "skipped": n_skipped,
              "damaged": len(damaged or []) - n_damaged}  # fmt: skip
    return counts, listed
