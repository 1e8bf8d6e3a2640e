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


def read_shard(path: str | Path) -> list[tuple[str, dict[str, bytes]]]:
    """All samples of a local shard as ``(key, {extension: bytes})``, in file order."""
    return list(iter_shard(path))


class DamagedShardError(MotionInputError):
    """A shard that cannot be read to its end, or one of its members that does not decode.

    The message names the shard and the member; ``shard`` and ``member`` hold them.
    """

    def __init__(self, message: str, shard: str | Path | None = None, member: str | None = None) -> None:
        super().__init__(message)
        self.shard = None if shard is None else str(shard)
        self.member = member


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


def _has_end_marker(path: str | Path, offset: int) -> bool:
    """Whether a zero block (the end-of-archive marker) follows the last member, at ``offset``.

    ``tarfile`` ends iteration silently at the end of the file, so a shard cut
    exactly between two members would otherwise read as a complete, shorter one.
    """
    with open(path, "rb") as f:
        f.seek(offset)
        block = f.read(BLOCK)
    return len(block) == BLOCK and block.count(0) == BLOCK


def iter_shard(path: str | Path):
    """Iterate ``(key, {extension: bytes})`` over a local shard (members grouped by key, WebDataset style).

    A sample is yielded only once all its members are read, so a damaged shard
    never gives a partial sample.

    Raises:
        DamagedShardError: the shard is missing, not a tar, truncated (including a cut
            between members: the end-of-archive marker is missing) or has a bad header;
            the message names the shard and the member where reading stopped.
    """
    key: str | None = None
    sample: dict[str, bytes] = {}
    member: str | None = None
    last_good: str | None = None
    try:
        with tarfile.open(path, "r:") as tar:
            for info in tar:
                member = info.name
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
                last_good = info.name
            end = tar.offset
    except FileNotFoundError:
        raise DamagedShardError(f"{path}: shard not found", path) from None
    except (tarfile.TarError, EOFError, OSError) as e:
        where = (
            f"member {member}"
            if member and member != last_good
            else (f"after member {last_good}" if last_good else "at the first member")
        )
        raise DamagedShardError(f"{path}: {where}: damaged or truncated tar ({e})", path, member) from None
    if last_good is not None and not _has_end_marker(path, end):
        raise DamagedShardError(
            f"{path}: truncated after member {last_good} (no end-of-archive marker)", path, last_good
        )
    if key is not None:
        yield key, sample


__all__ = [
    "SHARD_PATTERN",
    "DamageLog",
    "DamagedShardError",
    "ShardInfo",
    "ShardWriter",
    "handle_damage",
    "iter_shard",
    "json_bytes",
    "member_size",
    "npy_bytes",
    "read_shard",
]
