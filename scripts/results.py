"""The results tables of the README and ``docs/results.md``, rendered from committed figures.

Two steps, so that the docs never carry a hand-typed measurement:

``python scripts/results.py extract REPORTS_DIR --out docs/results``
    reads the JSON reports ``make demo`` writes (``tokenizer.json``, ``retrieval.json``,
    ``retrieval_teacher.json``, ``generator.json``, ``prediction.json``, ``coverage.json``,
    ``corpus_build.json`` (the corpus's ``timings.json``), ``.timings.tsv`` or ``timings.md``) and writes one small JSON file per report: the figures,
    the model ids, the git commit and the date only (no paths, no per-clip rows).

``python scripts/results.py render [--check] [--bench runs/bench]``
    reads ``docs/results/*.json`` and writes the block
    between ``<!-- results:begin -->`` and ``<!-- results:end -->`` in ``README.md`` and the whole
    of ``docs/results.md``. ``--check`` writes nothing and exits 1 when either differs. ``--bench``
    adds a folder of ``make bench`` figures to the page for a local look; the committed page never
    has them (they are this machine's, and the extract is the demo's).

Standard library only: it runs before anything is installed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
FORMAT = "semoco-results/1"
# the demo's reports, by the name each extract is written under
REPORTS = {
    "tokenizer": "tokenizer.json",
    "evaluator": "retrieval.json",
    "teacher": "retrieval_teacher.json",
    "generator": "generator.json",
    "prediction": "prediction.json",
    "coverage": "coverage.json",
    "corpus_build": "corpus_build.json",
}


# --- extract -----------------------------------------------------------------------------------


def _num(x: Any) -> float | None:
    """A finite float, or None (the extracts hold no NaN, which JSON cannot)."""
    if isinstance(x, dict):  # a {"mean", "std", "n"} summary
        x = x.get("mean")
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _mean_std(x: Any) -> dict[str, float | None] | None:
    if not isinstance(x, dict):
        return None if _num(x) is None else {"mean": _num(x), "std": None}
    return {"mean": _num(x.get("mean")), "std": _num(x.get("std"))}


def _recon(block: dict[str, Any]) -> dict[str, Any]:
    keys = ("mpjpe22_mm", "mpjpe77_mm", "median_mpjpe22_mm", "pa_mpjpe22_mm", "root_error_mm")
    return {"clips": block.get("num_clips"), **{k: _num(block.get(k)) for k in keys}}


def extract_tokenizer(r: dict[str, Any]) -> dict[str, Any]:
    physics = r.get("physics") or {}
    semantic = (r.get("semantic") or {}).get("teacher_space") or {}
    books = r.get("codebooks") or {}
    books = list(books.values()) if isinstance(books, dict) else list(books)
    return {
        "codec_id": r.get("codec_id"),
        "split": r.get("split"),
        "bitrate_bps": _num(r.get("bitrate_bps")),
        "overall": _recon(r.get("overall") or {}),
        "per_source": {s: _recon(b) for s, b in sorted((r.get("per_source") or {}).items())},
        "jerk_m_s3": {
            k: _num((physics.get(k) or {}).get("jerk_m_s3")) for k in ("reconstruction", "ground_truth")
        },
        "foot_skate_m_s": {
            k: _num((physics.get(k) or {}).get("foot_skate_m_s")) for k in ("reconstruction", "ground_truth")
        },
        "physics_per_source": {
            src: {
                k: {m: _num((sides.get(k) or {}).get(m)) for m in ("foot_skate_m_s", "jerk_m_s3")}
                for k in ("reconstruction", "ground_truth")
            }
            for src, sides in sorted((physics.get("per_source") or {}).items())
        },
        "teacher_cos": _num(semantic.get("cos")),
        "min_codebook_usage": min(
            (_num(b.get("usage")) or 0.0 for b in books if isinstance(b, dict)), default=None
        ),
    }


def extract_retrieval(r: dict[str, Any]) -> dict[str, Any]:
    gallery = r.get("gallery") or {}
    full = r.get("full") or {}
    ks = ("R@1", "R@3", "R@10", "MedR")
    return {
        "model_id": r.get("model_id"),
        "split": r.get("split"),
        "clips": r.get("num_clips"),
        "gallery_size": gallery.get("size"),
        "repeats": gallery.get("repeats"),
        "gallery": {d: {k: _mean_std((gallery.get(d) or {}).get(k)) for k in ks} for d in ("t2m", "m2t")},
        "gallery_chance": {k: _num((gallery.get("chance") or {}).get(k)) for k in ks},
        "full": {d: {k: _num((full.get(d) or {}).get(k)) for k in ks} for d in ("t2m", "m2t")},
        "per_source": {
            source: {
                "clips": b.get("num_clips"),
                "gallery_size": (b.get("gallery") or {}).get("size"),
                "t2m": {k: _mean_std(((b.get("gallery") or {}).get("t2m") or {}).get(k)) for k in ks},
            }
            for source, b in sorted((r.get("per_source") or {}).items())
        },
    }


GEN_METRICS = ("FID", "R@1", "R@3", "MedR", "MM-Dist", "Diversity", "FootSkate", "Jerk")
#: what the extract keeps of a per-content block (a labelled source has ten contents)
CONTENT_METRICS = ("FID", "R@1", "R@3", "Jerk")


def _metric(rows: dict[str, Any], row: str, name: str) -> dict[str, float | None] | None:
    metrics = rows.get(row) or {}
    # the physics figures carry their units in their names
    key = next((k for k in metrics if k == name or k.startswith(name + "_")), name)
    return _mean_std(metrics.get(key))


def extract_generator(r: dict[str, Any]) -> dict[str, Any]:
    overall = (r.get("results") or r.get("blocks") or {}).get("overall") or {}
    rows = overall.get("rows") or {}
    return {
        "model_id": (r.get("model") or {}).get("model_id"),
        "codec_id": (r.get("codec") or {}).get("codec_id"),
        "evaluator_id": (r.get("evaluator") or {}).get("evaluator_id"),
        "split": r.get("split"),
        "mode": r.get("mode"),
        "repeats": r.get("repeats"),
        "clips": overall.get("captioned_clips"),
        "gallery_size": overall.get("gallery_size"),
        # per block: clips per repeat, gallery size, galleries, chance, repeats (absent in older reports)
        "gallery_draw": r.get("gallery_draw"),
        "rows": {row: {m: _metric(rows, row, m) for m in GEN_METRICS} for row in rows if rows.get(row)},
        # the per-source and per-content blocks, the same rows in their own galleries
        "blocks": {
            name: {
                "clips": b.get("captioned_clips"),
                "gallery_size": b.get("gallery_size"),
                "rows": {
                    row: {
                        m: _metric(b.get("rows") or {}, row, m)
                        for m in (CONTENT_METRICS if name.startswith("content:") else GEN_METRICS)
                    }
                    for row in (b.get("rows") or {})
                    if (b.get("rows") or {}).get(row)
                },
            }
            for name, b in (r.get("results") or {}).items()
            if name != "overall" and isinstance(b, dict)
        },
    }


#: the extract's names of the prediction report's metrics (``semoco-prediction-eval/1``)
PRED_KEYS = {
    "ADE_22": "ADE_smpl22",
    "FDE_22": "FDE_smpl22",
    "ADE_77": "ADE_all77",
    "minADE_K_22": "minADE_K_smpl22",
}


def extract_prediction(r: dict[str, Any]) -> dict[str, Any]:
    results = r.get("results") or {}
    out: dict[str, Any] = {}
    per_source: dict[str, Any] = {}
    for protocol, by_source in results.items():
        for source, block in by_source.items():
            figures: dict[str, Any] = {"windows": block.get("windows")}
            for row, metrics in block.items():
                if isinstance(metrics, dict):
                    figures[row] = {k: _num(metrics[src]) for k, src in PRED_KEYS.items() if src in metrics}
            if source == "overall":
                out[protocol] = figures
            else:
                per_source.setdefault(source, {})[protocol] = figures
    return {
        "model_id": r.get("model_id"),
        "codec_id": r.get("codec_id"),
        "split": r.get("split"),
        "clips": r.get("clips"),
        "samples": (r.get("protocol") or {}).get("samples"),
        "temperature": _num((r.get("sampling") or {}).get("temperature")),
        "results": out,
        "per_source": per_source,
    }


def extract_coverage(r: dict[str, Any]) -> dict[str, Any]:
    overall = r.get("overall") or {}
    return {
        "split": r.get("split"),
        "sources": r.get("sources"),
        "reference_split": (r.get("reference") or {}).get("split"),
        "reference_poses": (r.get("reference") or {}).get("poses"),
        "clips": len(r.get("clips") or []),
        "overall": {k: _num(v) for k, v in overall.items() if _num(v) is not None},
    }


def read_timings(reports: Path) -> list[list[Any]] | None:
    """``[[stage, seconds], ...]`` from the demo's ``.timings.tsv`` (or ``timings.md``), total last."""
    tsv, md = reports / ".timings.tsv", reports / "timings.md"
    rows: list[list[Any]] = []
    if md.is_file():  # the table holds the total; the tsv does not
        for line in md.read_text().splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) == 2 and cells[1].isdigit():
                rows.append([cells[0], int(cells[1])])
    elif tsv.is_file():
        for line in tsv.read_text().splitlines():
            name, _, seconds = line.rpartition("\t")
            if name and seconds.strip().isdigit():
                rows.append([name, int(seconds)])
    return rows or None


def extract_corpus_build(r: dict[str, Any]) -> dict[str, Any]:
    """The corpus build's seconds per phase (``semoco-corpus-timings/1``)."""
    return {
        "workers": r.get("workers"),
        "items": r.get("items"),
        "wall_s": _num(r.get("wall_s")),
        "phase_s": {k: _num(v) for k, v in (r.get("phase_s") or {}).items()},
        "phase_share": {k: _num(v) for k, v in (r.get("phase_share") or {}).items()},
    }


EXTRACTORS = {
    "tokenizer": extract_tokenizer,
    "evaluator": extract_retrieval,
    "teacher": extract_retrieval,
    "generator": extract_generator,
    "prediction": extract_prediction,
    "coverage": extract_coverage,
    "corpus_build": extract_corpus_build,
}


def git_commit(where: Path) -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None


def report_date(path: Path, report: dict[str, Any]) -> str:
    created = report.get("created")
    if isinstance(created, str) and len(created) >= 10:
        return created[:10]
    return datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.UTC).date().isoformat()


def extract(reports: Path, out: Path, commit: str | None = None, date: str | None = None) -> list[Path]:
    """Write ``out/<name>.json`` for every demo report found in ``reports``; returns the files written."""
    if not reports.is_dir():
        raise SystemExit(f"results.py: error: {reports}: no such reports folder")
    commit = commit or git_commit(REPO)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, file in REPORTS.items():
        path = reports / file
        if not path.is_file():
            continue
        report = json.loads(path.read_text())
        figures = {"format": FORMAT, "report": file, "commit": commit, "date": date or report_date(path, report),
                   **EXTRACTORS[name](report)}  # fmt: skip
        target = out / f"{name}.json"
        target.write_text(json.dumps(figures, indent=1, sort_keys=False) + "\n")
        written.append(target)
    timings = read_timings(reports)
    if timings is not None:
        table = reports / "timings.md" if (reports / "timings.md").is_file() else reports / ".timings.tsv"
        stamp = date or report_date(table, {})
        target = out / "timings.json"
        target.write_text(json.dumps({"format": FORMAT, "commit": commit, "date": stamp, "stages": timings},
                                     indent=1) + "\n")  # fmt: skip
        written.append(target)
    if not written:
        raise SystemExit(f"results.py: error: {reports}: none of {', '.join(REPORTS.values())} is there")
    return written


# --- render ------------------------------------------------------------------------------------


def _f(x: Any, digits: int = 3) -> str:
    return "-" if x is None else f"{x:,.{digits}f}"


def _ms(x: dict[str, Any] | None, digits: int = 3) -> str:
    if not x or x.get("mean") is None:
        return "-"
    return _f(x["mean"], digits) + ("" if not x.get("std") else f" ± {_f(x['std'], digits)}")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def _stamp(d: dict[str, Any]) -> str:
    commit = (d.get("commit") or "unknown")[:10]
    return f"commit `{commit}`, {d.get('date') or 'undated'}"


def render_tokenizer(d: dict[str, Any]) -> list[str]:
    rows = []
    for source, b in [*d["per_source"].items(), ("all", d["overall"])]:
        rows.append([source, str(b.get("clips") or "-"), _f(b["mpjpe22_mm"], 1), _f(b["mpjpe77_mm"], 1),
                     _f(b["pa_mpjpe22_mm"], 1)])  # fmt: skip
    lines = [f"**Tokenizer** (`{d['codec_id']}`, {d['split']} split, mm; {_stamp(d)})", "",
             *_table(["source", "clips", "MPJPE-22", "MPJPE-77", "PA-MPJPE-22"], rows), ""]  # fmt: skip
    jerk, skate = d["jerk_m_s3"], d["foot_skate_m_s"]
    lines.append(f"Jerk {_f(jerk['reconstruction'], 0)} m/s^3 (ground truth {_f(jerk['ground_truth'], 0)}), "
                 f"FootSkate {_f(skate['reconstruction'])} m/s (ground truth {_f(skate['ground_truth'])}), "
                 f"teacher-space cosine {_f(d['teacher_cos'])}, {_f(d['bitrate_bps'], 0)} bit/s.")  # fmt: skip
    return [*lines, ""]


def render_retrieval(models: list[tuple[str, dict[str, Any]]]) -> list[str]:
    rows = []
    for role, d in models:
        g, full = d["gallery"], d["full"]
        for direction, label in (("t2m", "text -> motion"), ("m2t", "motion -> text")):
            rows.append([f"{role} (`{d['model_id']}`)" if direction == "t2m" else "", label,
                         _ms(g[direction]["R@1"]), _ms(g[direction]["R@3"], 3), _f(full[direction]["R@1"])])  # fmt: skip
    d = models[0][1]
    chance = d["gallery_chance"]
    rows.append(["chance", "", _f(chance.get("R@1")), _f(chance.get("R@3")), "-"])
    return [f"**Retrieval** ({d['split']} split, {d['clips']} clips; galleries of {d['gallery_size']}, "
            f"{d['repeats']} repeats, and the full split; {_stamp(d)})", "",
            *_table(["model", "direction", "R@1 (gallery)", "R@3 (gallery)", "R@1 (full split)"], rows), ""]  # fmt: skip


GEN_ROWS = {"real": "real motion", "codec": "codec reconstruction", "model": "generator",
            "null_text": "generator, null text"}  # fmt: skip


def render_generator(d: dict[str, Any]) -> list[str]:
    rows = []
    for row, label in GEN_ROWS.items():
        m = d["rows"].get(row)
        if m:
            rows.append([label, _ms(m["FID"]), _ms(m["R@1"]), _ms(m["R@3"]), _ms(m["MedR"], 1),
                         _ms(m["MM-Dist"]), _ms(m["FootSkate"]), _ms(m["Jerk"], 0)])  # fmt: skip
    real = (d["rows"].get("real") or {}).get("R@3") or {}
    model = (d["rows"].get("model") or {}).get("R@3") or {}
    ratio = ""
    if real.get("mean") and model.get("mean") is not None:
        ratio = f" The generator's R@3 is {model['mean'] / real['mean']:.2f}x real motion's."
    return [f"**Text-to-motion** (`{d['model_id']}`, {d['split']} split, {d['clips']} captioned clips, galleries "
            f"of {d['gallery_size']}, {d['repeats']} repeats, mode `{d['mode']}`; evaluator "
            f"`{d['evaluator_id']}`; {_stamp(d)})", "",
            *_table(["row", "FID", "R@1", "R@3", "MedR", "MM-Dist", "FootSkate (m/s)", "Jerk (m/s^3)"], rows),
            "", ratio.strip(), ""]  # fmt: skip


PRED_ROWS = {"model": "a sample (mean over the samples)", "model_consensus": "consensus of the samples",
             "zero_velocity": "zero velocity", "constant_velocity": "constant velocity",
             "codec_ceiling": "codec ceiling"}  # fmt: skip
PROTOCOL_NAMES = {"clip_start": "from the clip start", "inside": "inside the clips"}


def render_prediction(d: dict[str, Any]) -> list[str]:
    protocols = [p for p in PROTOCOL_NAMES if p in d["results"]]
    header = ["row"] + [f"ADE-22 / FDE-22, {PROTOCOL_NAMES[p]} ({d['results'][p]['windows']} windows)"
                        for p in protocols]  # fmt: skip
    rows = []
    for row, label in PRED_ROWS.items():
        cells = []
        for p in protocols:
            m = d["results"][p].get(row) or {}
            cells.append(f"{_f(m.get('ADE_22'))} / {_f(m.get('FDE_22'))}" if m else "-")
        rows.append([label, *cells])
    return [f"**Motion prediction** (`{d['model_id']}`, {d['split']} split, {d['clips']} clips, {d['samples']} "
            f"samples at temperature {_f(d['temperature'], 1)}, metres; {_stamp(d)})", "", *_table(header, rows), ""]  # fmt: skip


def render_coverage(d: dict[str, Any]) -> list[str]:
    o = d["overall"]
    return [f"**Pose coverage** ({', '.join(d.get('sources') or []) or 'all'} clips of the {d['split']} split against "
            f"the {d['reference_split']} split's {d['reference_poses']:,} poses; {_stamp(d)}): the nearest training "
            f"pose lies {_f(o.get('mean_mm'), 1)} mm away on average (median {_f(o.get('median_mm'), 1)}, "
            f"90th percentile {_f(o.get('p90_mm'), 1)}).", ""]  # fmt: skip


def render_timings(d: dict[str, Any], corpus: dict[str, Any] | None = None) -> list[str]:
    rows = [[name or "total", f"{seconds:,}"] for name, seconds in d["stages"]]
    lines = [f"**Demo stage wall times** (seconds, two CPU cores; {_stamp(d)})", "",
             *_table(["stage", "seconds"], rows), ""]  # fmt: skip
    if corpus:
        lines += [f"**Corpus build phases** ({corpus_phases(corpus, d)}; {_stamp(corpus)})", ""]
    return lines


def corpus_phases(c: dict[str, Any], timings: dict[str, Any] | None) -> str:
    """The corpus build's wall time, its share of the demo and the seconds of each phase (summed over
    the import workers: they add up to more than the wall time)."""
    total = next((s for n, s in (timings or {}).get("stages", []) if n == "total"), None)
    share = f", {c['wall_s'] / total:.1%} of the demo" if total and c.get("wall_s") is not None else ""
    phases = ", ".join(f"{name} {_f(sec, 0)} s ({_f(100 * (c['phase_share'].get(name) or 0), 0)}%)"
                       for name, sec in c["phase_s"].items() if sec)  # fmt: skip
    return (f"{_f(c.get('wall_s'), 0)} s with {c.get('workers')} workers{share}; seconds per phase, summed "
            f"over the workers: {phases}")  # fmt: skip


def render_bench(benches: list[tuple[str, dict[str, Any]]]) -> list[str]:
    rows = []
    for name, d in benches:
        figures = {k: v for k, v in d.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        rows.append(
            [name, ", ".join(f"{k} {_f(v, 3 if abs(v) < 100 else 0)}" for k, v in figures.items()) or "-"]
        )
    return ["**Benchmarks** (`make bench`)", "", *_table(["benchmark", "figures"], rows), ""]


def load(results: Path) -> dict[str, dict[str, Any]]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(results.glob("*.json"))}


def load_bench(bench: Path) -> list[tuple[str, dict[str, Any]]]:
    return (
        [(p.stem, json.loads(p.read_text())) for p in sorted(bench.glob("*.json"))] if bench.is_dir() else []
    )


def render_summary(r: dict[str, dict[str, Any]]) -> list[str]:
    """The README's block: the headline figures of each stage."""
    lines = ["*Rendered by `make results` from `docs/results/*.json`; tiny CPU models, not comparable with "
             "published HumanML3D figures. Every table is in [docs/results.md](docs/results.md).*", ""]  # fmt: skip
    rows = []
    if t := r.get("tokenizer"):
        for source, b in t["per_source"].items():
            rows.append([f"codec MPJPE-22 / -77, {source} {t['split']} clips", f"{_f(b['mpjpe22_mm'], 1)} / "
                         f"{_f(b['mpjpe77_mm'], 1)} mm"])  # fmt: skip
        rows.append(["codec Jerk / FootSkate (ground truth)", f"{_f(t['jerk_m_s3']['reconstruction'], 0)} m/s^3 "
                     f"({_f(t['jerk_m_s3']['ground_truth'], 0)}) / {_f(t['foot_skate_m_s']['reconstruction'])} m/s "
                     f"({_f(t['foot_skate_m_s']['ground_truth'])})"])  # fmt: skip
        for source, sides in (t.get("physics_per_source") or {}).items():
            rec, real = sides["reconstruction"], sides["ground_truth"]
            rows.append([f"codec Jerk / FootSkate, {source} (real motion)",
                         f"{_f(rec['jerk_m_s3'], 0)} ({_f(real['jerk_m_s3'], 0)}) m/s^3 / "
                         f"{_f(rec['foot_skate_m_s'])} ({_f(real['foot_skate_m_s'])}) m/s"])  # fmt: skip
    if c := r.get("coverage"):
        mean = (c.get("overall") or {}).get("mean_mm")
        if mean is not None:
            rows.append([f"nearest training pose of the {', '.join(c.get('sources') or [])} {c['split']} clips",
                         f"{_f(mean, 1)} mm"])  # fmt: skip
    for role in ("evaluator", "teacher"):
        if d := r.get(role):
            g = d["gallery"]["t2m"]
            rows.append([f"{role} text -> motion R@1 / R@3, galleries of {d['gallery_size']}",
                         f"{_ms(g['R@1'])} / {_ms(g['R@3'])}"])  # fmt: skip
            for source, b in (d.get("per_source") or {}).items() if role == "evaluator" else []:
                rows.append([f"{role} text -> motion R@1 / R@3, {source} clips, galleries of {b['gallery_size']}",
                             f"{_ms(b['t2m']['R@1'])} / {_ms(b['t2m']['R@3'])}"])  # fmt: skip
    if g := r.get("generator"):
        rr = g["rows"]
        r3 = {k: ((rr.get(k) or {}).get("R@3") or {}).get("mean") for k in ("model", "real", "null_text")}
        ratio = f" ({r3['model'] / r3['real']:.2f}x real)" if r3["model"] is not None and r3["real"] else ""
        rows.append(["generator R@3: generated / real / null text",
                     f"{_f(r3['model'])} / {_f(r3['real'])} / {_f(r3['null_text'])}{ratio}"])  # fmt: skip
        rows.append(["generator FID", _ms((rr.get("model") or {}).get("FID"))])
        for name, b in (g.get("blocks") or {}).items():
            if not name.startswith("source:"):
                continue
            br = b["rows"]
            r3 = {
                k: ((br.get(k) or {}).get("R@3") or {}).get("mean")
                for k in ("model", "codec", "real", "null_text")
            }
            if r3["real"] is None:
                continue
            ratio = (
                f" ({r3['model'] / r3['real']:.2f}x real)" if r3["model"] is not None and r3["real"] else ""
            )
            jerk = {k: ((br.get(k) or {}).get("Jerk") or {}).get("mean") for k in ("model", "real")}
            rows.append([f"generator R@3, {name[7:]} clips (galleries of {b['gallery_size']}): generated / codec / "
                         "real / null text", f"{_f(r3['model'])} / {_f(r3['codec'])} / {_f(r3['real'])} / "
                         f"{_f(r3['null_text'])}{ratio}; Jerk {_f(jerk['model'], 0)} (real {_f(jerk['real'], 0)})"])  # fmt: skip
    if p := r.get("prediction"):
        for protocol, label in PROTOCOL_NAMES.items():
            block = p["results"].get(protocol)
            if block:
                ade = {k: (block.get(k) or {}).get("ADE_22") for k in ("model_consensus", "model", "zero_velocity",
                                                                      "constant_velocity")}  # fmt: skip
                rows.append([f"predictor ADE-22 {label}: consensus / a sample / zero / constant velocity",
                             " / ".join(_f(v) for v in ade.values()) + " m"])  # fmt: skip
        for source, protocols in (p.get("per_source") or {}).items():
            cells = []
            for protocol, label in PROTOCOL_NAMES.items():
                block = protocols.get(protocol) or {}
                fig = {
                    k: (block.get(k) or {}) for k in ("model_consensus", "zero_velocity", "constant_velocity")
                }
                cells.append(f"{label} " + " / ".join(f"{_f(v.get('ADE_22'))}, {_f(v.get('FDE_22'))}"
                                                      for v in fig.values()))  # fmt: skip
            rows.append([f"predictor ADE-22, FDE-22 on {source}: consensus / zero / constant velocity",
                         "; ".join(cells) + " m"])  # fmt: skip
    if t := r.get("timings"):
        total = next((s for n, s in t["stages"] if n == "total"), None)
        if total is not None:
            rows.append(["`make demo` wall time, two CPU cores", f"{total / 60:.1f} min"])
    if c := r.get("corpus_build"):
        rows.append(["corpus build (stage 2)", corpus_phases(c, r.get("timings"))])
    if not rows:
        return [*lines, "No results extracted yet: run `make demo`, then `make results`.", ""]
    stamps = sorted({_stamp(d) for d in r.values()})
    missing = [name for name in [*REPORTS, "timings"] if name not in r]
    note = [f"Not extracted yet: {', '.join(missing)} (`make demo` writes them).", ""] if missing else []
    credit = []
    if any("bandai" in json.dumps(d) for d in r.values()):
        credit = ["Figures on `bandai` clips: Bandai-Namco-Research-Motiondataset, Bandai Namco Research Inc. "
                  "(CC BY-NC 4.0).", ""]  # fmt: skip
    return [
        *lines,
        *_table(["figure", "value"], rows),
        "",
        "From " + "; ".join(stamps) + ".",
        "",
        *credit,
        *note,
    ]


def render_page(r: dict[str, dict[str, Any]], benches: list[tuple[str, dict[str, Any]]]) -> str:
    lines = ["# Results", "",
             "<!-- generated by `python scripts/results.py render` from docs/results/*.json: do not edit -->", "",
             "What the last extracted `make demo` measured: the embedded default corpus (synthetic clips, plus the "
             "Debian BVH recordings as the `mocap` source where `assimp-testmodels` is installed, and Bandai-Namco-2 "
             "takes as the `bandai` source where that dataset is present), tiny models "
             "trained on two CPU cores. These figures are a smoke test of the pipeline; they are not comparable "
             "with papers on HumanML3D.", ""]  # fmt: skip
    if "tokenizer" in r:
        lines += render_tokenizer(r["tokenizer"])
    if "coverage" in r:
        lines += render_coverage(r["coverage"])
    models = [(role, r[role]) for role in ("evaluator", "teacher") if role in r]
    if models:
        lines += render_retrieval(models)
    if "generator" in r:
        lines += render_generator(r["generator"])
    if "prediction" in r:
        lines += render_prediction(r["prediction"])
    if "timings" in r:
        lines += render_timings(r["timings"], r.get("corpus_build"))
    if benches:
        lines += render_bench(benches)
    return "\n".join(_collapse(lines)).rstrip() + "\n"


def _collapse(lines: list[str]) -> list[str]:
    out: list[str] = []
    for line in lines:
        if line == "" and out and out[-1] == "":
            continue
        out.append(line)
    return out


def render_block(r: dict[str, dict[str, Any]]) -> str:
    return "\n".join(_collapse(render_summary(r))).strip() + "\n"


def replace_block(readme: str, block: str) -> str:
    start, end = readme.find(BEGIN), readme.find(END)
    if start < 0 or end < start:
        raise SystemExit(f"results.py: error: README.md has no {BEGIN} ... {END} block")
    return readme[: start + len(BEGIN)] + "\n" + block + readme[end:]


def render(
    repo: Path = REPO, check: bool = False, results: Path | None = None, bench: Path | None = None
) -> int:
    """Render (or with ``check`` compare) the README block and ``docs/results.md``; 1 when they differ."""
    r = load(results or repo / "docs" / "results")
    benches = load_bench(bench) if bench else []
    readme_path, page_path = repo / "README.md", repo / "docs" / "results.md"
    readme = readme_path.read_text()
    new_readme, new_page = replace_block(readme, render_block(r)), render_page(r, benches)
    stale = [p for p, new in ((readme_path, new_readme), (page_path, new_page))
             if not p.is_file() or p.read_text() != new]  # fmt: skip
    if check:
        for p in stale:
            print(f"results.py: {p.relative_to(repo)} differs from the render of docs/results/ "
                  "(run `make results` or `python scripts/results.py render`)", file=sys.stderr)  # fmt: skip
        return 1 if stale else 0
    readme_path.write_text(new_readme)
    page_path.write_text(new_page)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="results.py", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("extract", help="demo reports -> docs/results/*.json (figures, ids, commit, date)")
    ex.add_argument("reports", type=Path, help="the demo's reports folder (runs/demo/reports)")
    ex.add_argument("--out", type=Path, default=REPO / "docs" / "results")
    ex.add_argument("--commit", help="the commit the demo ran (default: this tree's HEAD)")
    ex.add_argument("--date", help="YYYY-MM-DD (default: the reports' own)")
    rd = sub.add_parser("render", help="docs/results/*.json -> README block + docs/results.md")
    rd.add_argument("--check", action="store_true", help="write nothing; exit 1 when the docs differ")
    rd.add_argument(
        "--bench",
        type=Path,
        help="add this folder of benchmark JSON (runs/bench) to the page; not for commits",
    )
    args = parser.parse_args(argv)
    if args.command == "extract":
        for path in extract(args.reports, args.out, args.commit, args.date):
            print(path)
        return 0
    return render(check=args.check, bench=args.bench)


if __name__ == "__main__":
    sys.exit(main())
