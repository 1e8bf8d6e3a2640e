"""The Lightning CLI that the codec's and the generator's trainings share.

Built-in YAML configs named by stem (:func:`builtin_config_path`, :func:`resolve_config_args`),
one dictionary-valued override merged key by key (:func:`merge_nested_dict_overrides`), and one
:class:`lightning.pytorch.cli.LightningCLI` run with a ``--threads`` option
(:func:`run_lightning_cli`). An argument that cannot be parsed, or that is refused while the
Trainer, its callbacks, the data and the model are built, is a one-line user error
(:func:`argument_errors`, :func:`~semoco_motion.train.schedule.check_adamw_settings`).

This module imports neither package: the arrows run shared <- tokenizer <- generator.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.train.schedule import check_adamw_settings

#: The subcommands that go through the Lightning CLI.
LIGHTNING_COMMANDS = ("fit", "validate")

__all__ = [
    "LIGHTNING_COMMANDS",
    "argument_errors",
    "builtin_config_path",
    "merge_nested_dict_overrides",
    "resolve_config_args",
    "run_lightning_cli",
]


def builtin_config_path(package: str, builtin: Sequence[str], name_or_path: str | Path) -> Path:
    """``package``'s built-in config by name (``tiny`` or ``tiny.yaml``) unless ``name_or_path`` is a file."""
    p = Path(name_or_path)
    stem = p.name.removesuffix(".yaml")
    if not p.is_file() and p.parent == Path(".") and stem in builtin:
        return Path(str(resources.files(package) / "configs" / f"{stem}.yaml"))
    return p


def resolve_config_args(args: list[str], config_path: Callable[[str], Path]) -> list[str]:
    """``args`` with every ``--config NAME`` replaced by ``config_path(NAME)``."""
    out = list(args)
    for i, a in enumerate(out):
        if a == "--config" and i + 1 < len(out):
            out[i + 1] = str(config_path(out[i + 1]))
        elif a.startswith("--config="):
            out[i] = "--config=" + str(config_path(a.split("=", 1)[1]))
    return out


def merge_nested_dict_overrides(args: list[str], path: str) -> list[str]:
    """``args`` with every ``--PATH.KEY V`` turned into ``--PATH=<the dictionary so far, KEY set to V>``.

    ``PATH`` names a dictionary inside a dict-typed argument (``model.codec.loss``: the
    loss weights inside the codec overrides). jsonargparse merges a dotted override into
    a dict-typed argument one level deep only: ``--model.codec.loss.body_joints 3`` would
    replace the config file's whole ``loss`` dictionary with ``{body_joints: 3}``. The
    dictionary each such override starts from is what the arguments before it set: the
    last ``--config`` file that holds ``PATH``, or a ``--PATH`` / ``--PARENT`` value given
    whole. Values are read as YAML scalars; a file that cannot be read is left for the
    parser to refuse.
    """
    import json

    import yaml

    parent, _, key = path.rpartition(".")

    def dictionary_in(value: Any, keys: list[str]) -> dict | None:
        for k in keys:
            if not isinstance(value, dict) or k not in value:
                return None
            value = value[k]
        return dict(value) if isinstance(value, dict) else None

    def parsed(text: str) -> Any:
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError:
            return text

    current: dict | None = None
    out: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        name, eq, inline = a.partition("=")
        has_value = bool(eq) or i + 1 < len(args)
        value = inline if eq else (args[i + 1] if i + 1 < len(args) else "")
        step = 1 if eq else 2
        if name == "--config" and has_value:
            try:
                found = dictionary_in(yaml.safe_load(Path(value).read_text()), path.split("."))
            except (OSError, UnicodeDecodeError, yaml.YAMLError):
                found = None
            current = found if found is not None else current
        elif name in (f"--{path}", f"--{parent}") and has_value:
            found = dictionary_in(parsed(value), [] if name == f"--{path}" else [key])
            current = found if found is not None else current
        elif name.startswith(f"--{path}.") and has_value:
            current = {**(current or {}), name[len(path) + 3 :]: parsed(value)}
            out.append(f"--{path}={json.dumps(current)}")
            i += step
            continue
        out.append(a)
        i += 1
    return out


@contextmanager
def argument_errors(what: str, kinds: tuple[type[Exception], ...] = (ValueError,)) -> Iterator[None]:
    """Errors of ``kinds`` raised inside, and Lightning's ``MisconfigurationException``, as user errors.

    For the code that builds objects from the user's arguments (a Trainer, its
    callbacks and loggers, a data module): Lightning refuses a bad argument with a
    ``ValueError`` or a ``MisconfigurationException`` (not a ``ValueError``);
    jsonargparse wraps a refusal inside a list of callbacks into a ``ValueError``
    caused by it, and the message kept is then the refusal's. Keep only the
    construction inside: an error raised later, while training, is internal and
    keeps its traceback.

    Raises:
        MotionInputError: ``what: message`` on one line.
    """
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        yield
    except MotionInputError:
        raise
    except (MisconfigurationException, *kinds) as e:
        cause: BaseException | None = e
        while cause is not None and not isinstance(cause, MisconfigurationException | MotionInputError):
            cause = cause.__cause__
        raise MotionInputError(f"{what}: {' '.join(str(cause or e).split())}") from e


def run_lightning_cli(
    model_class: type,
    datamodule_class: type,
    command: str,
    args: list[str],
    log_dir: str,
    log_name: str,
    links: Sequence[tuple[str, str]] = (),
) -> Any:
    """Run ``command`` (``fit`` / ``validate``) through :class:`lightning.pytorch.cli.LightningCLI`.

    Adds ``--threads`` (torch CPU threads; null keeps torch's default) and links
    ``(source, target)`` arguments at instantiation; seed 3407, the config saved
    beside the run, a CSV logger under ``log_dir/log_name``. ``args`` are passed
    as given (resolve built-in config names first). Returns the CLI object.

    Raises:
        MotionInputError: an argument or config file jsonargparse cannot parse (its
            message, on one line instead of the usage), or one that a data module, the
            model, a callback, a logger or the Trainer refuses while they are built
            (:func:`argument_errors`); training has not started then.
    """
    from jsonargparse import ArgumentError
    from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

    class SeMoCoCLI(LightningCLI):
        def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
            parser.add_argument(
                "--threads", type=int | None, default=None, help="torch CPU threads (null: torch's default)"
            )
            for source, target in links:
                parser.link_arguments(source, target, apply_on="instantiate")

        def before_instantiate_classes(self) -> None:
            config = self.config[self.subcommand]
            # refused from the parsed config, before anything is built: configure_optimizers reads
            # the AdamW settings only once fit has begun (after the run's config.yaml is written),
            # Lightning opens a missing checkpoint only inside the run (a traceback), and both
            # would come after the Trainer's device lines instead of being the only line printed
            model = config.get("model")
            if self.subcommand == "fit" and model is not None and "lr" in model:
                check_adamw_settings(
                    model.get("lr"), model.get("betas"), model.get("weight_decay"),
                    config.get("trainer", {}).get("max_steps"),
                )  # fmt: skip
            ckpt = config.get("ckpt_path")
            special = (
                ckpt in ("last", "best", "hpc") or "://" in str(ckpt) or str(ckpt).startswith("registry")
            )
            if ckpt is not None and not special and not Path(ckpt).is_file():
                raise MotionInputError(f"{ckpt}: no such checkpoint (--ckpt_path)")
            threads = config.get("threads")
            if threads:
                torch.set_num_threads(int(threads))

        def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
            try:
                super().parse_arguments(parser, args)
            except ArgumentError as e:
                message = " ".join(str(e).split())
                raise MotionInputError(
                    f"{command}: {message} (`{command} --help` lists the options)"
                ) from None

        def instantiate_classes(self) -> None:
            with argument_errors(command):
                super().instantiate_classes()

    # the console script passes its own argv on as `args`; LightningCLI warns about exactly that
    warnings.filterwarnings(
        "ignore", message=".*LightningCLI's args parameter is intended to run from within Python"
    )
    # parse errors raise (parse_arguments turns them into one line) instead of printing the whole usage
    raising = {"exit_on_error": False}
    # Lightning logs "Seed set to N" while the CLI is built, before any one-line error of the
    # arguments would print; the seed is in the run's config.yaml
    logging.getLogger("lightning.fabric.utilities.seed").setLevel(logging.WARNING)
    return SeMoCoCLI(
        model_class,
        datamodule_class,
        args=[command, *args],
        seed_everything_default=3407,
        save_config_kwargs={"overwrite": True},
        trainer_defaults={
            "logger": {
                "class_path": "lightning.pytorch.loggers.CSVLogger",
                "init_args": {"save_dir": log_dir, "name": log_name},
            }
        },
        parser_kwargs={**raising, **{name: raising for name in LIGHTNING_COMMANDS}},
    )
