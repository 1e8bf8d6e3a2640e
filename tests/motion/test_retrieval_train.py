"""Retrieval training on a tiny fake corpus: loss falls, export reloads exactly, evaluate, DDP."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval import RetrievalModel
from semoco_motion.retrieval.cli import main as retrieval_main
from semoco_motion.retrieval.data import RetrievalDataModule
from semoco_motion.retrieval.fit import fit, load_config
from semoco_motion.retrieval.module import RetrievalModule
from semoco_motion.text import HashTextEncoder, TextStoreMismatchError, build_text_store
from semoco_motion.text.store import TextFeatureStore
from tests.motion.test_retrieval_data import ACTIONS, write_fake_corpus

ACTIONS6 = ["walk_forward", "jump", "squat", "wave_right", "turn_left", "kick_left"]
MODEL = {"latent_dim": 32, "num_layers": 1, "decoder_layers": 1, "num_heads": 2, "ff_dim": 64, "dropout": 0.0}
FAST = [
    "threads=1",
    "model.latent_dim=32",
    "model.num_layers=1",
    "model.decoder_layers=1",
    "model.num_heads=2",
    "model.ff_dim=64",
    "data.batch_size=6",
    "data.max_seconds=1.0",
    "optim.warmup_steps=1",
    "trainer.val_check_interval=3",
    "trainer.log_every_n_steps=1",
]


@pytest.fixture(autouse=True)
def one_thread():
    # Tiny models on a shared CPU: intra-op threads only wait for each other.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("retrieval")
    corpus = write_fake_corpus(
        root / "corpus", {"train": 3, "val": 1, "test": 1}, ACTIONS6, seconds=(1.0, 1.6)
    )
    build_text_store([c for a in ACTIONS6 for c in ACTIONS[a]], HashTextEncoder(16), root / "text")
    return corpus, root / "text"


def test_loss_falls_on_a_fake_corpus(corpus: tuple[Path, Path]) -> None:
    torch.manual_seed(0)
    dm = RetrievalDataModule(*corpus, {"batch_size": 18, "max_seconds": 1.0})
    dm.setup("fit")
    module = RetrievalModule(model={**MODEL, "text_width": 16, "text_encoder_id": dm.store.encoder_id})
    module.model.set_feature_stats(dm.stats.mean, dm.stats.std, dm.stats.count)
    module.log = lambda *args, **kwargs: None
    opt = torch.optim.AdamW(module.parameters(), lr=2e-3)
    losses = []
    for _ in range(30):
        # Each epoch is one batch of all 18 clips, with fresh random crops and captions.
        (batch,) = list(dm.train_dataloader())
        loss = module.training_step(batch, 0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < 0.85 * first, losses


def test_datamodule_refuses_a_foreign_store(corpus: tuple[Path, Path]) -> None:
    with pytest.raises(TextStoreMismatchError, match="hash:16@tokens-v1"):
        RetrievalDataModule(*corpus, expected_encoder_id="minilm:all-MiniLM-L6-v2@abc")


def test_fit_export_evaluate(
    corpus: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = load_config("tiny", [*FAST, "trainer.max_steps=6", "trainer.log_every_n_steps=2"])
    result = fit(cfg, *corpus, tmp_path / "run")
    assert (
        result["steps"] == 6 and Path(result["best"]).name == "best.ckpt" and Path(result["last"]).is_file()
    )
    assert json.loads((tmp_path / "run" / "fit.json").read_text())["steps"] == 6
    assert "never validated" not in capsys.readouterr().err  # 6 steps validated every 3
    # the loss breakdown is logged on the steps the CSV logger writes (every second one), and only there
    with open(tmp_path / "run" / "logs" / "version_0" / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if r.get("train/loss")]
    assert [int(r["step"]) for r in rows] == [1, 3, 5]
    assert all(r["train/recon"] and r["train/contrastive"] and r["train/temperature"] for r in rows)

    assert retrieval_main(["export", result["last"], "--out", str(tmp_path / "model")]) == 0
    exported = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    model = RetrievalModel.from_pretrained(tmp_path / "model")
    assert model.model_id == exported["model_id"]
    meta = json.loads((tmp_path / "model" / "config.json").read_text())
    assert meta["text_encoder_id"] == "hash:16@tokens-v1" and len(meta["feature_stats"]["mean"]) == 186
    assert meta["training"]["global_step"] == 6 and meta["training"]["seed"] == 3407

    ckpt = torch.load(result["last"], map_location="cpu", weights_only=True)
    module = RetrievalModule(**ckpt["hyper_parameters"])
    module.load_state_dict(ckpt["state_dict"])
    clips = [torch.randn(40, 77, 3) * 0.1 + torch.tensor([0.0, 1.0, 0.0]), torch.randn(64, 77, 3) * 0.1 + 1.0]
    assert torch.equal(model.embed_motion(clips), module.model.embed_motion(clips))
    store = TextFeatureStore(corpus[1])
    feats, mask = store.batch(["a person jumps up and down", "someone does a squat"])
    assert torch.equal(model.embed_text(feats, mask), module.model.embed_text(feats, mask))

    report_path = tmp_path / "report.json"
    args = [
        "evaluate",
        "--model",
        str(tmp_path / "model"),
        "--corpus",
        str(corpus[0]),
        "--split",
        "test",
        "--text-store",
        str(corpus[1]),
        "--out",
        str(report_path),
        "--gallery-size",
        "4",  # galleries hold distinct clips: the 6 test clips fill one of 4
        "--repeats",
        "3",
    ]
    assert retrieval_main(args) == 0
    report = json.loads(report_path.read_text())
    assert report["model_id"] == model.model_id and report["num_clips"] == 6 and report["num_captions"] == 12
    assert set(report["gallery"]["t2m"]) == {"R@1", "R@2", "R@3", "R@5", "R@10", "MedR"}
    assert report["gallery"]["t2m"]["R@1"]["n"] == 3 and report["gallery"]["chance"]["R@1"] == 1 / 4
    assert report["full"]["size"] == 6  # ranks among distinct clips

    foreign = tmp_path / "foreign"
    build_text_store(["a person jumps up and down"], HashTextEncoder(8), foreign)
    capsys.readouterr()
    # a user error: status 2 and one line naming the store (semoco_motion.errors.run_cli)
    assert retrieval_main([*args[:7], "--text-store", str(foreign), "--out", str(report_path)]) == 2
    assert f"error: text store {foreign}" in capsys.readouterr().err
    with pytest.raises(MotionInputError, match="unknown config sections"):
        load_config("tiny", ["modle.latent_dim=8"])
    # YAML 1.1 reads 2e-3 as a string; on the command line it is a number
    cfg = load_config("tiny", ["optim.lr=2e-3", "data.batch_size=8", "model.attention_dropout=null"])
    assert cfg["optim"]["lr"] == 2e-3 and cfg["data"]["batch_size"] == 8
    assert cfg["model"]["attention_dropout"] is None


def test_bad_fit_config_is_a_one_line_user_error(
    corpus: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A config that is not YAML, an optimiser setting or Trainer argument refused before training:
    status 2, one line, nothing written."""
    (tmp_path / "bad.yaml").write_text("trainer: [unclosed\n")
    out = tmp_path / "run"
    base = ["fit", "--corpus", str(corpus[0]), "--text-store", str(corpus[1]), "--out", str(out)]
    cases = [
        (["--config", str(tmp_path / "bad.yaml")], ("bad.yaml: not YAML",)),
        (["--config", "tiny", "--set", "optim.lr=-1"], ("optim.lr -1",)),
        (["--config", "tiny", "--set", "optim.betas=[a,b]"], ("optim.betas", "two numbers")),
        (["--config", "tiny", "--set", "trainer.profiler=nonsense"], ("trainer section", "profiler")),
        (["--config", "tiny", "--set", "trainer.nope=1"], ("trainer section", "'nope'")),
    ]
    for args, expected in cases:
        capsys.readouterr()
        assert retrieval_main([*base, *args, "--set", "threads=1"]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error: " in err[0] and all(e in err[0] for e in expected), (expected, err)
        assert not out.exists(), args


@pytest.mark.slow
def test_ddp_two_cpu_processes(corpus: tuple[Path, Path], tmp_path: Path) -> None:
    overrides = [
        *FAST,
        "trainer.strategy=ddp",
        "trainer.devices=2",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "data.batch_size=4",
    ]
    cmd = [
        sys.executable,
        "-m",
        "semoco_motion.retrieval.cli",
        "fit",
        "--config",
        "tiny",
        "--corpus",
        str(corpus[0]),
        "--text-store",
        str(corpus[1]),
        "--out",
        str(tmp_path / "ddp"),
    ]
    for item in overrides:
        cmd += ["--set", item]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((tmp_path / "ddp" / "fit.json").read_text())
    assert result["steps"] == 2
    log = proc.stdout + proc.stderr
    assert "distributed_backend=gloo" in log and "Starting with 2 processes" in log
