"""A package's console script: ``fit`` / ``validate`` to the Lightning CLI, every other command to argparse.

The tokenizer's and the generator's console scripts are built from :func:`console_parser` and run
by :func:`run_console`, under the error contract of :func:`semoco_motion.errors.run_cli`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import Any

from semoco_motion.errors import run_cli
from semoco_motion.train.cli import LIGHTNING_COMMANDS

__all__ = ["console_parser", "run_console"]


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
