"""The one error contract of every ``semoco-*`` command, and the error type for bad input.

Contract (README, "Errors"): a *user error* -- a file that is missing,
malformed, damaged or inconsistent with another input, a name that is
unknown -- ends the command with exit status 2 and one line on stderr::

    PROG: error: <file> [member <name>]: <what is wrong>

with no traceback, and leaves no output behind (writers use
:mod:`semoco_motion.atomic`: a temporary name, renamed when complete).
Anything else is an internal error and keeps its traceback.

User errors are raised as :class:`MotionInputError` (a ``ValueError``) with
a message that starts with the file it is about. Every console entry point
runs its command through :func:`run_cli`::

    from semoco_motion.errors import run_cli

    def main(argv: list[str] | None = None) -> int:
        return run_cli("semoco-generator", _main, argv)   # _main(argv) -> int

:func:`run_cli` also treats the operating system's file errors
(``FileNotFoundError``, ``IsADirectoryError``, ``NotADirectoryError``,
``PermissionError``, ``FileExistsError``) as user errors: they name the path.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

#: The exit status of a user error (argparse's usage errors exit with it too).
USER_ERROR_STATUS = 2
#: Operating-system errors that are about a path the user gave.
FILE_ERRORS = (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError, FileExistsError)


class MotionInputError(ValueError):
    """Raised for malformed files, wrong shapes, non-finite values, unknown names."""


def user_error_message(error: BaseException) -> str | None:
    """The one-line message of a user error, or None when ``error`` is an internal error."""
    if isinstance(error, MotionInputError):
        text = str(error)
    elif isinstance(error, FILE_ERRORS):
        filename = getattr(error, "filename", None)
        text = f"{filename}: {error.strerror or error}" if filename else str(error)
    else:
        return None
    # an error re-raised from a DataLoader worker carries the worker's traceback text: keep its last line
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    if len(lines) > 1 and any(ln.startswith("Traceback") or "Original Traceback" in ln for ln in lines):
        last = lines[-1]
        text = last.split(": ", 1)[1] if last.split(": ", 1)[0].endswith("Error") else last
    return " ".join(text.split("\n")).strip()


def run_cli(prog: str, func: Callable[..., Any], *args: Any) -> int:
    """Run ``func(*args)`` under the error contract; return its exit status.

    A user error prints ``prog: error: message`` to stderr and returns 2; an
    internal error propagates with its traceback; ``func`` returning None
    counts as 0. ``SystemExit`` (argparse's ``--help`` and usage errors)
    passes through.
    """
    try:
        return int(func(*args) or 0)
    except (MotionInputError, *FILE_ERRORS) as e:
        message = user_error_message(e)
        print(f"{prog}: error: {message}", file=sys.stderr)
        return USER_ERROR_STATUS


__all__ = ["FILE_ERRORS", "USER_ERROR_STATUS", "MotionInputError", "run_cli", "user_error_message"]
