"""Generator training: configs, the step, fit through the CLI, exact resume, two-process DDP."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import torch
import yaml

from semoco_generator.models import DualAxisLM
from semoco_generator.train.data import PacketDataModule
from semoco_generator.train.lightning_cli import BUILTIN_CONFIGS, config_path
from semoco_generator.train.losses import PAPER_LEVEL_WEIGHTS, generator_loss
from semoco_generator.train.module import GeneratorModule, build_generator_config

from .conftest import CODEBOOK, TEXT_WIDTH, TINY_MODEL, default_clips, fit_args, write_packet_cache

REPO = Path(__file__).resolve().parents[2]


def _yaml(name: str) -> dict:
    return yaml.safe_load(config_path(name).read_text())


@pytest.mark.parametrize(("name", "count"), [("lite", 188.0e6), ("base", 391.1e6)])
def test_paper_configs_match_the_paper(name, count):
    cfg = _yaml(name)
    assert cfg["seed_everything"] == 3407
    m, d, t = cfg["model"], cfg["data"], cfg["trainer"]
    assert (m["lr"], m["weight_decay"], m["betas"], m["warmup_steps"]) == (2e-4, 0.01, [0.9, 0.95], 4000)
    assert m["loss"]["lambda_code_ramp_steps"] == 5000 and m["generator"]["null_text_prob"] == 0.1
    assert (d["batch_size"], d["max_packets"], d["max_text_tokens"]) == (32, 300, 64)
    assert (t["precision"], t["strategy"], t["max_steps"], t["gradient_clip_val"]) == (
        "bf16-mixed",
        "ddp",
        100_000,
        1.0,
    )
    assert any(c["class_path"].endswith("ProgressLog") for c in t["callbacks"])
    # the paper's 2,048-D Flan-T5-XL features and 16 x 1,024 codebooks
    config = build_generator_config(m["preset"], m["generator"], [1024] * 16, 2048, 64)
    with torch.device("meta"):
        model = DualAxisLM(config)
    assert model.count_parameters() == pytest.approx(count, rel=0.005)


def _checkpoints(trainer: dict) -> list[dict]:
    return [c["init_args"] for c in trainer["callbacks"] if c["class_path"].endswith("ModelCheckpoint")]


@pytest.mark.parametrize(("name", "processes", "global_batch"), [("lite", 1, 32), ("base", 2, 64)])
def test_paper_configs_pin_the_training_layout(name, processes, global_batch):
    # tab:sup-generator-training: 1 (Lite) / 2 (Base) processes, global batch 32 / 64, no accumulation,
    # validation every 1,000 steps, a checkpoint every 5,000
    cfg = _yaml(name)
    t, d = cfg["trainer"], cfg["data"]
    assert t["devices"] == processes and t["num_nodes"] == 1 and t["accumulate_grad_batches"] == 1
    assert t["devices"] * t["num_nodes"] * d["batch_size"] * t["accumulate_grad_batches"] == global_batch
    assert t["val_check_interval"] == 1000 and t["check_val_every_n_epoch"] is None
    best, periodic = _checkpoints(t)
    assert best["monitor"] == "val_loss" and best["save_top_k"] == 1
    assert periodic["every_n_train_steps"] == 5000 and periodic["save_top_k"] == -1
    assert periodic.get("monitor") is None and periodic["filename"] != best["filename"]
    assert d["caption_sampling"] == "pairs"  # the paper's
    # the documented fallback on fewer GPUs is named in the config
    assert "accumulate_grad_batches" in config_path(name).read_text().split("devices:")[0]


@pytest.mark.parametrize("name", ["predictor_lite", "predictor_base"])
def test_predictor_configs_validate_and_checkpoint_as_the_generator(name):
    t = _yaml(name)["trainer"]
    assert t["val_check_interval"] == 1000
    best, periodic = _checkpoints(t)
    assert best["monitor"] == "val_loss" and (periodic["every_n_train_steps"], periodic["save_top_k"]) == (
        5000,
        -1,
    )
    assert "silent" in config_path(name).read_text()


def test_tiny_config_scales_the_schedule_to_its_length():
    cfg = _yaml("tiny")
    steps = cfg["trainer"]["max_steps"]
    # the paper's shares of its 100,000 steps: 4 % warm-up, 5 % lambda_code ramp
    assert cfg["model"]["warmup_steps"] == pytest.approx(0.04 * steps, abs=1)
    assert cfg["model"]["loss"]["lambda_code_ramp_steps"] == pytest.approx(0.05 * steps, abs=1)
    assert cfg["trainer"]["accelerator"] == "cpu" and cfg["data"]["num_workers"] == 0
    assert cfg["data"]["caption_sampling"] == "per_clip"  # the demo keeps its draw until chosen on val
    assert {"lite", "base", "tiny"} <= set(BUILTIN_CONFIGS)
    build_generator_config("tiny", cfg["model"]["generator"], [64] * 16, 384, 64)


def test_build_config_takes_the_data_sizes():
    c = build_generator_config("tiny", {"width": 32}, [CODEBOOK] * 16, TEXT_WIDTH, 32)
    assert c.codebook_sizes == (CODEBOOK,) * 16 and c.text_dim == TEXT_WIDTH and c.max_text_tokens == 32
    with pytest.raises(ValueError, match="preset"):
        build_generator_config("huge")
    with pytest.raises(ValueError, match="generator config: unknown config keys"):
        build_generator_config("tiny", {"widht": 3})


def _module(**kw) -> GeneratorModule:
    generator = {**TINY_MODEL, **kw.pop("generator", {})}
    return GeneratorModule("tiny", generator, [CODEBOOK] * 16, TEXT_WIDTH, 64, **kw)


def test_training_loss_falls_and_the_step_calls_the_module(packets, text_store, monkeypatch):
    torch.manual_seed(0)
    dm = PacketDataModule(str(packets), str(text_store), batch_size=8)
    module = _module(loss={"lambda_code_ramp_steps": 0})
    batch = next(iter(dm.train_dataloader()))
    calls = []
    forward = GeneratorModule.forward

    def spy(self, inputs):
        calls.append(inputs.drop_text)
        return forward(self, inputs)

    monkeypatch.setattr(GeneratorModule, "forward", spy)
    opt = torch.optim.AdamW(module.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        out = module._outputs(batch, train=True)
        loss = generator_loss(out, batch, 100, module.loss_weights)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert len(calls) == 30  # the step goes through the module's own forward (the wrapped call under DDP)
    # rows without a caption always lose their text
    assert all(bool(d[~batch["has_text"]].all()) for d in calls)
    assert losses[-1] < 0.6 * losses[0]


def test_null_text_draws_follow_the_probability():
    torch.manual_seed(0)
    module = _module(generator={"null_text_prob": 0.25})
    has_text = torch.ones(4000, dtype=torch.bool)
    has_text[:100] = False
    drop = module.drop_text({"has_text": has_text}, train=True)
    assert bool(drop[:100].all()) and abs(float(drop[100:].float().mean()) - 0.25) < 0.03
    assert torch.equal(module.drop_text({"has_text": has_text}, train=False), ~has_text)


def test_fit_writes_checkpoints_with_the_resume_state(tiny_run):
    ckpt = torch.load(tiny_run["last"], map_location="cpu", weights_only=True)
    position = ckpt["PacketDataModule"]
    assert position["batches"] == 6 and position["positions"]["0"]["0"][1] > 0
    entry = ckpt["semoco_generator"]
    assert entry["rng"][0]["torch"].dtype == torch.uint8
    assert entry["data"]["codec_id"] == position["codec_id"]
    assert entry["data"]["text_encoder"]["width"] == TEXT_WIDTH
    assert entry["generator_config"]["codebook_sizes"] == [CODEBOOK] * 16  # from meta.json
    assert entry["loss_weights"]["level_weights"] == list(PAPER_LEVEL_WEIGHTS)
    metrics = tiny_run["cli"].trainer.callback_metrics
    assert math.isfinite(float(metrics["val_loss"]))
    for key in (
        "train/semantic",
        "train/code",
        "train/eos",
        "train/acc/eos",
        "train/ce/kin15",
        "val/acc/kin01",
    ):
        assert key in metrics, key
    # the loss breakdown is logged only on the steps the logger writes (writes_step_logs), and it
    # is written on every one of them: steps 2, 4 and 6 of 6, logged every 2
    rows = list(csv.DictReader(next(tiny_run["root"].rglob("metrics.csv")).open()))
    written = [r for r in rows if r["train/loss"]]
    assert [int(r["step"]) for r in written] == [1, 3, 5]
    assert all(r["train/ce/kin15"] and r["train/semantic"] for r in written)
    assert tiny_run["best"].is_file() and tiny_run["best"].name.startswith("best-")


def _fit(
    packets: Path,
    store: Path,
    root: Path,
    max_steps: int,
    ckpt_path: Path | None = None,
    every: int = 0,
    caption_sampling: str = "per_clip",
):
    L.seed_everything(3407, verbose=False)
    # null text at 0.5: the resumed run must continue the random stream too
    module = _module(
        generator={"null_text_prob": 0.5}, lr=3e-3, warmup_steps=2, loss={"lambda_code_ramp_steps": 4}
    )
    dm = PacketDataModule(
        str(packets), str(store), batch_size=3, shuffle_buffer=8, caption_sampling=caption_sampling
    )
    callbacks = []
    if every:
        callbacks.append(L.pytorch.callbacks.ModelCheckpoint(dirpath=root / "ckpt", every_n_train_steps=every,
                                                             save_top_k=-1, filename="step{step}",
                                                             auto_insert_metric_name=False))  # fmt: skip
    trainer = L.Trainer(max_steps=max_steps, accelerator="cpu", devices=1, logger=False, callbacks=callbacks,
                        enable_checkpointing=bool(every), limit_val_batches=0, enable_progress_bar=False,
                        enable_model_summary=False, deterministic=True, default_root_dir=root)  # fmt: skip
    trainer.fit(module, datamodule=dm, ckpt_path=None if ckpt_path is None else str(ckpt_path))
    return module, dm


@pytest.mark.parametrize("caption_sampling", ["per_clip", "pairs"])
def test_resume_continues_exactly(packets, text_store, tmp_path, caption_sampling):
    # per_clip: 14 clips in batches of 3 over two shards: 6 batches an epoch; pairs: one example per
    # caption, more batches an epoch. Steps 1-4 stop mid-epoch, the rest cross into epoch 1.
    dm = PacketDataModule(str(packets), str(text_store), batch_size=3, caption_sampling=caption_sampling)
    per_epoch = len(list(dm._stream("train", True).plan_epoch(0)))
    n, m = 4, per_epoch - 4 + 3
    straight, dm_a = _fit(
        packets, text_store, tmp_path / "a", n + m, every=n, caption_sampling=caption_sampling
    )
    ckpt = tmp_path / "a" / "ckpt" / f"step{n}.ckpt"
    assert ckpt.is_file()
    resumed, dm_b = _fit(
        packets, text_store, tmp_path / "b", n + m, ckpt_path=ckpt, caption_sampling=caption_sampling
    )
    a, b = straight.model.state_dict(), resumed.model.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert dm_a._positions == dm_b._positions and dm_b._positions[0][0] == 1
    # and the resumed run is not trivially the same as a fresh one
    fresh, _ = _fit(packets, text_store, tmp_path / "c", m)
    assert not all(torch.equal(a[k], v) for k, v in fresh.model.state_dict().items())


def test_fit_refuses_packets_of_another_codec(packets, text_store, tmp_path, capsys):
    from semoco_generator.cli import main

    args = fit_args(packets, text_store, tmp_path / "run", 2)
    assert main(["fit", *args, "--data.codec_id", "semoco-elsewhere"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "semoco-elsewhere" in err[0] and "semoco-test0000codec0" in err[0]
    assert not (tmp_path / "run").exists()


def test_bad_fit_arguments_are_one_line_user_errors(packets, text_store, tmp_path, capsys):
    """What the Trainer or the optimiser refuse before training starts, and a parse error: status 2,
    one line, nothing written (the codec's fit test covers the other cases of the shared CLI)."""
    from semoco_generator.cli import main

    args = fit_args(packets, text_store, tmp_path / "run", 2)
    for extra, expected in [
        (["--trainer.profiler", "nonsense"], "profiler"),
        (["--model.betas", "[0.9, 1.5]"], "model.betas"),
        (["--trainer.max_steps", "abc"], '"trainer.max_steps"'),
    ]:
        capsys.readouterr()
        assert main(["fit", *args, *extra]) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("semoco-generator: error: ") and expected in err[0], err
        assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_ddp_two_cpu_processes(text_store, tmp_path):
    # packets written as two train shards, one per process
    packets = write_packet_cache(tmp_path / "packets", default_clips(), shards_per_split={"train": 2})
    root = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "semoco_generator.cli", "fit", *fit_args(packets, text_store, root, 3),
           "--trainer.strategy", "ddp", "--trainer.devices", "2"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    log = proc.stdout + proc.stderr
    assert "distributed_backend=gloo" in log and "2 processes" in log
    last = next(root.rglob("last.ckpt"))
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 3 and ckpt["PacketDataModule"]["world_size"] == 2
    positions = ckpt["PacketDataModule"]["positions"]
    # each rank reads one shard of 7 clips, 2 batches of at most 4 an epoch: 3 steps end in epoch 1
    assert set(positions) == {"0", "1"} and all(p["0"][:2] == [1, 1] for p in positions.values())
    assert len(ckpt["semoco_generator"]["rng"]) == 2
    json.dumps(ckpt["PacketDataModule"])  # plain data


def test_validate_a_checkpoint(tiny_run, packets, text_store, tmp_path):
    from semoco_generator.train.lightning_cli import run_lightning

    args = fit_args(packets, text_store, tmp_path / "val", 6)
    cli = run_lightning("validate", [*args, "--ckpt_path", str(tiny_run["best"])])
    value = float(cli.trainer.callback_metrics["val_loss"])
    assert value == pytest.approx(
        float(tiny_run["cli"].trainer.checkpoint_callback.best_model_score), rel=1e-5
    )
