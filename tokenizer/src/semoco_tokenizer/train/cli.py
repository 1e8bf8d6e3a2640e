"""The Lightning-CLI plumbing of ``semoco-tokenizer fit`` / ``validate``: built-in configs and the CLI class.

One home for it, imported by the command line (:mod:`semoco_tokenizer.cli`) and
the ablation runner (:mod:`semoco_tokenizer.train.ablation`), so that neither imports
the other. The CLI class and the config-name resolution are
:mod:`semoco_motion.train`'s, shared with the generator.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from semoco_motion.train.cli import (
    LIGHTNING_COMMANDS,
    builtin_config_path,
    merge_nested_dict_overrides,
    resolve_config_args,
    run_lightning_cli,
)

BUILTIN_CONFIGS = (
    "semoco",
    "tiny",
    "single_chain",
    "single_chain_sem_l0",
    "single_chain_sem_l01",
    "split_nosem",
)


def config_path(name_or_path: str | Path) -> Path:
    """A built-in config's path by name (``tiny`` or ``tiny.yaml``) unless ``name_or_path`` is a file."""
    return builtin_config_path("semoco_tokenizer", BUILTIN_CONFIGS, name_or_path)


def run_lightning(command: str, args: list[str]) -> Any:
    """Run ``fit`` or ``validate`` through :class:`lightning.pytorch.cli.LightningCLI`; return the CLI object."""
    from semoco_tokenizer.train.data import CodecDataModule
    from semoco_tokenizer.train.module import SeMoCoModule

    args = resolve_config_args(args, config_path)
    # one loss weight on the command line keeps the config's others (README, "Codec")
    args = merge_nested_dict_overrides(args, "model.codec.loss")
    return run_lightning_cli(SeMoCoModule, CodecDataModule, command, args, "runs/tokenizer", "semoco")


__all__ = ["BUILTIN_CONFIGS", "LIGHTNING_COMMANDS", "config_path", "run_lightning"]
