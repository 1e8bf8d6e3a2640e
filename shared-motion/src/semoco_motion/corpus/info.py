"""``corpus info``: the manifest as the paper's corpus tables (composition, splits, partitions)."""

from __future__ import annotations

import json
from pathlib import Path

from semoco_motion.corpus.build import TIMINGS, timings_line
from semoco_motion.corpus.reader import load_manifest

SPLITS = ("train", "val", "test")


def text_table(header: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    """Aligned plain-text table lines; the last row is a total, set off by a rule (columns in ``right`` right-aligned)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def fmt(row: list[str]) -> str:
        return "  ".join(
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))
        )

    rule = "-" * len(fmt(header))
    return [fmt(header), rule, *[fmt(r) for r in rows[:-1]], rule, fmt(rows[-1])] if rows else [fmt(header)]


def _n(x: float | int) -> str:
    return f"{x:,}" if isinstance(x, int) else f"{x:,.2f}"


def format_manifest(manifest: dict, where: str = "") -> str:
    """Plain-text tables of a manifest: composition per source, pairs per source and split, partitions."""
    sources = [s["label"] for s in manifest["sources"]]
    totals = manifest["totals"]
    ratios = manifest.get("split_ratios", {})
    ratio_text = ":".join(f"{100 * ratios[s]:g}" for s in SPLITS if s in ratios)
    lines = [
        f"corpus {where}".rstrip(),
        f"format {manifest['format']}, seed {manifest['seed']}, split {ratio_text} by group, "
        f"{manifest['representation']['skeleton']} at {manifest['representation']['fps']:g} fps",
        "",
        "Composition",
    ]
    share_key = "pairs" if totals["pairs"] else "motions"
    rows = []
    for label in sources:
        s = manifest["per_source"][label]
        share = 100 * s[share_key] / totals[share_key] if totals[share_key] else 0.0
        rows.append(
            [
                label,
                _n(s["pairs"]),
                _n(s["motions"]),
                _n(s["groups"]),
                f"{s['hours']:.3f}",
                f"{s['mean_clip_seconds']:.2f}",
                f"{share:.1f}%",
            ]
        )
    rows.append(
        [
            "Total",
            _n(totals["pairs"]),
            _n(totals["motions"]),
            _n(totals["groups"]),
            f"{totals['hours']:.3f}",
            f"{totals['mean_clip_seconds']:.2f}",
            "100.0%",
        ]
    )
    lines += text_table(
        ["Source", "Pairs", "Motions", "Groups", "Hours", "Mean s", f"Share ({share_key})"],
        rows,
        {1, 2, 3, 4, 5, 6},
    )
    # pairs, then motions: uncaptioned sources (raw mocap) only show up in the second; hours,
    # because sources differ in clip length (whole takes against windows)
    for key, title in (("pairs", "Text-motion pairs"), ("motions", "Motions"), ("hours", "Hours")):
        fmt = (lambda x: f"{x:.3f}") if key == "hours" else _n
        lines += ["", f"{title} per source and partition"]
        rows = []
        for label in sources:
            per = manifest["per_source_split"][label]
            rows.append(
                [label, *[fmt(per[sp][key]) for sp in SPLITS], fmt(manifest["per_source"][label][key])]
            )
        rows.append(["Total", *[fmt(manifest["per_split"][sp][key]) for sp in SPLITS], fmt(totals[key])])
        lines += text_table(["Source", "Train", "Val", "Test", "Total"], rows, {1, 2, 3, 4})
    for src in manifest["sources"]:
        if "details" in src:
            lines += ["", *source_details(src["label"], src["details"])]
    lines += ["", "Partitions"]
    rows = []
    for sp in SPLITS:
        s = manifest["per_split"][sp]
        size = sum(x["bytes"] for x in manifest["shards"][sp]) / 2**20
        rows.append(
            [
                sp,
                _n(s["pairs"]),
                _n(s["motions"]),
                _n(s["groups"]),
                f"{s['hours']:.3f}",
                _n(s["shards"]),
                f"{size:.1f}",
            ]
        )
    shards_total = sum(manifest["per_split"][sp]["shards"] for sp in SPLITS)
    size_total = sum(x["bytes"] for sp in SPLITS for x in manifest["shards"][sp]) / 2**20
    rows.append(
        [
            "Total",
            _n(totals["pairs"]),
            _n(totals["motions"]),
            _n(totals["groups"]),
            f"{totals['hours']:.3f}",
            _n(shards_total),
            f"{size_total:.1f}",
        ]
    )
    lines += text_table(
        ["Split", "Pairs", "Motions", "Groups", "Hours", "Shards", "MiB"], rows, {1, 2, 3, 4, 5, 6}
    )
    lines += [
        "",
        f"uncaptioned motions: {totals['uncaptioned_motions']:,}; pair-weighted hours: {totals['pair_hours']:.3f}",
        f"duplicates removed: {manifest['dedup']['removed']:,}; skipped inputs: {manifest['skipped']['count']:,} "
        f"({manifest['skipped']['file']})",
        f"normalisation statistics: {manifest['stats']['file']} from {manifest['stats']['split']} "
        f"({manifest['stats']['records']:,} records)",
    ]
    lines += [f"split: {note}" for note in manifest.get("split_notes", [])]
    return "\n".join(lines)


def source_details(label: str, details: dict) -> list[str]:
    """Lines about a source that keeps its own split (a ``bandai`` source's takes per split)."""
    lines = [f"{label}: {details.get('dataset', '')} ({details['credit']})" if "credit" in details else label]
    per = details.get("takes_per_split")
    if per:
        lines.append(
            f"  {details['takes']:,} takes in {details.get('cells', 0)} (content, style) cells, split seed "
            f"{details.get('split_seed')}: train {per['train']:,}, val {per['val']:,}, test {per['test']:,}; "
            f"training share {details.get('share', 1.0):g} leaves {per.get('unused', 0):,} training takes out"
        )
    return lines


def corpus_info(corpus_dir: str | Path, as_json: bool = False) -> str:
    """The corpus tables as text (or the manifest as JSON with ``as_json``).

    Raises:
        MotionInputError: ``corpus_dir`` has no readable manifest.
    """
    manifest = load_manifest(corpus_dir)
    if as_json:
        return json.dumps(manifest, indent=1, ensure_ascii=False)
    text = format_manifest(manifest, str(corpus_dir))
    timings = Path(corpus_dir) / TIMINGS
    if timings.is_file():  # absent in a corpus built before it was written; informative only
        try:
            text = text.rstrip("\n") + "\n\nbuild: " + timings_line(json.loads(timings.read_text())) + "\n"
        except (ValueError, KeyError, TypeError):
            text = text.rstrip("\n") + f"\n\nbuild: {TIMINGS} is unreadable\n"
    return text


__all__ = ["corpus_info", "format_manifest", "source_details"]
