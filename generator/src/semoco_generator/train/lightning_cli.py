"""The Lightning-CLI plumbing of ``semoco-generator fit`` / ``validate``: built-in configs and the CLI class.

The data module is built first; its ``codebook_sizes`` (the packets'
``meta.json``), ``text_dim`` (the text store's width) and ``max_text_tokens``
are linked into the model's arguments at instantiation, so the embedding
tables and the text projection always match the data.

The same CLI trains the motion predictor (``--config predictor_tiny`` ...):
a config whose ``data`` section names a ``prediction_dir`` (or a command line
with ``--data.prediction_dir``) gets
:class:`semoco_generator.train.prediction_data.PredictionDataModule` instead of
the packet + text data module; model, optimiser, checkpoints and resume are
the same. The CLI class (with ``--threads``) and the config-name resolution
are :mod:`semoco_motion.train`'s, shared with the tokenizer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from semoco_motion.train import cli as train_cli
from semoco_motion.train.cli import LIGHTNING_COMMANDS, builtin_config_path, run_lightning_cli

BUILTIN_CONFIGS = ("lite", "base", "tiny", "predictor_lite", "predictor_base", "predictor_tiny")
#: Data-module attributes that size the model (source, target).
DATA_TO_MODEL = (
    ("data.codebook_sizes", "model.codebook_sizes"),
    ("data.text_dim", "model.text_dim"),
    ("data.max_text_tokens", "model.max_text_tokens"),
)


def config_path(name_or_path: str | Path) -> Path:
    """A built-in config's path by name (``tiny`` or ``tiny.yaml``) unless ``name_or_path`` is a file."""
    return builtin_config_path("semoco_generator", BUILTIN_CONFIGS, name_or_path)


def resolve_config_args(args: list[str]) -> list[str]:
    """``args`` with every ``--config NAME`` of a built-in config replaced by its path."""
    return train_cli.resolve_config_args(args, config_path)


def is_prediction_run(args: list[str]) -> bool:
    """Whether ``args`` (built-in config names resolved) train the motion predictor: a ``--config``
    whose ``data`` section has ``prediction_dir``, or ``--data.prediction_dir`` on the command line."""
    import yaml

    for i, a in enumerate(args):
        if a == "--data.prediction_dir" or a.startswith("--data.prediction_dir="):
            return True
        path = args[i + 1] if a == "--config" and i + 1 < len(args) else None
        if a.startswith("--config="):
            path = a.split("=", 1)[1]
        if path and Path(path).is_file():
            try:
                loaded = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
            except (OSError, yaml.YAMLError):
                continue  # the Lightning CLI reports it
            data = loaded.get("data") if isinstance(loaded, dict) else None
            if isinstance(data, dict) and "prediction_dir" in data:
                return True
    return False


def run_lightning(command: str, args: list[str]) -> Any:
    """Run ``fit`` or ``validate`` through :class:`lightning.pytorch.cli.LightningCLI`; return the CLI object."""
    from semoco_generator.train.data import PacketDataModule
    from semoco_generator.train.module import GeneratorModule
    from semoco_motion.train.progress import quiet_lightning

    quiet_lightning()
    args = resolve_config_args(args)
    if is_prediction_run(args):
        from semoco_generator.train.prediction_data import PredictionDataModule as datamodule
    else:
        datamodule = PacketDataModule
    return run_lightning_cli(
        GeneratorModule, datamodule, command, args, "runs/generator", "lite", links=DATA_TO_MODEL
    )


__all__ = ["BUILTIN_CONFIGS", "LIGHTNING_COMMANDS", "config_path", "is_prediction_run", "resolve_config_args",
           "run_lightning"]  # fmt: skip
