"""File I/O with guarantees: atomic writes (temporary name, then rename), JSON reads that name the file.

A crash or an exception mid-write leaves the previous file (or nothing) in
place, never a half-written one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    ``suffix`` keeps the extension (some writers, numpy and pillow among them,
    choose the format from it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=suffix if suffix is not None else path.suffix, dir=path.parent
    )
    os.close(fd)
    # mkstemp creates 0600 files; give the result the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def staged_dir(out_dir: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder beside ``out_dir``; on success move its files into ``out_dir``.

    ``out_dir`` is created then, and files of the same name are replaced one by
    one (``os.replace``); an exception leaves ``out_dir`` as it was. The staging
    folder (``.NAME.partial-PID``) is removed either way.
    """
    out = Path(out_dir)
    staging = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        yield staging
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(staging.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def read_json(path: str | Path, missing: str | None = None, fmt: str | None = None) -> Any:
    """Parse a JSON file; a missing file or bad JSON raises MotionInputError naming the file.

    ``missing`` replaces the default "file not found" message (e.g. to say how
    to make the file). ``fmt``: the file must be an object whose ``format`` is
    ``fmt`` (the version string of a project file), else MotionInputError.
    """
    from semoco_motion.errors import MotionInputError

    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MotionInputError(missing or f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise MotionInputError(f"{path}: invalid JSON at line {e.lineno}: {e.msg}") from None
    if fmt is not None and (not isinstance(data, dict) or data.get("format") != fmt):
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise MotionInputError(f"{path}: format {got!r}, expected {fmt!r}")
    return data
