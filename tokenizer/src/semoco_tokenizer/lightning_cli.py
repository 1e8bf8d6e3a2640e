"""The Lightning-CLI plumbing of ``semoco-tokenizer fit`` / ``validate``: built-in configs and the CLI class.

One home for it, imported by the command line (:mod:`semoco_tokenizer.cli`) and
the ablation runner (:mod:`semoco_tokenizer.ablation`), so that neither imports
the other.
"""

from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path
from typing import Any

LIGHTNING_COMMANDS = ("fit", "validate")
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
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name[: -len(".yaml")] if p.name.endswith(".yaml") else p.name
    if p.parent == Path(".") and stem in BUILTIN_CONFIGS:
        return Path(str(resources.files("semoco_tokenizer") / "configs" / f"{stem}.yaml"))
    return p


def _resolve_configs(args: list[str]) -> list[str]:
    out = list(args)
    for i, a in enumerate(out):
        if a == "--config" and i + 1 < len(out):
            out[i + 1] = str(config_path(out[i + 1]))
        elif a.startswith("--config="):
            out[i] = "--config=" + str(config_path(a.split("=", 1)[1]))
    return out


def run_lightning(command: str, args: list[str]) -> Any:
    """Run ``fit`` or ``validate`` through :class:`lightning.pytorch.cli.LightningCLI`; return the CLI object."""
    import torch
    from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

    from semoco_tokenizer.data import CodecDataModule
    from semoco_tokenizer.module import SeMoCoModule

    class CodecCLI(LightningCLI):
        def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
            parser.add_argument(
                "--threads", type=int | None, default=None, help="torch CPU threads (null: torch's default)"
            )

        def before_instantiate_classes(self) -> None:
            threads = self.config[self.subcommand].get("threads")
            if threads:
                torch.set_num_threads(int(threads))

    # the console script passes its own argv on as `args`; LightningCLI warns about exactly that
    warnings.filterwarnings(
        "ignore", message=".*LightningCLI's args parameter is intended to run from within Python"
    )
    return CodecCLI(
        SeMoCoModule,
        CodecDataModule,
        args=[command, *_resolve_configs(args)],
        seed_everything_default=3407,
        save_config_kwargs={"overwrite": True},
        trainer_defaults={
            "logger": {
                "class_path": "lightning.pytorch.loggers.CSVLogger",
                "init_args": {"save_dir": "runs/tokenizer", "name": "semoco"},
            }
        },
    )


__all__ = ["BUILTIN_CONFIGS", "LIGHTNING_COMMANDS", "config_path", "run_lightning"]
