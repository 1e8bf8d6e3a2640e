"""One motion file through the codec: ``semoco-tokenizer encode`` (motion file -> packets ``.npz``)
and ``decode`` (packets ``.npz``, or one sample of a packet shard -> motion file).

The packets file (``semoco-packets-npz/1``, :data:`semoco_tokenizer.packets.NPZ_FORMAT`)
holds ``format``, ``codes`` int16 ``[T, 16]``, ``anchor`` float32 ``[465]``,
``records`` (count), ``fps``, ``packet_rate``, ``codec_id``, ``captions``,
``source`` and ``canonical`` (JSON of the floor, origin and yaw that encoding
removed, so that decoding can put the motion back in the world).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semoco_motion.atomic import atomic_path
from semoco_motion.corpus.reader import MIN_RECORDS
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.inference import check_packets, decode_codes, encode_records, load_codec
from semoco_tokenizer.packets import NPZ_FORMAT, read_packet_sample


@dataclass(frozen=True)
class EncodeOptions:
    """What :func:`encode_motion_file` reads and writes.

    Args:
        motion_path: a ``semoco-motion/1`` file on the codec's skeleton (reads).
        codec_dir: exported codec folder (reads).
        out_path: packets ``.npz`` (writes).
        device: where the codec runs.
    """

    motion_path: str | Path
    codec_dir: str | Path
    out_path: str | Path
    device: str = "cpu"


@dataclass(frozen=True)
class DecodeOptions:
    """What :func:`decode_packets_file` reads and writes: a packets ``.npz`` (``packets_path``)
    or one sample of a packet shard (``shard`` and ``key``), never both.

    Args:
        codec_dir: exported codec folder (reads).
        out_path: ``semoco-motion/1`` file (writes).
        packets_path: packets ``.npz`` of :func:`encode_motion_file` (reads).
        shard, key: a packet shard and the key of its sample (reads).
        levels: kinematic levels used after the semantic code (0..15), None for all.
        world: put the motion back where :func:`encode_motion_file` found it.
        device: where the codec runs.
    """

    codec_dir: str | Path
    out_path: str | Path
    packets_path: str | Path | None = None
    shard: str | Path | None = None
    key: str | None = None
    levels: int | None = None
    world: bool = False
    device: str = "cpu"

    def __post_init__(self) -> None:
        if (self.packets_path is None) == (self.shard is None):
            raise MotionInputError("decode: give either a packets file or a packet shard with a sample key")
        if self.shard is not None and self.key is None:
            raise MotionInputError(f"{self.shard}: decode from a shard needs the sample key")


def encode_motion_file(options: EncodeOptions) -> dict[str, Any]:
    """Tokenize a ``semoco-motion/1`` file into a packets ``.npz``.

    The motion goes through what every corpus clip went through (resampled
    to the codec's 50 fps, canonicalised: floor at 0, frame-0 root at the
    origin facing +Z), then UMR encoding, normalisation, padding and the
    codec. The removed global placement is stored so that decoding with
    ``world`` can put the result back (the file's fields: the module docstring).

    Returns:
        ``out``, ``codec_id``, ``packets``, ``records``, ``bitrate_bps``.
    """
    from semoco_motion.canonical import standardize
    from semoco_motion.io.npz import load_motion
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.umr import encode_umr

    motion_path, out_path = options.motion_path, options.out_path
    codec, stats, meta = load_codec(options.codec_dir, options.device)
    config = codec.config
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


def decode_packets_file(options: DecodeOptions) -> dict[str, Any]:
    """Packets (a ``.npz`` from :func:`encode_motion_file`, or ``shard`` + ``key``) -> ``semoco-motion/1`` file.

    Returns:
        ``out``, ``frames``, ``levels``, ``bitrate_bps``.
    """
    from semoco_motion.io.npz import save_motion
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.umr import UMRLayout, materialize_motion

    o = options
    codec_dir, out_path, levels = o.codec_dir, o.out_path, o.levels
    shard, key, world = o.shard, o.key, o.world
    codec, stats, meta = load_codec(codec_dir, o.device)
    if shard is not None:
        assert key is not None
        s = read_packet_sample(shard, key)
        where = f"{shard}: sample {key}"
        if "records" not in s["meta"]:
            raise MotionInputError(f"{where}: its json has no 'records' count")
        data = {"codes": s["codes"], "anchor": s["anchor"], "records": int(s["meta"]["records"]),
                "codec_id": s["meta"].get("codec_id", ""), "captions": s["meta"].get("captions", []),
                "source": f"{s['meta'].get('source', '')}:{key}", "canonical": None}  # fmt: skip
    else:
        assert o.packets_path is not None
        data = _load_packets_npz(o.packets_path)
        where = str(o.packets_path)
    # everything is checked before the codec runs: codec id, codes, anchor
    if data["codec_id"] and data["codec_id"] != meta["codec_id"]:
        raise MotionInputError(
            f"{where}: packets were made by codec {data['codec_id']}, not by {meta['codec_id']} ({codec_dir})"
        )
    if world and not data["canonical"]:
        raise MotionInputError(
            f"{where}: these packets carry no canonical placement (decoding into the world needs `encode` output)"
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
