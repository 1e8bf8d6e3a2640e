"""End-to-end smoke run: every stage of the README's pipeline, through its command line, on a tiny corpus.

Each stage reads only the files the previous stages wrote (architecture.md: no
gradient or object crosses a stage boundary).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from semoco_generator.cli import main as generator_main
from semoco_motion.cli import main as motion_main
from semoco_motion.io.bvh import read_bvh
from semoco_motion.io.npz import load_motion
from semoco_tokenizer.cli import main as tokenizer_main

pytestmark = pytest.mark.slow


def test_corpus_to_packets_to_generated_motion(tmp_path, capsys):
    corpus, feats, reports = tmp_path / "corpus", tmp_path / "textfeats", tmp_path / "reports"
    assert motion_main(["corpus", "build", "--source", "synthetic:40", "--out", str(corpus), "--split", "60:20:20",
                        "--shard-mb", "1", "--quiet"]) == 0  # fmt: skip
    manifest = json.loads((corpus / "manifest.json").read_text())
    assert manifest["totals"]["motions"] == 40

    assert (
        motion_main(["text", "cache", "--corpus", str(corpus), "--encoder", "hash:32", "--out", str(feats)])
        == 0
    )
    assert motion_main(["retrieval", "fit", "--config", "tiny", "--corpus", str(corpus), "--text-store", str(feats),
                        "--out", str(tmp_path / "tmr"), "--max-steps", "4", "--set", "data.batch_size=8",
                        "--set", "trainer.val_check_interval=2"]) == 0  # fmt: skip
    teacher = tmp_path / "teacher"
    assert (
        motion_main(
            ["retrieval", "export", str(tmp_path / "tmr/checkpoints/best.ckpt"), "--out", str(teacher)]
        )
        == 0
    )
    assert motion_main(["retrieval", "evaluate", "--model", str(teacher), "--corpus", str(corpus), "--split", "test",
                        "--text-store", str(feats), "--out", str(reports / "retrieval.json"),
                        "--gallery-size", "8", "--repeats", "2"]) == 0  # fmt: skip
    assert json.loads((reports / "retrieval.json").read_text())["model_id"].startswith("tmr-")

    run = tmp_path / "tok"
    logger = json.dumps({"class_path": "lightning.pytorch.loggers.CSVLogger",
                         "init_args": {"save_dir": str(run), "name": "tiny"}})  # fmt: skip
    assert tokenizer_main(["fit", "--config", "tiny", "--data.corpus_dir", str(corpus), "--model.teacher_dir",
                           str(teacher), "--trainer.max_steps", "4", "--trainer.val_check_interval", "2",
                           "--data.batch_size", "8", "--trainer.default_root_dir", str(run),
                           "--trainer.logger", logger]) in (0, None)  # fmt: skip
    best = sorted(run.glob("tiny/version_*/checkpoints/best-*.ckpt"))[-1]
    codec = tmp_path / "codec"
    assert tokenizer_main(["export", str(best), "--out", str(codec)]) == 0
    assert (
        tokenizer_main(
            ["cache", "--codec", str(codec), "--corpus", str(corpus), "--out", str(tmp_path / "packets")]
        )
        == 0
    )
    meta = json.loads((tmp_path / "packets/meta.json").read_text())
    assert meta["packet_rate"] == 12.5
    assert tokenizer_main(["evaluate", "--codec", str(codec), "--corpus", str(corpus), "--split", "test",
                           "--teacher", str(teacher), "--out", str(reports / "tokenizer.json")]) == 0  # fmt: skip
    report = json.loads((reports / "tokenizer.json").read_text())
    assert report["overall"]["mpjpe22_mm"] > 0

    # the generator half reads only packets/, textfeats/ and codec/
    gen = tmp_path / "gen"
    gen_model = json.dumps({"width": 32, "layers": 1, "heads": 2, "kv_heads": 1, "head_dim": 16, "ffn": 64,
                            "depth_width": 32, "depth_layers": 1, "depth_heads": 2, "depth_kv_heads": 1,
                            "depth_ffn": 64})  # fmt: skip
    gen_logger = json.dumps({"class_path": "lightning.pytorch.loggers.CSVLogger",
                             "init_args": {"save_dir": str(gen), "name": "tiny"}})  # fmt: skip
    assert generator_main(["fit", "--config", "tiny", "--data.packet_dir", str(tmp_path / "packets"),
                           "--data.text_store", str(feats), "--model.generator", gen_model,
                           "--data.batch_size", "4", "--trainer.max_steps", "4", "--trainer.val_check_interval", "2",
                           "--trainer.default_root_dir", str(gen), "--trainer.logger", gen_logger]) == 0  # fmt: skip
    best = sorted(gen.glob("tiny/version_*/checkpoints/best-*.ckpt"))[-1]
    model = tmp_path / "model"
    assert generator_main(["export", str(best), "--out", str(model)]) == 0
    samples = tmp_path / "samples"
    assert generator_main(["sample", "--model", str(model), "--codec", str(codec), "--text", "a person walks forward",
                           "--seconds", "2", "--num-samples", "2", "--seed", "5", "--out", str(samples)]) == 0  # fmt: skip
    index = json.loads((samples / "index.json").read_text())
    assert [e["packets"] for e in index["samples"]] == [25, 25]
    first = index["samples"][0]["files"]
    motion = load_motion(samples / first["motion"])
    assert motion.num_frames == 101 and motion.skeleton.num_joints == 77
    assert read_bvh(samples / first["bvh"]).num_frames == 101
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


REPO = Path(__file__).resolve().parents[2]


def install_non_editable(venv: Path) -> Path:
    """A fresh venv holding wheels built from the three source folders (not editable).

    The wheels are built with ``pip wheel --no-deps`` (which installs nothing) and unpacked into the
    new venv's site-packages; the third-party dependencies come from this interpreter's
    site-packages through a ``.pth`` line (a plain folder on sys.path, so the editable finders of
    the development install stay inactive and pip never touches the development venv). The full
    install from the registries (``pip install torch==2.13.0 ./shared-motion ./tokenizer
    ./generator``, README) takes minutes, too long for every test run.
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
