"""A tiny exported codec + text-to-motion generator for the browser tests, built through the command lines.

A few training steps each on a 24-clip synthetic corpus with the hash text
encoder: the motion means little, but every file is what the real pipeline
writes (the page, the streaming and the downloads are what the tests check).
"""

from __future__ import annotations

import json
from pathlib import Path

TINY_GENERATOR = {"width": 32, "layers": 1, "heads": 2, "kv_heads": 1, "head_dim": 16, "ffn": 64,
                  "depth_width": 32, "depth_layers": 1, "depth_heads": 2, "depth_kv_heads": 1, "depth_ffn": 64}  # fmt: skip


def _logger(root: Path) -> str:
    return json.dumps({"class_path": "lightning.pytorch.loggers.CSVLogger",
                       "init_args": {"save_dir": str(root), "name": "tiny"}})  # fmt: skip


def build_tiny_generator(root: Path) -> dict[str, Path]:
    """``{"corpus", "codec", "model", "predictor"}`` under ``root``."""
    from semoco_generator.cli import main as generator_main
    from semoco_motion.cli import main as motion_main
    from semoco_motion.retrieval.model import RetrievalConfig, RetrievalModel
    from semoco_tokenizer.cli import main as tokenizer_main

    corpus, feats = root / "corpus", root / "textfeats"
    assert motion_main(["corpus", "build", "--source", "synthetic:24", "--out", str(corpus), "--split", "60:20:20",
                        "--shard-mb", "1", "--quiet"]) == 0  # fmt: skip
    assert (
        motion_main(["text", "cache", "--corpus", str(corpus), "--encoder", "hash:16", "--out", str(feats)])
        == 0
    )
    teacher = root / "teacher"  # an untrained stand-in: the semantic loss only needs its descriptors
    cfg = RetrievalConfig(text_width=16, text_encoder_id="test:none", latent_dim=32, num_layers=1, decoder_layers=1,
                          num_heads=2, ff_dim=64, dropout=0.0)  # fmt: skip
    RetrievalModel(cfg).save_pretrained(teacher)
    tok = root / "tok"
    assert tokenizer_main(["fit", "--config", "tiny", "--data.corpus_dir", str(corpus), "--model.teacher_dir",
                           str(teacher), "--model.codec", json.dumps({"semantic_dim": 32}),
                           "--trainer.max_steps", "2", "--trainer.val_check_interval", "2",
                           "--data.batch_size", "8", "--trainer.default_root_dir", str(tok),
                           "--trainer.logger", _logger(tok)]) in (0, None)  # fmt: skip
    codec = root / "codec"
    assert tokenizer_main(["export", str(sorted(tok.glob("tiny/version_*/checkpoints/best-*.ckpt"))[-1]),
                           "--out", str(codec)]) == 0  # fmt: skip
    packets = root / "packets"
    assert (
        tokenizer_main(["cache", "--codec", str(codec), "--corpus", str(corpus), "--out", str(packets)]) == 0
    )
    gen = root / "gen"
    assert generator_main(["fit", "--config", "tiny", "--data.packet_dir", str(packets), "--data.text_store",
                           str(feats), "--model.generator", json.dumps(TINY_GENERATOR), "--data.batch_size", "4",
                           "--trainer.max_steps", "2", "--trainer.val_check_interval", "2",
                           # the schedule pinned, not the demo's (tuned with the demo's steps): the browser
                           # tests' timing (a request still running when it is cancelled) depends on this model
                           "--model.warmup_steps", "16", "--model.loss.lambda_code_ramp_steps", "20",
                           "--trainer.default_root_dir", str(gen), "--trainer.logger", _logger(gen)]) == 0  # fmt: skip
    model = root / "model"
    assert generator_main(["export", str(sorted(gen.glob("tiny/version_*/checkpoints/best-*.ckpt"))[-1]),
                           "--out", str(model)]) == 0  # fmt: skip
    predpackets, pred = root / "predpackets", root / "pred"
    assert generator_main(["prepare-prediction", "--codec", str(codec), "--corpus", str(corpus), "--out",
                           str(predpackets), "--max-future", "2", "--max-clips", "8"]) == 0  # fmt: skip
    assert generator_main(["fit", "--config", "predictor_tiny", "--data.prediction_dir", str(predpackets),
                           "--model.generator", json.dumps({**TINY_GENERATOR, "text_conditioned": False}),
                           "--data.batch_size", "4", "--trainer.max_steps", "2", "--trainer.val_check_interval", "2",
                           "--trainer.default_root_dir", str(pred), "--trainer.logger", _logger(pred)]) == 0  # fmt: skip
    predictor = root / "predictor"
    assert generator_main(["export", str(sorted(pred.glob("tiny/version_*/checkpoints/best-*.ckpt"))[-1]),
                           "--out", str(predictor)]) == 0  # fmt: skip
    return {"corpus": corpus, "codec": codec, "model": model, "predictor": predictor}
