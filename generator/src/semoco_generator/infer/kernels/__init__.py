"""The fast sampling path's CPU kernel (``gemv.cpp``), built from source on first use.

torch's ``cpp_extension`` compiles it once per machine into its extension cache
(``TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``; about 30 s on two
cores; ``make install`` does it) and loads the cached build afterwards; a changed
source or flag set rebuilds. It needs a C++ compiler and ninja (``ninja`` is a
dependency of this package). AVX2 and FMA are used where the CPU has them
(``torch.backends.cpu.get_cpu_capability()``), plain loops elsewhere.
"""

from __future__ import annotations

import functools
import logging
import os
import sys
from pathlib import Path
from types import ModuleType

import torch

SOURCE = Path(__file__).with_name("gemv.cpp")
NAME = "semoco_gemv"
log = logging.getLogger(__name__)


class KernelBuildError(RuntimeError):
    """The kernel could not be compiled or loaded on this machine (its first line says why)."""


def _flags() -> list[str]:
    flags = ["-O3"]
    if torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512"):
        flags += ["-mavx2", "-mfma"]
    if torch.backends.openmp.is_available():  # torch's thread pool is OpenMP: at::parallel_for needs the flag
        flags += ["-fopenmp"]
    return flags


def _built() -> bool:
    """Whether the extension cache holds a build (a changed source still rebuilds, without the notice)."""
    from torch.utils import cpp_extension

    try:
        folder = Path(cpp_extension._get_build_directory(NAME, verbose=False))
    except Exception:  # a private helper of torch's: when it moves, say nothing rather than fail
        return True
    return (folder / f"{NAME}.so").exists()


@functools.cache
def gemv() -> ModuleType:
    """The compiled module: ``pack(weight [N, K]) -> packed``, ``linear(x [M, K], packed, N, scale) -> [M, N]``.

    Raises:
        KernelBuildError: no compiler, no ninja, or the build failed.
    """
    from torch.utils import cpp_extension

    try:
        import ninja  # the PyPI wheel's binary, where the venv's bin is not on PATH

        os.environ["PATH"] = f"{ninja.BIN_DIR}{os.pathsep}{os.environ.get('PATH', '')}"
    except ImportError:
        pass
    flags = _flags()
    if not _built():
        print(f"semoco: building the CPU sampling kernel {SOURCE.name} (once per machine, about 30 s)",
              file=sys.stderr, flush=True)  # fmt: skip
    try:
        return cpp_extension.load(
            NAME, [str(SOURCE)], extra_cflags=flags,
            extra_ldflags=["-fopenmp"] if "-fopenmp" in flags else [],
        )  # fmt: skip
    except Exception as err:  # a compiler's or ninja's failure arrives as RuntimeError, OSError, ...
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise KernelBuildError(f"building {SOURCE.name} failed: {first}") from err


@functools.cache
def available() -> bool:
    """Whether :func:`gemv` builds here (a failure is logged once)."""
    try:
        gemv()
    except KernelBuildError as err:
        log.warning("the fast fp32 path falls back to torch's matrix products: %s", err)
        return False
    return True


__all__ = ["SOURCE", "KernelBuildError", "available", "gemv"]
