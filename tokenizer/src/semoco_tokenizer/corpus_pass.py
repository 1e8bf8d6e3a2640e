"""One pass over a corpus split, as the commands that read a whole split make it (``cache``,
``evaluate``, the generator's prediction cache): the corpus's identity, the split's sample count
and a progress bar over its clips."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from semoco_motion.corpus.reader import load_manifest


def manifest_sha256(corpus_dir: str | Path) -> str:
    """SHA-256 of the corpus's ``manifest.json`` bytes (identifies the corpus a model was trained on)."""
    return hashlib.sha256((Path(corpus_dir) / "manifest.json").read_bytes()).hexdigest()


def shard_samples(corpus_dir: str | Path, shards: list[str]) -> int | None:
    """Samples the corpus manifest lists for ``shards`` (paths as ``corpus_shards`` gives them); None if unknown."""
    try:
        listed = {
            str(Path(corpus_dir) / s["path"]): s.get("samples")
            for v in load_manifest(corpus_dir)["shards"].values()
            for s in v
        }
    except Exception:  # no manifest: count without a total
        return None
    counts = [listed.get(str(s)) for s in shards]
    return None if any(c is None for c in counts) else int(sum(counts))


def clip_progress(total: int | None, desc: str) -> Any:
    """A bar on a terminal, a line every 30 s elsewhere (semoco_motion.train.progress)."""
    from semoco_motion.train.progress import progress  # imports Lightning: only when work runs

    return progress(total, desc, "clip")
