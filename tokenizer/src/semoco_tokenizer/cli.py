"""``semoco-tokenizer``: train, export, cache and evaluate the SeMoCo codec."""

from __future__ import annotations

import argparse
import sys

from semoco_tokenizer import __version__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="semoco-tokenizer", description=__doc__)
    p.add_argument("--version", action="version", version=f"semoco-tokenizer {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    build_parser().print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
