"""``semoco-generator``: train, sample and evaluate the dual-axis models (commands land per stage)."""

from __future__ import annotations

import argparse
import sys

from semoco_generator import __version__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="semoco-generator", description=__doc__)
    p.add_argument("--version", action="version", version=f"semoco-generator {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    build_parser().print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
