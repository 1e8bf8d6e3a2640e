"""What the Lightning trainings of the codec and the generator share: exact resume and the CLI plumbing.

Exact resume: the Lightning checkpoint holds the
weights, optimiser and schedule; a module adds every rank's random-number
state (:func:`rng_state`, gathered with :func:`gather_objects`) and a data
module the position of every reader (:func:`data_position_state`,
:func:`restore_data_position`). The checkpoint keys written here are part of
the checkpoint formats of both packages: changing them breaks resuming older
runs.

The CLI plumbing: built-in YAML configs named by stem (:func:`builtin_config_path`,
:func:`resolve_config_args`), one :class:`lightning.pytorch.cli.LightningCLI`
run with a ``--threads`` option (:func:`run_lightning_cli`), and the console
script that sends ``fit`` / ``validate`` to it and every other command to
argparse (:func:`run_console`). An argument that cannot be parsed, or that is
refused while the Trainer, its callbacks, the data and the model are built, is
a one-line user error (:func:`argument_errors`, :func:`check_adamw_settings`).

This module imports neither package: the arrows run shared <- tokenizer <- generator.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import random
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from semoco_motion.corpus.reader import node_rank_world
from semoco_motion.errors import MotionInputError, run_cli
from semoco_motion.schedules import warmup_cosine

#: The subcommands that go through the Lightning CLI.
LIGHTNING_COMMANDS = ("fit", "validate")


# --- logging -------------------------------------------------------------------------------


def writes_step_logs(trainer: Any) -> bool:
    """Whether the training step running now is one whose logged values the loggers write.

    Lightning writes step metrics every ``log_every_n_steps`` optimiser steps, counted from 1
    (the step about to finish is ``global_step + 1``), and drops the others; but every
    ``self.log`` still costs about a millisecond of bookkeeping. The generator's 38 loss terms
    a step were about 10% of the motion predictor's training step: a module logs its breakdown only
    when this is True (the progress bar's loss every step). A test of each package reads the
    terms back from the CSV log, so a Lightning that counts otherwise fails it.
    """
    every = int(getattr(trainer, "log_every_n_steps", 0) or 0)
    return every > 0 and (int(trainer.global_step) + 1) % every == 0


# --- validation ------------------------------------------------------------------------------


def validation_loader(dataset: Any, **kwargs: Any) -> DataLoader:
    """A ``DataLoader`` for validation whose passes leave torch's global random state as it was.

    Every DataLoader iterator draws a base seed for its workers from the loader's ``generator``,
    or from the global generator when it has none, even with no workers: each validation pass
    would then shift every later random draw of the training (dropout masks, crops, quantizer
    dropout), so how often a run validates would change the model it trains (the demo's
    evaluator, validated every 50 steps instead of 100, trained differently from step 51 on).
    With a private generator the draw is its own.
    """
    return DataLoader(dataset, generator=torch.Generator(), **kwargs)


def unvalidated_tail(
    max_steps: Any, val_check_interval: Any, check_val_every_n_epoch: Any, limit_val_batches: Any = None
) -> int:
    """How many of a run's last training steps no validation sees (0 when the last step is validated).

    The arguments are the Trainer's settings of those names. With ``val_check_interval`` an
    integer number of steps and ``check_val_every_n_epoch`` None (how every SeMoCo config
    validates), Lightning validates after each multiple of the interval and not at the end of
    training: the steps after the last multiple are trained and never validated, so the best
    checkpoint cannot be one of them (the demo's evaluator trained 250 steps validated every 100,
    and its best checkpoint was step 200's). Any other schedule, or no step budget, gives 0.
    :class:`semoco_motion.progress.ProgressLog` says so when training starts.
    """
    if check_val_every_n_epoch is not None or limit_val_batches == 0:
        return 0
    if not all(
        isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (max_steps, val_check_interval)
    ):
        return 0
    return max_steps % val_check_interval


# --- optimiser -----------------------------------------------------------------------------


def adamw_warmup_cosine(
    parameters: Any,
    lr: float,
    betas: tuple[float, float],
    weight_decay: float,
    warmup_steps: int,
    min_lr_ratio: float,
    max_steps: int,
) -> dict[str, Any]:
    """A LightningModule's ``configure_optimizers`` result: AdamW, stepped by a warm-up + cosine factor.

    The factor is :func:`semoco_motion.schedules.warmup_cosine` over ``max_steps``
    (the Trainer's; both papers' schedules are per step).

    Raises:
        MotionInputError: a setting :func:`check_adamw_settings` refuses.
    """
    check_adamw_settings(lr, betas, weight_decay, max_steps)
    optimizer = torch.optim.AdamW(parameters, lr=lr, betas=betas, weight_decay=weight_decay)
    total = int(max_steps)

    def factor(step: int) -> float:
        return warmup_cosine(step, warmup_steps, total, min_lr_ratio)

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


def check_adamw_settings(
    lr: float,
    betas: Sequence[float],
    weight_decay: float,
    max_steps: int | None = None,
    section: str = "model",
) -> None:
    """Refuse settings AdamW (and the cosine over ``max_steps``, unless None) cannot train with.

    ``section`` is the config section that holds them, for the message.

    Raises:
        MotionInputError: ``lr`` not a positive number, ``betas`` not two numbers in
            ``[0, 1)``, ``weight_decay`` not a number >= 0, or ``max_steps`` unset (the
            cosine needs the step budget).
    """

    def number(v: Any) -> float:
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan

    if not (math.isfinite(number(lr)) and number(lr) > 0):
        raise MotionInputError(f"{section}.lr {lr}: must be a positive number")
    if not (isinstance(betas, Sequence) and len(betas) == 2 and all(0 <= number(b) < 1 for b in betas)):
        raise MotionInputError(f"{section}.betas {betas}: must be two numbers in [0, 1)")
    if not (math.isfinite(number(weight_decay)) and number(weight_decay) >= 0):
        raise MotionInputError(f"{section}.weight_decay {weight_decay}: must be a number >= 0")
    if max_steps is not None and int(max_steps) <= 0:
        given = "" if int(max_steps) == -1 else f" (got {max_steps})"  # -1: Lightning's "unset"
        raise MotionInputError(
            f"set trainer.max_steps to a positive number of steps{given}: the cosine schedule needs the step budget"
        )


# --- exact resume --------------------------------------------------------------------------


def rng_state() -> dict[str, Any]:
    """This process's random-number state: torch (CPU, and CUDA once initialised) and Python's."""
    state: dict[str, Any] = {"torch": torch.get_rng_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore a :func:`rng_state` (its CUDA part only where CUDA is available)."""
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def this_rank_rng(states: list[dict[str, Any]] | None) -> dict[str, Any] | None:
    """This rank's entry of a checkpoint's gathered :func:`rng_state` list (None where it has none)."""
    if not states:
        return None
    rank, _ = node_rank_world()
    return states[rank] if rank < len(states) else None


def gather_objects(obj: Any) -> list[Any]:
    """``obj`` of every rank (a one-element list outside distributed runs); collective under DDP."""
    _, world = node_rank_world()
    if world == 1:
        return [obj]
    out: list[Any] = [None] * world
    torch.distributed.all_gather_object(out, obj)
    return out


def stream_position(batch: Any, trainer: Any) -> tuple[int, tuple[int, ...]] | None:
    """``(worker, position)`` from the ``stream`` tag of a training batch, None for any other batch.

    A resumable stream tags each batch ``stream = [worker, *position]``; validation
    and sanity-check batches do not move the training position.
    """
    if (
        isinstance(batch, dict)
        and "stream" in batch
        and trainer is not None
        and trainer.training
        and not trainer.sanity_checking
    ):
        worker, *position = (int(v) for v in batch["stream"].tolist())
        return worker, tuple(position)
    return None


def data_position_state(
    fmt: str,
    positions: dict[int, tuple[int, ...]],
    batches: int,
    batch_size: int,
    num_workers: int,
    **extra: Any,
) -> dict[str, Any]:
    """A data module's ``state_dict``: the reader positions of every rank and worker.

    Collective under DDP (all ranks call it). ``positions`` is this process's
    ``{worker: position}``; ``extra`` entries (e.g. the ids of the data's codec)
    are stored beside them for :meth:`load_state_dict` to check.
    """
    rank, world = node_rank_world()
    local = {"rank": rank, "positions": {str(w): list(p) for w, p in positions.items()}}
    ranks = gather_objects(local)
    return {
        "format": fmt,
        "batch_size": batch_size,
        "num_workers": num_workers,
        "world_size": world,
        "batches": batches,
        **extra,
        "positions": {str(r["rank"]): r["positions"] for r in ranks},
    }


def restore_data_position(
    state_dict: dict[str, Any], batch_size: int, num_workers: int, width: int
) -> tuple[int, dict[int, tuple[int, ...]]]:
    """``(batches, {worker: position})`` of this rank from a :func:`data_position_state`.

    The same layout of readers (world size, workers, batch size) continues
    exactly where the checkpoint stopped. Any other layout has no exact
    continuation: every reader starts a fresh epoch after the last one any
    reader was in (positions ``(epoch, 0, ...)`` of ``width`` fields), with a warning.
    """
    rank, world = node_rank_world()
    batches = int(state_dict.get("batches", 0))
    mine = {int(w): tuple(int(v) for v in p) for w, p in state_dict["positions"].get(str(rank), {}).items()}
    same = (
        int(state_dict["world_size"]) == world
        and int(state_dict["num_workers"]) == num_workers
        and int(state_dict["batch_size"]) == batch_size
    )
    if same:
        return batches, mine
    last = max((int(p[0]) for ranks in state_dict["positions"].values() for p in ranks.values()), default=-1)
    warnings.warn(
        f"resuming with world size {world}, {num_workers} workers, batch {batch_size} "
        f"(checkpoint: {state_dict['world_size']}, {state_dict['num_workers']}, {state_dict['batch_size']}): "
        f"the data stream restarts at epoch {last + 1}, not at the exact position",
        stacklevel=3,
    )
    return batches, {w: (last + 1,) + (0,) * (width - 1) for w in range(max(1, num_workers))}


# --- the Lightning CLI ---------------------------------------------------------------------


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


def console_parser(prog: str, version: str, description: str | None) -> tuple[argparse.ArgumentParser, Any]:
    """A console script's parser and its subcommands, ``fit`` / ``validate`` listed for the help.

    Their arguments are the Lightning CLI's (:func:`run_console` hands them over
    before argparse parses), so they are listed without options or ``--help``.
    """
    p = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--version", action="version", version=f"{prog} {version}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in LIGHTNING_COMMANDS:
        sub.add_parser(
            name, help=f"{name} through the Lightning CLI (see `{prog} {name} --help`)", add_help=False
        )
    return p, sub


def run_console(
    prog: str,
    argv: list[str],
    build_parser: Callable[[], Any],
    run_lightning: Callable[[str, list[str]], Any],
) -> int:
    """A package's console script under the error contract (:func:`semoco_motion.errors.run_cli`).

    ``fit`` / ``validate`` go to ``run_lightning(command, rest)`` (the Lightning
    CLI parses its own arguments); any other command to the argparse parser's
    ``func``; no command prints the help. Nothing reaches a hub: ``HF_HUB_OFFLINE``
    defaults to 1.
    """
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    def run(argv: list[str]) -> int:
        if argv and argv[0] in LIGHTNING_COMMANDS:
            run_lightning(argv[0], argv[1:])
            return 0
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0
        return int(args.func(args))

    return run_cli(prog, run, argv)


__all__ = [
    "LIGHTNING_COMMANDS",
    "adamw_warmup_cosine",
    "argument_errors",
    "builtin_config_path",
    "check_adamw_settings",
    "console_parser",
    "data_position_state",
    "gather_objects",
    "merge_nested_dict_overrides",
    "resolve_config_args",
    "restore_data_position",
    "rng_state",
    "run_console",
    "run_lightning_cli",
    "set_rng_state",
    "stream_position",
    "this_rank_rng",
    "unvalidated_tail",
    "validation_loader",
]
