"""``semoco-motion text ...`` commands (registered by :func:`add_text_commands`)."""

from __future__ import annotations

import argparse
import json
import sys

from semoco_motion.errors import MotionInputError, run_cli


def _cache(args: argparse.Namespace) -> int:
    from semoco_motion.retrieval.corpus import corpus_captions
    from semoco_motion.text.encoders import get_text_encoder
    from semoco_motion.text.store import build_text_store

    captions = corpus_captions(args.corpus, tuple(args.splits))
    if not captions:
        raise MotionInputError(f"{args.corpus}: no captions in splits {args.splits}")
    encoder = get_text_encoder(args.encoder, device=args.device)
    store = build_text_store(
        captions, encoder, args.out, batch_size=args.batch_size, chunk_size=args.chunk_size, log=print
    )
    print(
        json.dumps(
            {
                "store": str(args.out),
                "encoder_id": store.encoder_id,
                "width": store.width,
                "captions": len(store),
            }
        )
    )
    return 0


def _info(args: argparse.Namespace) -> int:
    from semoco_motion.text.store import TextFeatureStore

    store = TextFeatureStore(args.store)
    print(
        json.dumps(
            {
                "store": str(args.store),
                "encoder_id": store.encoder_id,
                "width": store.width,
                "max_tokens": store.max_tokens,
                "captions": len(store),
            }
        )
    )
    return 0


def add_text_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``text cache`` and ``text info``; each sets ``func(args) -> int``."""
    text = subparsers.add_parser("text", help="text encoders and the caption feature store")
    sub = text.add_subparsers(dest="text_command", required=True)

    cache = sub.add_parser(
        "cache",
        help="encode every unique caption of a corpus once into a feature store",
        description="Reads corpus/{split}/*.tar captions; writes OUT/store.json and "
        "OUT/chunk-*.safetensors (fp16 token features, lengths, mean-pooled features). "
        "An existing store is extended when it was made by the same encoder and refused otherwise.",
    )
    cache.add_argument("--corpus", required=True, help="corpus directory (with train/ val/ test/ shards)")
    cache.add_argument(
        "--encoder",
        default="minilm",
        help="encoder spec: minilm (default), t5:/dir, siglip:/dir, qwen3:/dir, hash[:width]",
    )
    cache.add_argument("--out", required=True, help="store directory to create or extend")
    cache.add_argument("--splits", nargs="+", default=["train", "val", "test"], help="splits to read")
    cache.add_argument("--batch-size", type=int, default=64, help="captions per encoder call")
    cache.add_argument("--chunk-size", type=int, default=4096, help="captions per safetensors chunk")
    cache.add_argument("--device", default="cpu", help="torch device for the encoder (cpu, cuda)")
    cache.set_defaults(func=_cache)

    info = sub.add_parser("info", help="print a feature store's encoder id, width and size")
    info.add_argument("store", help="store directory")
    info.set_defaults(func=_info)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m semoco_motion.text.cli cache ...``."""
    parser = argparse.ArgumentParser(prog="semoco-motion")
    add_text_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["text", *(sys.argv[1:] if argv is None else argv)])
    return run_cli("semoco-motion text", args.func, args)


if __name__ == "__main__":
    raise SystemExit(main())
