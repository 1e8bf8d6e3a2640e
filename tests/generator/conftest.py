"""Fixtures for the generator's training tests: a tiny packet cache and a hash-encoder text store.

No codec is trained: the packets are written directly in the cache's format
(:mod:`semoco_tokenizer.packets`: ``codes.npy`` int16 ``[T, 16]``, ``anchor.npy``,
``json``; ``meta.json`` with the codebook sizes, codec id and shard list). The
codes follow the caption (each caption's action gives its own code pattern), so
a model can learn them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion.corpus.shards import ShardWriter, json_bytes, npy_bytes
from semoco_motion.text import HashTextEncoder, build_text_store
from semoco_tokenizer.packets import META_FORMAT, SAMPLE_FORMAT

CODEBOOK = 8
CODEC_ID = "semoco-test0000codec0"
TEXT_WIDTH = 16
ACTIONS = {
    "walk": ["a person walks forward", "someone walks straight ahead"],
    "jump": ["a person jumps in place", "someone hops up and down"],
    "wave": ["a person waves the right hand", "someone waves hello"],
}
#: Generator sizes of every test (width 32, 2 layers, 8-entry codebooks).
TINY_MODEL = {"width": 32, "layers": 2, "heads": 2, "kv_heads": 1, "head_dim": 16, "ffn": 64,
              "depth_width": 32, "depth_layers": 2, "depth_heads": 2, "depth_kv_heads": 1, "depth_ffn": 64}  # fmt: skip


@pytest.fixture(autouse=True)
def one_thread():
    # tiny models on a shared CPU: intra-op threads only wait for each other
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def clip_codes(action: str, packets: int, index: int) -> np.ndarray:
    """Codes ``[packets, 16]`` int16 whose pattern depends on the action (learnable from the caption)."""
    base = list(ACTIONS).index(action)
    t = np.arange(packets)[:, None]
    col = np.arange(16)[None]
    return ((base * 3 + t * (base + 1) + col + (index % 2)) % CODEBOOK).astype(np.int16)


def write_packet_cache(
    root: Path,
    clips: dict[str, list[tuple[str, str | None, int]]],
    codec_id: str = CODEC_ID,
    shards_per_split: dict[str, int] | None = None,
) -> Path:
    """A packet cache at ``root`` in the format of ``semoco-tokenizer cache``.

    Args:
        clips: ``{split: [(key, action or None for an uncaptioned clip, packets), ...]}``.
        shards_per_split: shards per split (clips dealt round-robin); default 1.
    """
    shards: dict[str, list[dict]] = {}
    counts: dict[str, dict[str, int]] = {}
    for split, items in clips.items():
        n_shards = (shards_per_split or {}).get(split, 1)
        listed = []
        for s in range(n_shards):
            part = items[s::n_shards]
            with ShardWriter(root / split / f".staging-{s}", 1 << 30, root=root) as writer:
                for i, (key, action, packets) in enumerate(part):
                    info = {"format": SAMPLE_FORMAT, "key": key, "captions": ACTIONS[action] if action else [],
                            "source": "synthetic" if action else "mocap", "split": split,
                            "records": 4 * packets - 1, "packets": packets, "codec_id": codec_id}  # fmt: skip
                    anchor = np.full(465, float(i), np.float32)
                    writer.write(key, {"codes.npy": npy_bytes(clip_codes(action or "walk", packets, i)),
                                       "anchor.npy": npy_bytes(anchor), "json": json_bytes(info)})  # fmt: skip
            final = root / split / f"shard-r0-{s:06d}.tar"
            (root / writer.shards[0].path).rename(final)
            (root / split / f".staging-{s}").rmdir()
            listed.append({"path": final.relative_to(root).as_posix(), "samples": len(part), "rank": 0})
        shards[split] = listed
        counts[split] = {"clips": len(items), "packets": sum(p for _, _, p in items), "skipped": 0}
    meta = {
        "format": META_FORMAT,
        "codec": {"id": codec_id, "weights_sha256": "0" * 64, "dir": "codec"},
        "corpus": {"dir": "corpus", "manifest_sha256": "0" * 64},
        "num_codes": 16,
        "columns": ["semantic", *(f"kin{i}" for i in range(1, 16))],
        "codebook_sizes": [CODEBOOK] * 16,
        "packet_rate": 12.5,
        "record_fps": 50.0,
        "downsample": 4,
        "dtype": "int16",
        "counts": counts,
        "shards": shards,
    }
    (root / "meta.json").write_text(json.dumps(meta, indent=1))
    return root


def default_clips() -> dict[str, list[tuple[str, str | None, int]]]:
    """12 captioned train clips of 4-12 packets, one uncaptioned, one of 40 packets; 3 val clips."""
    train = [(f"clip{i:02d}", list(ACTIONS)[i % 3], 4 + (i * 5) % 9) for i in range(12)]
    train += [("mocap00", None, 9), ("long00", "walk", 40)]
    val = [(f"val{i}", list(ACTIONS)[i % 3], 5 + i) for i in range(3)]
    return {"train": train, "val": val, "test": [("test0", "jump", 6)]}


@pytest.fixture(scope="session")
def text_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "textfeats"
    build_text_store([c for cs in ACTIONS.values() for c in cs], HashTextEncoder(TEXT_WIDTH), out)
    return out


@pytest.fixture(scope="session")
def packets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default clips, train split in two shards."""
    root = tmp_path_factory.mktemp("gen") / "packets"
    return write_packet_cache(root, default_clips(), shards_per_split={"train": 2})


def scoring_pipeline(root: Path) -> dict:
    """A synthetic corpus (48 clips, half train), its hash-encoder caption features and a tiny
    retrieval evaluator trained 150 plain steps (no Lightning) on it, so that retrieval of the
    train clips is well above chance: ``{"corpus", "text", "evaluator"}``."""
    from semoco_motion.corpus import build_corpus
    from semoco_motion.retrieval.corpus import corpus_captions
    from semoco_motion.retrieval.data import RetrievalDataModule
    from semoco_motion.retrieval.module import RetrievalModule

    corpus = root / "corpus"
    build_corpus(["synthetic:48"], corpus, split_ratios=(0.5, 0.1, 0.4), shard_mb=0.5, progress=False)
    text = root / "textfeats"
    build_text_store(corpus_captions(corpus), HashTextEncoder(TEXT_WIDTH), text)
    torch.manual_seed(1234)
    dm = RetrievalDataModule(corpus, text, {"batch_size": 16, "max_seconds": 2.0})
    dm.setup("fit")
    module = RetrievalModule(model={"latent_dim": 32, "num_layers": 1, "decoder_layers": 1, "num_heads": 2,
                                    "ff_dim": 64, "dropout": 0.0, "text_width": TEXT_WIDTH,
                                    "text_encoder_id": dm.store.encoder_id})  # fmt: skip
    module.model.set_feature_stats(dm.stats.mean, dm.stats.std, dm.stats.count)
    module.log = lambda *args, **kwargs: None
    opt = torch.optim.AdamW(module.parameters(), lr=3e-3)
    for _ in range(150):  # one batch per epoch: 24 train clips, batches of 16
        for batch in dm.train_dataloader():
            loss = module.training_step(batch, 0)
            opt.zero_grad()
            loss.backward()
            opt.step()
    evaluator = root / "evaluator"
    module.model.save_pretrained(evaluator, extra={"training": {"seed": 1234}})
    return {"corpus": corpus, "text": text, "evaluator": evaluator}


def tiny_logger(root: Path, name: str = "fit") -> str:
    return json.dumps({"class_path": "lightning.pytorch.loggers.CSVLogger",
                       "init_args": {"save_dir": str(root), "name": name}})  # fmt: skip


def fit_args(
    packets: Path, store: Path, root: Path, steps: int, log_every: int = 1, **generator
) -> list[str]:
    """``fit --config tiny`` on the test packets with the test sizes, validating every 3 steps."""
    model = json.dumps({**TINY_MODEL, "null_text_prob": 0.1, **generator})
    return ["--config", "tiny", "--data.packet_dir", str(packets), "--data.text_store", str(store),
            "--model.generator", model, "--data.batch_size", "4", "--data.shuffle_buffer", "8",
            "--trainer.max_steps", str(steps), "--trainer.val_check_interval", "3",
            "--trainer.log_every_n_steps", str(log_every), "--trainer.default_root_dir", str(root),
            "--trainer.logger", tiny_logger(root), "--model.warmup_steps", "2"]  # fmt: skip


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory, packets: Path, text_store: Path) -> dict:
    """Six steps of ``fit --config tiny`` at test sizes, logged every 2; best and last checkpoints."""
    from semoco_generator.train.lightning_cli import run_lightning

    root = tmp_path_factory.mktemp("gen") / "run"
    cli = run_lightning("fit", fit_args(packets, text_store, root, 6, log_every=2))
    cb = cli.trainer.checkpoint_callback
    return {"root": root, "best": Path(cb.best_model_path), "last": Path(cb.last_model_path), "cli": cli}
