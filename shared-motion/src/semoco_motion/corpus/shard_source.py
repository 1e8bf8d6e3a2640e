"""Where a corpus or packet folder lives: a local folder, an http(s) URL, a ``pipe:`` command, a brace pattern.

Every reader of shards takes a *shard source*, a string (or :class:`ShardSource`) in one of
these forms:

=====================================================  ===================================================
``corpus/`` (a local folder)                           the shards its ``manifest.json`` / ``meta.json``
                                                       lists (without one: ``<split>/*.tar``, sorted)
``https://host/data/corpus`` (any URL WebDataset       the folder behind the URL: the manifest is
opens: ``http``, ``https``, ``gs``, ``hf``, ...)       ``<url>/manifest.json``, the shards ``<url>/<path>``
``pipe:aws s3 cp s3://bucket/corpus/{path} -``         a command that writes one file of the folder to
                                                       stdout; ``{path}`` is the file's path in the folder
                                                       (``manifest.json``, ``train/shard-000000.tar``)
``https://host/corpus/train/shard-{000000..000041}.tar``  a brace pattern: the shards of one split (the
``pipe:cat /d/corpus/train/shard-{000000..000003}.tar``   folder two levels up holds the manifest; the
                                                       other splits come from the manifest)
=====================================================  ===================================================

The manifest, the statistics and the packets' ``meta.json`` are read from the same place as the
shards, with the same opener (:func:`webdataset.gopen`: ``curl`` for URLs, the shell for
``pipe:``), so a folder that streams from object storage needs nothing on local disk.

A listed shard is a :class:`ShardURL`: the string WebDataset opens, carrying the sample count
the manifest records, which the reader checks (:mod:`semoco_motion.corpus.stream`).
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path
from typing import Any

from semoco_motion.errors import MotionInputError

__all__ = ["SOURCE_HELP", "ShardSource", "ShardURL", "SourceSpec", "as_source", "is_remote"]

_BRACE = re.compile(r"\{\d+\.\.\d+\}")
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")

#: The forms, for ``--help`` texts of every command that reads shards.
SOURCE_HELP = (
    "a folder, an http(s)/gs/hf URL of one, a `pipe:` command with {path} (e.g. "
    "'pipe:aws s3 cp s3://b/corpus/{path} -'), or a brace pattern of one split's shards "
    "(.../train/shard-{000000..000009}.tar); see docs/data.md"
)


class ShardURL(str):
    """One shard as WebDataset opens it (a path, a URL or a ``pipe:`` command), with the
    ``samples`` count the manifest lists for it (``None``: not listed)."""

    samples: int | None

    def __new__(cls, url: str, samples: int | None = None) -> ShardURL:
        out = super().__new__(cls, url)
        out.samples = None if samples is None else int(samples)
        return out

    def __reduce__(self) -> tuple:  # DataLoader workers get the count too
        return (ShardURL, (str(self), self.samples))


def is_remote(spec: Any) -> bool:
    """Whether ``spec`` names a URL or a ``pipe:`` command rather than a local folder."""
    s = str(spec.spec if isinstance(spec, ShardSource) else spec)
    return s.startswith("pipe:") or bool(_URL.match(s))


class ShardSource:
    """A corpus or packet folder wherever it lives (see the module docstring for the forms).

    Attributes:
        spec: the string as given.
        kind: ``local``, ``url`` or ``pipe``.
        root: the local folder (``Path``; ``None`` for the other kinds).
        pattern, pattern_split: the brace pattern and the split it names (``None`` without one).
    """

    def __init__(self, spec: str | Path | ShardSource) -> None:
        if isinstance(spec, ShardSource):
            self.__dict__.update(spec.__dict__)
            return
        s = str(spec)
        if not s:
            raise MotionInputError("an empty shard source")
        self.spec = s
        self.pattern: str | None = None
        self.pattern_split: str | None = None
        folder = s
        if _BRACE.search(s):
            self.pattern = s
            folder, self.pattern_split = _pattern_folder(s)
        if folder.startswith("pipe:"):
            if "{path}" not in folder:
                raise MotionInputError(
                    f"{s}: a pipe: source needs {{path}} where the file's path in the folder goes "
                    "(e.g. 'pipe:aws s3 cp s3://bucket/corpus/{path} -'), or a brace pattern of shards"
                )
            self.kind, self.root, self._base = "pipe", None, folder
        elif _URL.match(folder):
            self.kind, self.root, self._base = "url", None, folder.rstrip("/")
        else:
            self.kind, self.root, self._base = "local", Path(folder), folder

    def __str__(self) -> str:
        return self.spec

    def __repr__(self) -> str:
        return f"ShardSource({self.spec!r})"

    def __fspath__(self) -> str:
        """A local source is its folder (``Path(source)`` works); the others are not paths."""
        if self.root is None:
            raise TypeError(f"{self.spec} is not a local folder")
        return str(self.root)

    @property
    def local(self) -> bool:
        return self.root is not None

    def locate(self, rel: str) -> str:
        """What WebDataset opens for the file ``rel`` (a path relative to the folder)."""
        if self.root is not None:
            return str(self.root / rel)
        if self.kind == "pipe":
            return self._base.replace("{path}", shlex.quote(rel))
        return f"{self._base}/{rel}"

    def exists(self, rel: str) -> bool:
        """Whether ``rel`` is there (local: a file test; elsewhere: it can be read)."""
        if self.root is not None:
            return (self.root / rel).is_file()
        try:
            self.read_bytes(rel)
        except MotionInputError:
            return False
        return True

    def is_folder(self) -> bool:
        """A local folder that exists, or any remote source (which is only known when read)."""
        return self.root is None or self.root.is_dir()

    def read_bytes(self, rel: str, missing: str | None = None) -> bytes:
        """The bytes of ``rel`` (the manifest, the statistics, ``meta.json``) from the same place as the shards.

        Raises:
            MotionInputError: it cannot be read (``missing`` is the message, else one naming the file).
        """
        where = self.locate(rel)
        if self.root is not None:
            try:
                return Path(where).read_bytes()
            except OSError as e:
                raise MotionInputError(missing or f"{where}: {e.strerror or e}") from None
        import webdataset as wds  # the opener of the shards (curl, the shell, gsutil, ...)

        try:
            stream = wds.gopen(where)
            try:
                data = stream.read()
            finally:
                stream.close()
        except Exception as e:  # the Pipe raises OSError with the command's status
            raise MotionInputError(missing or f"{where}: cannot be read ({_first_line(e)})") from None
        if not data:
            raise MotionInputError(missing or f"{where}: empty or missing")
        return data

    def read_json(self, rel: str, missing: str | None = None, fmt: str | None = None) -> dict:
        """``rel`` parsed as a JSON object (and checked to have ``format == fmt`` when given).

        Raises:
            MotionInputError: missing, not JSON, or another format.
        """
        if self.root is not None:
            from semoco_motion.atomic import read_json

            return read_json(self.root / rel, missing=missing, fmt=fmt)
        where = self.locate(rel)
        try:
            data = json.loads(self.read_bytes(rel, missing))
        except (ValueError, UnicodeDecodeError) as e:
            raise MotionInputError(f"{where}: not valid JSON ({e})") from None
        if not isinstance(data, dict):
            raise MotionInputError(f"{where}: a JSON {type(data).__name__}, not an object")
        if fmt is not None and data.get("format") != fmt:
            raise MotionInputError(f"{where}: format {data.get('format')!r}, expected {fmt!r}")
        return data

    def shard_urls(self, split: str, listing: list[dict] | None) -> list[ShardURL]:
        """The shards of ``split``: the brace pattern's (for its split), else the ``listing``'s
        (``[{"path", "samples", ...}]`` from the manifest), each with its listed sample count."""
        counts = {self.locate(e["path"]): e.get("samples") for e in listing or []}
        if self.pattern is not None and split == self.pattern_split:
            import braceexpand

            return [ShardURL(u, counts.get(u)) for u in braceexpand.braceexpand(self.pattern)]
        return [ShardURL(self.locate(e["path"]), e.get("samples")) for e in listing or []]


#: What the readers take for a corpus or packet folder.
SourceSpec = str | Path | ShardSource


def as_source(spec: SourceSpec) -> ShardSource:
    """``spec`` as a :class:`ShardSource` (one is returned as it is)."""
    return spec if isinstance(spec, ShardSource) else ShardSource(spec)


def _pattern_folder(pattern: str) -> tuple[str, str]:
    """The folder form and the split of a brace pattern ``<folder>/<split>/<shard pattern>``."""
    m = _BRACE.search(pattern)
    assert m is not None
    start = pattern.rfind(" ", 0, m.start()) + 1
    end = pattern.find(" ", m.end())
    end = len(pattern) if end < 0 else end
    token = pattern[start:end]
    parts = token.rsplit("/", 2)
    if len(parts) < 3 or _BRACE.search(parts[0]) or _BRACE.search(parts[1]):
        raise MotionInputError(
            f"{pattern}: a shard pattern names <folder>/<split>/<shards>, e.g. "
            "https://host/corpus/train/shard-{000000..000009}.tar"
        )
    head, split, _ = parts
    if pattern.startswith("pipe:"):
        return pattern[:start] + head + "/{path}" + pattern[end:], split
    return head, split


def _first_line(e: BaseException) -> str:
    text = str(e.args[0]) if e.args else type(e).__name__
    return text.splitlines()[0][:200] if text else type(e).__name__
