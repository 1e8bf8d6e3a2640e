"""End-to-end smoke run: the README's "Train on your own data" recipe, as written, on a tiny corpus.

The recipe is the fenced bash block of README.md between ``<!-- recipe:begin -->`` and
``<!-- recipe:end -->``; this test runs it with its optional variables set to a short run (40
synthetic clips, the hash text encoder, four steps per fit, small galleries), so the README's
commands cannot drift from what works. Each stage reads only the files the previous stages wrote
(no gradient or object crosses a stage boundary).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from semoco_generator.cli import main as generator_main
from semoco_motion.io.bvh import read_bvh
from semoco_motion.io.npz import load_motion
from semoco_tokenizer.cli import main as tokenizer_main

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
# the recipe's optional variables, set to a short run (README, "Train on your own data")
SHORT_RUN = {
    "SOURCES": "--source synthetic:40 --split 60:20:20 --shard-mb 1",
    "ENCODER": "hash:32",
    "FIT": "--trainer.max_steps 4 --trainer.val_check_interval 2 --data.batch_size 4",
    "RETRIEVAL_FIT": "--max-steps 4 --set data.batch_size=8 --set trainer.val_check_interval=2",
    "GALLERY": "8",
    "REPEATS": "2",
    "EVAL_MODE": "once",
}


def readme_recipe() -> str:
    readme = (REPO / "README.md").read_text()
    part = readme.split("<!-- recipe:begin -->", 1)[1].split("<!-- recipe:end -->", 1)[0]
    assert part.count("```bash") == 1, "the recipe is one fenced bash block"
    return part.split("```bash", 1)[1].split("```", 1)[0]


def run_recipe(out: Path) -> None:
    """The README recipe in bash (-e: the first failing command fails the run), the CLIs on PATH."""
    bin_dir = Path(sys.executable).parent
    if shutil.which("semoco-motion") is None:
        assert (bin_dir / "semoco-motion").exists(), "the console scripts are not installed"
    env = {**os.environ, **SHORT_RUN, "OUT": str(out), "HF_HUB_OFFLINE": "1",
           "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}  # fmt: skip
    run = subprocess.run(["bash", "-euo", "pipefail", "-c", readme_recipe()], cwd=out.parent, env=env,
                         capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-5000:]


def test_readme_recipe_from_corpus_to_generated_motion(tmp_path, capsys):
    out = tmp_path / "run"
    run_recipe(out)
    manifest = json.loads((out / "corpus/manifest.json").read_text())
    assert manifest["totals"]["motions"] == 40
    reports = out / "reports"
    assert json.loads((reports / "retrieval.json").read_text())["model_id"].startswith("tmr-")
    meta = json.loads((out / "packets/meta.json").read_text())
    assert meta["packet_rate"] == 12.5
    assert json.loads((reports / "tokenizer.json").read_text())["overall"]["mpjpe22_mm"] > 0
    generator_report = json.loads((reports / "generator.json").read_text())
    assert generator_report["results"]["overall"]["rows"]["model"]["R@3"] is not None

    codec, model, samples = out / "codec", out / "model", out / "samples"
    index = json.loads((samples / "index.json").read_text())
    assert [e["packets"] for e in index["samples"]] == [50]
    first = index["samples"][0]["files"]
    motion = load_motion(samples / first["motion"])
    assert motion.num_frames == 201 and motion.skeleton.num_joints == 77
    assert read_bvh(samples / first["bvh"]).num_frames == 201
    assert (samples / first["gif"]).stat().st_size > 0
    # the packets file decodes with the tokenizer's own command
    assert tokenizer_main(["decode", str(samples / first["packets"]), "--codec", str(codec),
                           "--out", str(tmp_path / "decoded.npz")]) == 0  # fmt: skip

    # bad input to `sample`: one line, status 2, nothing written
    (tmp_path / "empty.txt").write_text("# only a comment\n\n")
    other = tmp_path / "model_other_codec"
    other.mkdir()
    for f in model.iterdir():
        (other / f.name).write_bytes(f.read_bytes())
    meta = json.loads((other / "config.json").read_text())
    meta["codec"]["id"] = "semoco-0000000000000000"
    (other / "config.json").write_text(json.dumps(meta))
    base = ["sample", "--codec", str(codec), "--out", str(tmp_path / "bad_out")]
    for argv, words in [
        ([*base, "--model", str(model), "--prompts", str(tmp_path / "missing.txt")], "missing.txt"),
        ([*base, "--model", str(model), "--prompts", str(tmp_path / "empty.txt")], "no prompts"),
        ([*base, "--model", str(model), "--text", "   "], "empty"),
        ([*base, "--model", str(model), "--text", "a person walks", "--seconds", "0.05"], "seconds 0.05"),
        ([*base, "--model", str(model), "--text", "a person walks", "--seconds", "900"], "seconds 900"),
        ([*base, "--model", str(other), "--text", "a person walks"], "semoco-0000000000000000"),
        (
            [*base, "--model", str(model), "--text", "a person walks", "--text-encoder", "hash:16"],
            "text encoder",
        ),
    ]:
        capsys.readouterr()
        assert generator_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], err
        assert not (tmp_path / "bad_out").exists()

    # the three packages installed non-editable (wheels built from the source folders) run `sample` on their own
    venv = install_non_editable(tmp_path / "venv")
    out = tmp_path / "samples_installed"
    run = subprocess.run([str(venv / "bin" / "python"), "-m", "semoco_generator.cli", "sample", "--model", str(model), "--codec",
                          str(codec), "--text", "a person walks forward", "--seconds", "2", "--seed", "5",
                          "--out", str(out)], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""})  # fmt: skip
    assert run.returncode == 0, run.stderr
    installed = json.loads((out / "index.json").read_text())
    assert installed["samples"][0]["packets"] == 25


def install_non_editable(venv: Path) -> Path:
    """A fresh venv holding wheels built from the three source folders (not editable).

    The wheels are built with ``pip wheel --no-deps`` (which installs nothing) and unpacked into the
    new venv's site-packages; the third-party dependencies come from this interpreter's
    site-packages through a ``.pth`` line (a plain folder on sys.path, so the editable finders of
    the development install stay inactive and pip never touches the development venv). The full
    install from the registries (README, "Install") takes minutes, too long for every test run.
    """
    import zipfile

    wheels = venv.parent / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(wheels), str(REPO / "shared-motion"), str(REPO / "tokenizer"), str(REPO / "generator")],
                   check=True, cwd=venv.parent, capture_output=True)  # fmt: skip
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    site.mkdir(parents=True, exist_ok=True)
    built = sorted(wheels.glob("semoco_*.whl"))
    assert len(built) == 3, built
    for wheel in built:
        with zipfile.ZipFile(wheel) as z:
            z.extractall(site)
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import semoco_generator, semoco_tokenizer; "
                            "print(semoco_generator.__file__, semoco_tokenizer.__file__)"],
                           capture_output=True, text=True, check=True, env={**os.environ, "PYTHONPATH": ""})  # fmt: skip
    assert str(REPO) not in where.stdout and str(venv) in where.stdout, where.stdout
    return venv
