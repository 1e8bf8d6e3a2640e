"""Corpus sources: what ``--source`` specs mean and how each input file becomes clips.

Spec grammar (``kind:ARG[:option...]``; options are ``key=value``):

==================================== ==========================================================
``synthetic:N[:seed=S][:variety=V]`` N clips of :func:`semoco_motion.synth.synthesize_clip`
                                     (seed defaults to the corpus seed; ``variety`` = amount of
                                     posture style, default 1, 0 for the version-1 clips);
                                     group = ``clip.group``
``bvh:DIR[:MAP][:scale=F]``          every ``*.bvh`` under DIR, retargeted to SOMA77 with the
                                     named or JSON joint map MAP (when absent: a SOMA77 file as
                                     it is, any other with the first built-in map whose
                                     joints the file has); ``scale`` = metres per
                                     file unit (informative: retargeting rescales to the SOMA77
                                     template's leg length anyway);
                                     group = the file (one recording)
``amass:DIR[:texts=T]``              every AMASS ``*.npz`` under DIR (SMPL-H / SMPL-X) through
                                     SMPL-22 to SOMA77; captions from HumanML3D-style files in
                                     T (or the build's ``--texts``); ``shape.npz`` files are
                                     not motions and are passed over; group = the file
``bandai:PATH[:share=F][:seed=S]``   Bandai-Namco-Research-Motiondataset-2
``[:unpack=DIR]``                    (:mod:`semoco_motion.corpus.bandai`): PATH is its
                                     ``dataset-2.tar.xz``, a folder holding it, the unpacked
                                     folder or a ``git clone`` of its repository; an archive is
                                     unpacked once into DIR (default: ``bandai-namco-2/``
                                     beside the corpus output); each take is one clip with its
                                     ``labels`` (content, style) and three captions; its own
                                     stratified take split (seed S, default fixed), of whose
                                     training takes a share F (default 1) is built;
                                     group = the take; label ``bandai``
==================================== ==========================================================

Options for ``bvh`` and ``amass`` sources: ``name=LABEL`` (the source label in tables,
default ``kind:DIRNAME``), ``split=PATH`` (official split lists: a folder with
``train/val/test.txt`` or one ``name,split`` file; ``split=none`` turns off
the automatic ``splits/`` lookup beside caption folders), ``timeline=DIR``
(timeline files, see :mod:`semoco_motion.io.timeline`), ``window=S`` and
``overlap=S`` (fixed windows for recordings without captions or timeline).

A split entry names a recording (its relative path without suffix, its stem,
or an AMASS motion's caption file stem) and puts all its clips in one split;
an entry ``NAME#LABEL`` names one clip of it by the part of its clip id after
``#`` (:meth:`~semoco_motion.io.timeline.Segment.label`, e.g. ``0.00-8.00``,
``14.93-22.93``, or ``all``). That clip becomes its own group (the
recording's group with ``#LABEL`` appended) in the named split, so that a part of a real recording can be
validation motion while the rest stays in the recording's split. The clips
exist only once a worker has cut the recording, so a window entry is checked
after the import (:func:`semoco_motion.corpus.splits.carve_windows`): a window
the recording does not have stops the build with the windows it does have.
A window entry whose recording is not in the folder stops it at parse time.

How a recording is cut (first that applies): its HumanML3D caption file's
time ranges (AMASS), its timeline file, fixed windows, else the whole file.

Every source turns into a list of :class:`WorkItem` (one per input file or
synthetic clip). A work item names its loader by ``"module:function"`` (the built-in kinds'
loaders are :mod:`semoco_motion.corpus.loaders`) and
carries plain arguments, so it pickles under the ``spawn`` start method and
any importable function can be a loader (tests and plugins use
:meth:`Source.from_loader`).
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semoco_motion.errors import MotionInputError
from semoco_motion.exports import file_sha256
from semoco_motion.io.humanml3d import find_split_dir, read_split_lists
from semoco_motion.io.timeline import fixed_windows
from semoco_motion.motion import Motion

SOURCE_KINDS = ("synthetic", "bvh", "amass", "bandai")
#: The options a ``bandai`` spec takes (its split is its own, its takes are whole).
BANDAI_OPTIONS = ("share", "seed", "unpack", "name")


@dataclass
class RawClip:
    """A clip as an importer produced it, before standardisation.

    Attributes:
        motion: SOMA77 motion at any frame rate, any placement.
        clip_id: unique within its source, readable (``<file>#<range>``).
        group: recording id within its source (all clips of one recording share it).
        captions: zero or more captions.
        actions: zero or more action labels.
        annotations: one dict per caption saying where it came from (kind, file, line).
        provenance: importer, file, frame range, source frame rate, joint map, ...
        window: label of the recording's range the clip was cut from (the part of
            ``clip_id`` after ``#``; a split file names a window by it), ``""`` if none.
        labels: the clip's class labels by name (``{"content": "walk", "style": "elderly"}``),
            for a labelled dataset; empty for the others.
    """

    motion: Motion
    clip_id: str
    group: str
    captions: list[str] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    annotations: list[dict] = field(default_factory=list)
    provenance: dict = field(default_factory=dict)
    window: str = ""
    labels: dict[str, str] = field(default_factory=dict)


@dataclass
class LoadResult:
    """What a loader returns for one work item.

    Attributes:
        clips: the clips it produced.
        skipped: ``{"file": ..., "reason": ...}`` for every part it had to drop.
        inputs: ``{relative path: sha256}`` of the files it read.
        seconds: time spent per build phase (:data:`BUILD_PHASES`: ``synthesize``, ``import``,
            ``retarget``), filled with :func:`timed`; the build sums them over items.
    """

    clips: list[RawClip] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    inputs: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


#: The phases of a corpus build whose seconds it reports in ``timings.json``
#: (:mod:`semoco_motion.corpus.build` says what each covers).
BUILD_PHASES: tuple[str, ...] = ("sources", "synthesize", "import", "retarget", "umr", "shards")


@contextmanager
def timed(seconds: dict[str, float], phase: str) -> Iterator[None]:
    """Add the wall time of the ``with`` body to ``seconds[phase]``."""
    start = time.perf_counter()
    try:
        yield
    finally:
        seconds[phase] = seconds.get(phase, 0.0) + time.perf_counter() - start


@dataclass(frozen=True)
class WorkItem:
    """One unit of import work: ``loader(*args) -> LoadResult``; ``name`` identifies it in skipped.json."""

    source: str
    loader: str
    args: tuple
    name: str


@dataclass(frozen=True)
class WindowSplit:
    """A split entry ``NAME#LABEL,split``: one window of a recording, in its own group and split.

    Attributes:
        group: the recording's group (relative path without suffix).
        window: the window's label (:meth:`~semoco_motion.io.timeline.Segment.label`).
        split: ``train``, ``val`` or ``test``.
        entry: the entry as the split list writes it.
        file: the recording's relative path (its work item's name).
        split_file: the split file or folder, for messages.
    """

    group: str
    window: str
    split: str
    entry: str
    file: str
    split_file: str


@dataclass
class Source:
    """A parsed source.

    Attributes:
        kind: ``synthetic``, ``bvh``, ``amass``, ``bandai`` or ``custom``.
        label: name in tables and sample metadata (unique within a build).
        spec: the spec string it was parsed from.
        work: the work items, in a deterministic order.
        split_overrides: ``{group: split}`` for groups with an official split.
        inputs: ``{path: sha256}`` of side files read while parsing (maps, split lists).
        window_splits: windows that a split list moves into their own group and split.
        details: a summary of the source for the manifest (a ``bandai`` source: takes per split,
            share, split seed, credit); empty for the others.
    """

    kind: str
    label: str
    spec: str
    work: list[WorkItem]
    split_overrides: dict[str, str] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)
    window_splits: list[WindowSplit] = field(default_factory=list)
    details: dict = field(default_factory=dict)

    @classmethod
    def from_loader(
        cls, label: str, loader: str, args: list[tuple], split_overrides: dict[str, str] | None = None
    ) -> Source:
        """A custom source: ``loader`` (``"module:function"``) is called once per argument tuple."""
        work = [WorkItem(label, loader, tuple(a), f"{label}[{i}]") for i, a in enumerate(args)]
        return cls("custom", label, f"custom:{label}", work, dict(split_overrides or {}))


def display_path(path: Path, *bases: Path | None) -> str:
    """``path`` relative to the first base that holds it, prefixed with that base's name.

    Metadata and input hashes name files this way, so that a corpus built from
    the same data in another place is byte-identical.
    """
    for base in bases:
        if base is None:
            continue
        try:
            rel = path.resolve().relative_to(base.resolve())
        except ValueError:
            continue
        return f"{base.resolve().name}/{rel.as_posix()}"
    return path.name


def jsonable(value: Any) -> Any:
    """``value`` with numpy / torch scalars and arrays, tuples and paths turned into JSON types."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return value.as_posix()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "detach") and hasattr(value, "tolist"):
        return value.detach().cpu().tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if hasattr(value, "to_dict"):
        return jsonable(value.to_dict())
    if hasattr(value, "__dataclass_fields__"):
        return {k: jsonable(getattr(value, k)) for k in value.__dataclass_fields__}
    return str(value)


def call_loader(item: WorkItem) -> LoadResult:
    module, _, name = item.loader.partition(":")
    fn = getattr(importlib.import_module(module), name)
    result = fn(*item.args)
    if not isinstance(result, LoadResult):
        raise TypeError(f"loader {item.loader} returned {type(result).__name__}, expected LoadResult")
    return result


# --- spec parsing ---------------------------------------------------------------------


def _parse_options(parts: list[str], spec: str) -> tuple[list[str], dict[str, str]]:
    positional, options = [], {}
    for p in parts:
        if "=" in p:
            k, _, v = p.partition("=")
            options[k.strip().lower()] = v.strip()
        elif p:
            positional.append(p)
    return positional, options


def _float_option(options: dict[str, str], key: str, spec: str, default: float | None) -> float | None:
    if key not in options:
        return default
    try:
        return float(options[key])
    except ValueError:
        raise MotionInputError(f"source {spec!r}: {key}={options[key]!r} is not a number") from None


def _files(root: Path, suffix: str, spec: str) -> list[Path]:
    if not root.is_dir():
        raise MotionInputError(f"source {spec!r}: {root} is not a folder")
    files = sorted(
        (
            p
            for p in root.rglob("*")
            if p.is_file() and p.suffix.lower() == suffix and not p.name.startswith(".")
        ),
        key=lambda p: p.relative_to(root).as_posix(),
    )
    return files


def _official_split(
    options: dict[str, str], texts: Path | None, spec: str
) -> tuple[dict[str, str], dict[str, str], str]:
    """``({name: split}, {split file: sha256}, where)`` from ``split=`` or a ``splits/`` folder beside the texts."""
    where: Path | None = None
    if "split" in options:
        if options["split"].lower() == "none":
            return {}, {}, ""
        where = Path(options["split"])
    elif texts is not None:
        where = find_split_dir(texts)
    if where is None:
        return {}, {}, ""
    try:
        assignment = read_split_lists(where)
    except MotionInputError as e:
        raise MotionInputError(f"source {spec!r}: {e}") from None
    files = [where / f"{s}.txt" for s in ("train", "val", "test")] if where.is_dir() else [where]
    # named from the parent of the split folder (``HumanML3D/splits/train.txt``) or of the split file
    # (``scripts/split.csv``), not from the folders above it: the input hash must not depend on where a
    # checkout lies
    return (
        assignment,
        {f"split:{display_path(f, where.parent)}": file_sha256(f) for f in files if f.is_file()},
        str(where),
    )


def _match_split(assignment: dict[str, str], names: list[str]) -> str | None:
    for n in names:
        if n in assignment:
            return assignment[n]
    return None


def _split_entries(
    assignment: dict[str, str], recordings: list[tuple[str, str, list[str]]], where: str, root: Path
) -> tuple[dict[str, str], list[WindowSplit]]:
    """``({group: split}, window splits)`` of ``recordings`` (``[(file, group, names)]``) by the split list.

    A name matches as in :func:`_match_split` (the first of ``names`` listed
    wins); an entry ``NAME#LABEL`` that is no recording's name names the window
    ``LABEL`` of the recording called ``NAME``.

    Raises:
        MotionInputError: a window entry whose recording is not among ``recordings``,
            or one window put in two splits under two of its recording's names.
    """
    overrides: dict[str, str] = {}
    for _, group, names in recordings:
        split = _match_split(assignment, names)
        if split:
            overrides[group] = split
    all_names = {n for _, _, names in recordings for n in names}
    by_name: dict[str, list[tuple[str, str, str]]] = {}
    for entry, split in assignment.items():
        name, sep, label = entry.rpartition("#")
        if sep and entry not in all_names:
            by_name.setdefault(name, []).append((label, split, entry))
    windows: list[WindowSplit] = []
    used: set[str] = set()
    for rel, group, names in recordings:
        chosen: dict[str, WindowSplit] = {}
        for name in names:
            for label, split, entry in by_name.get(name, []):
                used.add(entry)
                old = chosen.setdefault(label, WindowSplit(group, label, split, entry, rel, where))
                if old.split != split:
                    raise MotionInputError(
                        f"{where}: window {label!r} of {rel} is listed as {old.entry!r} in {old.split!r} "
                        f"and as {entry!r} in {split!r}"
                    )
        windows += chosen.values()
    unused = [e for entries in by_name.values() for _, _, e in entries if e not in used]
    if unused:
        name = unused[0].rpartition("#")[0]
        raise MotionInputError(
            f"{where}: entry {unused[0]!r} names a window of {name!r}, but no recording of that name is in {root}"
        )
    return overrides, windows


def caption_file_for(motion_file: Path, root: Path, texts: Path) -> Path | None:
    """HumanML3D-style caption file of ``motion_file``: ``texts/<relative path>.txt``, else ``texts/<stem>.txt``."""
    rel = motion_file.relative_to(root).with_suffix(".txt")
    for c in (texts / rel, texts / rel.name):
        if c.is_file():
            return c
    return None


def parse_source(
    spec: str,
    *,
    seed: int,
    texts: str | Path | None = None,
    window_s: float | None = None,
    overlap_s: float = 0.0,
    run_dir: str | Path | None = None,
    show_progress: bool = False,
) -> Source:
    """Parse one ``--source`` spec (grammar in the module docstring).

    Args:
        spec: the spec string.
        seed: the corpus seed (default seed of ``synthetic`` sources).
        texts: the build's ``--texts`` folder, used by ``amass`` sources without ``texts=``.
        window_s, overlap_s: default fixed-window cutting for recordings without captions or timeline.
        run_dir: the run's folder (the build passes the corpus output's parent): a ``bandai``
            archive without ``unpack=`` is unpacked into ``run_dir/bandai-namco-2/``.
        show_progress: progress of an archive's unpacking on stderr.

    Raises:
        MotionInputError: unknown kind, bad numbers, missing folders, bad split lists, a
            ``bandai`` dataset that is not there or whose annotations disagree with its names.
    """
    kind, _, rest = spec.partition(":")
    kind = kind.strip().lower()
    if kind not in SOURCE_KINDS:
        raise MotionInputError(f"source {spec!r}: unknown kind {kind!r}; use one of {SOURCE_KINDS}")
    positional, options = _parse_options(rest.split(":"), spec)
    if not positional:
        raise MotionInputError(f"source {spec!r}: missing argument after {kind}:")
    if kind == "synthetic":
        try:
            n = int(positional[0])
            syn_seed = int(options.get("seed", seed))
        except ValueError:
            raise MotionInputError(f"source {spec!r}: expected synthetic:N[:seed=S] with integers") from None
        if n < 0:
            raise MotionInputError(f"source {spec!r}: N must be >= 0")
        try:
            from semoco_motion.synth import DEFAULT_VARIETY
            from semoco_motion.synth import GENERATOR_ID as generator
        except ImportError:
            generator, DEFAULT_VARIETY = "unavailable", 1.0
        variety = _float_option(options, "variety", spec, DEFAULT_VARIETY)
        if not (math.isfinite(variety) and variety >= 0.0):
            raise MotionInputError(f"source {spec!r}: variety must be a number >= 0")
        label = options.get("name", "synthetic")
        work = [
            WorkItem(
                label,
                "semoco_motion.corpus.loaders:load_synthetic",
                (syn_seed, i, variety),
                f"synthetic[{i}]",
            )
            for i in range(n)
        ]
        # synthetic inputs are the generator version and its arguments: they decide every clip
        inputs = {
            "synthetic:generator": str(generator),
            "synthetic:seed": str(syn_seed),
            "synthetic:n": str(n),
            "synthetic:variety": str(variety),
        }
        return Source(kind, label, spec, work, {}, inputs)
    if kind == "bandai":
        return _bandai_source(spec, positional, options, run_dir, show_progress)

    root = Path(positional[0])
    label = options.get("name", f"{kind}:{root.resolve().name or kind}")
    window = _float_option(options, "window", spec, window_s)
    overlap = _float_option(options, "overlap", spec, overlap_s) or 0.0
    if window is not None:
        fixed_windows(2 * window, window, overlap)  # validates window / overlap early
    timeline_dir = options.get("timeline")
    inputs: dict[str, str] = {}
    if kind == "bvh":
        joint_map = options.get("map", positional[1] if len(positional) > 1 else None)
        scale = _float_option(options, "scale", spec, 1.0)
        if joint_map is not None and (joint_map.endswith(".json") or Path(joint_map).is_file()):
            if not Path(joint_map).is_file():
                raise MotionInputError(f"source {spec!r}: joint map file {joint_map} not found")
            inputs[f"map:{Path(joint_map).name}"] = file_sha256(Path(joint_map))
        files = _files(root, ".bvh", spec)
        assignment, split_inputs, where = _official_split(options, None, spec)
        inputs.update(split_inputs)
        work, recordings = [], []
        for f in files:
            rel = f.relative_to(root).as_posix()
            group = Path(rel).with_suffix("").as_posix()
            recordings.append((rel, group, [group, f.stem]))
            work.append(
                WorkItem(
                    label,
                    "semoco_motion.corpus.loaders:load_bvh",
                    (str(root), rel, joint_map, scale, timeline_dir, window, overlap),
                    rel,
                )
            )
        overrides, windows = _split_entries(assignment, recordings, where, root)
        return Source(kind, label, spec, work, overrides, inputs, windows)

    # amass
    texts_opt = options.get("texts")
    texts_dir = Path(texts_opt) if texts_opt else (Path(texts) if texts is not None else None)
    if texts_dir is not None and not texts_dir.is_dir():
        raise MotionInputError(f"source {spec!r}: caption folder {texts_dir} not found")
    # AMASS keeps each subject's body shape in a motion-less shape.npz: not an input
    files = [f for f in _files(root, ".npz", spec) if f.name != "shape.npz"]
    assignment, split_inputs, where = _official_split(options, texts_dir, spec)
    inputs.update(split_inputs)
    work, recordings = [], []
    for f in files:
        rel = f.relative_to(root).as_posix()
        group = Path(rel).with_suffix("").as_posix()
        caption_file = caption_file_for(f, root, texts_dir) if texts_dir is not None else None
        names = [group, f.stem] + ([caption_file.stem] if caption_file is not None else [])
        recordings.append((rel, group, names))
        work.append(
            WorkItem(
                label,
                "semoco_motion.corpus.loaders:load_amass",
                (
                    str(root),
                    rel,
                    str(texts_dir) if texts_dir is not None else None,
                    str(caption_file) if caption_file is not None else None,
                    timeline_dir,
                    window,
                    overlap,
                ),
                rel,
            )
        )
    overrides, windows = _split_entries(assignment, recordings, where, root)
    return Source(kind, label, spec, work, overrides, inputs, windows)


def _bandai_source(
    spec: str,
    positional: list[str],
    options: dict[str, str],
    run_dir: str | Path | None,
    show_progress: bool,
) -> Source:
    """A ``bandai`` spec: every kept take one work item, its split the source's official split."""
    from semoco_motion.corpus.bandai import SPLIT_SEED, UNPACK_FOLDER, plan_bandai
    from semoco_motion.io.bandai import take_captions

    unknown = sorted(set(options) - set(BANDAI_OPTIONS))
    if unknown or len(positional) > 1:
        what = f"option {unknown[0]!r}" if unknown else f"argument {positional[1]!r}"
        raise MotionInputError(
            f"source {spec!r}: a bandai source takes no {what}; its options are {', '.join(BANDAI_OPTIONS)}"
        )
    share = _float_option(options, "share", spec, 1.0)
    try:
        split_seed = int(options.get("seed", SPLIT_SEED))
    except ValueError:
        raise MotionInputError(f"source {spec!r}: seed={options['seed']!r} is not an integer") from None
    if not (math.isfinite(share) and 0.0 < share <= 1.0):
        raise MotionInputError(f"source {spec!r}: share must be in (0, 1], got {options['share']}")
    unpack = options.get("unpack")
    unpack_dir = Path(unpack) if unpack else (Path(run_dir) / UNPACK_FOLDER if run_dir is not None else None)
    try:
        plan = plan_bandai(
            Path(positional[0]),
            share=share,
            seed=split_seed,
            unpack_dir=unpack_dir,
            show_progress=show_progress,
        )
    except MotionInputError as e:
        raise MotionInputError(f"source {spec!r}: {e}") from None
    label = options.get("name", "bandai")
    work = [
        WorkItem(
            label,
            "semoco_motion.corpus.loaders:load_bandai",
            (str(plan.folder), take.name, take.content, take.style, tuple(take_captions(take, split_seed))),
            f"data/{take.name}.bvh",
        )
        for take, _ in plan.takes
    ]
    overrides = {take.name: split for take, split in plan.takes}
    inputs = {f"bandai:{k}": v for k, v in plan.inputs.items()}
    return Source("bandai", label, spec, work, overrides, inputs, [], plan.details)


__all__ = [
    "BUILD_PHASES",
    "SOURCE_KINDS",
    "LoadResult",
    "RawClip",
    "Source",
    "WindowSplit",
    "WorkItem",
    "call_loader",
    "caption_file_for",
    "display_path",
    "jsonable",
    "parse_source",
    "timed",
]
