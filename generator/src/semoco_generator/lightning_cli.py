"""The Lightning-CLI plumbing of ``semoco-generator fit`` / ``validate``: built-in configs and the CLI class.

The data module is built first; its ``codebook_sizes`` (the packets'
``meta.json``), ``text_dim`` (the text store's width) and ``max_text_tokens``
are linked into the model's arguments at instantiation, so the embedding
tables and the text projection always match the data (issue 8: "the
embedding tables take their sizes from the packet shards' meta.json").
"""

from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path
from typing import Any

LIGHTNING_COMMANDS = ("fit", "validate")
BUILTIN_CONFIGS = ("lite", "base", "tiny")
#: Data-module attributes that size the model (source, target).
DATA_TO_MODEL = (
    ("data.codebook_sizes", "model.codebook_sizes"),
    ("data.text_dim", "model.text_dim"),
    ("data.max_text_tokens", "model.max_text_tokens"),
)


def config_path(name_or_path: str | Path) -> Path:
    """A built-in config's path by name (``tiny`` or ``tiny.yaml``) unless ``name_or_path`` is a file."""
    p = Path(name_or_path)
    stem = p.name.removesuffix(".yaml")
    if not p.is_file() and p.parent == Path(".") and stem in BUILTIN_CONFIGS:
        return Path(str(resources.files("semoco_generator") / "configs" / f"{stem}.yaml"))
    return p


def resolve_config_args(args: list[str]) -> list[str]:
    """``args`` with every ``--config NAME`` of a built-in config replaced by its path."""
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

    from semoco_generator.data import PacketDataModule
    from semoco_generator.module import GeneratorModule
    from semoco_motion.progress import quiet_lightning

    class GeneratorCLI(LightningCLI):
        def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
            parser.add_argument(
                "--threads", type=int | None, default=None, help="torch CPU threads (null: torch's default)"
            )
            for source, target in DATA_TO_MODEL:
                parser.link_arguments(source, target, apply_on="instantiate")

        def before_instantiate_classes(self) -> None:
            threads = self.config[self.subcommand].get("threads")
            if threads:
                torch.set_num_threads(int(threads))

    quiet_lightning()
    # the console script passes its own argv on as `args`; LightningCLI warns about exactly that
    warnings.filterwarnings(
        "ignore", message=".*LightningCLI's args parameter is intended to run from within Python"
    )
    return GeneratorCLI(
        GeneratorModule,
        PacketDataModule,
        args=[command, *resolve_config_args(args)],
        seed_everything_default=3407,
        save_config_kwargs={"overwrite": True},
        trainer_defaults={
            "logger": {
                "class_path": "lightning.pytorch.loggers.CSVLogger",
                "init_args": {"save_dir": "runs/generator", "name": "lite"},
            }
        },
    )


__all__ = ["BUILTIN_CONFIGS", "LIGHTNING_COMMANDS", "config_path", "resolve_config_args", "run_lightning"]
