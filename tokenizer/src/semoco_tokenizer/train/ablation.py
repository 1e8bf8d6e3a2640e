"""The tokenizer ablation: train the variants of the paper's tokenizer tables with matched settings.

Paper appendix "Full Tokenizer Reconstruction Ablation" (table (a): single
chain and split, each with and without semantic distillation) and
"Semantic Branch Design" (no semantics, split branch, single chain with the
loss on level 0 or on levels 0-1). Variants and their config files:

=======================  ============  ========  =================  =====================
variant                  RVQ layout    SemDist.  semantic route     config
=======================  ============  ========  =================  =====================
single_chain             single chain  no        --                 single_chain.yaml
single_chain_sem_l0      single chain  yes       layer 0            single_chain_sem_l0.yaml
single_chain_sem_l01     single chain  yes       layers 0-1         single_chain_sem_l01.yaml
split_nosem              split         no        --                 split_nosem.yaml
semoco                   split         yes       split branch       semoco.yaml
=======================  ============  ========  =================  =====================

Each variant is the base config (``tiny`` by default) with the variant
file's ``model.codec`` entries laid over the base's, so every run shares
the seed, data, steps, optimiser and schedule. Each run is trained with
``semoco-tokenizer fit``, its best-validation checkpoint exported and
evaluated on the test split (with the teacher and the checkpoint's semantic
head when the variant has one). ``DIR/ablation.md`` and ``DIR/ablation.json``
hold the comparison; ``DIR/<variant>/`` the run, ``codec/`` and ``report.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from semoco_motion.atomic import atomic_write_text
from semoco_motion.errors import MotionInputError

ALL_VARIANTS = ("single_chain", "single_chain_sem_l0", "single_chain_sem_l01", "split_nosem", "semoco")
#: The four rows of the paper's tokenizer table (a).
DEFAULT_VARIANTS = ("single_chain", "single_chain_sem_l0", "split_nosem", "semoco")
LABELS = {
    "single_chain": ("Single-chain", False, "--"),
    "single_chain_sem_l0": ("Single-chain", True, "layer 0"),
    "single_chain_sem_l01": ("Single-chain", True, "layers 0-1"),
    "split_nosem": ("Split-branch", False, "--"),
    "semoco": ("Split-branch", True, "split branch"),
}
#: The paper's full-test-split numbers (table "Full Tokenizer Reconstruction Ablation" (a), mm).
PAPER_TABLE = {
    "single_chain": {"mpjpe22_mm": 11.98, "median_mpjpe22_mm": 9.28, "mpjpe77_mm": 15.60, "pa_mpjpe22_mm": 10.12},
    "single_chain_sem_l0": {"mpjpe22_mm": 13.18, "median_mpjpe22_mm": 10.44, "mpjpe77_mm": 18.54, "pa_mpjpe22_mm": 10.84},
    "split_nosem": {"mpjpe22_mm": 10.92, "median_mpjpe22_mm": 9.08, "mpjpe77_mm": 13.70, "pa_mpjpe22_mm": 9.58},
    "semoco": {"mpjpe22_mm": 12.83, "median_mpjpe22_mm": 10.13, "mpjpe77_mm": 15.93, "pa_mpjpe22_mm": 11.07},
}  # fmt: skip


def variant_codec(variant: str) -> dict[str, Any]:
    """The ``model.codec`` overrides of a variant's config file."""
    from semoco_tokenizer.train.cli import config_path

    if variant not in ALL_VARIANTS:
        raise MotionInputError(f"unknown variant {variant!r}; known: {ALL_VARIANTS}")
    config = yaml.safe_load(config_path(variant).read_text())
    return dict((config.get("model") or {}).get("codec") or {})


def _teacher_width(teacher: str | Path) -> int:
    meta = json.loads((Path(teacher) / "config.json").read_text())
    return int(meta["config"]["latent_dim"])


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "--"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The comparison as a markdown table (ours), followed by the paper's numbers for the same variants."""
    lines = [
        "| Variant | RVQ layout | SemDist. | Route | MPJPE-22 | Median-22 | MPJPE-77 | PA-MPJPE-22 | Cos | R@10 "
        "| best val loss | steps | train s |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['layout']} | {'yes' if r['semdist'] else 'no'} | {r['route']} "
            f"| {_fmt(r['mpjpe22_mm'])} | {_fmt(r['median_mpjpe22_mm'])} | {_fmt(r['mpjpe77_mm'])} "
            f"| {_fmt(r['pa_mpjpe22_mm'])} | {_fmt(r['cos'], 3)} | {_fmt(r['r_at_10'], 3)} "
            f"| {_fmt(r['best_val_loss'], 4)} | {r['steps']} | {_fmt(r['train_seconds'], 0)} |"
        )
    paper = [r for r in rows if r["variant"] in PAPER_TABLE]
    if paper:
        lines += ["", "Paper, full test split (mm):", "",
                  "| Variant | MPJPE-22 | Median-22 | MPJPE-77 | PA-MPJPE-22 |", "|---|---:|---:|---:|---:|"]  # fmt: skip
        for r in paper:
            p = PAPER_TABLE[r["variant"]]
            lines.append(f"| {r['variant']} | {p['mpjpe22_mm']:.2f} | {p['median_mpjpe22_mm']:.2f} "
                         f"| {p['mpjpe77_mm']:.2f} | {p['pa_mpjpe22_mm']:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class AblationOptions:
    """What :func:`run_ablation` trains, where, and how long.

    Args:
        corpus: corpus directory.
        out_dir: where the runs and the tables go.
        teacher: teacher directory (required by the semantic variants; also used for
            the teacher-space agreement of every variant).
        max_steps: training steps per variant (default: the base config's; >= 1).
        base_config: config name or path the variants are laid over.
        variants: subset of :data:`ALL_VARIANTS` (default :data:`DEFAULT_VARIANTS`).
        split: the corpus split every variant is evaluated on.
        max_clips: evaluate only the first N clips (N >= 1).
        extra_args: further ``fit`` arguments given to every run (e.g. ``--trainer.val_check_interval 5``).
    """

    corpus: str | Path
    out_dir: str | Path
    teacher: str | Path | None = None
    max_steps: int | None = None
    base_config: str = "tiny"
    variants: tuple[str, ...] | None = None
    split: str = "test"
    max_clips: int | None = None
    extra_args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.variants is not None:
            object.__setattr__(self, "variants", tuple(self.variants))
            for v in self.variants:
                if v not in ALL_VARIANTS:
                    raise MotionInputError(f"unknown variant {v!r}; known: {ALL_VARIANTS}")
        object.__setattr__(self, "extra_args", tuple(self.extra_args))
        if self.max_steps is not None and self.max_steps < 1:
            raise MotionInputError(f"max steps {self.max_steps}: must be at least 1")
        if self.max_clips is not None and self.max_clips < 1:
            raise MotionInputError(f"max clips {self.max_clips}: must be at least 1")


def run_ablation(options: AblationOptions) -> dict[str, Any]:
    """Train, export and evaluate every variant; write ``ablation.md`` and ``ablation.json``.

    Returns:
        ``{"rows": [...], "files": {...}, ...}`` as written to ``ablation.json``.
    """
    from semoco_tokenizer.evaluate import EvaluateOptions, evaluate_codec
    from semoco_tokenizer.export import export_checkpoint
    from semoco_tokenizer.train.cli import config_path, run_lightning
    from semoco_tokenizer.train.module import build_codec_config

    opts = options
    corpus, teacher, max_steps, split = opts.corpus, opts.teacher, opts.max_steps, opts.split
    variants = list(opts.variants or DEFAULT_VARIANTS)
    base_path = config_path(opts.base_config)
    base = yaml.safe_load(base_path.read_text())
    base_model = base.get("model") or {}
    base_codec = dict(base_model.get("codec") or {})
    preset = base_model.get("preset", "paper")
    out = Path(opts.out_dir)
    rows = []
    for v in variants:
        codec = {**base_codec, **variant_codec(v)}
        if teacher is not None:
            codec["semantic_dim"] = _teacher_width(teacher)
        config = build_codec_config(preset, codec)
        if config.semantic_loss and teacher is None:
            raise MotionInputError(f"variant {v} distils the teacher: give a teacher directory")
        run_dir = out / v
        logger = {"class_path": "lightning.pytorch.loggers.CSVLogger",
                  "init_args": {"save_dir": str(run_dir), "name": "fit"}}  # fmt: skip
        args = ["--config", str(base_path), "--model.codec", json.dumps(codec), "--data.corpus_dir", str(corpus),
                "--trainer.default_root_dir", str(run_dir), "--trainer.logger", json.dumps(logger)]  # fmt: skip
        if teacher is not None:
            args += ["--model.teacher_dir", str(teacher)]
        if max_steps is not None:
            args += ["--trainer.max_steps", str(max_steps)]
            interval = (base.get("trainer") or {}).get("val_check_interval")
            if isinstance(interval, int) and max_steps < interval:
                # validate at least once, so that every variant's checkpoint is chosen on val
                args += ["--trainer.val_check_interval", str(max_steps)]
        args += list(opts.extra_args)
        start = time.time()
        cli = run_lightning("fit", args)
        seconds = time.time() - start
        ckpt_cb = cli.trainer.checkpoint_callback
        best = (ckpt_cb.best_model_path or ckpt_cb.last_model_path) if ckpt_cb is not None else ""
        if not best:
            raise RuntimeError(f"variant {v}: training wrote no checkpoint")
        export_checkpoint(best, run_dir / "codec")
        report = evaluate_codec(EvaluateOptions(
            run_dir / "codec", corpus, run_dir / "report.json", split=split, teacher=teacher,
            checkpoint=best if config.semantic_loss and teacher is not None else None,
            max_clips=opts.max_clips, gif=False,
        ))  # fmt: skip
        sem = report.get("semantic") or {}
        head = sem.get("head") or {}
        layout, semdist, route = LABELS[v]
        score = ckpt_cb.best_model_score if ckpt_cb is not None else None
        o = report["overall"]
        rows.append({
            "variant": v, "layout": layout, "semdist": semdist, "route": route,
            **{k: o[k] for k in ("mpjpe22_mm", "median_mpjpe22_mm", "mpjpe77_mm", "median_mpjpe77_mm",
                                 "pa_mpjpe22_mm", "pa_mpjpe77_mm", "num_clips")},
            "cos": head.get("cos"), "r_at_10": head.get("R@10"),
            "teacher_space_cos": (sem.get("teacher_space") or {}).get("cos"),
            "best_val_loss": float(score) if score is not None else None,
            "steps": int(cli.trainer.global_step), "train_seconds": seconds,
            "checkpoint": str(best), "codec_id": report["codec_id"], "codec": config.to_dict(),
        })  # fmt: skip
    result = {
        "format": "semoco-tokenizer-ablation/1",
        "base_config": str(base_path),
        "corpus": str(corpus),
        "teacher": None if teacher is None else str(teacher),
        "split": split,
        "max_steps": max_steps,
        "rows": rows,
        "paper": {k: v for k, v in PAPER_TABLE.items() if k in variants},
        "files": {"markdown": str(out / "ablation.md"), "json": str(out / "ablation.json")},
    }
    atomic_write_text(out / "ablation.md", markdown_table(rows))
    atomic_write_text(out / "ablation.json", json.dumps(result, indent=1) + "\n")
    return result
