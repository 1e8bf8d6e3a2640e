"""``corpus build``: sources -> standardised UMR clips -> de-duplicated, split, sharded corpus.

Pipeline:

1. Parse the sources into work items (one per input file / synthetic clip),
   in a fixed order: sources as given, files sorted by relative path.
2. Import (optionally in ``workers`` spawn processes, results consumed in
   item order): each item's loader yields SOMA77 clips; each clip is
   standardised (50 fps, canonical), encoded to UMR records ``[N-1, 499]`` +
   anchor ``[465]``, its joint positions ``[N, 77, 3]`` are computed by FK,
   and the arrays are staged on disk. A failing input or clip goes to
   ``skipped.json`` and the build continues.
3. De-duplicate by content hash (SHA-256 of records and anchor quantised to
   1e-3): the first occurrence is kept and the captions of later copies that
   it lacks are merged into it, so no text-motion pair is lost and no motion
   appears twice. Several captions of one motion are one sample with several
   captions; the pair count is the number of captions.
4. Split by group (recording), per source, 80:5:15: a window that a split
   list names (``NAME#LABEL,split``) is its own group (:func:`carve_windows`,
   before step 3); groups with an official split keep it; the rest are
   ordered by ``sha256(seed, source, group)`` (a seeded permutation that
   does not depend on library versions) and cut at 80 % and 85 %; a source
   of at least three groups gives every split at least one
   (:func:`split_counts`; the manifest's ``split_notes`` says so).
5. Write each split's samples, in a seeded order, into size-capped tar shards;
   compute normalisation statistics from the train records; write
   ``stats.json``, ``skipped.json`` and, last, ``manifest.json``.

Determinism: the same inputs, seed and options give byte-identical shards
for any ``workers`` (items are imported with one torch thread each and
consumed in item order; tar members carry fixed metadata), on the same
platform and library versions: floating-point results of the importers may
differ across CPU instruction sets or torch builds.

Everything is written into a hidden staging folder beside ``out`` that is
renamed onto ``out`` only when complete, so an interrupted build leaves no
partial shard and no manifest (and an ``--overwrite`` build that fails
leaves the old corpus in place).
"""

from __future__ import annotations

import hashlib
import io
import json
import multiprocessing as mp
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

import semoco_motion
from semoco_motion.atomic import atomic_write_text
from semoco_motion.canonical import CORPUS_FPS, standardize
from semoco_motion.corpus.shards import ShardInfo, ShardWriter, json_bytes, npy_bytes
from semoco_motion.corpus.sources import LoadResult, RawClip, Source, WorkItem, call_loader, parse_source
from semoco_motion.errors import MotionInputError
from semoco_motion.skeleton import soma77
from semoco_motion.stats import RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr

FORMAT = "semoco-corpus/1"
SAMPLE_FORMAT = "semoco-corpus-sample/1"
DEFAULT_SEED = 20260717
SPLITS = ("train", "val", "test")
DEFAULT_RATIOS = (0.80, 0.05, 0.15)
#: Quantum of the content hash: records and anchor are rounded to this before hashing.
HASH_QUANTUM = 1e-3
MANIFEST = "manifest.json"
STATS = "stats.json"
SKIPPED = "skipped.json"
_STAGE = ".stage"
_MEMBERS = ("records.npy", "anchor.npy", "joints.npy")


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

    @property
    def seconds(self) -> float:
        return self.frames / CORPUS_FPS

    @property
    def key(self) -> str:
        return sample_key(self.id)


@dataclass
class ItemResult:
    index: int
    samples: list[StagedSample]
    skipped: list[dict]
    inputs: dict[str, str]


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
    for k, raw in enumerate(loaded.clips):
        try:
            samples.append(_stage_clip(raw, item.source, stage_dir / f"{index:08d}-{k:04d}.bin", index, k))
        except Exception as e:
            skipped.append({"source": item.source, "file": raw.clip_id, "reason": _reason(e)})
    return ItemResult(index, samples, skipped, loaded.inputs)


def _process_packed(args: tuple[int, WorkItem, str]) -> ItemResult:
    return process_item(*args)


def _init_worker() -> None:
    # one thread per process: K workers x all cores each would oversubscribe the CPU, and the
    # in-process path uses one thread too, so that results do not depend on the worker count
    torch.set_num_threads(1)


def _read_staged(stage_dir: Path, s: StagedSample) -> dict[str, bytes]:
    data = (stage_dir / s.stage_file).read_bytes()
    a, b, _ = s.sizes
    return {"records.npy": data[:a], "anchor.npy": data[a : a + b], "joints.npy": data[a + b :]}


def _order(seed: int, *parts: str) -> str:
    return hashlib.sha256(":".join([str(seed), *parts]).encode()).hexdigest()


def split_counts(n: int, ratios: tuple[float, float, float] = DEFAULT_RATIOS) -> tuple[list[int], bool]:
    """Groups per split (train, val, test) for ``n`` seeded groups, and whether a split was topped up.

    The cuts are ``round(0.80 n)`` and ``round(0.85 n)``; with ``n >= 3``, a
    split with a positive ratio that the rounding left empty gets one group
    from the largest split (e.g. 11 groups: 9 / 0 / 2 -> 8 / 1 / 2), so a
    small corpus still has validation data to choose a checkpoint on and
    test data to report.
    """
    total = sum(ratios)
    train_end, val_end = ratios[0] / total, (ratios[0] + ratios[1]) / total
    a, b = int(np.floor(train_end * n + 0.5)), int(np.floor(val_end * n + 0.5))
    counts = [a, b - a, n - b]
    topped = False
    if n >= 3:
        for i in (1, 2, 0):
            if ratios[i] > 0 and counts[i] == 0:
                donor = max(range(3), key=lambda j: (counts[j], -j))
                counts[donor] -= 1
                counts[i] += 1
                topped = True
    return counts, topped


def assign_splits(
    groups: dict[str, list[str]],
    overrides: dict[str, dict[str, str]],
    seed: int,
    ratios: tuple[float, float, float] = DEFAULT_RATIOS,
    notes: list[str] | None = None,
) -> dict[str, str]:
    """``{group: split}`` for the groups of every source.

    Args:
        groups: ``{source label: [group ids]}``.
        overrides: ``{source label: {group id: split}}`` (official splits).
        seed: split seed.
        ratios: train, val, test fractions (normalised to sum 1).
        notes: when given, a line is appended for every source whose split was topped up.

    Per source, groups without an override are ordered by
    ``sha256(seed:source:group)`` and cut by :func:`split_counts`: the first
    ``round(0.80 n)`` go to train, the next up to ``round(0.85 n)`` to val,
    the rest to test, with every split given at least one group when the
    source has at least three.
    """
    total = sum(ratios)
    if total <= 0 or any(r < 0 for r in ratios):
        raise MotionInputError(f"split ratios {ratios} must be non-negative with a positive sum")
    out: dict[str, str] = {}
    for source, gs in groups.items():
        fixed = overrides.get(source, {})
        free = sorted(g for g in set(gs) if g not in fixed)
        free.sort(key=lambda g: _order(seed, "split", source, g))
        n = len(free)
        (a, n_val, _), topped = split_counts(n, ratios)
        b = a + n_val
        if topped and notes is not None:
            notes.append(
                f"{source}: {n} groups; every split given at least one group "
                f"(train {a}, val {n_val}, test {n - b} groups)"
            )
        for i, g in enumerate(free):
            out[g] = "train" if i < a else "val" if i < b else "test"
        for g in set(gs):
            if g in fixed:
                out[g] = fixed[g]
    return out


def carve_windows(srcs: Sequence[Source], results: Sequence[ItemResult]) -> dict[str, dict[str, str]]:
    """Give every window a split list names its own group; ``{source: {group: split}}`` of those groups.

    A sample of recording ``GROUP`` cut as window ``LABEL``
    (:class:`~semoco_motion.corpus.sources.WindowSplit`) moves to the group
    ``<source>/GROUP#LABEL``; the recording's other windows keep its group.
    The windows are known only once the workers have cut the recordings, so
    the check runs here, in the main process, before de-duplication.

    Raises:
        MotionInputError: a named window that the recording does not have, that
            was skipped, or whose recording gave no clips (one line naming the
            split list, the entry, and the windows the recording has).
    """
    out: dict[str, dict[str, str]] = {}
    for src in srcs:
        if not src.window_splits:
            continue
        prefix = f"{src.label}/"
        wanted = {(w.group, w.window): w for w in src.window_splits}
        windows_of: dict[str, list[str]] = {w.group: [] for w in src.window_splits}
        for s in (s for r in results for s in r.samples if s.source == src.label):
            group = s.group.removeprefix(prefix)
            if group in windows_of:
                windows_of[group].append(s.window)
            w = wanted.get((group, s.window))
            if w is not None:
                s.group = f"{prefix}{w.group}#{w.window}"
        skipped = {s["file"]: s["reason"] for r in results for s in r.skipped if s.get("source") == src.label}
        for w in src.window_splits:
            have = windows_of[w.group]
            if w.window in have:
                continue
            where = f"{w.split_file}: entry {w.entry!r}"
            clip = f"{w.file}#{w.window}"
            if clip in skipped:
                raise MotionInputError(
                    f"{where}: window {w.window!r} of {w.file} was skipped: {skipped[clip]}"
                )
            if not have:
                why = f": {skipped[w.file]}" if w.file in skipped else ""
                raise MotionInputError(f"{where}: recording {w.file} gave no clips{why}")
            raise MotionInputError(
                f"{where}: recording {w.file} has no window {w.window!r}; its windows are {', '.join(have)}"
            )
        out[src.label] = {f"{prefix}{w.group}#{w.window}": w.split for w in src.window_splits}
    return out


def _summary(samples: list[StagedSample]) -> dict:
    motions = len(samples)
    seconds = sum(s.seconds for s in samples)
    pairs = sum(len(s.captions) for s in samples)
    return {
        "pairs": pairs,
        "motions": motions,
        "uncaptioned_motions": sum(1 for s in samples if not s.captions),
        "groups": len({s.group for s in samples}),
        "frames": sum(s.frames for s in samples),
        "hours": round(seconds / 3600, 6),
        "pair_hours": round(sum(s.seconds * len(s.captions) for s in samples) / 3600, 6),
        "mean_clip_seconds": round(seconds / motions, 4) if motions else 0.0,
    }


def _digest(entries: dict[str, str]) -> str:
    return hashlib.sha256("".join(f"{k}\t{v}\n" for k, v in sorted(entries.items())).encode()).hexdigest()


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise MotionInputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise MotionInputError(f"{out}: a corpus (or other files) already exists there; pass --overwrite")
        if not (out / MANIFEST).is_file():
            raise MotionInputError(
                f"{out}: not empty and has no {MANIFEST}; refusing to delete a folder that is not a corpus"
            )


def _swap_into_place(building: Path, out: Path) -> None:
    if out.is_dir():
        if not any(out.iterdir()):
            out.rmdir()
        else:
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / "corpus")
            os.replace(building, out)
            shutil.rmtree(old, ignore_errors=True)
            return
    os.replace(building, out)


def resolve_sources(
    sources: Sequence[str | Source],
    *,
    seed: int,
    texts: str | Path | None,
    window_s: float | None,
    overlap_s: float,
) -> list[Source]:
    """Parse spec strings (Source objects pass through); labels made unique with ``-2``, ``-3``, ..."""
    parsed = [
        s
        if isinstance(s, Source)
        else parse_source(s, seed=seed, texts=texts, window_s=window_s, overlap_s=overlap_s)
        for s in sources
    ]
    seen: dict[str, int] = {}
    for src in parsed:
        n = seen.get(src.label, 0) + 1
        seen[src.label] = n
        if n > 1:
            new = f"{src.label}-{n}"
            src.work = [WorkItem(new, w.loader, w.args, w.name) for w in src.work]
            src.label = new
    return parsed


def build_corpus(
    sources: Sequence[str | Source],
    out: str | Path,
    *,
    seed: int = DEFAULT_SEED,
    workers: int = 1,
    overwrite: bool = False,
    shard_mb: float = 64.0,
    texts: str | Path | None = None,
    split_ratios: tuple[float, float, float] = DEFAULT_RATIOS,
    window_s: float | None = None,
    overlap_s: float = 0.0,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Build a corpus in ``out`` and return its manifest (see :mod:`semoco_motion.corpus`).

    Args:
        sources: ``--source`` spec strings (:func:`~semoco_motion.corpus.sources.parse_source`)
            or :class:`~semoco_motion.corpus.sources.Source` objects.
        out: corpus folder; must not exist or be empty unless ``overwrite``
            (which replaces only a folder holding a ``manifest.json``).
        seed: split and ordering seed (also the default seed of synthetic sources).
        workers: import processes (``spawn``); the output does not depend on it.
        overwrite: replace an existing corpus.
        shard_mb: shard size cap in MiB (a single larger sample gets its own shard).
        texts: HumanML3D-style caption folder for ``amass`` sources without ``texts=``.
        split_ratios: train, val, test fractions of each source's groups.
        window_s, overlap_s: fixed-window cutting (seconds) for recordings
            without captions or timeline; ``None`` keeps them whole.
        progress: tqdm progress bars on stderr.
        log: where to print one-line notes (default: stderr when ``progress``).

    Raises:
        MotionInputError: bad specs, an existing ``out``, no usable sample, an empty train split.
    """
    out = Path(out)
    say = log or ((lambda msg: print(msg, file=sys.stderr)) if progress else (lambda msg: None))
    _check_out(out, overwrite)
    if workers < 1:
        raise MotionInputError(f"workers must be >= 1, got {workers}")
    if not shard_mb > 0:
        raise MotionInputError(f"shard size must be positive, got {shard_mb} MiB")
    srcs = resolve_sources(sources, seed=seed, texts=texts, window_s=window_s, overlap_s=overlap_s)
    items = [w for s in srcs for w in s.work]
    out.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".building", dir=out.parent))
    try:
        stage = building / _STAGE
        stage.mkdir()
        results: list[ItemResult] = []
        bar = progress_bar(len(items), "corpus import", "item", progress)
        jobs = [(i, it, str(stage)) for i, it in enumerate(items)]
        if workers == 1 or len(items) <= 1:
            # the same single torch thread as a pool worker: intra-op parallel reductions may
            # round differently with another thread count (and on small clips threads only contend)
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                for job in jobs:
                    results.append(_process_packed(job))
                    bar.update(1)
            finally:
                torch.set_num_threads(threads)
        else:
            with mp.get_context("spawn").Pool(min(workers, len(items)), initializer=_init_worker) as pool:
                # imap keeps item order, so the output is identical to workers=1
                for res in pool.imap(_process_packed, jobs, chunksize=1):
                    results.append(res)
                    bar.update(1)
        bar.close()
        manifest = _finish(
            building, stage, srcs, results, seed, shard_mb, split_ratios, window_s, overlap_s, progress, say
        )
        shutil.rmtree(stage)
        _swap_into_place(building, out)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        raise
    return manifest


def _finish(
    building: Path,
    stage: Path,
    srcs: list[Source],
    results: list[ItemResult],
    seed: int,
    shard_mb: float,
    ratios: tuple[float, float, float],
    window_s: float | None,
    overlap_s: float,
    progress: bool,
    say: Callable[[str], None],
) -> dict:
    skipped = [s for r in results for s in r.skipped]
    carved = carve_windows(srcs, results)
    # --- de-duplication, in item order so that the first submission wins
    kept: list[StagedSample] = []
    by_hash: dict[str, StagedSample] = {}
    duplicates: list[dict] = []
    for s in (s for r in results for s in r.samples):
        first = by_hash.get(s.content_hash)
        if first is None:
            by_hash[s.content_hash] = s
            kept.append(s)
            continue
        duplicates.append({"id": s.id, "duplicate_of": first.id})
        first.duplicates.append(s.id)
        for cap, ann in zip(s.captions, s.annotations, strict=True):
            if cap not in first.captions:
                first.captions.append(cap)
                first.annotations.append({**ann, "merged_from": s.id})
        first.actions += [a for a in s.actions if a not in first.actions]
    if not kept:
        reasons = "; ".join(f"{s['file']}: {s['reason']}" for s in skipped[:3])
        raise MotionInputError(f"no usable samples from the sources ({len(skipped)} skipped: {reasons} ...)")
    # --- splits by group
    groups: dict[str, list[str]] = {s.label: [] for s in srcs}
    for s in kept:
        groups.setdefault(s.source, []).append(s.group)
    overrides = {
        src.label: {f"{src.label}/{g}": sp for g, sp in src.split_overrides.items()}
        | carved.get(src.label, {})
        for src in srcs
    }
    split_notes: list[str] = []
    split_of = assign_splits(groups, overrides, seed, ratios, split_notes)
    by_split: dict[str, list[StagedSample]] = {sp: [] for sp in SPLITS}
    for s in kept:
        by_split[split_of[s.group]].append(s)
    if not by_split["train"]:
        raise MotionInputError("the train split is empty: normalisation statistics need train samples")
    # --- shards
    max_bytes = int(shard_mb * 1024 * 1024)
    stats = RunningStats(SOMA77_LAYOUT.dim)
    shards: dict[str, list[ShardInfo]] = {}
    bar = progress_bar(len(kept), "corpus shards", "clip", progress)
    for split in SPLITS:
        ordered = sorted(by_split[split], key=lambda s: _order(seed, "order", split, s.key))
        with ShardWriter(building / split, max_bytes, root=building) as writer:
            for s in ordered:
                members = _read_staged(stage, s)
                if split == "train":
                    stats.update(np.load(io.BytesIO(members["records.npy"]), allow_pickle=False))
                members["json"] = json_bytes(_sample_meta(s, split))
                writer.write(s.key, members)
                bar.update(1)
        shards[split] = writer.shards
    bar.close()
    norm = stats.finalize(binary_channels=SOMA77_LAYOUT.contacts)
    norm.save(building / STATS)
    atomic_write_text(building / SKIPPED, _pretty(skipped))
    # --- manifest
    inputs_by_source: dict[str, dict[str, str]] = {s.label: dict(s.inputs) for s in srcs}
    labels = [w.source for src in srcs for w in src.work]
    for r in results:
        inputs_by_source[labels[r.index]].update(r.inputs)
    manifest = {
        "format": FORMAT,
        "sample_format": SAMPLE_FORMAT,
        "producer": {"package": "semoco-motion", "version": semoco_motion.__version__},
        "seed": seed,
        "split_ratios": dict(zip(SPLITS, [r / sum(ratios) for r in ratios], strict=True)),
        "split_notes": split_notes,
        "representation": {
            "skeleton": "soma77",
            "fps": CORPUS_FPS,
            "record_dim": SOMA77_LAYOUT.dim,
            "anchor_dim": SOMA77_LAYOUT.anchor_dim,
            "num_joints": SOMA77_LAYOUT.num_joints,
            "contact_channels": [SOMA77_LAYOUT.contacts.start, SOMA77_LAYOUT.contacts.stop],
            "members": {
                "records.npy": "float32 [N-1, 499]",
                "anchor.npy": "float32 [465]",
                "joints.npy": "float32 [N, 77, 3] metres",
                "json": SAMPLE_FORMAT,
            },
        },
        "options": {"shard_mb": shard_mb, "window_s": window_s, "overlap_s": overlap_s},
        "sources": [
            {
                "label": src.label,
                "kind": src.kind,
                "spec": src.spec,
                "items": len(src.work),
                "official_split_groups": len(src.split_overrides),
                "official_split_windows": len(src.window_splits),
                "inputs": len(inputs_by_source[src.label]),
                "input_sha256": _digest(inputs_by_source[src.label]),
                "content_sha256": _digest({s.key: s.content_hash for s in kept if s.source == src.label}),
            }
            for src in srcs
        ],
        "totals": _summary(kept),
        "per_source": {src.label: _summary([s for s in kept if s.source == src.label]) for src in srcs},
        "per_split": {sp: {**_summary(by_split[sp]), "shards": len(shards[sp])} for sp in SPLITS},
        "per_source_split": {
            src.label: {sp: _summary([s for s in by_split[sp] if s.source == src.label]) for sp in SPLITS}
            for src in srcs
        },
        "shards": {sp: [info.to_dict() for info in shards[sp]] for sp in SPLITS},
        "stats": {"file": STATS, "split": "train", "records": int(norm.count)},
        "skipped": {"file": SKIPPED, "count": len(skipped)},
        "dedup": {
            "method": f"sha256 of records and anchor rounded to {HASH_QUANTUM:g}",
            "removed": len(duplicates),
            "duplicates": duplicates,
        },
    }
    atomic_write_text(building / MANIFEST, _pretty(manifest))
    if skipped:
        say(f"corpus: skipped {len(skipped)} input(s); reasons in {SKIPPED}")
    return manifest


def _sample_meta(s: StagedSample, split: str) -> dict:
    meta = {
        "format": SAMPLE_FORMAT,
        "key": s.key,
        "id": s.id,
        "source": s.source,
        "group": s.group,
        "split": split,
        "captions": s.captions,
        "annotations": s.annotations,
        "actions": s.actions,
        "provenance": s.provenance,
        "fps": CORPUS_FPS,
        "frames": s.frames,
        "records": s.frames - 1,
        "seconds": round(s.seconds, 6),
        "skeleton": "soma77",
        "content_hash": s.content_hash,
    }
    if s.duplicates:
        meta["duplicates"] = s.duplicates
    return meta


def progress_bar(total: int | None, desc: str, unit: str, enabled: bool):
    """A bar on a terminal, a periodic log line elsewhere, or silence (``semoco_motion.train.progress``)."""
    from semoco_motion.train.progress import progress  # imports Lightning: only when a build runs

    return progress(total, desc, unit, enabled=enabled)


def _pretty(obj: object) -> str:
    return json.dumps(obj, indent=1, sort_keys=False, ensure_ascii=False) + "\n"


__all__ = [
    "DEFAULT_SEED",
    "FORMAT",
    "SAMPLE_FORMAT",
    "SPLITS",
    "assign_splits",
    "build_corpus",
    "carve_windows",
    "content_hash",
    "process_item",
    "sample_key",
    "split_counts",
]
