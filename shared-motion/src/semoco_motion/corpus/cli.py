"""``semoco-motion corpus build``, ``corpus info`` and ``corpus coverage``, registered by :func:`add_corpus_commands`.

The command functions return an exit code and raise
:class:`~semoco_motion.errors.MotionInputError` for bad input (the main CLI
prints it and exits 2). ``python -m semoco_motion.corpus`` runs them alone.
"""

from __future__ import annotations

import argparse
import json

from semoco_motion.corpus.build import DEFAULT_SEED, build_corpus
from semoco_motion.corpus.coverage import corpus_coverage, format_coverage, write_coverage
from semoco_motion.corpus.info import corpus_info, format_manifest
from semoco_motion.corpus.shard_source import SOURCE_HELP as SOURCE_HELP_SHARDS
from semoco_motion.errors import run_cli

SOURCE_HELP = (
    "input source, repeatable: synthetic:N[:seed=S][:variety=V] | bvh:DIR[:MAP][:scale=F] | amass:DIR[:texts=DIR] "
    "(options name=LABEL, split=PATH|none, timeline=DIR, window=S, overlap=S) | "
    "bandai:PATH[:share=F][:seed=S][:unpack=DIR][:name=LABEL] (Bandai-Namco-Research-Motiondataset-2: "
    "its dataset-2.tar.xz, a folder holding it, the unpacked folder or a git clone; an archive is unpacked "
    "once into DIR, default bandai-namco-2/ beside --out; its own take split, of which a share F of the "
    "training takes is built)"
)


def _ratios(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TRAIN:VAL:TEST, got {text!r}") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers TRAIN:VAL:TEST, got {text!r}")
    return parts  # type: ignore[return-value]


def _cmd_build(args: argparse.Namespace) -> int:
    manifest = build_corpus(
        args.source,
        args.out,
        seed=args.seed,
        workers=args.workers,
        overwrite=args.overwrite,
        shard_mb=args.shard_mb,
        texts=args.texts,
        split_ratios=args.split,
        window_s=args.window,
        overlap_s=args.overlap,
        progress=not args.quiet,
    )
    if not args.quiet:
        print(format_manifest(manifest, str(args.out)))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    print(corpus_info(args.corpus, as_json=args.json))
    return 0


def _cmd_coverage(args: argparse.Namespace) -> int:
    report = corpus_coverage(
        args.corpus,
        split=args.split,
        reference_split=args.reference_split,
        sources=args.source,
        stride=args.stride,
        jitter_draws=args.jitter_draws,
        jitter_scale=args.jitter_scale,
        jitter_legs=args.jitter_legs,
        seed=args.seed,
        show_progress=not args.quiet,
    )
    if args.out:
        write_coverage(report, args.out)
    print(json.dumps(report, indent=2) if args.json else format_coverage(report))
    return 0


def add_corpus_commands(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``corpus build``, ``corpus info`` and ``corpus coverage`` on ``subparsers``; each sets ``func``."""
    corpus = subparsers.add_parser("corpus", help="build and inspect WebDataset motion corpora")
    sub = corpus.add_subparsers(dest="corpus_command", required=True)
    b = sub.add_parser("build", help="sources -> SOMA77 / UMR499 shards + manifest + train statistics")
    b.add_argument("--source", action="append", required=True, metavar="SPEC", help=SOURCE_HELP)
    b.add_argument("--out", required=True, help="corpus folder to create")
    b.add_argument("--texts", default=None, help="HumanML3D-style caption folder for amass sources")
    b.add_argument(
        "--seed", type=int, default=DEFAULT_SEED, help="split and ordering seed (default %(default)s)"
    )
    b.add_argument(
        "--split",
        type=_ratios,
        default=(0.80, 0.05, 0.15),
        metavar="TRAIN:VAL:TEST",
        help="group split ratios (default 80:5:15)",
    )
    b.add_argument("--workers", type=int, default=1, help="import processes (output does not depend on it)")
    b.add_argument("--shard-mb", type=float, default=64.0, help="shard size cap in MiB (default %(default)s)")
    b.add_argument(
        "--window", type=float, default=None, help="cut caption-less recordings into windows of S s"
    )
    b.add_argument("--overlap", type=float, default=0.0, help="overlap of those windows, seconds")
    b.add_argument("--overwrite", action="store_true", help="replace an existing corpus in --out")
    b.add_argument("--quiet", action="store_true", help="no progress bars or tables")
    b.set_defaults(func=_cmd_build)
    i = sub.add_parser("info", help="a corpus's composition and split tables")
    i.add_argument("corpus", help=f"the corpus: {SOURCE_HELP_SHARDS}")
    i.add_argument("--json", action="store_true", help="print the manifest as JSON")
    i.set_defaults(func=_cmd_info)
    c = sub.add_parser("coverage", help="distance of each clip's poses to the nearest training pose (mm)")
    c.add_argument("corpus", help=f"the corpus: {SOURCE_HELP_SHARDS}")
    c.add_argument("--split", default="test", help="the clips to measure (default %(default)s)")
    c.add_argument(
        "--reference-split", default="train", help="the poses to compare with (default %(default)s)"
    )
    c.add_argument(
        "--source",
        action="append",
        default=None,
        metavar="NAME",
        help="measure only clips of this source (repeatable, e.g. mocap); default every clip",
    )
    c.add_argument("--stride", type=int, default=1, help="every N-th reference frame (default %(default)s)")
    c.add_argument(
        "--jitter-draws",
        type=int,
        default=0,
        help="add N pose-augmented copies of each reference clip (default %(default)s)",
    )
    c.add_argument("--jitter-scale", type=float, default=1.0, help="their angle scale (default %(default)s)")
    c.add_argument("--jitter-legs", action="store_true", help="their legs turned too")
    c.add_argument("--seed", type=int, default=0, help="their seed (default %(default)s)")
    c.add_argument("--out", default=None, help="also write the report as JSON here")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.add_argument("--quiet", action="store_true", help="no progress bars")
    c.set_defaults(func=_cmd_coverage)
    return corpus


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m semoco_motion.corpus")
    add_corpus_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run_cli("corpus", args.func, args)


__all__ = ["add_corpus_commands", "main"]
