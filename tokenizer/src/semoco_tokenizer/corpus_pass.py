"""One pass over a corpus split, as the commands that read a whole split make it (``cache``,
``evaluate``, the generator's prediction cache): the corpus's identity, the split's sample count
and a progress bar over its clips."""

from __future__ import annotations

import hashlib
from typing import Any

from semoco_motion.corpus.shard_source import SourceSpec, as_source


def manifest_sha256(corpus_dir: SourceSpec) -> str:
    """SHA-256 of the corpus's ``manifest.json`` bytes (identifies the corpus a model was trained on),
    read from wherever the corpus lives."""
    source = as_source(corpus_dir)
    return hashlib.sha256(
        source.read_bytes("manifest.json", missing=f"{corpus_dir}: no manifest.json")
    ).hexdigest()


def shard_samples(corpus_dir: SourceSpec, shards: list[str]) -> int | None:
    """Samples the corpus manifest lists for ``shards`` (as ``corpus_shards`` gives them: each
    carries its listed count); None if one is unknown."""
    counts = [getattr(s, "samples", None) for s in shards]
    return None if any(c is None for c in counts) else int(sum(counts))


def clip_progress(total: int | None, desc: str) -> Any:
    """A bar on a terminal, a line every 30 s elsewhere (semoco_motion.train.progress)."""
    from semoco_motion.train.progress import progress  # imports Lightning: only when work runs

    return progress(total, desc, "clip")
