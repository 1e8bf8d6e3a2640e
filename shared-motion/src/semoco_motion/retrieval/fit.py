"""Config-driven training of the retrieval model on top of ``lightning.Trainer``.

A config is a YAML file (or the name of a built-in one: ``paper``, ``tiny``)
with the sections ``seed``, ``model`` (:class:`RetrievalConfig`), ``loss``
(:class:`LossConfig`), ``optim`` (:class:`OptimConfig`), ``data``
(:class:`DataConfig`), ``module`` (``init_from``, ``freeze_decoder``,
``val_gallery``), ``checkpoint`` (``every_n_steps``), ``threads`` (torch
CPU threads; null keeps torch's default) and ``trainer`` (keyword arguments of
``lightning.Trainer``, passed through). ``--set a.b=value``
overrides any entry; the value is parsed as YAML.

The text encoder is never run here: ``text_width`` and ``text_encoder_id``
come from the text store.
"""

from __future__ import annotations

import copy
import json
import time
from importlib import resources
from pathlib import Path

import lightning as L
import torch
import yaml
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger

from semoco_motion.atomic import atomic_write_text
from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.data import DataConfig, RetrievalDataModule
from semoco_motion.retrieval.module import RetrievalModule
from semoco_motion.text.store import TextFeatureStore
from semoco_motion.train.cli import argument_errors
from semoco_motion.train.progress import ProgressLog

BUILTIN_CONFIGS = ("paper", "tiny", "tiny_evaluator")
_SECTIONS = {"seed", "threads", "model", "loss", "optim", "data", "module", "checkpoint", "trainer"}


def config_path(name_or_path: str | Path) -> Path:
    """A built-in config's path by name, or the given path."""
    if str(name_or_path) in BUILTIN_CONFIGS:
        return Path(str(resources.files("semoco_motion") / "configs" / "retrieval" / f"{name_or_path}.yaml"))
    return Path(name_or_path)


def _set(config: dict, dotted: str, value: object) -> None:
    *parents, leaf = dotted.split(".")
    node = config
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise MotionInputError(f"override {dotted}: {part!r} is not a section")
    node[leaf] = value


def _override_value(raw: str) -> object:
    """A ``--set`` value as YAML, except that anything ``float()`` reads is a number.

    PyYAML follows YAML 1.1, where ``2e-3`` (no dot) is a string; on a command
    line it is meant as a number.
    """
    value = yaml.safe_load(raw)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    return value


def load_config(name_or_path: str | Path, overrides: list[str] | None = None) -> dict:
    """Read a YAML config and apply ``key.sub=value`` overrides."""
    path = config_path(name_or_path)
    try:
        config = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise MotionInputError(f"{path}: config not found (built-in configs: {BUILTIN_CONFIGS})") from None
    except yaml.YAMLError as e:
        raise MotionInputError(f"{path}: not YAML ({' '.join(str(e).split())})") from None
    if not isinstance(config, dict):
        raise MotionInputError(f"{path}: expected a mapping of config sections, got {type(config).__name__}")
    for item in overrides or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise MotionInputError(f"override {item!r}: expected key.sub=value")
        _set(config, key.strip(), _override_value(raw))
    unknown = set(config) - _SECTIONS
    if unknown:
        raise MotionInputError(
            f"{path}: unknown config sections {sorted(unknown)}; known: {sorted(_SECTIONS)}"
        )
    return config


def fit(config: dict, corpus: str | Path, text_store: str | Path, out_dir: str | Path) -> dict:
    """Train; return (and on rank 0 write to ``out_dir/fit.json``) the checkpoint paths.

    Writes ``out_dir/checkpoints/best.ckpt`` (highest validation R-sum, when
    the corpus has a validation split), ``step*.ckpt`` every
    ``checkpoint.every_n_steps``, ``last.ckpt``, and CSV logs under ``out_dir/logs``.
    """
    config = copy.deepcopy(config)
    out_dir = Path(out_dir)
    seed = int(config.get("seed", 3407))
    L.seed_everything(seed, workers=True, verbose=False)
    if config.get("threads"):
        # Small models on a shared CPU run many times faster on one thread than on
        # several threads that wait for each other.
        torch.set_num_threads(int(config["threads"]))

    store = TextFeatureStore(text_store)
    model_cfg = dict(config.get("model", {}))
    if model_cfg.get("text_encoder_id"):
        store.check_encoder(model_cfg["text_encoder_id"], "the retrieval config")
    data_cfg = DataConfig.from_dict(config.get("data", {}))
    model_cfg.update(text_width=store.width, text_encoder_id=store.encoder_id, max_frames=data_cfg.max_frames)

    dm = RetrievalDataModule(corpus, text_store, data_cfg, store.encoder_id)
    dm.setup("fit")
    if not dm.has_val and not data_cfg.allow_empty_val:
        raise MotionInputError(
            f"{corpus}: the {data_cfg.val_split!r} split has no usable clip, so no validation R-sum and no "
            "best.ckpt; rebuild the corpus with more groups or other split ratios, or set "
            "data.allow_empty_val to true to train without validation"
        )
    module_cfg = dict(config.get("module", {}))
    module = RetrievalModule(
        model=model_cfg, loss=config.get("loss", {}), optim=config.get("optim", {}), seed=seed, **module_cfg
    )

    ckpt_dir = out_dir / "checkpoints"
    every = int(config.get("checkpoint", {}).get("every_n_steps", 5000))
    periodic = ModelCheckpoint(
        dirpath=ckpt_dir,
        filename="step{step:07d}",
        auto_insert_metric_name=False,
        every_n_train_steps=every,
        save_top_k=-1,
        save_last=True,
    )
    # a progress bar on a terminal, a periodic log line elsewhere (semoco_motion.train.progress)
    callbacks = [periodic, ProgressLog()]
    trainer_kwargs = dict(config.get("trainer", {}))
    if dm.has_val:
        best = ModelCheckpoint(
            dirpath=ckpt_dir,
            filename="best",
            monitor="val/rsum",
            mode="max",
            save_top_k=1,
            save_on_train_epoch_end=False,
            enable_version_counter=False,
        )
        callbacks.append(best)
    else:
        best = None
        trainer_kwargs["limit_val_batches"] = 0
    # an unknown Trainer argument is a TypeError, a bad value a ValueError or MisconfigurationException
    with argument_errors("the retrieval config's trainer section", (ValueError, TypeError)):
        trainer = L.Trainer(
            default_root_dir=out_dir,
            callbacks=callbacks,
            logger=CSVLogger(out_dir, name="logs"),
            **trainer_kwargs,
        )
    start = time.time()
    trainer.fit(module, datamodule=dm)
    result = {
        "best": best.best_model_path if best is not None and best.best_model_path else None,
        "best_score": float(best.best_model_score)
        if best is not None and best.best_model_score is not None
        else None,
        "last": periodic.last_model_path or None,
        "steps": trainer.global_step,
        "seconds": round(time.time() - start, 1),
        "seed": seed,
        "text_encoder_id": store.encoder_id,
        "corpus": str(corpus),
        "text_store": str(text_store),
        "config": config,
    }
    if trainer.is_global_zero:
        atomic_write_text(out_dir / "fit.json", json.dumps(result, indent=1))
    return result
