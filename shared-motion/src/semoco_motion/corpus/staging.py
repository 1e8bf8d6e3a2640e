"""Importing one work item: its clips standardised, encoded to UMR and staged on disk for the build.

Each clip of a loader (:mod:`semoco_motion.corpus.loaders`) is standardised (50 fps, canonical),
encoded to UMR records ``[N-1, 499]`` + anchor ``[465]``, its joint positions ``[N, 77, 3]``
computed by FK, and the arrays written into the build's staging folder; a failing input or clip
becomes a ``skipped.json`` entry. :func:`content_hash` is the key of the build's de-duplication.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from semoco_motion.canonical import CORPUS_FPS, standardize
from semoco_motion.corpus.shards import npy_bytes
from semoco_motion.corpus.sources import LoadResult, RawClip, WorkItem, call_loader, timed
from semoco_motion.errors import MotionInputError
from semoco_motion.skeleton import soma77
from semoco_motion.umr import encode_umr

#: Quantum of the content hash: records and anchor are rounded to this before hashing.
HASH_QUANTUM = 1e-3
_MEMBERS = ("records.npy", "anchor.npy", "joints.npy")

__all__ = ["HASH_QUANTUM", "ItemResult", "StagedSample", "content_hash", "process_item", "sample_key"]


@dataclass
class StagedSample:
    """A standardised clip whose arrays wait in the staging folder."""

    item: int
    clip: int
    id: str
    source: str
    group: str
    captions: list[str]
    annotations: list[dict]
    actions: list[str]
    provenance: dict
    frames: int
    content_hash: str
    stage_file: str
    sizes: tuple[int, int, int]
    duplicates: list[str] = field(default_factory=list)
    window: str = ""
    labels: dict[str, str] = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        return self.frames / CORPUS_FPS

    @property
    def key(self) -> str:
        return sample_key(self.id)


@dataclass
class ItemResult:
    """One work item imported: its staged clips, what it skipped, the inputs it read and the
    seconds per build phase (``synthesize`` / ``import`` / ``retarget`` from the loader, ``umr``)."""

    index: int
    samples: list[StagedSample]
    skipped: list[dict]
    inputs: dict[str, str]
    seconds: dict[str, float] = field(default_factory=dict)


def sample_key(sample_id: str) -> str:
    """A WebDataset-safe key for ``sample_id``: readable prefix + 10 hex digits of its SHA-1.

    Keys hold only ``[A-Za-z0-9_-]`` (a ``.`` would end the key, a ``/`` would
    make a folder) and stay short enough for plain USTAR member names.
    """
    readable = re.sub(r"[^A-Za-z0-9_-]+", "_", sample_id).strip("_")[:48]
    return f"{readable}-{hashlib.sha1(sample_id.encode()).hexdigest()[:10]}"


def content_hash(records: np.ndarray, anchor: np.ndarray, quantum: float = HASH_QUANTUM) -> str:
    """SHA-256 of ``records [N-1, D]`` and ``anchor [A]`` rounded to multiples of ``quantum``.

    Identical motions (the same file submitted twice, or re-saved at float32)
    hash equal; it is not a near-duplicate detector.
    """
    h = hashlib.sha256(f"umr:{records.shape}:{anchor.shape}:{quantum}".encode())
    for a in (records, anchor):
        q = np.round(np.asarray(a, dtype=np.float64) / quantum).astype("<i8")
        h.update(q.tobytes())
    return h.hexdigest()


def _reason(e: BaseException) -> str:
    return str(e) if isinstance(e, MotionInputError) else f"{type(e).__name__}: {e}"


def _stage_clip(raw: RawClip, source: str, path: Path, item: int, clip: int) -> StagedSample:
    m = raw.motion
    if not m.skeleton.same_topology(soma77()):
        raise MotionInputError(f"{raw.clip_id}: importer gave skeleton {m.skeleton.name!r}, expected SOMA77")
    motion, canon = standardize(m, CORPUS_FPS)
    umr = encode_umr(motion)
    records = umr.records.numpy().astype(np.float32)
    anchor = umr.anchor.numpy().astype(np.float32)
    joints = motion.joints().to(torch.float32).numpy()
    if not (np.isfinite(records).all() and np.isfinite(anchor).all() and np.isfinite(joints).all()):
        raise MotionInputError(f"{raw.clip_id}: encoding gave NaN or infinite values")
    blobs = [npy_bytes(records), npy_bytes(anchor), npy_bytes(joints)]
    path.write_bytes(b"".join(blobs))
    provenance = dict(raw.provenance)
    provenance["canonical"] = canon.to_dict()
    # annotations stay parallel to captions, so that merging duplicates can carry them along
    annotations = list(raw.annotations)[: len(raw.captions)]
    annotations += [{} for _ in range(len(raw.captions) - len(annotations))]
    return StagedSample(
        item=item,
        clip=clip,
        id=f"{source}/{raw.clip_id}",
        source=source,
        group=f"{source}/{raw.group}",
        captions=list(raw.captions),
        annotations=annotations,
        actions=list(raw.actions),
        provenance=provenance,
        frames=motion.num_frames,
        content_hash=content_hash(records, anchor),
        stage_file=path.name,
        sizes=(len(blobs[0]), len(blobs[1]), len(blobs[2])),
        window=raw.window,
        labels=dict(raw.labels),
    )


def process_item(index: int, item: WorkItem, stage_dir: str | Path) -> ItemResult:
    """Import one work item: load, standardise, encode, stage. Failures become skipped entries."""
    stage_dir = Path(stage_dir)
    try:
        loaded: LoadResult = call_loader(item)
    except Exception as e:  # any defect of one input file must not stop the build
        return ItemResult(index, [], [{"source": item.source, "file": item.name, "reason": _reason(e)}], {})
    skipped = [{"source": item.source, **s} for s in loaded.skipped]
    samples: list[StagedSample] = []
    seconds = dict(loaded.seconds)
    for k, raw in enumerate(loaded.clips):
        try:
            with timed(seconds, "umr"):
                samples.append(
                    _stage_clip(raw, item.source, stage_dir / f"{index:08d}-{k:04d}.bin", index, k)
                )
        except Exception as e:
            skipped.append({"source": item.source, "file": raw.clip_id, "reason": _reason(e)})
    return ItemResult(index, samples, skipped, loaded.inputs, seconds)


def process_packed(args: tuple[int, WorkItem, str]) -> ItemResult:
    return process_item(*args)


def init_worker() -> None:
    # one thread per process: K workers x all cores each would oversubscribe the CPU, and the
    # in-process path uses one thread too, so that results do not depend on the worker count
    torch.set_num_threads(1)


def read_staged(stage_dir: Path, s: StagedSample) -> dict[str, bytes]:
    data = (stage_dir / s.stage_file).read_bytes()
    a, b, _ = s.sizes
    return {"records.npy": data[:a], "anchor.npy": data[a : a + b], "joints.npy": data[a + b :]}
