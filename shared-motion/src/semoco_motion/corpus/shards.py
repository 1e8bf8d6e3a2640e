"""Deterministic WebDataset shards: plain POSIX tar files written with :mod:`tarfile`.

Every member gets the same fixed metadata (mtime 0, uid/gid 0, empty user
and group names, mode 0644, USTAR format), members of a sample are written in
sorted extension order and samples in the order given, so the same samples
give byte-identical shards on any machine. (webdataset's ``TarWriter`` is
deterministic only when ``mtime`` is fixed and still writes its own user and
group names; writing the tar here keeps the format fully in this package.)

Each shard is written to a temporary name in its folder and renamed when it
is complete, so a crash never leaves a partial ``shard-*.tar``.
"""

from __future__ import annotations

import hashlib
import io
import json
import tarfile
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import numpy as np

from semoco_motion.atomic import atomic_path

BLOCK = tarfile.BLOCKSIZE  # 512
RECORD = tarfile.RECORDSIZE  # 10240: tarfile pads the archive to a multiple of this
SHARD_PATTERN = "shard-{index:06d}.tar"


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as the bytes of a ``.npy`` file (format 1.0, little-endian, C order)."""
    buf = io.BytesIO()
    a = np.ascontiguousarray(array)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def json_bytes(obj: dict) -> bytes:
    """Canonical JSON (sorted keys, no spaces) so that equal metadata gives equal bytes."""
    return json.dumps(obj, sort_keys=True, ensure_ascii=False, separators=(",", ":")).encode("utf-8")


def member_size(data_len: int) -> int:
    """Bytes one member takes in a tar: a 512-byte header plus data padded to 512."""
    return BLOCK + (data_len + BLOCK - 1) // BLOCK * BLOCK


def _tarinfo(name: str, size: int) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size = size
    info.mtime = 0
    info.mode = 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    info.type = tarfile.REGTYPE
    return info


@dataclass
class ShardInfo:
    """One finished shard: path relative to the corpus root, sample count, size and sha256."""

    path: str
    samples: int
    bytes: int
    sha256: str
    keys: list[str] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        return {"path": self.path, "samples": self.samples, "bytes": self.bytes, "sha256": self.sha256}


class ShardWriter:
    """Write samples into size-capped shards ``<folder>/shard-000000.tar``, ``...-000001.tar``, ...

    A sample is ``(key, {extension: bytes})``; a new shard starts when the
    next sample would push the current one past ``max_bytes`` (a single larger
    sample gets a shard of its own).

    Use as a context manager: on normal exit the last shard is closed and
    renamed into place; on an exception the open shard's temporary file is
    deleted and no partial shard remains.
    """

    def __init__(self, folder: str | Path, max_bytes: int, root: str | Path | None = None) -> None:
        self.folder = Path(folder)
        self.root = Path(root) if root is not None else self.folder.parent
        self.max_bytes = int(max_bytes)
        self.shards: list[ShardInfo] = []
        self._index = 0
        self._tar: tarfile.TarFile | None = None
        self._ctx = None
        self._tmp: Path | None = None
        self._size = 0
        self._keys: list[str] = []

    def __enter__(self) -> ShardWriter:
        self.folder.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self._finish()
        else:
            self._abort(exc_type, exc, tb)

    def _open(self) -> None:
        final = self.folder / SHARD_PATTERN.format(index=self._index)
        self._ctx = atomic_path(final, suffix=".tmp")
        self._tmp = self._ctx.__enter__()
        self._tar = tarfile.open(self._tmp, "w", format=tarfile.USTAR_FORMAT)
        self._size = 0
        self._keys = []

    def _finish(self) -> None:
        if self._tar is None:
            return
        self._tar.close()
        assert self._tmp is not None and self._ctx is not None
        data = self._tmp.read_bytes()
        final = self.folder / SHARD_PATTERN.format(index=self._index)
        self._ctx.__exit__(None, None, None)  # renames onto the final name
        self.shards.append(
            ShardInfo(
                final.relative_to(self.root).as_posix(),
                len(self._keys),
                len(data),
                hashlib.sha256(data).hexdigest(),
                self._keys,
            )
        )
        self._tar = self._ctx = self._tmp = None
        self._index += 1

    def _abort(self, exc_type, exc, tb) -> None:
        if self._tar is not None:
            try:
                self._tar.close()
            finally:
                assert self._ctx is not None
                # atomic_path's finally-clause deletes the temporary file without renaming it
                try:
                    self._ctx.__exit__(exc_type, exc, tb)
                except BaseException:
                    pass
        self._tar = self._ctx = self._tmp = None

    def write(self, key: str, members: dict[str, bytes]) -> None:
        """Add one sample; members are written as ``<key>.<extension>`` in sorted extension order."""
        if "." in key or "/" in key:
            raise ValueError(f"sample key {key!r} must not contain '.' or '/'")
        size = sum(member_size(len(v)) for v in members.values())
        if self._tar is not None and self._keys and self._size + size > self.max_bytes:
            self._finish()
        if self._tar is None:
            self._open()
        assert self._tar is not None
        for ext in sorted(members):
            data = members[ext]
            self._tar.addfile(_tarinfo(f"{key}.{ext}", len(data)), io.BytesIO(data))
        self._size += size
        self._keys.append(key)


def read_shard(path: str | Path) -> list[tuple[str, dict[str, bytes]]]:
    """All samples of a local shard as ``(key, {extension: bytes})``, in file order."""
    return list(iter_shard(path))


def iter_shard(path: str | Path):
    """Iterate ``(key, {extension: bytes})`` over a local shard (members grouped by key, WebDataset style)."""
    key: str | None = None
    sample: dict[str, bytes] = {}
    with tarfile.open(path, "r") as tar:
        for info in tar:
            if not info.isreg():
                continue
            base = info.name.rsplit("/", 1)[-1]
            k, _, ext = base.partition(".")
            prefix = info.name[: len(info.name) - len(base)]
            k = prefix + k
            if k != key:
                if key is not None:
                    yield key, sample
                key, sample = k, {}
            f = tar.extractfile(info)
            assert f is not None
            sample[ext] = f.read()
    if key is not None:
        yield key, sample


__all__ = [
    "SHARD_PATTERN",
    "ShardInfo",
    "ShardWriter",
    "iter_shard",
    "json_bytes",
    "member_size",
    "npy_bytes",
    "read_shard",
]
