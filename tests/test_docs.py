"""The docs cannot drift: the README's results block is the render of the committed extract, every
command the README and ``docs/`` show answers ``--help``, and the results extract keeps figures only.

The README's "Train on your own data" recipe itself runs end to end in ``tests/e2e/test_pipeline.py``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROGRAMS = ("semoco-motion", "semoco-tokenizer", "semoco-generator")


def load_results_script():
    spec = importlib.util.spec_from_file_location("semoco_results_script", REPO / "scripts" / "results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


results = load_results_script()


# --- the rendered results ---------------------------------------------------------------------


def test_readme_results_block_is_the_render_of_the_committed_extract():
    figures = results.load(REPO / "docs" / "results")
    readme = (REPO / "README.md").read_text()
    assert readme.count(results.BEGIN) == 1 and readme.count(results.END) == 1
    assert readme == results.replace_block(readme, results.render_block(figures)), (
        "README.md's results block differs from `python scripts/results.py render` of docs/results/*.json"
    )
    page = (REPO / "docs" / "results.md").read_text()
    assert page == results.render_page(figures, []), "docs/results.md differs from its render"


def test_committed_extract_holds_no_paths_and_no_per_clip_rows():
    for path in sorted((REPO / "docs" / "results").glob("*.json")):
        text = path.read_text()
        data = json.loads(text)
        assert data["format"] == results.FORMAT and "commit" in data and "date" in data, path
        # "a / b" is a stage name, "content:bandai/walk" a per-content block's name, not paths
        paths = [x for x in _strings(data) if re.search(r"\S/|/\S", x) and x != results.FORMAT
                 and not re.fullmatch(r"content:[\w-]+/[\w-]+", x)]  # fmt: skip
        assert not paths, f"{path}: paths in the extract: {paths}"
        # figures only: per-source and per-content blocks (a labelled source has ten contents), never
        # one row per clip (a test split holds hundreds) nor a clip's key
        assert len(text) < 40_000 and _longest_list(data) <= 64, f"{path}: the extract is figures only"
        assert not any(re.search(r"-[0-9a-f]{10}$", x) for x in _strings(data)), f"{path}: a clip key"


def _longest_list(x) -> int:
    if isinstance(x, dict):
        return max((_longest_list(v) for v in x.values()), default=0)
    if isinstance(x, list):
        return max([len(x), *(_longest_list(v) for v in x)])
    return 0


def _strings(x):
    if isinstance(x, str):
        yield x
    elif isinstance(x, dict):
        for k, v in x.items():
            yield k
            yield from _strings(v)
    elif isinstance(x, list):
        for v in x:
            yield from _strings(v)


def fabricated_reports(d: Path) -> Path:
    """A demo reports folder in the formats the evaluate commands write, with paths and per-clip rows."""
    d.mkdir()
    ms = lambda m, s=0.01: {"mean": m, "std": s, "n": 30}  # noqa: E731
    recon = {"mpjpe22_mm": 19.0, "mpjpe77_mm": 34.3, "median_mpjpe22_mm": 19.1, "pa_mpjpe22_mm": 19.0,
             "root_error_mm": 160.0, "num_clips": 129, "num_frames": 9}  # fmt: skip
    (d / "tokenizer.json").write_text(json.dumps({
        "codec_id": "semoco-abc", "codec_dir": "/tmp/x/codec", "split": "test", "bitrate_bps": 1200.0,
        "corpus": {"dir": "/tmp/x/corpus"}, "overall": recon,
        "per_source": {"synthetic": recon, "mocap": {**recon, "mpjpe22_mm": 120.7, "num_clips": 9}},
        "per_recording": {"mocap/01_03": recon},
        "physics": {"reconstruction": {"jerk_m_s3": 556.0, "foot_skate_m_s": 0.052},
                    "ground_truth": {"jerk_m_s3": 214.0, "foot_skate_m_s": 0.002}},
        "codebooks": {"c00": {"usage": 0.8}, "c01": {"usage": 0.9}}, "semantic": {"teacher_space": {"cos": 0.98}},
        "skipped": {"count": 1, "clips": [{"key": "synthetic_0001"}]},
    }))  # fmt: skip
    gallery = {
        d_: {"R@1": ms(0.59), "R@3": ms(0.88), "R@10": ms(0.99), "MedR": ms(1.0)} for d_ in ("t2m", "m2t")
    }
    retrieval = {"model_id": "tmr-abc", "split": "test", "corpus": "/tmp/x/corpus", "text_store": "/tmp/x/t",
                 "num_clips": 129, "created": "2026-01-02T03:04:05+00:00",
                 "gallery": {"size": 32, "repeats": 30, "chance": {"R@1": 0.031, "R@3": 0.094}, **gallery},
                 "full": {"size": 129, "t2m": {"R@1": 0.32}, "m2t": {"R@1": 0.16}}}  # fmt: skip
    (d / "retrieval.json").write_text(json.dumps(retrieval))
    (d / "retrieval_teacher.json").write_text(json.dumps({**retrieval, "model_id": "tmr-teacher"}))
    row = {"FID": ms(0.1), "R@1": ms(0.2), "R@3": ms(0.36), "MedR": ms(5.6), "MM-Dist": ms(0.87),
           "Diversity": ms(1.2), "FootSkate_m_s": ms(0.058), "Jerk_m_s3": ms(564.0)}  # fmt: skip
    (d / "generator.json").write_text(json.dumps({
        "mode": "once", "repeats": 30, "split": "test", "model": {"dir": "/tmp/x/model", "model_id": "semoco-gen-1"},
        "codec": {"dir": "/tmp/x/codec", "codec_id": "semoco-abc"}, "evaluator": {"evaluator_id": "tmr-abc"},
        "results": {"overall": {"clips": 129, "captioned_clips": 129, "gallery_size": 32,
                                "rows": {"real": {**row, "R@3": ms(0.87), "FID": None}, "codec": row,
                                         "model": row, "null_text": {**row, "R@3": ms(0.076)}}}},
    }))  # fmt: skip
    # the metric names of evaluate-prediction's report (semoco-prediction-eval/1)
    pred_rows = {r: {"ADE_smpl22": 0.4, "FDE_smpl22": 0.7, "ADE_all77": 0.5} for r in
                 ("model", "model_consensus", "zero_velocity", "constant_velocity", "codec_ceiling")}  # fmt: skip
    (d / "prediction.json").write_text(json.dumps({
        "model_id": "semoco-gen-2", "codec_id": "semoco-abc", "corpus": "/tmp/x/corpus", "split": "test",
        "clips": 133, "protocol": {"samples": 20}, "sampling": {"temperature": 0.3},
        "results": {p: {"overall": {"windows": 133, **pred_rows}, "synthetic": {"windows": 124, **pred_rows}}
                    for p in ("clip_start", "inside")},
    }))  # fmt: skip
    (d / "coverage.json").write_text(json.dumps({
        "corpus": "/tmp/x/corpus", "split": "test", "sources": ["mocap"],
        "reference": {"split": "train", "poses": 196000}, "clips": [{"key": "mocap_1", "mean_mm": 90.0}],
        "overall": {"mean_mm": 108.9, "median_mm": 100.0, "p90_mm": 150.0, "frames": 5000},
    }))  # fmt: skip
    (d / "timings.md").write_text(
        "| stage | seconds |\n|---|---|\n| 2. corpus build | 31 |\n| total | 1473 |\n"
    )
    phases = {"sources": 1.0, "synthesize": 10.0, "import": 4.0, "retarget": 5.0, "umr": 30.0, "shards": 10.0}
    (d / "corpus_build.json").write_text(json.dumps({
        "format": "semoco-corpus-timings/1", "workers": 2, "items": 900, "wall_s": 29.46,
        "steps_wall_s": {"sources": 1.0, "import_loop": 18.0, "shards": 10.0}, "phase_s": phases,
        "phase_share": {k: v / 60.0 for k, v in phases.items()},
    }))  # fmt: skip
    return d


def test_extract_keeps_figures_ids_commit_and_date_only(tmp_path):
    reports = fabricated_reports(tmp_path / "reports")
    out = tmp_path / "results"
    written = results.extract(reports, out, commit="0123456789abcdef", date="2026-01-02")
    assert sorted(p.name for p in written) == ["corpus_build.json", "coverage.json", "evaluator.json",
                                               "generator.json", "prediction.json", "teacher.json", "timings.json",
                                               "tokenizer.json"]  # fmt: skip
    for path in written:
        text = path.read_text()
        assert "/tmp/x" not in text and "synthetic_0001" not in text and "mocap_1" not in text, path
        data = json.loads(text)
        assert data["commit"] == "0123456789abcdef" and data["date"] == "2026-01-02"
    tok = json.loads((out / "tokenizer.json").read_text())
    assert tok["codec_id"] == "semoco-abc" and tok["per_source"]["mocap"]["mpjpe22_mm"] == 120.7
    assert "per_recording" not in tok and tok["jerk_m_s3"] == {"reconstruction": 556.0, "ground_truth": 214.0}
    gen = json.loads((out / "generator.json").read_text())
    assert gen["rows"]["model"]["Jerk"] == {"mean": 564.0, "std": 0.01} and gen["rows"]["real"]["FID"] is None
    assert json.loads((out / "timings.json").read_text())["stages"][-1] == ["total", 1473]

    block = results.render_block(results.load(out))
    assert (
        "120.7 / 34.3 mm" in block and "0.360 / 0.870 / 0.076 (0.41x real)" in block and "24.6 min" in block
    )
    # the corpus stage's share of the demo (29 of 1,473 s) and each phase's
    assert "29 s with 2 workers, 2.0% of the demo" in block and "umr 30 s (50%)" in block, block
    page = results.render_page(results.load(out), [("bench_codec", {"frames_per_s": 129000.0})])
    assert "tmr-teacher" in page and "bench_codec" in page and "0.400 / 0.700" in page
    pred = json.loads((out / "prediction.json").read_text())
    assert pred["results"]["inside"]["model_consensus"] == {"ADE_22": 0.4, "FDE_22": 0.7, "ADE_77": 0.5}


def test_render_check_fails_on_a_stale_block(tmp_path):
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "README.md").write_text(f"# x\n\n{results.BEGIN}\nhand-typed 1.0 mm\n{results.END}\n")
    assert results.render(tmp_path, check=True) == 1
    assert results.render(tmp_path) == 0
    assert results.render(tmp_path, check=True) == 0
    assert "hand-typed" not in (tmp_path / "README.md").read_text()


# --- every documented command answers --help ---------------------------------------------------

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
WORD = re.compile(r"[a-z][a-z0-9-]*")


def documented_commands() -> dict[str, set[tuple[str, ...]]]:
    """``{program: {(subcommand words, ...)}}`` of every line in a fenced block that starts with a program."""
    found: dict[str, set[tuple[str, ...]]] = {p: set() for p in PROGRAMS}
    for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for block in FENCE.findall(page.read_text()):
            for line in block.splitlines():
                words = line.split()
                if not words or words[0] not in PROGRAMS:
                    continue
                sub = []
                for w in words[1:]:
                    if not WORD.fullmatch(w):
                        break
                    sub.append(w)
                found[words[0]].add(tuple(sub))
    return found


def entry_points() -> dict[str, str]:
    out = {}
    for pkg in ("shared-motion", "tokenizer", "generator"):
        out.update(tomllib.loads((REPO / pkg / "pyproject.toml").read_text())["project"]["scripts"])
    return out


DRIVER = """
import contextlib, importlib, io, json, sys
module, func = sys.argv[1].split(":")
main = getattr(importlib.import_module(module), func)
codes = {}
for words in json.loads(sys.argv[2]):
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            code = main([*words, "--help"])
    except SystemExit as e:
        code = e.code
    codes[" ".join(words)] = [code or 0, "usage:" in out.getvalue(), out.getvalue()[-400:]]
print(json.dumps(codes))
"""


@pytest.mark.parametrize("program", PROGRAMS)
def test_every_documented_command_answers_help(program):
    commands = sorted(documented_commands()[program])
    assert commands, f"no {program} command in README.md or docs/"
    target = entry_points()[program]
    # one interpreter per program: the CLIs import torch, so each --help in a process of its own is slow
    run = subprocess.run([sys.executable, "-c", DRIVER, target, json.dumps(commands)], capture_output=True,
                         text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    codes = json.loads(run.stdout.strip().splitlines()[-1])
    failed = {cmd: out for cmd, (code, _, out) in codes.items() if code != 0}
    assert not failed, f"{program}: documented commands whose --help fails: {failed}"
    for cmd, (_, usage, _) in codes.items():
        assert usage, f"{program} {cmd} --help printed no usage"


def test_the_readme_recipe_is_a_bash_block_of_documented_commands():
    readme = (REPO / "README.md").read_text()
    recipe = readme_recipe(readme)
    steps = [line for line in recipe.splitlines() if line.split()[:1] and line.split()[0] in PROGRAMS]
    assert len(steps) >= 15, steps
    for word in ("corpus build", "text cache", "retrieval fit", "tokenizer fit", "cache", "generator fit",
                 "sample", "evaluate"):  # fmt: skip
        assert word in recipe, word


def readme_recipe(readme: str) -> str:
    """The fenced bash block between ``<!-- recipe:begin -->`` and ``<!-- recipe:end -->``."""
    part = readme.split("<!-- recipe:begin -->", 1)[1].split("<!-- recipe:end -->", 1)[0]
    blocks = FENCE.findall(part)
    assert len(blocks) == 1, "the recipe is one fenced block"
    return blocks[0]


LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")


def test_relative_links_point_at_files_that_exist():
    for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for target, _ in LINK.findall(page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(REPO)}: link to a missing {target}"
