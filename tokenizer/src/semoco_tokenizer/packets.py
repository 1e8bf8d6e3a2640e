"""The packet-shard format: what ``semoco-tokenizer cache`` writes and every reader of packets reads.

A packet folder::

    packets/
      train/shard-r0-000000.tar ...   one sample per clip (key = the corpus key):
                                        codes.npy   int16 [T, 16], column 0 the semantic code
                                        anchor.npy  float32 [465], the clip anchor (frame 0)
                                        json        key, captions, source, group, split,
                                                    provenance, records, packets, codec_id, ...
      val/ test/                      the same
      .meta-r0.json ...               what each rank wrote
      meta.json                       codebook sizes, packet rate, codec id and hash, counts,
                                      skipped clips, shard list (written when all ranks are done;
                                      readers take the shards from it, see packet_shards)

Length rule. A clip of N frames has N - 1 records. The records are padded
to a multiple of 4 by repeating the last record and encoded, giving
``T = ceil((N - 1) / 4)`` packets; the sample's ``records`` field says how
many of the ``4 T`` decoded records to keep.

This module holds the format's names, the per-sample json, the shard writer
(:class:`PacketShardWriter`), the merge of the per-rank partials into
``meta.json``, and the one reader of packet samples (:func:`iter_shard_samples`,
:func:`iter_packet_samples`, :func:`read_packet_sample`), which the tokenizer's
commands and the generator share: the WebDataset pipeline of
:mod:`semoco_motion.corpus.stream` over a packet folder wherever it lives (a
folder, a URL, a ``pipe:`` command, a brace pattern:
:mod:`semoco_motion.corpus.shard_source`; ``meta.json`` is read from the same
place).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.corpus.reader import decode_member
from semoco_motion.corpus.shard_source import ShardURL, SourceSpec, as_source, is_remote
from semoco_motion.corpus.shards import DamageLog, ShardWriter, json_bytes, npy_bytes
from semoco_motion.corpus.stream import DamageHandler, map_samples, tar_samples
from semoco_motion.errors import MotionInputError

META_FORMAT = "semoco-packets/1"
SAMPLE_FORMAT = "semoco-packet-sample/1"
#: The single-clip packets file of ``semoco-tokenizer encode`` (:mod:`semoco_tokenizer.motion_files`).
NPZ_FORMAT = "semoco-packets-npz/1"
SPLITS = ("train", "val", "test")
PADDING_RULE = (
    "records padded to a multiple of 4 by repeating the last record; packets = ceil(records / 4); "
    "decode 4 x packets records and keep the first `records`"
)
COUNT_KEYS = ("clips", "packets", "skipped", "damaged")


# --- names ------------------------------------------------------------------------------------


def shard_name(rank: int, index: int) -> str:
    """File name of a rank's ``index``-th packet shard of a split."""
    return f"shard-r{rank}-{index:06d}.tar"


def partial_name(rank: int) -> str:
    """File name of what one rank wrote (merged into ``meta.json`` when every rank is done)."""
    return f".meta-r{rank}.json"


def staging_dir(out_dir: str | Path, split: str, rank: int) -> Path:
    """The hidden folder a rank writes a split's shards into before they are renamed into place."""
    return Path(out_dir) / split / f".staging-r{rank}"


# --- writing ----------------------------------------------------------------------------------


def sample_json(sample: dict, split: str, records: int, packets: int, codec_id: str, config: Any) -> dict:
    """The ``json`` member of a packet sample, from a corpus sample (``key``, ``meta``) and the codec config."""
    meta = sample["meta"]
    out = {
        "format": SAMPLE_FORMAT,
        "key": sample["key"],
        "id": meta.get("id", sample["key"]),
        "captions": list(meta.get("captions", [])),
        "annotations": list(meta.get("annotations", [])),
        "actions": list(meta.get("actions", [])),
        "source": meta.get("source", ""),
        "group": meta.get("group", ""),
        "split": split,
        "provenance": meta.get("provenance", {}),
        "records": records,
        "frames": records + 1,
        "packets": packets,
        "pad_records": packets * config.downsample - records,
        "fps": config.fps,
        "packet_rate": config.packet_rate,
        "codec_id": codec_id,
    }
    # a labelled source's {"content", "style"} and "content/style" (readers treat a sample without
    # them as its own label, so older caches read as before)
    if meta.get("labels"):
        out["labels"] = dict(meta["labels"])
    if meta.get("label"):
        out["label"] = str(meta["label"])
    return out


class PacketShardWriter:
    """One rank's packet shards of one split.

    Samples go into size-capped shards in the rank's staging folder
    (:func:`staging_dir`); :meth:`publish` renames each shard to its final
    name (:func:`shard_name`), so a shard appears under that name only when
    complete.

    Args:
        out_dir: the packet folder.
        split, rank: which shards these are.
        shard_mb: shard size cap in MiB.
    """

    def __init__(self, out_dir: str | Path, split: str, rank: int, shard_mb: float) -> None:
        self.out = Path(out_dir)
        self.split, self.rank = split, rank
        self.staging = staging_dir(self.out, split, rank)
        shutil.rmtree(self.staging, ignore_errors=True)
        self._writer = ShardWriter(self.staging, int(shard_mb * 2**20), root=self.out)

    def __enter__(self) -> PacketShardWriter:
        self._writer.__enter__()
        return self

    def __exit__(self, *exc: Any) -> Any:
        return self._writer.__exit__(*exc)

    def write(self, key: str, codes: np.ndarray, anchor: np.ndarray, info: dict[str, Any]) -> None:
        """One sample: ``codes`` int16 ``[T, 16]``, ``anchor`` float32 ``[465]``, ``info`` its json."""
        self._writer.write(
            key, {"codes.npy": npy_bytes(codes), "anchor.npy": npy_bytes(anchor), "json": json_bytes(info)}
        )

    def publish(self, written: list[Path]) -> list[dict[str, Any]]:
        """Rename the finished shards into place (appending each to ``written``); return their listing."""
        listed = []
        for i, s in enumerate(self._writer.shards):
            final = self.out / self.split / shard_name(self.rank, i)
            os.replace(self.out / s.path, final)
            written.append(final)
            listed.append({"path": final.relative_to(self.out).as_posix(), "samples": s.samples,
                           "bytes": s.bytes, "sha256": s.sha256, "rank": self.rank})  # fmt: skip
        shutil.rmtree(self.staging, ignore_errors=True)
        return listed


def merge_partials(out_dir: str | Path, world_size: int, base: dict[str, Any]) -> bool:
    """Write ``meta.json`` (``base`` + the merged counts, skipped clips and shard lists) from the
    ``world_size`` per-rank partials when all exist; return whether it was written.

    Raises:
        MotionInputError: the partials disagree on the codec id or the world size.
    """
    out = Path(out_dir)
    parts = []
    for r in range(world_size):
        p = out / partial_name(r)
        if not p.is_file():
            return False
        parts.append(read_json(p))
    if {p["codec_id"] for p in parts} != {base["codec"]["id"]} or {p["world_size"] for p in parts} != {
        world_size
    }:
        raise MotionInputError(
            f"{out}: rank partials disagree on codec id or world size; rerun every rank with overwrite"
        )
    splits = sorted({s for p in parts for s in p["splits"]}, key=lambda s: (*SPLITS, s).index(s))
    counts, shards = {}, {}
    for s in splits:
        counts[s] = {k: sum(p["counts"].get(s, {}).get(k, 0) for p in parts) for k in COUNT_KEYS}
        shards[s] = sorted((x for p in parts for x in p["shards"].get(s, [])), key=lambda x: x["path"])
    listed = {x["path"] for v in shards.values() for x in v}
    # shards of an earlier run with another world size are not part of this cache
    unlisted = sorted(
        p.relative_to(out).as_posix()
        for s in splits
        for p in (out / s).glob("shard-*.tar")
        if p.relative_to(out).as_posix() not in listed
    )
    meta = {
        **base,
        "world_size": world_size,
        "unlisted_files": unlisted,
        "counts": counts,
        "total": {k: sum(c[k] for c in counts.values()) for k in COUNT_KEYS},
        "skipped": sorted((x for p in parts for x in p["skipped"]), key=lambda x: (x["split"], x["key"])),
        "damaged": [x for p in parts for x in p.get("damaged", [])],
        "shards": shards,
    }
    atomic_write_text(out / "meta.json", json.dumps(meta, indent=1) + "\n")
    return True


# --- reading ----------------------------------------------------------------------------------


def read_packet_meta(packet_dir: SourceSpec, fmt: str = META_FORMAT) -> dict[str, Any]:
    """``packets/meta.json`` (from wherever the packets live), checked to be a packet cache's.

    ``fmt``: the cache's format (the generator's prediction windows are packet shards with a
    ``meta.json`` of their own format).

    Raises:
        MotionInputError: no meta.json, bad JSON, or another format.
    """
    return as_source(packet_dir).read_json(
        "meta.json",
        missing=f"{packet_dir}: no meta.json (make packets with `semoco-tokenizer cache --codec DIR "
        "--corpus DIR --out DIR`)",
        fmt=fmt,
    )


def meta_codec_id(meta: dict[str, Any]) -> str:
    """The id of the codec that wrote a packet cache (from its ``meta.json`` dict)."""
    return str(meta["codec"]["id"])


def packet_shards(packet_dir: SourceSpec, split: str, fmt: str = META_FORMAT) -> list[Path] | list[str]:
    """The shards of a packet split: those ``meta.json`` (of format ``fmt``) lists, else every
    ``shard-*.tar`` (sorted); ``Path`` objects for a local folder,
    :class:`~semoco_motion.corpus.shard_source.ShardURL` strings for the other sources
    (:func:`packet_shard_urls` gives the latter for every source)."""
    urls = packet_shard_urls(packet_dir, split, fmt)
    return urls if as_source(packet_dir).root is None else [Path(u) for u in urls]


def packet_shard_urls(packet_dir: SourceSpec, split: str, fmt: str = META_FORMAT) -> list[str]:
    """The shards of a packet split as the reader opens them (:class:`~semoco_motion.corpus.shard_source.ShardURL`,
    each with the sample count ``meta.json`` lists): those ``meta.json`` lists (or the source's brace
    pattern), else, for a local folder without one, every ``shard-*.tar`` (sorted). ``fmt``: as
    :func:`read_packet_meta`."""
    source = as_source(packet_dir)
    if source.root is None or (source.root / "meta.json").is_file():
        return list(source.shard_urls(split, read_packet_meta(source, fmt).get("shards", {}).get(split, [])))
    if not source.root.is_dir():
        raise MotionInputError(
            f"{packet_dir}: no such packet directory (make one with `semoco-tokenizer cache`)"
        )
    return [ShardURL(str(p)) for p in sorted((source.root / split).glob("shard-*.tar"))]


def _packet_sample(raw: dict[str, Any]) -> dict[str, Any]:
    return {
        "key": str(raw["__key__"]).rsplit("/", 1)[-1],
        "shard": str(raw["__url__"]),
        "codes": decode_member(raw, "codes.npy"),
        "anchor": decode_member(raw, "anchor.npy"),
        "meta": decode_member(raw, "json"),
    }


def iter_packets(shards: list[str], damaged: DamageLog | None = None) -> Iterator[dict[str, Any]]:
    """Every sample of ``shards`` (paths, URLs, ``pipe:`` commands), in order, decoded as
    :func:`iter_shard_samples` gives them (one WebDataset pipeline over all of them)."""
    handler = DamageHandler(damaged)
    return map_samples(tar_samples(shards, handler=handler), _packet_sample, handler)


def iter_shard_samples(shard: str | Path, damaged: DamageLog | None = None) -> Iterator[dict[str, Any]]:
    """Every sample of one packet shard, in order: ``key``, ``shard``, ``codes`` int16 ``[T, 16]``,
    ``anchor`` float32 ``[465]``, ``meta`` (its json).

    A damaged shard or sample raises :class:`~semoco_motion.corpus.shards.DamagedShardError`
    naming shard and member; with a ``damaged`` log it is recorded and skipped.
    """
    yield from iter_packets([shard if isinstance(shard, str) else str(shard)], damaged)


def iter_packet_samples(
    packet_dir: SourceSpec, split: str, damaged: DamageLog | None = None
) -> Iterator[dict[str, Any]]:
    """Every sample of a packet split (as :func:`iter_shard_samples` gives them), shard by shard."""
    yield from iter_packets(packet_shard_urls(packet_dir, split), damaged)


def read_packet_sample(shard: str | Path, key: str) -> dict[str, Any]:
    """One sample of a packet shard: ``codes`` int16 ``[T, 16]``, ``anchor`` ``[465]``, ``meta`` (its json).

    Raises:
        MotionInputError: no sample ``key`` in the shard (the message lists a few keys it has).
        DamagedShardError: the shard is damaged before ``key`` or one of its members does not decode.
    """
    if not isinstance(shard, str) or not is_remote(shard):
        if not Path(shard).is_file():
            raise MotionInputError(f"{shard}: packet shard not found")
    keys = []
    for raw in tar_samples([str(shard)]):
        short = str(raw["__key__"]).rsplit("/", 1)[-1]
        if short == key:
            return _packet_sample(raw)
        keys.append(short)
    have = ", ".join(keys[:3]) + (", ..." if len(keys) > 3 else "")
    raise MotionInputError(f"{shard}: no sample with key {key!r} ({len(keys)} samples: {have})")
