"""Fixtures of the motion tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from semoco_motion.corpus import Source, build_corpus

from .test_corpus import CLIPS, LOADER


@pytest.fixture(scope="package")
def window_corpus(tmp_path_factory) -> Path:
    """A four-clip, train-only corpus of the fake loader (the augmentation tests' windows)."""
    out = tmp_path_factory.mktemp("windows") / "c"
    clips = [(i, n, g, caps) for i, (n, g, caps) in enumerate(CLIPS) if i in (0, 1, 6, 8)]
    build_corpus([Source.from_loader("fake", LOADER, clips)], out, split_ratios=(1.0, 0.0, 0.0),
                 shard_mb=0.6, progress=False)  # fmt: skip
    return out
