"""``semoco-motion retrieval ...`` commands (registered by :func:`add_retrieval_commands`)."""

from __future__ import annotations

import argparse
import json
import sys

from semoco_motion.errors import run_cli


def _fit(args: argparse.Namespace) -> int:
    from semoco_motion.retrieval.fit import fit, load_config

    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.max_steps is not None:
        overrides.append(f"trainer.max_steps={args.max_steps}")
    result = fit(load_config(args.config, overrides), args.corpus, args.text_store, args.out)
    print(json.dumps({k: result[k] for k in ("best", "best_score", "last", "steps", "seconds")}))
    return 0


def _export(args: argparse.Namespace) -> int:
    from semoco_motion.retrieval.export import export_checkpoint

    model = export_checkpoint(args.checkpoint, args.out)
    print(
        json.dumps(
            {
                "out": str(args.out),
                "model_id": model.model_id,
                "text_encoder_id": model.config.text_encoder_id,
            }
        )
    )
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from semoco_motion.retrieval.evaluate import evaluate_retrieval, write_report
    from semoco_motion.retrieval.model import RetrievalModel

    model = RetrievalModel.from_pretrained(args.model, args.device)
    report = evaluate_retrieval(
        model, args.corpus, args.split, args.text_store, args.gallery_size, args.repeats, args.seed
    )
    report["model_dir"] = str(args.model)
    write_report(report, args.out)
    g = report["gallery"]
    summary = {
        "model_id": report["model_id"],
        "out": str(args.out),
        "full_t2m_R@1": report["full"]["t2m"]["R@1"],
    }
    if g:
        summary.update(
            {
                "gallery_t2m_R@1": g["t2m"]["R@1"]["mean"],
                "gallery_m2t_R@1": g["m2t"]["R@1"]["mean"],
                "chance_R@1": g["chance"]["R@1"],
            }
        )
    print(json.dumps(summary))
    return 0


def add_retrieval_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``retrieval fit | export | evaluate``; each sets ``func(args) -> int``."""
    retrieval = subparsers.add_parser(
        "retrieval", help="the TMR-style retrieval model (teacher and evaluator)"
    )
    sub = retrieval.add_subparsers(dest="retrieval_command", required=True)

    fit = sub.add_parser(
        "fit",
        help="train a retrieval model",
        description="Reads corpus/{train,val}/*.tar and a text feature store; writes OUT/checkpoints/ "
        "(best.ckpt on validation R-sum, step*.ckpt, last.ckpt), OUT/logs/ (CSV) and OUT/fit.json.",
    )
    fit.add_argument(
        "--config", required=True, help="YAML config, or a built-in name: paper, tiny, tiny_evaluator"
    )
    fit.add_argument("--corpus", required=True, help="corpus directory")
    fit.add_argument("--text-store", required=True, help="text feature store (semoco-motion text cache)")
    fit.add_argument("--out", required=True, help="run directory")
    fit.add_argument("--seed", type=int, help="override the config's seed (train the evaluator with another)")
    fit.add_argument("--max-steps", type=int, help="override trainer.max_steps")
    fit.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config entry, e.g. --set data.batch_size=64 (repeatable)",
    )
    fit.set_defaults(func=_fit)

    export = sub.add_parser(
        "export",
        help="turn a training checkpoint into model.safetensors + config.json",
        description="Reads a Lightning checkpoint (weights_only); writes OUT/model.safetensors and "
        "OUT/config.json (architecture, feature statistics, text encoder id, model id).",
    )
    export.add_argument("checkpoint", help="Lightning .ckpt file")
    export.add_argument("--out", required=True, help="export directory")
    export.set_defaults(func=_export)

    evaluate = sub.add_parser(
        "evaluate",
        help="text-to-motion and motion-to-text R@1/2/3/5/10 and MedR",
        description="Reads an exported model, a corpus split and a text store made by the model's encoder; "
        "writes a JSON report: galleries (mean, std over repeats), the full split, chance levels, model id.",
    )
    evaluate.add_argument("--model", required=True, help="exported model directory")
    evaluate.add_argument("--corpus", required=True, help="corpus directory")
    evaluate.add_argument("--split", default="test", help="split to evaluate (default: test)")
    evaluate.add_argument("--text-store", required=True, help="text feature store")
    evaluate.add_argument("--out", required=True, help="report JSON file")
    evaluate.add_argument("--gallery-size", type=int, default=32, help="clips per gallery (default 32)")
    evaluate.add_argument("--repeats", type=int, default=30, help="galleries drawn (default 30)")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the gallery draws")
    evaluate.add_argument("--device", default="cpu", help="torch device")
    evaluate.set_defaults(func=_evaluate)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m semoco_motion.retrieval.cli fit ...``."""
    parser = argparse.ArgumentParser(prog="semoco-motion")
    add_retrieval_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["retrieval", *(sys.argv[1:] if argv is None else argv)])
    return run_cli("semoco-motion retrieval", args.func, args)


if __name__ == "__main__":
    raise SystemExit(main())
