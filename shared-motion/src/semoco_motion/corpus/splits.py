"""Splitting a corpus by group (recording), per source, 80:5:15, reproducibly from the seed.

A window that a split list names (``NAME#LABEL,split``) is its own group (:func:`carve_windows`);
groups with an official split keep it; the rest are ordered by ``sha256(seed, source, group)`` (a
seeded permutation that does not depend on library versions) and cut at 80 % and 85 %; a source
of at least three groups gives every split at least one (:func:`split_counts`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from semoco_motion.corpus.sources import Source
from semoco_motion.corpus.staging import ItemResult
from semoco_motion.errors import MotionInputError

SPLITS = ("train", "val", "test")
DEFAULT_RATIOS = (0.80, 0.05, 0.15)

__all__ = ["DEFAULT_RATIOS", "SPLITS", "assign_splits", "carve_windows", "split_counts"]


def order_key(seed: int, *parts: str) -> str:
    return hashlib.sha256(":".join([str(seed), *parts]).encode()).hexdigest()


def split_counts(n: int, ratios: tuple[float, float, float] = DEFAULT_RATIOS) -> tuple[list[int], bool]:
    """Groups per split (train, val, test) for ``n`` seeded groups, and whether a split was topped up.

    The cuts are ``round(0.80 n)`` and ``round(0.85 n)``; with ``n >= 3``, a
    split with a positive ratio that the rounding left empty gets one group
    from the largest split (e.g. 11 groups: 9 / 0 / 2 -> 8 / 1 / 2), so a
    small corpus still has validation data to choose a checkpoint on and
    test data to report.
    """
    total = sum(ratios)
    train_end, val_end = ratios[0] / total, (ratios[0] + ratios[1]) / total
    a, b = int(np.floor(train_end * n + 0.5)), int(np.floor(val_end * n + 0.5))
    counts = [a, b - a, n - b]
    topped = False
    if n >= 3:
        for i in (1, 2, 0):
            if ratios[i] > 0 and counts[i] == 0:
                donor = max(range(3), key=lambda j: (counts[j], -j))
                counts[donor] -= 1
                counts[i] += 1
                topped = True
    return counts, topped


def assign_splits(
    groups: dict[str, list[str]],
    overrides: dict[str, dict[str, str]],
    seed: int,
    ratios: tuple[float, float, float] = DEFAULT_RATIOS,
    notes: list[str] | None = None,
) -> dict[str, str]:
    """``{group: split}`` for the groups of every source.

    Args:
        groups: ``{source label: [group ids]}``.
        overrides: ``{source label: {group id: split}}`` (official splits).
        seed: split seed.
        ratios: train, val, test fractions (normalised to sum 1).
        notes: when given, a line is appended for every source whose split was topped up.

    Per source, groups without an override are ordered by
    ``sha256(seed:source:group)`` and cut by :func:`split_counts`: the first
    ``round(0.80 n)`` go to train, the next up to ``round(0.85 n)`` to val,
    the rest to test, with every split given at least one group when the
    source has at least three.
    """
    total = sum(ratios)
    if total <= 0 or any(r < 0 for r in ratios):
        raise MotionInputError(f"split ratios {ratios} must be non-negative with a positive sum")
    out: dict[str, str] = {}
    for source, gs in groups.items():
        fixed = overrides.get(source, {})
        free = sorted(g for g in set(gs) if g not in fixed)
        free.sort(key=lambda g: order_key(seed, "split", source, g))
        n = len(free)
        (a, n_val, _), topped = split_counts(n, ratios)
        b = a + n_val
        if topped and notes is not None:
            notes.append(
                f"{source}: {n} groups; every split given at least one group "
                f"(train {a}, val {n_val}, test {n - b} groups)"
            )
        for i, g in enumerate(free):
            out[g] = "train" if i < a else "val" if i < b else "test"
        for g in set(gs):
            if g in fixed:
                out[g] = fixed[g]
    return out


def carve_windows(srcs: Sequence[Source], results: Sequence[ItemResult]) -> dict[str, dict[str, str]]:
    """Give every window a split list names its own group; ``{source: {group: split}}`` of those groups.

    A sample of recording ``GROUP`` cut as window ``LABEL``
    (:class:`~semoco_motion.corpus.sources.WindowSplit`) moves to the group
    ``<source>/GROUP#LABEL``; the recording's other windows keep its group.
    The windows are known only once the workers have cut the recordings, so
    the check runs here, in the main process, before de-duplication.

    Raises:
        MotionInputError: a named window that the recording does not have, that
            was skipped, or whose recording gave no clips (one line naming the
            split list, the entry, and the windows the recording has).
    """
    out: dict[str, dict[str, str]] = {}
    for src in srcs:
        if not src.window_splits:
            continue
        prefix = f"{src.label}/"
        wanted = {(w.group, w.window): w for w in src.window_splits}
        windows_of: dict[str, list[str]] = {w.group: [] for w in src.window_splits}
        for s in (s for r in results for s in r.samples if s.source == src.label):
            group = s.group.removeprefix(prefix)
            if group in windows_of:
                windows_of[group].append(s.window)
            w = wanted.get((group, s.window))
            if w is not None:
                s.group = f"{prefix}{w.group}#{w.window}"
        skipped = {s["file"]: s["reason"] for r in results for s in r.skipped if s.get("source") == src.label}
        for w in src.window_splits:
            have = windows_of[w.group]
            if w.window in have:
                continue
            where = f"{w.split_file}: entry {w.entry!r}"
            clip = f"{w.file}#{w.window}"
            if clip in skipped:
                raise MotionInputError(
                    f"{where}: window {w.window!r} of {w.file} was skipped: {skipped[clip]}"
                )
            if not have:
                why = f": {skipped[w.file]}" if w.file in skipped else ""
                raise MotionInputError(f"{where}: recording {w.file} gave no clips{why}")
            raise MotionInputError(
                f"{where}: recording {w.file} has no window {w.window!r}; its windows are {', '.join(have)}"
            )
        out[src.label] = {f"{prefix}{w.group}#{w.window}": w.split for w in src.window_splits}
    return out
