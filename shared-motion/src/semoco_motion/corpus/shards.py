"""Deterministic WebDataset shards: plain POSIX tar files written with :mod:`tarfile`.

Every member gets the same fixed metadata (mtime 0, uid/gid 0, empty user
and group names, mode 0644, USTAR format), members of a sample are written in
sorted extension order and samples in the order given, so the same samples
give byte-identical shards on any machine.

Why the writer is the project's own while the reader is WebDataset's
(:mod:`semoco_motion.corpus.stream`): a shard's sha256 in the manifest
identifies the corpus (a codec records the manifest's hash), so equal samples
must give equal bytes. webdataset's ``TarWriter`` is deterministic only with a
fixed ``mtime`` and still writes the writing user's and group's names, so two
machines would write two different corpora. Reading has no such constraint;
any WebDataset reader reads these shards.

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
from semoco_motion.errors import MotionInputError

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


class DamagedShardError(MotionInputError):
    """A shard that cannot be read to its end, or one of its members that does not decode.

    The message names the shard and the member; ``shard`` and ``member`` hold them.
    """

    def __init__(self, message: str, shard: str | Path | None = None, member: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.shard = None if shard is None else str(shard)
        self.member = member

    def __str__(self) -> str:
        # webdataset's stages append the stream and URL to an exception's args as it passes them
        return self.message


class DamageLog:
    """What a reader skipped because it was damaged (the skip-damaged option); ``None`` in its place = stop.

    :meth:`record` keeps ``{"shard", "member", "problem"}`` for the report.
    """

    def __init__(self) -> None:
        self.items: list[dict[str, str | None]] = []

    def record(self, error: DamagedShardError) -> None:
        self.items.append({"shard": error.shard, "member": error.member, "problem": str(error)})

    def __len__(self) -> int:
        return len(self.items)

    def to_dict(self) -> dict:
        return {"count": len(self.items), "items": list(self.items)}


def handle_damage(error: DamagedShardError, damaged: DamageLog | None) -> None:
    """Re-raise ``error`` (no log: the reader stops) or record it (the reader skips the damaged part)."""
    if damaged is None:
        raise error
    damaged.record(error)


__all__ = [
    "SHARD_PATTERN",
    "DamageLog",
    "DamagedShardError",
    "ShardInfo",
    "ShardWriter",
    "handle_damage",
    "json_bytes",
    "member_size",
    "npy_bytes",
]
