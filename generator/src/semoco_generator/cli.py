"""``semoco-generator``: train, export, sample and evaluate the dual-axis models.

Commands (each has ``--help``)::

    fit       --config lite|base|tiny|FILE [--data.packet_dir DIR --data.text_store DIR ...]
              train (Lightning CLI; YAML configs; --ckpt_path CKPT resumes)
    validate  --config CONFIG --ckpt_path CKPT        validation loss of a checkpoint
    export    CKPT --out model/ [--packets DIR]       model.safetensors + config.json
    sample    --model model/ --codec codec/ --text "..." [--prompts FILE] [--seconds S]
              [--cfg 3.0] [--num-samples K] [--seed N] --out out/   packets, .npz, .bvh, .gif, index.json

User errors (missing or mismatched inputs) exit with status 2 and one line
naming the file; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from semoco_generator import __version__
from semoco_generator.lightning_cli import LIGHTNING_COMMANDS
from semoco_motion.errors import run_cli


def _print(obj: dict) -> None:
    print(json.dumps(obj, indent=1))


def _export(a: argparse.Namespace) -> int:
    from semoco_generator.export import export_checkpoint

    meta = export_checkpoint(a.checkpoint, a.out, packet_dir=a.packets)
    _print({"out": str(a.out), "model_id": meta["model_id"], "codec_id": meta["codec"]["id"],
            "text_encoder": meta["text_encoder"]["id"], "step": meta["training"]["global_step"]})  # fmt: skip
    return 0


def add_export_command(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser(
        "export",
        help="training checkpoint -> model/ (model.safetensors + config.json)",
        description="Reads a checkpoint of `semoco-generator fit` and the train split of its packets (for the "
        "canonical start anchor); writes model/model.safetensors and model/config.json.",
    )
    e.add_argument("checkpoint", help="Lightning checkpoint of `semoco-generator fit` (reads)")
    e.add_argument("--out", required=True, help="model directory to write")
    e.add_argument(
        "--packets",
        default=None,
        help="packet cache whose train split gives the canonical anchor (default: the one trained on)",
    )
    e.set_defaults(func=_export)


def _sample(a: argparse.Namespace) -> int:
    from semoco_generator.generate import read_prompts, sample_to_dir

    prompts = read_prompts(a.text, a.prompts)
    index = sample_to_dir(a.model, a.codec, prompts, a.out, seconds=a.seconds, cfg_scale=a.cfg,
                          temperature=a.temperature, top_p=a.top_p, num_samples=a.num_samples, seed=a.seed,
                          text_encoder=a.text_encoder, device=a.device)  # fmt: skip
    for e in index["samples"]:
        print(f"{a.out}/{e['files']['gif']}: {e['seconds']:.2f} s ({e['packets']} packets)  {e['prompt']!r}")
    return 0


def add_sample_command(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "sample",
        help="text -> motion: packets, .npz, .bvh and .gif per sample, plus index.json",
        description="Reads an exported text-to-motion model and the codec its packets came from; encodes the "
        "prompts with the model's text encoder; writes per sample PREFIX.packets.npz, PREFIX.npz, PREFIX.bvh, "
        "PREFIX.gif (titled with the prompt) and out/index.json. Without --seconds a sample ends at EOS.",
    )
    s.add_argument("--model", required=True, help="exported generator (semoco-generator export)")
    s.add_argument("--codec", required=True, help="exported codec the model's packets came from")
    s.add_argument("--text", default=None, help="one prompt")
    s.add_argument("--prompts", default=None, help="a UTF-8 file with one prompt per line (# comments)")
    s.add_argument(
        "--seconds", type=float, default=None, help="forced length in seconds (default: stop at EOS)"
    )
    s.add_argument("--cfg", type=float, default=3.0, help="classifier-free guidance scale (1 = none)")
    s.add_argument("--temperature", type=float, default=0.9)
    s.add_argument("--top-p", type=float, default=0.9)
    s.add_argument("--num-samples", type=int, default=1, help="samples per prompt")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--text-encoder", default=None,
                   help="encoder spec when its weights live in a local folder (t5:/path); default: from the model")  # fmt: skip
    s.add_argument("--device", default="cpu")
    s.add_argument("--out", required=True, help="output folder")
    s.set_defaults(func=_sample)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="semoco-generator", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--version", action="version", version=f"semoco-generator {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in LIGHTNING_COMMANDS:
        sub.add_parser(name, help=f"{name} through the Lightning CLI (see `semoco-generator {name} --help`)",
                       add_help=False)  # fmt: skip
    add_export_command(sub)
    add_sample_command(sub)
    return p


def _main(argv: list[str]) -> int:
    if argv and argv[0] in LIGHTNING_COMMANDS:
        from semoco_generator.lightning_cli import run_lightning

        run_lightning(argv[0], argv[1:])
        return 0
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    return int(args.func(args))


def main(argv: list[str] | None = None) -> int:
    """The console script: user errors exit 2 with one line (:func:`semoco_motion.errors.run_cli`)."""
    return run_cli("semoco-generator", _main, list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
