"""The ``bandai`` corpus source: where the dataset is, unpacking its archive once, and its split.

``bandai:PATH`` takes the dataset (:mod:`semoco_motion.io.bandai`) as it is shipped or cloned:
PATH is the ``dataset-2.tar.xz`` archive, a folder holding it, the unpacked
``Bandai-Namco-Research-Motiondataset-2/`` folder (or a folder holding that), or the root of a
``git clone`` of the public repository (whose ``dataset/`` holds the folder). An unpacked folder
is preferred to an archive beside it.

An archive is unpacked once (:func:`unpack_archive`) into the run's folder, never beside the data
or into the source tree: by default ``<corpus output's parent>/bandai-namco-2/``, or the spec's
``unpack=DIR``. Every member must lie inside the dataset folder and be a plain file or folder
(no links, no absolute or ``..`` names); the archive is unpacked into a staging folder that is
renamed into place when complete, with the archive's sha256 in ``archive.json`` beside the
folder; the next build that finds the same sha256 there reuses the folder.

Split (:func:`split_takes`): by take, stratified by (content, style) cell, seeded (default seed
:data:`SPLIT_SEED`, not the build's ``--seed``, so that test stays the same takes whatever a run
chooses): in every cell, in a seeded order, the first ``max(3, round(0.09 n))`` takes go to test,
the next ``max(2, round(0.04 n))`` to val, the rest to train (2,473 / 151 / 278 takes of 2,902).
A training share ``share=F`` keeps the first ``max(1, round(F m))`` of a cell's ``m`` training
takes in that order and leaves the others out of the build; val and test do not depend on it, and
a smaller share's training takes are a subset of a larger share's.
"""

from __future__ import annotations

import lzma
import os
import shutil
import tarfile
import tempfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.errors import MotionInputError
from semoco_motion.exports import file_sha256
from semoco_motion.io.bandai import (
    ARCHIVE_NAME,
    CLONE_SUBFOLDER,
    CONTENTS,
    CREDIT,
    DATASET_FOLDER,
    REPOSITORY,
    STYLES,
    Take,
    check_label_files,
    is_dataset_folder,
    parse_take,
    read_annotation,
)

#: Default seed of the take split and the captions: fixed, so that every build has the same test takes.
SPLIT_SEED = 20260717
#: Test and val per (content, style) cell: at least this many takes, or this share of the cell.
TEST_MIN, TEST_SHARE = 3, 0.09
VAL_MIN, VAL_SHARE = 2, 0.04
#: The folder an archive is unpacked into, beside the corpus output, when the spec names none.
UNPACK_FOLDER = "bandai-namco-2"
#: Beside the unpacked folder: which archive (by sha256) it came from.
UNPACK_RECORD = "archive.json"
UNUSED = "unused"

__all__ = [
    "SPLIT_SEED",
    "UNPACK_FOLDER",
    "BandaiPlan",
    "locate_dataset",
    "plan_bandai",
    "read_takes",
    "split_takes",
    "unpack_archive",
]


def _how_to_get() -> str:
    return f"get it with `git clone {REPOSITORY}` (its {CLONE_SUBFOLDER}/) or as {ARCHIVE_NAME}"


def locate_dataset(path: Path) -> tuple[str, Path]:
    """``("folder", dataset folder)`` or ``("archive", archive file)`` for a ``bandai:PATH``.

    Raises:
        MotionInputError: PATH is none of the accepted layouts (the message says which).
    """
    if path.is_file():
        if not path.name.endswith((".tar.xz", ".txz")):
            raise MotionInputError(f"{path}: not a .tar.xz archive of {DATASET_FOLDER}")
        return "archive", path
    if not path.is_dir():
        raise MotionInputError(f"{path}: not found; {_how_to_get()}")
    for candidate in (path, path / DATASET_FOLDER, path / CLONE_SUBFOLDER):
        if is_dataset_folder(candidate):
            return "folder", candidate
    if (path / ARCHIVE_NAME).is_file():
        return "archive", path / ARCHIVE_NAME
    raise MotionInputError(
        f"{path}: holds neither {DATASET_FOLDER}/ (cfg/ and data/), {CLONE_SUBFOLDER}/ nor {ARCHIVE_NAME}; "
        + _how_to_get()
    )


def _member_problem(member: tarfile.TarInfo) -> str | None:
    name = PurePosixPath(member.name)
    if name.is_absolute() or ".." in name.parts:
        return "lies outside the dataset folder"
    if name.parts[:1] != (DATASET_FOLDER,):
        return f"is not inside {DATASET_FOLDER}/"
    if not (member.isfile() or member.isdir()):
        return "is not a plain file or folder"
    return None


def unpack_archive(archive: Path, dest: Path, show_progress: bool = False) -> Path:
    """The dataset folder of ``archive``, unpacked into ``dest`` unless it already is.

    ``dest/archive.json`` records the archive's sha256; a ``dest`` that records the same one is
    reused, one that records another is replaced, and a non-empty ``dest`` without the record is
    left alone (an error: this function did not write it).

    Raises:
        MotionInputError: an unreadable or damaged archive, a member outside the dataset folder
            or not a plain file or folder, no dataset folder in it, a foreign ``dest``.
    """
    digest = file_sha256(archive)
    record = dest / UNPACK_RECORD
    folder = dest / DATASET_FOLDER
    if record.is_file():
        seen = read_json(record)
        if isinstance(seen, dict) and seen.get("sha256") == digest and is_dataset_folder(folder):
            return folder
    elif dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise MotionInputError(
            f"{dest}: exists and holds no {UNPACK_RECORD}; refusing to unpack {archive.name} over files "
            "this build did not write (choose another folder with the unpack option)"
        )
    dest.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".unpacking", dir=dest.parent))
    try:
        _extract(archive, stage, show_progress)
        if not is_dataset_folder(stage / DATASET_FOLDER):
            raise MotionInputError(f"{archive}: holds no {DATASET_FOLDER}/ with cfg/ and data/")
        atomic_write_text(
            stage / UNPACK_RECORD,
            f'{{"archive": "{archive.name}", "sha256": "{digest}", "bytes": {archive.stat().st_size}}}\n',
        )
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old", dir=dest.parent))
            os.replace(dest, old / "previous")
            os.replace(stage, dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(stage, dest)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return folder


def _extract(archive: Path, stage: Path, show_progress: bool) -> None:
    from semoco_motion.train.progress import progress  # imports Lightning: only when unpacking

    bar = progress(None, f"unpack {archive.name}", "file", enabled=show_progress)
    try:
        with tarfile.open(archive, "r:xz") as tar:
            for member in tar:
                problem = _member_problem(member)
                if problem is not None:
                    raise MotionInputError(f"{archive}: member {member.name!r} {problem}")
                # the "data" filter refuses links, devices and names outside stage once more
                tar.extract(member, stage, filter="data")
                bar.update(1)
    except (tarfile.TarError, EOFError, lzma.LZMAError) as e:
        raise MotionInputError(f"{archive}: not a readable .tar.xz archive ({e})") from None
    finally:
        bar.close()


def split_takes(takes: list[Take], seed: int, train_share: float = 1.0) -> dict[str, str]:
    """``{take name: "train" | "val" | "test" | "unused"}``, stratified by (content, style) cell.

    The rule is in the module docstring; ``unused`` takes are training takes that the share leaves
    out of the build.

    Raises:
        MotionInputError: a share outside (0, 1], or a cell too small for its test, val and one
            training take.
    """
    if not 0.0 < train_share <= 1.0:
        raise MotionInputError(f"Bandai-Namco-2 training share {train_share} is not in (0, 1]")
    cells: dict[tuple[str, str], list[Take]] = {}
    for take in sorted(takes, key=lambda t: t.name):
        cells.setdefault((take.content, take.style), []).append(take)
    out: dict[str, str] = {}
    for (content, style), members in sorted(cells.items()):
        n = len(members)
        n_test, n_val = max(TEST_MIN, round(TEST_SHARE * n)), max(VAL_MIN, round(VAL_SHARE * n))
        if n < n_test + n_val + 1:
            raise MotionInputError(
                f"Bandai-Namco-2 cell {content}/{style} has {n} takes: too few for "
                f"{n_test} test, {n_val} val and one training take"
            )
        rng = np.random.default_rng([seed, CONTENTS.index(content), STYLES.index(style)])
        order = [members[i] for i in rng.permutation(n)]
        kept = max(1, round(train_share * (n - n_test - n_val)))
        for i, take in enumerate(order):
            if i < n_test:
                out[take.name] = "test"
            elif i < n_test + n_val:
                out[take.name] = "val"
            else:
                out[take.name] = "train" if i - n_test - n_val < kept else UNUSED
    return out


@dataclass
class BandaiPlan:
    """What a ``bandai`` spec resolves to.

    Attributes:
        folder: the dataset folder (unpacked or as given).
        takes: the takes the build imports, with their split, in name order (``unused`` ones left out).
        inputs: ``{name: sha256}`` of the label files and annotations (names relative to the folder).
        details: the manifest's summary of the source (takes per split, share, seed, credit).
    """

    folder: Path
    takes: list[tuple[Take, str]]
    inputs: dict[str, str] = field(default_factory=dict)
    details: dict = field(default_factory=dict)


def read_takes(folder: Path) -> tuple[list[Take], dict[str, str]]:
    """Every take of a dataset folder, its labels checked, and the sha256 of the files read.

    Raises:
        MotionInputError: label files that disagree with the known labels, a BVH without its JSON
            (or the reverse), a bad take name, an annotation that disagrees with its file name.
    """
    check_label_files(folder)
    inputs = {f"cfg/{n}": file_sha256(folder / "cfg" / n) for n in ("content_label.txt", "style_label.txt")}
    data = folder / "data"
    bvhs = {p.stem for p in data.glob("*.bvh")}
    jsons = {p.stem for p in data.glob("*.json")}
    orphans = sorted(jsons - bvhs)
    if orphans:
        raise MotionInputError(f"{data / orphans[0]}.json: an annotation without its take {orphans[0]}.bvh")
    if not bvhs:
        raise MotionInputError(f"{data}: no .bvh takes")
    takes = []
    for stem in sorted(bvhs):
        where = data / f"{stem}.json"
        annotation = read_annotation(where, str(where))
        takes.append(parse_take(stem, annotation, str(data / f"{stem}.bvh")))
        inputs[f"data/{stem}.json"] = file_sha256(where)
    return takes, inputs


def plan_bandai(
    path: Path,
    *,
    share: float = 1.0,
    seed: int = SPLIT_SEED,
    unpack_dir: Path | None = None,
    show_progress: bool = False,
) -> BandaiPlan:
    """Locate (and, for an archive, unpack) the dataset, read its takes and split them.

    Args:
        path: the spec's PATH (:func:`locate_dataset`).
        share: the training share (0, 1].
        seed: split and caption seed.
        unpack_dir: where an archive is unpacked; required when PATH is (or holds) an archive.

    Raises:
        MotionInputError: see :func:`locate_dataset`, :func:`unpack_archive`, :func:`read_takes`,
            :func:`split_takes`.
    """
    if not 0.0 < share <= 1.0:
        raise MotionInputError(f"share {share} is not in (0, 1]")
    kind, where = locate_dataset(path)
    if kind == "archive":
        if unpack_dir is None:
            raise MotionInputError(f"{where}: an archive needs a folder to unpack into (the unpack option)")
        folder = unpack_archive(where, unpack_dir, show_progress)
    else:
        folder = where
    takes, inputs = read_takes(folder)
    split = split_takes(takes, seed, share)
    counts = {s: sum(1 for v in split.values() if v == s) for s in ("train", "val", "test", UNUSED)}
    details = {
        "dataset": DATASET_FOLDER,
        "credit": CREDIT,
        "takes": len(takes),
        "share": share,
        "split_seed": seed,
        "takes_per_split": counts,
        "cells": len({(t.content, t.style) for t in takes}),
    }
    kept = [(t, split[t.name]) for t in takes if split[t.name] != UNUSED]
    return BandaiPlan(folder, kept, inputs, details)
