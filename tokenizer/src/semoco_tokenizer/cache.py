"""The packet cache: every corpus clip encoded once (paper appendix: "the selected tokenizer is then
frozen and every corpus clip is encoded once into a cached packet sequence"), and the file-level
``encode`` / ``decode`` commands.

``semoco-tokenizer cache --codec codec/ --corpus corpus/ --out packets/`` writes::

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
many of the ``4 T`` decoded records to keep. Clips with fewer than 8
records (two packets) are skipped and counted, as the corpus reader does.
Each clip is encoded on its own (batch of one): the encoder is non-causal
with a receptive field of about 14 packets, so batching clips padded to a
common length would change the codes near a clip's end.

Ranks. ``--rank R --world-size W`` (or torchrun's ``RANK`` / ``WORLD_SIZE``,
or an initialised ``torch.distributed``) gives rank R the corpus shards
``i`` with ``i % W == R`` of every split, so ranks read disjoint shards
that together cover the corpus. Each rank writes its own shards
(``shard-r{R}-NNNNNN.tar``) into a hidden staging folder and renames each
into place only when complete, then writes ``.meta-r{R}.json``; whichever
rank finds all W of them merges them into ``meta.json`` (atomically; two
ranks finishing together write the same file).
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semoco_motion.atomic import atomic_path, atomic_write_text, read_json
from semoco_motion.corpus.reader import (
    MIN_RECORDS,
    corpus_shards,
    decode_member,
    iter_samples,
    load_manifest,
    split_shards,
)
from semoco_motion.corpus.shards import (
    DamagedShardError,
    DamageLog,
    ShardWriter,
    handle_damage,
    iter_shard,
    json_bytes,
    npy_bytes,
)
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.data import manifest_sha256
from semoco_tokenizer.inference import check_packets, decode_codes, encode_records, load_codec, num_packets

META_FORMAT = "semoco-packets/1"
SAMPLE_FORMAT = "semoco-packet-sample/1"
NPZ_FORMAT = "semoco-packets-npz/1"
SPLITS = ("train", "val", "test")
PADDING_RULE = (
    "records padded to a multiple of 4 by repeating the last record; packets = ceil(records / 4); "
    "decode 4 x packets records and keep the first `records`"
)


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


def shard_name(rank: int, index: int) -> str:
    """File name of a rank's ``index``-th packet shard of a split."""
    return f"shard-r{rank}-{index:06d}.tar"


def _sample_json(sample: dict, split: str, records: int, packets: int, codec_id: str, config: Any) -> dict:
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
    return out


def _partial_name(rank: int) -> str:
    return f".meta-r{rank}.json"


def shard_samples(corpus_dir: str | Path, shards: list[str]) -> int | None:
    """Samples the corpus manifest lists for ``shards`` (paths as ``corpus_shards`` gives them); None if unknown."""
    try:
        listed = {
            str(Path(corpus_dir) / s["path"]): s.get("samples")
            for v in load_manifest(corpus_dir)["shards"].values()
            for s in v
        }
    except Exception:  # no manifest: count without a total
        return None
    counts = [listed.get(str(s)) for s in shards]
    return None if any(c is None for c in counts) else int(sum(counts))


def clip_progress(total: int | None, desc: str) -> Any:
    """A bar on a terminal, a line every 30 s elsewhere (semoco_motion.train.progress)."""
    from semoco_motion.train.progress import progress  # imports Lightning: only when work runs

    return progress(total, desc, "clip")


def cache_packets(
    codec_dir: str | Path,
    corpus_dir: str | Path,
    out_dir: str | Path,
    *,
    rank: int | None = None,
    world_size: int | None = None,
    splits: list[str] | None = None,
    shard_mb: float = 64.0,
    overwrite: bool = False,
    device: str = "cpu",
    log: Callable[[str], None] | None = None,
    skip_damaged: bool = False,
) -> dict[str, Any]:
    """Encode this rank's share of the corpus into packet shards (see the module docstring).

    A damaged corpus shard or sample stops the run (nothing of this call is
    left behind); with ``skip_damaged`` it is skipped and listed under
    ``damaged`` in the partial meta and ``meta.json``.

    Returns:
        this rank's partial meta (``rank``, ``world_size``, ``counts``, ``shards``, ``skipped``,
        ``damaged``) with ``merged`` = whether ``meta.json`` was written by this call.

    Raises:
        FileExistsError: this rank's shards exist already and ``overwrite`` is off.
        DamagedShardError: a damaged corpus shard or sample, without ``skip_damaged``.
    """
    rank, world = resolve_rank(rank, world_size)
    say = log or (lambda msg: None)
    codec, stats, meta = load_codec(codec_dir, device)
    config = codec.config
    if config.codebook_size > np.iinfo(np.int16).max + 1:
        raise ValueError(f"codebooks of {config.codebook_size} entries do not fit the int16 packet format")
    manifest = load_manifest(corpus_dir)
    splits = list(splits or [s for s in SPLITS if manifest.get("shards", {}).get(s)])
    out = Path(out_dir)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    for split in splits:
        mine = sorted((out / split).glob(f"shard-r{rank}-*.tar"))
        if mine and not overwrite:
            raise FileExistsError(
                f"{out / split}: rank {rank} shards exist ({mine[0].name}, ...); use --overwrite"
            )
        for p in mine:
            p.unlink()
    (out / _partial_name(rank)).unlink(missing_ok=True)

    codec_id = meta["codec_id"]
    counts: dict[str, dict[str, int]] = {}
    shards: dict[str, list[dict]] = {}
    skipped: list[dict] = []
    damaged = DamageLog() if skip_damaged else None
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
                shard_mb,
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
            shutil.rmtree(out / split / f".staging-r{rank}", ignore_errors=True)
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
    atomic_write_text(out / _partial_name(rank), json.dumps(partial, indent=1))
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
    staging = out / split / f".staging-r{rank}"
    shutil.rmtree(staging, ignore_errors=True)
    n_clips = n_packets = n_skipped = 0
    n_damaged = len(damaged or [])
    bar = clip_progress(shard_samples(corpus_dir, todo), f"cache {split}")
    with bar, ShardWriter(staging, int(shard_mb * 2**20), root=out) as writer:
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
            info = _sample_json(sample, split, n, int(codes.shape[0]), codec_id, config)
            writer.write(
                sample["key"],
                {"codes.npy": npy_bytes(codes), "anchor.npy": npy_bytes(sample["anchor"].astype(np.float32)),
                 "json": json_bytes(info)},
            )  # fmt: skip
            n_clips += 1
            n_packets += int(codes.shape[0])
    listed = []
    for i, s in enumerate(writer.shards):
        final = out / split / shard_name(rank, i)
        os.replace(out / s.path, final)  # each shard appears under its final name only when complete
        written.append(final)
        listed.append({"path": final.relative_to(out).as_posix(), "samples": s.samples, "bytes": s.bytes,
                       "sha256": s.sha256, "rank": rank})  # fmt: skip
    shutil.rmtree(staging, ignore_errors=True)
    counts = {"clips": n_clips, "packets": n_packets, "skipped": n_skipped,
              "damaged": len(damaged or []) - n_damaged}  # fmt: skip
    return counts, listed


def merge_partials(out_dir: str | Path, world_size: int, base: dict[str, Any]) -> bool:
    """Write ``meta.json`` from the W per-rank partials when all exist; return whether it was written."""
    out = Path(out_dir)
    parts = []
    for r in range(world_size):
        p = out / _partial_name(r)
        if not p.is_file():
            return False
        parts.append(read_json(p))
    if {p["codec_id"] for p in parts} != {base["codec"]["id"]} or {p["world_size"] for p in parts} != {
        world_size
    }:
        raise MotionInputError(
            f"{out}: rank partials disagree on codec id or world size; rerun with --overwrite"
        )
    splits = sorted({s for p in parts for s in p["splits"]}, key=lambda s: (*SPLITS, s).index(s))
    counts, shards = {}, {}
    for s in splits:
        counts[s] = {
            k: sum(p["counts"].get(s, {}).get(k, 0) for p in parts)
            for k in ("clips", "packets", "skipped", "damaged")
        }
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
        "total": {k: sum(c[k] for c in counts.values()) for k in ("clips", "packets", "skipped", "damaged")},
        "skipped": sorted((x for p in parts for x in p["skipped"]), key=lambda x: (x["split"], x["key"])),
        "damaged": [x for p in parts for x in p.get("damaged", [])],
        "shards": shards,
    }
    atomic_write_text(out / "meta.json", json.dumps(meta, indent=1) + "\n")
    return True


def _packet_sample(shard: str | Path, key: str, members: dict[str, bytes]) -> dict[str, Any]:
    raw = {"__key__": key, "__url__": str(shard), **members}
    return {
        "key": key.rsplit("/", 1)[-1],
        "shard": str(shard),
        "codes": decode_member(raw, "codes.npy"),
        "anchor": decode_member(raw, "anchor.npy"),
        "meta": decode_member(raw, "json"),
    }


def read_packet_sample(shard: str | Path, key: str) -> dict[str, Any]:
    """One sample of a packet shard: ``codes`` int16 ``[T, 16]``, ``anchor`` ``[465]``, ``meta`` (its json).

    Raises:
        MotionInputError: no sample ``key`` in the shard (the message lists a few keys it has).
        DamagedShardError: the shard is damaged before ``key`` or one of its members does not decode.
    """
    if not Path(shard).is_file():
        raise MotionInputError(f"{shard}: packet shard not found")
    keys = []
    for k, members in iter_shard(shard):
        short = k.rsplit("/", 1)[-1]
        if short == key:
            return _packet_sample(shard, k, members)
        keys.append(short)
    have = ", ".join(keys[:3]) + (", ..." if len(keys) > 3 else "")
    raise MotionInputError(f"{shard}: no sample with key {key!r} ({len(keys)} samples: {have})")


def packet_shards(packet_dir: str | Path, split: str) -> list[Path]:
    """The shards of a packet split: those ``meta.json`` lists, else every ``shard-*.tar`` (sorted)."""
    packet_dir = Path(packet_dir)
    meta = packet_dir / "meta.json"
    if meta.is_file():
        return [packet_dir / s["path"] for s in read_json(meta).get("shards", {}).get(split, [])]
    if not packet_dir.is_dir():
        raise MotionInputError(
            f"{packet_dir}: no such packet directory (make one with `semoco-tokenizer cache`)"
        )
    return sorted((packet_dir / split).glob("shard-*.tar"))


def iter_packet_samples(
    packet_dir: str | Path, split: str, damaged: DamageLog | None = None
) -> Iterator[dict[str, Any]]:
    """Every sample of a packet split (``key``, ``shard``, ``codes``, ``anchor``, ``meta``), shard by shard.

    A damaged shard or sample raises :class:`~semoco_motion.corpus.shards.DamagedShardError`
    naming shard and member; with a ``damaged`` log it is recorded and skipped.
    """
    for shard in packet_shards(packet_dir, split):
        try:
            for k, members in iter_shard(shard):
                try:
                    sample = _packet_sample(shard, k, members)
                except DamagedShardError as e:
                    handle_damage(e, damaged)
                    continue
                yield sample
        except DamagedShardError as e:
            handle_damage(e, damaged)


# --- files -----------------------------------------------------------------------------------


def encode_motion_file(
    motion_path: str | Path, codec_dir: str | Path, out_path: str | Path, device: str = "cpu"
) -> dict[str, Any]:
    """Tokenize a ``semoco-motion/1`` file into a packets ``.npz``.

    The motion goes through what every corpus clip went through (resampled
    to the codec's 50 fps, canonicalised: floor at 0, frame-0 root at the
    origin facing +Z), then UMR encoding, normalisation, padding and the
    codec. The removed global placement is stored so that ``decode --world``
    can put the result back.

    Writes ``format``, ``codes`` int16 ``[T, 16]``, ``anchor`` float32 ``[465]``,
    ``records`` (count), ``fps``, ``packet_rate``, ``codec_id``, ``captions``,
    ``source``, ``canonical`` (JSON of the removed floor, origin and yaw).
    """
    from semoco_motion.canonical import standardize
    from semoco_motion.io.npz import load_motion
    from semoco_motion.umr import encode_umr

    codec, stats, meta = load_codec(codec_dir, device)
    config = codec.config
    from semoco_motion.skeleton import get_skeleton

    motion = load_motion(motion_path)
    expected = get_skeleton(config.skeleton)
    sk = motion.skeleton
    if sk.joint_names != expected.joint_names or tuple(sk.parents) != tuple(expected.parents):
        raise MotionInputError(
            f"{motion_path}: skeleton {sk.name!r} ({sk.num_joints} joints); the codec reads "
            f"{config.skeleton!r} ({expected.num_joints} joints): retarget it first "
            "(e.g. `semoco-motion import FILE.bvh --map ...`)"
        )
    std, canonical = standardize(motion, config.fps)
    umr = encode_umr(std)
    records = umr.records.float()
    if records.shape[0] < MIN_RECORDS:
        raise MotionInputError(
            f"{motion_path}: {records.shape[0]} records; the codec needs at least {MIN_RECORDS}"
        )
    codes = encode_records(codec, stats, records).numpy().astype(np.int16)
    arrays = {
        "format": np.array(NPZ_FORMAT),
        "codes": codes,
        "anchor": umr.anchor.float().numpy(),
        "records": np.array(int(records.shape[0])),
        "fps": np.array(float(config.fps)),
        "packet_rate": np.array(float(config.packet_rate)),
        "codec_id": np.array(meta["codec_id"]),
        "captions": np.array(list(motion.captions), dtype=str),
        "source": np.array(motion.source or Path(motion_path).name),
        "canonical": np.array(json.dumps(canonical.to_dict())),
    }
    with atomic_path(out_path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)
    return {"out": str(out_path), "codec_id": meta["codec_id"], "packets": int(codes.shape[0]),
            "records": int(records.shape[0]), "bitrate_bps": config.bitrate}  # fmt: skip


def _load_packets_npz(path: str | Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MotionInputError(f"{path}: file not found") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise MotionInputError(f"{path}: not a readable .npz file ({e})") from None
    if not isinstance(data, dict) or str(data.get("format", "")) != NPZ_FORMAT:
        raise MotionInputError(f"{path}: not a {NPZ_FORMAT} packets file")
    missing = [k for k in ("codes", "anchor", "records", "codec_id") if k not in data]
    if missing:
        raise MotionInputError(f"{path}: packets file without {', '.join(missing)}")
    try:
        return {
            "codes": data["codes"],
            "anchor": data["anchor"],
            "records": int(data["records"]),
            "codec_id": str(data["codec_id"]),
            "captions": [str(c) for c in data.get("captions", [])],
            "source": str(data.get("source", Path(path).name)),
            "canonical": json.loads(str(data["canonical"])) if "canonical" in data else None,
        }
    except (TypeError, ValueError) as e:
        raise MotionInputError(f"{path}: malformed packets file ({e})") from None


def _to_world(motion: Any, canonical: dict) -> Any:
    """Undo :func:`semoco_motion.canonical.canonicalize` (floor, origin, yaw) on a motion."""
    from semoco_motion.motion import Motion
    from semoco_motion.rotations import yaw_matrix

    dtype = motion.root_translation.dtype
    rot = yaw_matrix(torch.tensor(float(canonical["yaw_rad"]), dtype=dtype)).to(dtype)
    ox, oz = canonical["origin_xz_m"]
    shift = torch.tensor([ox, canonical["floor_height_m"], oz], dtype=dtype)
    root = motion.root_translation @ rot + shift
    local = motion.local_rotations.clone()
    local[:, 0] = rot.T @ local[:, 0]
    return Motion(motion.skeleton, motion.fps, root, local, list(motion.captions), motion.source)


def decode_packets_file(
    packets_path: str | Path | None,
    codec_dir: str | Path,
    out_path: str | Path,
    *,
    levels: int | None = None,
    shard: str | Path | None = None,
    key: str | None = None,
    world: bool = False,
    device: str = "cpu",
) -> dict[str, Any]:
    """Packets (a ``.npz`` from :func:`encode_motion_file`, or ``shard`` + ``key``) -> ``semoco-motion/1`` file.

    Args:
        levels: kinematic levels used after the semantic code (0..15), None for all.
        world: put the motion back where :func:`encode_motion_file` found it.
    """
    from semoco_motion.io.npz import save_motion
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.umr import UMRLayout, materialize_motion

    codec, stats, meta = load_codec(codec_dir, device)
    if shard is not None:
        if key is None:
            raise MotionInputError(f"{shard}: decode from a shard needs the sample key")
        s = read_packet_sample(shard, key)
        where = f"{shard}: sample {key}"
        if "records" not in s["meta"]:
            raise MotionInputError(f"{where}: its json has no 'records' count")
        data = {"codes": s["codes"], "anchor": s["anchor"], "records": int(s["meta"]["records"]),
                "codec_id": s["meta"].get("codec_id", ""), "captions": s["meta"].get("captions", []),
                "source": f"{s['meta'].get('source', '')}:{key}", "canonical": None}  # fmt: skip
    else:
        assert packets_path is not None
        data = _load_packets_npz(packets_path)
        where = str(packets_path)
    # everything is checked before the codec runs: codec id, codes, anchor
    if data["codec_id"] and data["codec_id"] != meta["codec_id"]:
        raise MotionInputError(
            f"{where}: packets were made by codec {data['codec_id']}, not by {meta['codec_id']} ({codec_dir})"
        )
    if world and not data["canonical"]:
        raise MotionInputError(
            f"{where}: these packets carry no canonical placement (--world needs `encode` output)"
        )
    check_packets(codec, data["codes"], levels, data["records"], where)
    skeleton = get_skeleton(codec.config.skeleton)
    anchor_dim = UMRLayout.for_skeleton(skeleton).anchor_dim
    anchor_in = np.asarray(data["anchor"])
    if anchor_in.shape != (anchor_dim,) or anchor_in.dtype.kind != "f" or not np.isfinite(anchor_in).all():
        raise MotionInputError(
            f"{where}: anchor of shape {anchor_in.shape}, dtype {anchor_in.dtype}; expected finite float [{anchor_dim}]"
        )
    records = decode_codes(
        codec, stats, data["codes"], levels=levels, num_records=data["records"], source=where
    )
    anchor = torch.as_tensor(anchor_in.astype(np.float32))
    motion = materialize_motion(records, anchor, skeleton, codec.config.fps)
    motion.captions = list(data["captions"])
    motion.source = f"semoco-tokenizer decode ({meta['codec_id']}, levels={levels}) of {data['source']}"
    if world:
        motion = _to_world(motion, data["canonical"])
    save_motion(motion, out_path)
    used = codec.config.num_codes if levels is None else levels + 1
    return {"out": str(out_path), "frames": int(motion.num_frames), "levels": levels,
            "bitrate_bps": codec.config.packet_rate * used * (codec.config.codebook_size - 1).bit_length()}  # fmt: skip
