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
   list names (``NAME#LABEL,split``) is its own group (:func:`~semoco_motion.corpus.splits.carve_windows`,
   before step 3); groups with an official split keep it; the rest are
   ordered by ``sha256(seed, source, group)`` (a seeded permutation that
   does not depend on library versions) and cut at 80 % and 85 %; a source
   of at least three groups gives every split at least one
   (:func:`~semoco_motion.corpus.splits.split_counts`; the manifest's ``split_notes`` says so).
5. Write each split's samples, in a seeded order, into size-capped tar shards;
   compute normalisation statistics from the train records; write
   ``stats.json``, ``skipped.json``, ``timings.json`` (seconds per build phase, below) and, last,
   ``manifest.json``.

``timings.json`` (``semoco-corpus-timings/1``) gives the build's wall seconds and, per phase of
:data:`~semoco_motion.corpus.sources.BUILD_PHASES`, the seconds spent: ``synthesize``, ``import``
(reading the input files), ``retarget`` and ``umr`` summed over the items (so over the workers:
with two workers they add up to about twice the import loop's wall time); ``sources`` (step 1,
with the labels' checks and an archive's unpacking) and ``shards`` (steps 3-5) on the wall clock.
It is apart from the manifest, which depends on the inputs only.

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
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

import semoco_motion
from semoco_motion.atomic import atomic_write_text
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.corpus.shards import ShardInfo, ShardWriter, json_bytes
from semoco_motion.corpus.sources import BUILD_PHASES, Source, WorkItem, parse_source
from semoco_motion.corpus.splits import DEFAULT_RATIOS, SPLITS, assign_splits, carve_windows, order_key
from semoco_motion.corpus.staging import (
    HASH_QUANTUM,
    ItemResult,
    StagedSample,
    init_worker,
    process_packed,
    read_staged,
)
from semoco_motion.errors import MotionInputError
from semoco_motion.stats import RunningStats
from semoco_motion.umr import SOMA77_LAYOUT

FORMAT = "semoco-corpus/1"
SAMPLE_FORMAT = "semoco-corpus-sample/1"
DEFAULT_SEED = 20260717
MANIFEST = "manifest.json"
STATS = "stats.json"
SKIPPED = "skipped.json"
TIMINGS = "timings.json"
TIMINGS_FORMAT = "semoco-corpus-timings/1"
_STAGE = ".stage"
_MEMBERS = ("records.npy", "anchor.npy", "joints.npy")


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
            raise MotionInputError(
                f"{out}: a corpus (or other files) already exists there; replace it with the overwrite option"
            )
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
    run_dir: str | Path | None = None,
    show_progress: bool = False,
) -> list[Source]:
    """Parse spec strings (Source objects pass through); labels made unique with ``-2``, ``-3``, ...

    ``run_dir`` and ``show_progress`` go to :func:`~semoco_motion.corpus.sources.parse_source`
    (where a ``bandai`` archive is unpacked).
    """
    parsed = [
        s
        if isinstance(s, Source)
        else parse_source(
            s,
            seed=seed,
            texts=texts,
            window_s=window_s,
            overlap_s=overlap_s,
            run_dir=run_dir,
            show_progress=show_progress,
        )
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
            (which replaces only a folder holding a ``manifest.json``). A ``bandai``
            archive without ``unpack=`` is unpacked (once) into ``bandai-namco-2/`` beside it.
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
    started = time.perf_counter()
    say = log or ((lambda msg: print(msg, file=sys.stderr)) if progress else (lambda msg: None))
    _check_out(out, overwrite)
    if workers < 1:
        raise MotionInputError(f"workers must be >= 1, got {workers}")
    if not shard_mb > 0:
        raise MotionInputError(f"shard size must be positive, got {shard_mb} MiB")
    srcs = resolve_sources(
        sources,
        seed=seed,
        texts=texts,
        window_s=window_s,
        overlap_s=overlap_s,
        run_dir=out.resolve().parent,
        show_progress=progress,
    )
    items = [w for s in srcs for w in s.work]
    resolved_s = time.perf_counter() - started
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
                    results.append(process_packed(job))
                    bar.update(1)
            finally:
                torch.set_num_threads(threads)
        else:
            with mp.get_context("spawn").Pool(min(workers, len(items)), initializer=init_worker) as pool:
                # imap keeps item order, so the output is identical to workers=1
                for res in pool.imap(process_packed, jobs, chunksize=1):
                    results.append(res)
                    bar.update(1)
        bar.close()
        import_s = time.perf_counter() - started - resolved_s
        manifest = _finish(building, stage, srcs, results, seed, shard_mb, split_ratios, window_s, overlap_s,
                           progress, say)  # fmt: skip
        shards_s = time.perf_counter() - started - resolved_s - import_s
        timings = build_timings(
            results, workers, resolved_s, import_s, shards_s, time.perf_counter() - started
        )
        atomic_write_text(building / TIMINGS, _pretty(timings))
        say("corpus: " + timings_line(timings))
        shutil.rmtree(stage)
        _swap_into_place(building, out)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        raise
    return manifest


def build_timings(
    results: list[ItemResult],
    workers: int,
    sources_s: float,
    import_s: float,
    shards_s: float,
    total_s: float,
) -> dict:
    """``timings.json``: the wall seconds of the build and of its steps, and the seconds per phase."""
    phases = dict.fromkeys(BUILD_PHASES, 0.0)
    for r in results:
        for phase, sec in r.seconds.items():
            phases[phase] += sec
    phases["sources"], phases["shards"] = sources_s, shards_s
    total = sum(phases.values()) or 1.0
    return {
        "format": TIMINGS_FORMAT,
        "workers": workers,
        "items": len(results),
        "wall_s": round(total_s, 3),
        "steps_wall_s": {
            "sources": round(sources_s, 3),
            "import_loop": round(import_s, 3),
            "shards": round(shards_s, 3),
        },
        "phase_s": {k: round(v, 3) for k, v in phases.items()},
        "phase_share": {k: round(v / total, 4) for k, v in phases.items()},
    }


def timings_line(timings: dict) -> str:
    """One line: the build's wall time and each phase's seconds and share."""
    parts = [
        f"{k} {v:.0f} s ({timings['phase_share'][k]:.0%})" for k, v in timings["phase_s"].items() if v > 0
    ]
    return (f"built in {timings['wall_s']:.0f} s with {timings['workers']} worker(s); "
            f"seconds per phase (over the workers): " + ", ".join(parts))  # fmt: skip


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
        ordered = sorted(by_split[split], key=lambda s: order_key(seed, "order", split, s.key))
        with ShardWriter(building / split, max_bytes, root=building) as writer:
            for s in ordered:
                members = read_staged(stage, s)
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
                **({"details": src.details} if src.details else {}),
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
    if s.labels:
        # class labels of a labelled source, and their join: clips of one label show the same
        # thing done the same way (evaluation galleries keep labels distinct)
        meta["labels"] = s.labels
        meta["label"] = "/".join(s.labels.values())
    if s.duplicates:
        meta["duplicates"] = s.duplicates
    return meta


def progress_bar(total: int | None, desc: str, unit: str, enabled: bool):
    """A bar on a terminal, a periodic log line elsewhere, or silence (``semoco_motion.train.progress``)."""
    from semoco_motion.train.progress import progress  # imports Lightning: only when a build runs

    return progress(total, desc, unit, enabled=enabled)


def _pretty(obj: object) -> str:
    return json.dumps(obj, indent=1, sort_keys=False, ensure_ascii=False) + "\n"


__all__ = ["DEFAULT_SEED", "FORMAT", "SAMPLE_FORMAT", "build_corpus", "progress_bar", "resolve_sources"]
