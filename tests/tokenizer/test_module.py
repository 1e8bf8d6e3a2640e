"""Codec training: configs, schedule, the loss falls, resuming continues exactly, paper-scale size."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import torch
import yaml

from semoco_motion.skeleton import get_skeleton
from semoco_motion.train.schedule import warmup_cosine
from semoco_tokenizer.models import CodecConfig, SeMoCo
from semoco_tokenizer.train.cli import BUILTIN_CONFIGS, config_path
from semoco_tokenizer.train.data import CodecDataModule, target_joints, teacher_inputs
from semoco_tokenizer.train.losses import CodecLoss
from semoco_tokenizer.train.module import SeMoCoModule, build_codec_config

from .conftest import FAST, TEACHER_WIDTH, tiny_logger

REPO = Path(__file__).resolve().parents[2]


def test_build_codec_config_presets_and_overrides():
    assert build_codec_config("paper") == CodecConfig.paper()
    c = build_codec_config(
        "tiny", {"quantizer": "single_chain", "semantic_levels": [0, 1], "loss": {"semantic": 0.3}}
    )
    assert c.quantizer == "single_chain" and c.semantic_levels == (0, 1) and c.width == 64
    assert c.loss.semantic == 0.3 and c.loss.velocity == 0.5  # partial loss overrides keep the others
    with pytest.raises(ValueError, match="codec config: unknown config keys"):
        build_codec_config("tiny", {"widht": 3})
    with pytest.raises(ValueError, match="preset"):
        build_codec_config("huge")


def test_warmup_then_cosine():
    f = [warmup_cosine(s, 500, 100_000) for s in (0, 249, 499, 500, 50_250, 100_000)]
    assert f[0] == pytest.approx(1 / 500) and f[1] == pytest.approx(0.5) and f[2] == 1.0
    assert f[3] == pytest.approx(1.0) and f[4] == pytest.approx(0.5) and f[5] == pytest.approx(0.0, abs=1e-12)
    assert warmup_cosine(100_000, 500, 100_000, min_ratio=0.1) == pytest.approx(0.1)


def _yaml(name: str) -> dict:
    return yaml.safe_load(config_path(name).read_text())


def test_paper_config_builds_on_meta_with_the_reported_size():
    cfg = _yaml("semoco")
    assert cfg["seed_everything"] == 3407
    assert (cfg["data"]["batch_size"], cfg["trainer"]["devices"], cfg["trainer"]["strategy"]) == (
        1024,
        8,
        "ddp",
    )
    assert cfg["trainer"]["precision"] == "bf16-mixed" and cfg["trainer"]["gradient_clip_val"] == 1.0
    m = cfg["model"]
    assert (m["weight_decay"], m["betas"], m["warmup_steps"]) == (1e-4, [0.9, 0.95], 500)
    config = build_codec_config(m["preset"], m["codec"])
    with torch.device("meta"):
        model = SeMoCo(config)
    # reference.md: about 22.9M including the 16 x 1024 x 512 codebook buffers
    assert model.count_parameters() == pytest.approx(22.9e6, rel=0.005)
    assert config.bitrate == 2000 and config.num_codes == 16


def test_ablation_configs_match_the_paper_config_except_the_codec():
    def strip(c: dict) -> dict:
        c = yaml.safe_load(yaml.safe_dump(c))
        c["model"].pop("codec")
        c["trainer"].pop("default_root_dir")
        c["trainer"]["logger"]["init_args"].pop("name")
        return c

    ref = strip(_yaml("semoco"))
    variants = {
        n: build_codec_config("paper", _yaml(n)["model"]["codec"]) for n in BUILTIN_CONFIGS if n != "tiny"
    }
    for name in variants:
        assert strip(_yaml(name)) == ref, name
    assert (variants["single_chain"].quantizer, variants["single_chain"].semantic_loss) == (
        "single_chain",
        False,
    )
    assert (
        variants["single_chain_sem_l0"].semantic_levels == (0,)
        and variants["single_chain_sem_l0"].semantic_loss
    )
    assert variants["single_chain_sem_l01"].semantic_levels == (0, 1)
    assert (variants["split_nosem"].quantizer, variants["split_nosem"].semantic_loss) == ("split", False)
    assert variants["semoco"] == CodecConfig.paper()


def test_teacher_reads_the_64_frames_the_records_describe(tiny_corpus):
    dm = CodecDataModule(str(tiny_corpus), batch_size=4, with_joints=True)
    batch = next(iter(dm.train_dataloader()))
    joints, weight = teacher_inputs(batch)
    assert joints.shape == (4, 64, 77, 3) and torch.equal(joints, batch["joints"][:, 1:65])
    assert torch.all(weight == (batch["lengths"] == 64).float())
    # frame `start` (not fed to the teacher) is the window origin
    assert torch.allclose(batch["joints"][:, 0, 0, [0, 2]], torch.zeros(4, 2))


def test_the_loss_takes_the_batch_joints_as_its_target(tiny_corpus):
    # augmented windows too: the reader's joints of a jittered, turned window are the loss's target
    dm = CodecDataModule(str(tiny_corpus), batch_size=8, with_joints=True, heading_augment=True, pose_augment=1.0,
                         rotation_std_floor=0.2)  # fmt: skip
    batch = next(iter(dm.train_dataloader()))
    loss = CodecLoss(dm.stats, get_skeleton("soma77"))
    frames = batch["mask"].float()[..., None]
    err = ((loss.joints(batch["records"]) - target_joints(batch)).norm(dim=-1) * frames).amax()
    assert err < 1e-5  # metres
    noise = torch.randn(batch["records"].shape, generator=torch.Generator().manual_seed(0))
    recon = batch["records"] + 0.1 * noise
    fk = loss(recon, batch["records"], batch["mask"])
    reused = loss(recon, batch["records"], batch["mask"], target_joints=target_joints(batch))
    for name, value in fk.items():
        assert torch.allclose(value, reused[name], rtol=1e-4, atol=1e-6), name
    with pytest.raises(ValueError, match="target joints"):
        loss(recon, batch["records"], batch["mask"], target_joints=target_joints(batch)[:, 1:])
    assert target_joints({"records": batch["records"]}) is None


def test_training_loss_falls_and_the_step_calls_the_module(tiny_corpus, monkeypatch):
    torch.manual_seed(0)
    dm = CodecDataModule(str(tiny_corpus), batch_size=8)
    module = SeMoCoModule(preset="tiny", codec={"semantic_loss": False, "dropout": 0.0})
    module.set_stats(dm.stats)
    batch = next(iter(dm.train_dataloader()))
    calls = []
    forward = SeMoCoModule.forward

    def spy(self, *args, **kwargs):
        calls.append(1)
        return forward(self, *args, **kwargs)

    monkeypatch.setattr(SeMoCoModule, "forward", spy)
    opt = torch.optim.AdamW(module.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        terms, _ = module._losses(batch)
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
        losses.append(float(terms["total"].detach()))
    assert len(calls) == 25  # the step goes through the module's own forward (the wrapped call under DDP)
    assert losses[-1] < 0.6 * losses[0]


def _fit(
    corpus: Path, teacher: Path, root: Path, max_steps: int, ckpt_path: Path | None = None, every: int = 0
):
    L.seed_everything(3407, verbose=False)
    module = SeMoCoModule(preset="tiny", codec={"semantic_dim": TEACHER_WIDTH}, teacher_dir=str(teacher),
                          lr=3e-3, warmup_steps=2)  # fmt: skip
    dm = CodecDataModule(str(corpus), batch_size=8, shuffle_buffer=16)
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


def test_resume_continues_exactly(tiny_corpus, tiny_teacher, tmp_path):
    # 4 batches of 8 windows per epoch: steps 1-3 stop mid-epoch, steps 4-7 cross into epoch 1.
    # Dropout, quantizer dropout and dead-code replacement stay on: the RNG state must resume too.
    n, m = 3, 4
    straight, dm_a = _fit(tiny_corpus, tiny_teacher, tmp_path / "a", n + m, every=n)
    ckpt = tmp_path / "a" / "ckpt" / f"step{n}.ckpt"
    assert ckpt.is_file()
    resumed, dm_b = _fit(tiny_corpus, tiny_teacher, tmp_path / "b", n + m, ckpt_path=ckpt)
    a, b = straight.codec.state_dict(), resumed.codec.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert dm_a._positions == dm_b._positions and dm_b._positions[0][0] == 1
    assert "teacher" not in "".join(a) and all(not k.startswith("_teacher") for k in straight.state_dict())


def test_resume_state_is_in_the_checkpoint(tiny_run):
    ckpt = torch.load(tiny_run["last"], map_location="cpu", weights_only=True)
    position = ckpt["CodecDataModule"]
    assert position["batches"] == 6 and position["positions"]["0"]["0"][1] > 0
    assert ckpt["semoco"]["rng"][0]["torch"].dtype == torch.uint8
    assert any(k.endswith("cluster_size") for k in ckpt["state_dict"])
    assert not any("teacher" in k for k in ckpt["state_dict"])
    assert math.isfinite(float(tiny_run["cli"].trainer.callback_metrics["val_loss"]))


@pytest.mark.slow
def test_ddp_two_cpu_processes_validate_with_uneven_shards(tiny_corpus, tiny_teacher, tmp_path):
    # one validation shard: rank 1 has no validation batch at all, rank 0 has them all. With DDP's
    # per-forward buffer broadcast on, rank 0's first validation forward waited for rank 1 forever.
    corpus = tmp_path / "corpus"
    shutil.copytree(tiny_corpus, corpus)
    manifest = json.loads((corpus / "manifest.json").read_text())
    keep, *drop = manifest["shards"]["val"]
    for shard in drop:
        (corpus / shard["path"]).unlink()
    manifest["shards"]["val"] = [keep]
    (corpus / "manifest.json").write_text(json.dumps(manifest))
    assert len(manifest["shards"]["train"]) >= 2
    root = tmp_path / "ddp"
    codec = json.dumps({"semantic_dim": TEACHER_WIDTH})
    cmd = [sys.executable, "-m", "semoco_tokenizer.cli", "fit", "--config", "tiny.yaml", "--threads", "1",
           "--data.corpus_dir", str(corpus), "--model.teacher_dir", str(tiny_teacher), "--model.codec", codec,
           "--trainer.max_steps", "6", "--trainer.default_root_dir", str(root), "--trainer.logger", tiny_logger(root),
           *FAST, "--trainer.strategy", "ddp", "--trainer.devices", "2"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "distributed_backend=gloo" in proc.stdout + proc.stderr
    ckpt = torch.load(next(root.rglob("last.ckpt")), map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 6 and len(ckpt["semoco"]["rng"]) == 2
    metrics = next(root.rglob("metrics.csv")).read_text().splitlines()
    column = metrics[0].split(",").index("val_loss")
    val = [float(row.split(",")[column]) for row in metrics[1:] if row.split(",")[column]]
    assert len(val) == 2 and all(math.isfinite(v) for v in val)  # steps 3 and 6
