"""Shards as WebDataset pipelines: open (any source), expand the tar, group members into samples,
check that each shard ended where its manifest says, and report damage through the handler hook.

:func:`tar_samples` is the one tar reader of the project (corpus samples, packet samples, the
prediction windows)::

    shard URLs (semoco_motion.corpus.shard_source.ShardURL: path, http(s) URL or pipe: command)
      -> webdataset.gopen (curl for URLs, the shell for pipe:), through a stream that keeps
         the last bytes it read
      -> the whole shard read into memory (one stream, so HTTP and pipes work), then tarfile in
         seekable mode over it (:meth:`DamageHandler.expand`; webdataset's stream-mode expander
         costs a Python call per 10 KiB record)
      -> members grouped by key into ``{"__key__", "__url__", "<ext>": bytes}``; a shard's last
         sample is given only after the shard is checked:
           * an end-of-archive marker (two zero blocks) ends the stream: tarfile's stream reader
             takes a shard cut between two members for a complete, shorter one, and a shard
             fetched over HTTP can be cut anywhere;
           * the shard gave as many samples as the manifest lists for it (``ShardURL.samples``).

Damage (a missing shard, a failed download or command, a cut, a bad header, a member that does not
decode) goes to the handler hook every WebDataset stage takes (``handler(exn) -> bool``):
:class:`DamageHandler` turns it into a :class:`~semoco_motion.corpus.shards.DamagedShardError` that
names the shard and the member, and raises it (the reader stops), or, with a
:class:`~semoco_motion.corpus.shards.DamageLog`, records it once and goes on: the rest of a damaged
shard is skipped (never a partial sample), a sample that does not decode is skipped alone.

Splitting between readers (:func:`reader_share`): ranks and DataLoader workers read disjoint shards
of a seeded per-epoch order (:func:`~semoco_motion.corpus.reader.split_shards`), and every rank
reads the same number of samples per epoch: the smallest share any rank's shards hold (from the
manifest's per-shard counts), the rest of the epoch is dropped. Chosen over resampled shards with a
fixed epoch length because it keeps one process's stream exactly what it was (every sample once
per epoch, in the same order), so runs and resumes stay reproducible, while under DDP no rank runs
out of data before the others and waits in a collective.
"""

from __future__ import annotations

import io
import tarfile
from collections.abc import Callable, Iterable, Iterator
from itertools import islice
from typing import Any

import webdataset as wds

from semoco_motion.corpus.shards import BLOCK, DamagedShardError, DamageLog

__all__ = ["DamageHandler", "limited", "map_samples", "reader_share", "split_shards", "tar_samples"]

#: What reading a tar stream raises when it is damaged (tarfile's errors, a cut, a failed command).
TAR_ERRORS = (tarfile.TarError, EOFError, OSError)


class _Checked:
    """A shard's byte stream that remembers its last bytes (for the end-of-archive check) and says
    which command failed in one line (webdataset's Pipe raises with its whole argument tuple)."""

    def __init__(self, stream: Any, url: str) -> None:
        self.stream, self.url = stream, url
        self.tail = b""

    def read(self, n: int = -1) -> bytes:
        try:
            data = self.stream.read(n)
            if not data and hasattr(self.stream, "wait_for_child"):
                self.stream.wait_for_child()  # at the end of a command's output: its exit status
        except OSError as e:
            raise OSError(_stream_problem(self.stream, e)) from None
        if len(data) >= 2 * BLOCK:
            self.tail = data[-2 * BLOCK :]
        elif data:
            self.tail = (self.tail + data)[-2 * BLOCK :]
        return data

    def drain(self) -> None:
        while self.read(1 << 20):
            pass

    def read_all(self) -> bytes:
        """The rest of the stream as one buffer (read in 1 MiB chunks, the tail kept as by :meth:`read`)."""
        chunks = []
        while chunk := self.read(1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)

    def ended(self) -> bool:
        """Whether the stream ended with the two zero blocks tar writers put at the end."""
        return len(self.tail) == 2 * BLOCK and self.tail.count(0) == 2 * BLOCK

    def close(self) -> None:
        try:
            self.stream.close()
        except OSError as e:
            raise OSError(_stream_problem(self.stream, e)) from None

    def __str__(self) -> str:
        return self.url


def _stream_problem(stream: Any, e: OSError) -> str:
    status = getattr(stream, "status", None)
    args = getattr(stream, "args", None)
    if status not in (None, 0) and args:
        cmd = args[0][0]
        prog = cmd[0] if isinstance(cmd, list | tuple) else str(cmd).split()[0]
        if prog == "curl":
            what = {22: "the server answered with an error (missing?)", 18: "the transfer ended early",
                    7: "could not connect", 28: "timed out"}.get(status, "the download failed")  # fmt: skip
            return f"{what} (curl exit {status})"
        return f"the command exited with status {status}"
    return str(e.args[-1] if e.args else e).splitlines()[0][:200]


class DamageHandler:
    """The WebDataset handler hook of one reader, and what it knows of the shard being read.

    Args:
        damaged: ``None`` stops at the first damage (raises); a log records and skips.
    """

    def __init__(self, damaged: DamageLog | None = None) -> None:
        self.damaged = damaged
        self.url: Any = None  # the shard being read (a ShardURL carries its listed sample count)
        self.stream: _Checked | None = None
        self.shard = 0  # ordinal of the shard being read (a shard may be listed twice)
        self.bad: set[int] = set()  # ordinals of damaged shards
        self.member: str | None = None  # the member being read
        self.last_good: str | None = None  # the last member read whole

    def __call__(self, exn: BaseException) -> bool:
        if isinstance(exn, DamagedShardError):
            err = exn
        elif isinstance(exn, TAR_ERRORS):
            if self.shard in self.bad and self.damaged is not None:
                return True  # the same shard again: it was recorded at its first damage
            err = self._tar_error(exn)
            self.bad.add(self.shard)
        else:
            raise exn
        if self.damaged is None:
            raise err
        if not getattr(err, "_recorded", False):
            err._recorded = True  # type: ignore[attr-defined]
            self.damaged.record(err)
        return True

    def _tar_error(self, exn: BaseException) -> DamagedShardError:
        url = self.url
        if isinstance(exn, FileNotFoundError) and self.member is None:
            return DamagedShardError(f"{url}: shard not found", url)
        member, last = self.member, self.last_good
        where = (
            f"member {member}"
            if member and member != last
            else (f"after member {last}" if last else "at the first member")
        )
        text = str(exn.args[0]) if exn.args else type(exn).__name__
        problem = text.split(" @ ", 1)[0].splitlines()[0][:200] or type(exn).__name__
        return DamagedShardError(f"{url}: {where}: damaged or truncated tar ({problem})", url, member or last)

    # -- stages

    def open(self, urls: Iterable[str]) -> Iterator[dict[str, Any]]:
        """``{"url", "stream"}`` per shard (webdataset's ``url_opener``, with a checked stream)."""
        try:
            for url in urls:
                self._close()
                self.shard += 1
                self.url, self.member, self.last_good = url, None, None
                try:
                    self.stream = _Checked(wds.gopen(str(url)), str(url))
                    # at most the writer's shard size (64 MB by default); expand says why
                    data = io.BytesIO(self.stream.read_all())
                except Exception as exn:
                    self(exn)
                    continue
                yield {"url": url, "stream": data}
        finally:
            self._close()

    def _close(self) -> None:
        if self.stream is not None:
            stream, self.stream = self.stream, None
            try:
                stream.close()
            except OSError:
                pass

    def expand(self, sources: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """``{"fname", "data", "__url__"}`` per regular member of each opened shard, then ``{}`` (the
        end-of-shard marker :meth:`group` waits for). The shard is in memory (:meth:`open`), so
        tarfile reads it in seekable mode, each member in one read; its stream mode (webdataset's
        ``tar_file_expander``) costs a Python call per 10 KiB record."""
        for source in sources:
            try:
                with tarfile.open(fileobj=source["stream"], mode="r:") as tar:
                    for info in tar:
                        if not info.isreg():
                            continue
                        name = self._name(info.name)
                        member = tar.extractfile(info)
                        assert member is not None  # a regular file
                        yield {"fname": name, "data": member.read(), "__url__": source["url"]}
                        tar.members = []  # tarfile keeps every header otherwise
            except Exception as exn:
                if self(exn):
                    yield {}  # the shard was recorded as damaged: group drops what it holds
                    continue
                raise
            yield {}

    def _name(self, fname: str) -> str:
        # called by expand before each member is read, so an error names it
        self.member = fname
        return fname

    def _end(self, url: Any, count: int) -> bool:
        """Check the shard that just ended; whether it is whole (the damage went to the handler)."""
        stream = self.stream
        try:
            if stream is not None:
                stream.drain()
                if not stream.ended():
                    where = f"after member {self.last_good}" if self.last_good else "before any member"
                    raise DamagedShardError(
                        f"{url}: truncated {where} (no end-of-archive marker)", url, self.last_good
                    )
                self.stream = None
                stream.close()
            expected = getattr(url, "samples", None)
            if expected is not None and count != expected:
                raise DamagedShardError(
                    f"{url}: {count} samples where the manifest lists {expected} (truncated or replaced)",
                    url,
                    self.last_good,
                )
        except (DamagedShardError, *TAR_ERRORS) as exn:
            self.bad.add(self.shard)
            self(exn)
            return False
        return True

    def group(self, files: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Members grouped into samples (webdataset's ``group_by_keys``: key = the name up to the first
        dot of its base name, extension = the rest); a shard's last sample waits for :meth:`_end`."""
        sample: dict[str, Any] | None = None
        shard, count = 0, 0
        for f in files:
            if shard != self.shard:  # a new shard (the last one stopped at damage: its sample is dropped)
                shard, count, sample = self.shard, 0, None
            if not f:  # tar_file_expander's end-of-shard marker
                if shard not in self.bad and self._end(self.url, count + (sample is not None)):
                    if sample is not None:
                        yield sample
                sample = None
                continue
            if shard in self.bad:
                continue
            name = f["fname"]
            base = name.rsplit("/", 1)[-1]
            key, _, ext = base.partition(".")
            key = name[: len(name) - len(base)] + key
            if sample is not None and key != sample["__key__"]:
                yield sample
                count += 1
                sample = None
            if sample is None:
                sample = {"__key__": key, "__url__": f["__url__"]}
            sample[ext] = f["data"]
            self.last_good = name


def tar_samples(
    urls: Iterable[str], damaged: DamageLog | None = None, handler: DamageHandler | None = None
) -> Iterator[dict[str, Any]]:
    """``{"__key__", "__url__", "<ext>": bytes}`` for every sample of ``urls`` in order (a WebDataset
    pipeline, see the module docstring); damage raises, or with ``damaged`` is recorded and skipped."""
    h = handler or DamageHandler(damaged)
    return iter(wds.DataPipeline(lambda: iter(urls), h.open, h.expand, h.group))


def map_samples(
    samples: Iterable[Any], fn: Callable[[Any], Any], handler: Callable[[BaseException], bool]
) -> Iterator[Any]:
    """``fn`` of every sample; what it raises goes to ``handler`` (True: skip the sample).

    webdataset's own ``map`` copies ``__key__`` into dict results, which the decoded samples
    do not carry, hence this stage."""
    for s in samples:
        try:
            out = fn(s)
        except Exception as exn:
            if handler(exn):
                continue
            raise
        yield out


def split_shards(shards: list[str], rank: int, world_size: int, worker: int, num_workers: int) -> list[str]:
    """The shards that worker ``worker`` of rank ``rank`` reads: every ``world_size * num_workers``-th one."""
    if not (0 <= rank < world_size and 0 <= worker < num_workers):
        raise ValueError(f"rank {rank} / {world_size}, worker {worker} / {num_workers} out of range")
    readers = world_size * num_workers
    me = rank * num_workers + worker
    return [s for i, s in enumerate(shards) if i % readers == me]


def reader_share(
    order: list[Any], rank: int, world: int, worker: int, num_workers: int
) -> tuple[list[Any], int | None]:
    """The shards reader (rank, worker) reads from ``order`` and how many samples it takes.

    The count is the smallest number of samples worker ``worker`` of any rank finds in its shards
    (from ``ShardURL.samples``), so that every rank reads as many samples per epoch; ``None``
    (no limit) for a single process or when a shard's count is unknown.
    """
    mine = split_shards(order, rank, world, worker, num_workers)
    if world == 1:
        return mine, None
    totals = []
    for r in range(world):
        counts = [getattr(s, "samples", None) for s in split_shards(order, r, world, worker, num_workers)]
        if any(c is None for c in counts):
            return mine, None
        totals.append(sum(counts))
    return mine, min(totals)


def limited(items: Iterable[Any], count: int | None) -> Iterator[Any]:
    """The first ``count`` items (all when ``None``)."""
    return iter(items) if count is None else islice(items, count)
