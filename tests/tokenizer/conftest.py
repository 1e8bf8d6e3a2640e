"""Session fixtures for the codec pipeline tests: a tiny corpus, an untrained tiny teacher, one short
tiny-config training run and its export (each built once per session; two CPU cores)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

TEACHER_WIDTH = 32
#: Settings shared by every test run of the tiny config: small batches, a few steps, one thread.
FAST = ["--data.batch_size", "8", "--data.shuffle_buffer", "16", "--trainer.val_check_interval", "3",
        "--trainer.log_every_n_steps", "1", "--model.codebook_log_every_n_steps", "1"]  # fmt: skip


def tiny_logger(root: Path, name: str = "fit") -> str:
    return json.dumps({"class_path": "lightning.pytorch.loggers.CSVLogger",
                       "init_args": {"save_dir": str(root), "name": name}})  # fmt: skip


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """24 synthetic clips (about 6 s each) in three groups: 8 train, 8 val, 8 test clips, one per shard."""
    from semoco_motion.corpus import build_corpus

    out = tmp_path_factory.mktemp("codec") / "corpus"
    build_corpus(["synthetic:24"], out, split_ratios=(0.34, 0.33, 0.33), shard_mb=0.25, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_teacher(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained, exported retrieval model with 32-D window descriptors (a stand-in teacher)."""
    from semoco_motion.retrieval.model import RetrievalConfig, RetrievalModel

    torch.manual_seed(0)
    cfg = RetrievalConfig(text_width=16, text_encoder_id="test:none", latent_dim=TEACHER_WIDTH, num_layers=1,
                          decoder_layers=1, num_heads=2, ff_dim=64, dropout=0.0)  # fmt: skip
    out = tmp_path_factory.mktemp("codec") / "teacher"
    RetrievalModel(cfg).save_pretrained(out)
    return out


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory, tiny_corpus: Path, tiny_teacher: Path) -> dict:
    """Six steps of ``fit --config tiny.yaml`` with the semantic loss on; best and last checkpoints."""
    from semoco_tokenizer.train.cli import run_lightning

    root = tmp_path_factory.mktemp("codec") / "run"
    codec = json.dumps({"semantic_dim": TEACHER_WIDTH})
    cli = run_lightning("fit", ["--config", "tiny.yaml", "--data.corpus_dir", str(tiny_corpus),
                                "--model.teacher_dir", str(tiny_teacher), "--model.codec", codec,
                                "--trainer.max_steps", "6", "--trainer.default_root_dir", str(root),
                                "--trainer.logger", tiny_logger(root), *FAST])  # fmt: skip
    cb = cli.trainer.checkpoint_callback
    return {"root": root, "best": Path(cb.best_model_path), "last": Path(cb.last_model_path), "cli": cli}


@pytest.fixture(scope="session")
def tiny_codec(tmp_path_factory: pytest.TempPathFactory, tiny_run: dict) -> Path:
    """The export of the tiny run's best checkpoint."""
    from semoco_tokenizer.export import export_checkpoint

    out = tmp_path_factory.mktemp("codec") / "codec"
    export_checkpoint(tiny_run["best"], out)
    return out
