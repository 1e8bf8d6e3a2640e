"""``semoco-tokenizer``: train, export, cache, encode/decode and evaluate the SeMoCo codec.

Commands (each has ``--help``)::

    fit       --config CONFIG [--trainer.max_steps N ...]   train (Lightning CLI; YAML configs)
    validate  --config CONFIG --ckpt_path CKPT              validation loss of a checkpoint
    export    CKPT --out codec/                             model.safetensors + config.json
    cache     --codec codec/ --corpus corpus/ --out packets/ [--rank R --world-size W]
    encode    motion.npz --codec codec/ --out packets.npz
    decode    packets.npz --codec codec/ --out motion.npz [--levels K]
              (or --shard packets/test/shard-r0-000000.tar --key KEY)
    evaluate  --codec codec/ --corpus corpus/ --split test --out report.json
              [--levels K | --per-level] [--teacher DIR] [--checkpoint CKPT]
    ablation  --corpus corpus/ --teacher DIR --out DIR [--max-steps N]
    plot      RUN_DIR [--out DIR]                           loss and codebook-perplexity curves

``--config`` takes a YAML path or the name of a built-in config
(``semoco``, ``tiny``, ``single_chain``, ``single_chain_sem_l0``,
``single_chain_sem_l01``, ``split_nosem``; with or without ``.yaml``).
"""

from __future__ import annotations

import argparse
import json
import sys

from semoco_motion.corpus.shard_source import SOURCE_HELP
from semoco_motion.errors import MotionInputError
from semoco_motion.train.console import console_parser, run_console
from semoco_tokenizer import __version__
from semoco_tokenizer.train.cli import run_lightning

# --- argparse commands ------------------------------------------------------------------

SKIP_DAMAGED_HELP = (
    "skip a truncated shard or a sample that does not decode, and count it in the output "
    "(default: stop with an error naming the shard and member)"
)


def _print(obj: dict) -> None:
    print(json.dumps(obj, indent=1))


def _export(a: argparse.Namespace) -> int:
    from semoco_tokenizer.export import export_checkpoint

    meta = export_checkpoint(a.checkpoint, a.out)
    _print({"out": str(a.out), "codec_id": meta["codec_id"], "teacher": meta["teacher"]})
    return 0


def _cache(a: argparse.Namespace) -> int:
    from semoco_tokenizer.cache import CacheOptions, cache_packets

    options = CacheOptions(
        a.codec, a.corpus, a.out, rank=a.rank, world_size=a.world_size, splits=a.splits,
        shard_mb=a.shard_mb, overwrite=a.overwrite, device=a.device, skip_damaged=a.skip_damaged,
    )  # fmt: skip
    try:
        result = cache_packets(options)
    except FileExistsError as e:
        raise FileExistsError(f"{e} (--overwrite)") from None
    _print(
        {
            **{k: result[k] for k in ("rank", "world_size", "counts", "merged")},
            "damaged": len(result["damaged"]),
        }
    )
    return 0


def _encode(a: argparse.Namespace) -> int:
    from semoco_tokenizer.motion_files import EncodeOptions, encode_motion_file

    info = encode_motion_file(EncodeOptions(a.motion, a.codec, a.out, device=a.device))
    _print(info)
    return 0


def _decode(a: argparse.Namespace) -> int:
    from semoco_tokenizer.motion_files import DecodeOptions, decode_packets_file

    if (a.packets is None) == (a.shard is None):
        raise MotionInputError("decode: give either a packets .npz or --shard SHARD --key KEY")
    if a.shard is not None and a.key is None:
        raise MotionInputError(f"{a.shard}: decode --shard needs --key")
    options = DecodeOptions(a.codec, a.out, packets_path=a.packets, shard=a.shard, key=a.key, levels=a.levels,
                            world=a.world, device=a.device)  # fmt: skip
    info = decode_packets_file(options)
    _print(info)
    return 0


def _evaluate(a: argparse.Namespace) -> int:
    from semoco_tokenizer.evaluate import EvaluateOptions, evaluate_codec

    options = EvaluateOptions(
        a.codec, a.corpus, a.out, split=a.split, levels=a.levels, per_level=a.per_level, teacher=a.teacher,
        checkpoint=a.checkpoint, max_clips=a.max_clips, gif=not a.no_gif, device=a.device,
        skip_damaged=a.skip_damaged,
    )  # fmt: skip
    report = evaluate_codec(options)
    o = report["overall"]
    _print({"out": str(a.out), "num_clips": o["num_clips"], "mpjpe22_mm": o["mpjpe22_mm"],
            "mpjpe77_mm": o["mpjpe77_mm"], "pa_mpjpe22_mm": o["pa_mpjpe22_mm"], "files": report["files"],
            "damaged": report["damaged"]["count"]})  # fmt: skip
    return 0


def _ablation(a: argparse.Namespace) -> int:
    from semoco_tokenizer.train.ablation import AblationOptions, run_ablation

    options = AblationOptions(
        a.corpus, a.out, teacher=a.teacher, max_steps=a.max_steps, base_config=a.config,
        variants=a.variants, split=a.split, max_clips=a.max_clips,
    )  # fmt: skip
    result = run_ablation(options)
    _print({"table": result["files"], "variants": [r["variant"] for r in result["rows"]]})
    return 0


def _plot(a: argparse.Namespace) -> int:
    from semoco_tokenizer.plots import plot_training

    _print(plot_training(a.run_dir, a.out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p, sub = console_parser("semoco-tokenizer", __version__, __doc__)

    e = sub.add_parser("export", help="training checkpoint -> codec/ (model.safetensors + config.json)")
    e.add_argument("checkpoint", help="Lightning checkpoint of `semoco-tokenizer fit` (reads)")
    e.add_argument("--out", required=True, help="codec directory to write")
    e.set_defaults(func=_export)

    c = sub.add_parser(
        "cache",
        help="encode every clip of a corpus into packet shards",
        description="Reads corpus/{split}/*.tar; writes packets/{split}/shard-r{rank}-NNNNNN.tar "
        "(codes.npy int16 [T, 16], anchor.npy, json) and, once every rank is done, packets/meta.json.",
    )
    c.add_argument("--codec", required=True, help="exported codec directory (reads)")
    c.add_argument("--corpus", required=True, help=f"the corpus (reads): {SOURCE_HELP}")
    c.add_argument("--out", required=True, help="packet directory (writes)")
    c.add_argument("--rank", type=int, default=None, help="this process's rank (default: RANK or 0)")
    c.add_argument(
        "--world-size", type=int, default=None, help="number of processes (default: WORLD_SIZE or 1)"
    )
    c.add_argument("--splits", nargs="+", default=None, help="splits to encode (default: all)")
    c.add_argument("--shard-mb", type=float, default=64.0, help="packet shard size cap in MiB")
    c.add_argument("--overwrite", action="store_true", help="replace this rank's earlier shards")
    c.add_argument("--skip-damaged", action="store_true", help=SKIP_DAMAGED_HELP)
    c.add_argument("--device", default="cpu")
    c.set_defaults(func=_cache)

    n = sub.add_parser(
        "encode",
        help="tokenize a motion file",
        description="Reads a semoco-motion/1 .npz on the codec's skeleton (resampled to 50 fps and "
        "canonicalised as corpus clips are); writes packets .npz (codes int16 [T, 16], anchor, canonical).",
    )
    n.add_argument("motion", help="motion .npz (reads)")
    n.add_argument("--codec", required=True, help="exported codec directory (reads)")
    n.add_argument("--out", required=True, help="packets .npz (writes)")
    n.add_argument("--device", default="cpu")
    n.set_defaults(func=_encode)

    d = sub.add_parser(
        "decode",
        help="packets -> motion file",
        description="Reads a packets .npz (from `encode`) or one sample of a packet shard; writes a "
        "semoco-motion/1 .npz at 50 fps.",
    )
    d.add_argument("packets", nargs="?", default=None, help="packets .npz (reads)")
    d.add_argument("--shard", default=None, help="a packet shard (instead of a packets .npz)")
    d.add_argument("--key", default=None, help="sample key inside --shard")
    d.add_argument("--codec", required=True, help="exported codec directory (reads)")
    d.add_argument("--out", required=True, help="motion .npz (writes)")
    d.add_argument("--levels", type=int, default=None, help="kinematic levels after the semantic code (0-15)")
    d.add_argument("--world", action="store_true", help="undo the canonicalisation recorded by `encode`")
    d.add_argument("--device", default="cpu")
    d.set_defaults(func=_decode)

    v = sub.add_parser(
        "evaluate",
        help="reconstruction report of a codec on a corpus split",
        description="Reads the codec and corpus/{split}; writes report.json, report.cdf.png (per-sequence "
        "MPJPE CDF), report.worst_median.gif and, with --per-level, report.levels.png.",
    )
    v.add_argument("--codec", required=True, help="exported codec directory (reads)")
    v.add_argument("--corpus", required=True, help=f"the corpus (reads): {SOURCE_HELP}")
    v.add_argument("--split", default="test")
    v.add_argument("--out", required=True, help="report .json (writes; plots beside it)")
    g = v.add_mutually_exclusive_group()
    g.add_argument("--levels", type=int, default=None, help="kinematic levels used after the semantic code")
    g.add_argument("--per-level", action="store_true", help="evaluate every prefix k = 0..15 in one run")
    v.add_argument("--teacher", default=None, help="teacher directory: teacher-space agreement (reads)")
    v.add_argument("--checkpoint", default=None, help="training checkpoint: semantic-head cosine (reads)")
    v.add_argument("--max-clips", type=int, default=None, help="evaluate only the first N clips")
    v.add_argument("--no-gif", action="store_true", help="skip the worst / median GIF")
    v.add_argument("--skip-damaged", action="store_true", help=SKIP_DAMAGED_HELP)
    v.add_argument("--device", default="cpu")
    v.set_defaults(func=_evaluate)

    b = sub.add_parser(
        "ablation",
        help="train the tokenizer-table variants with matched settings and compare them",
        description="Writes DIR/<variant>/ (training run, codec/, report.json) and DIR/ablation.md + .json.",
    )
    b.add_argument("--corpus", required=True, help="corpus directory (reads)")
    b.add_argument("--teacher", default=None, help="teacher directory (needed by the semantic variants)")
    b.add_argument("--out", required=True, help="output directory (writes)")
    b.add_argument("--max-steps", type=int, default=None, help="training steps per variant")
    b.add_argument("--config", default="tiny", help="base config (default: tiny)")
    b.add_argument("--variants", nargs="+", default=None, help="variants (default: the four of the table)")
    b.add_argument("--split", default="test")
    b.add_argument("--max-clips", type=int, default=None)
    b.set_defaults(func=_ablation)

    t = sub.add_parser(
        "plot",
        help="training curves of a fit run: loss.png and perplexity.png",
        description="Reads the CSVLogger metrics.csv of a `fit` run (RUN_DIR/metrics.csv, or the newest one "
        "below RUN_DIR); writes loss.png (training and validation loss) and perplexity.png (codebook "
        "perplexity per packet column) into --out (default: beside metrics.csv).",
    )
    t.add_argument("run_dir", help="a run folder such as runs/tokenizer/tiny/version_0 (reads)")
    t.add_argument("--out", default=None, help="folder for the PNGs (writes; default: the run folder)")
    t.set_defaults(func=_plot)
    return p


def main(argv: list[str] | None = None) -> int:
    """The console script (:func:`semoco_motion.train.console.run_console`): user errors exit 2 with one line."""
    return run_console(
        "semoco-tokenizer", list(sys.argv[1:] if argv is None else argv), build_parser, run_lightning
    )


if __name__ == "__main__":
    sys.exit(main())
