"""Reconstruction evaluation of an exported codec (paper "Motion Reconstruction", appendix
"Reconstruction Diagnostics", "Semantic Branch Design", "Evaluation Protocols").

For every clip of a corpus split (clips under 8 records are skipped and
counted): records -> packets (:func:`~semoco_tokenizer.inference.encode_records`)
-> records from the semantic code plus the first K kinematic levels (all 15
by default) -> joints by UMR materialisation from the clip's true anchor,
compared with the corpus's ground-truth joints.

What the report measures (all errors in mm, pelvis aligned):

* ``overall`` and ``per_source``: MPJPE-22 (SMPL-22 joints inside SOMA77)
  and MPJPE-77 (frame-weighted means), their medians over sequences, and
  PA-MPJPE (one similarity fit per sequence), from
  :func:`semoco_motion.metrics.reconstruction_report` applied to each clip
  and pooled with the same frame weights (equal to one call on all clips,
  without holding every clip in memory).
* ``per_recording``: the same for each group of every source but the
  synthesizer (a recording, e.g. one BVH file cut into windows; the
  synthesizer's groups are performers; keys are the group ids, ``source/name``).
* ``physics``: FootSkate (m/s) and Jerk (m/s^3) of the reconstructions and
  of the ground truth, on world-space positions at 50 fps, pooled over
  clips as the metric functions pool a list of clips; ``physics.per_source``
  the same per source (``{source: {"reconstruction", "ground_truth"}}``).
* ``codebooks``: per packet column, on this split: ``usage`` (fraction of
  entries used at least once), ``perplexity`` (exp of the entropy of the
  code histogram; at most the codebook size), ``dead_ratio`` (fraction of
  entries never used on this split, 1 - usage) and ``ema_dead_ratio``
  (fraction whose training EMA count is below the dead-code threshold).
* ``semantic`` (with a ``teacher``): windows of 64 records (stride 32, at most
  4 per clip, full windows only), the teacher reading frames start+1 ..
  start+64 as in training (``semoco_tokenizer.train.data``):

  - ``teacher_space``: cosine between the teacher descriptor of the
    reconstructed window and of the ground-truth window, and teacher-neighbour
    R@k: for each window, whether its ground-truth descriptor is among the k
    nearest ground-truth descriptors of the reconstruction's descriptor
    (gallery: all windows of the split). This measures how much of what the
    teacher sees survives the codec; it is not the paper's Cos column.
  - ``head`` (needs the training ``checkpoint``, since the export leaves the head out):
    the paper's Cos and R@10 of table "Semantic Branch Design": cosine between
    G(z_sem) of the window (the window's 64 records encoded alone, as in
    training) and the teacher descriptor of the ground-truth window, and R@k
    of the ground truth among all windows for the query G(z_sem).

  The teacher is the distillation target, not an independent evaluator.
* ``bitrate_bps``: packet rate x codes used x bits per code.

Files: ``report.json``; ``report.cdf.png`` (per-sequence MPJPE CDF);
``report.worst_median.gif`` (the worst and the median clip by MPJPE-22,
each beside its ground truth); with ``per_level``, ``report.levels.png``
(MPJPE against the number of kinematic levels k = 0..15) and the curve in
``report.json["per_level"]``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from semoco_motion.atomic import atomic_write_text
from semoco_motion.corpus.reader import MIN_RECORDS, corpus_shards, iter_samples, window_starts
from semoco_motion.corpus.shards import DamageLog
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics import (
    foot_skate_stats,
    jerk_m_s3,
    recall_at_k,
    reconstruction_report,
    retrieval_ranks,
)
from semoco_motion.skeleton import get_skeleton
from semoco_motion.umr import materialize_motion
from semoco_tokenizer.corpus_pass import clip_progress, manifest_sha256, shard_samples
from semoco_tokenizer.export import checkpoint_entry
from semoco_tokenizer.inference import decode_codes, encode_records, load_codec, normalise
from semoco_tokenizer.models import SemanticHead
from semoco_tokenizer.models.columns import column_names, packet_codebooks, semantic_embeddings
from semoco_tokenizer.plots import plot_cdf, plot_levels, plot_training
from semoco_tokenizer.train.data import TEACHER_FRAMES

REPORT_FORMAT = "semoco-codec-eval/1"
RECON_KEYS = (
    "mpjpe22_mm",
    "mpjpe77_mm",
    "median_mpjpe22_mm",
    "median_mpjpe77_mm",
    "pa_mpjpe22_mm",
    "pa_mpjpe77_mm",
    "root_error_mm",
)
RECALL_KS = (1, 5, 10)


# --- reading the split -------------------------------------------------------------------


def iter_split(
    corpus_dir: str | Path, split: str, with_joints: bool = True, damaged: DamageLog | None = None
) -> Iterator[dict]:
    """Every clip of a split (local shards, manifest order) with its shard path in ``shard``.

    A damaged shard or sample stops it (``DamagedShardError`` naming shard and member)
    unless ``damaged`` is given: then it is recorded there and skipped.
    """
    for s in iter_samples(corpus_shards(corpus_dir, split), with_joints, damaged):
        s["source"] = s["meta"].get("source", "")
        s["captions"] = list(s["meta"].get("captions", []))
        yield s


# --- pooling per-clip numbers --------------------------------------------------------------


class ReconPool:
    """Per-clip reconstruction reports pooled into the report of all clips.

    ``reconstruction_report([pred], [target])`` of one clip gives that clip's
    frame means; frame-weighted means of those are the frame-weighted means
    of all clips (every frame has the same joints), and the medians are the
    medians of the per-clip values, as in one call on the whole list.
    """

    def __init__(self) -> None:
        self.rows: list[dict[str, float]] = []

    def add(self, pred: Tensor, target: Tensor) -> dict[str, float]:
        """Add one clip (``[N, 77, 3]`` metres each); return its own report."""
        row = reconstruction_report([pred], [target])
        self.rows.append(row)
        return row

    def report(self) -> dict[str, float]:
        if not self.rows:
            return {**dict.fromkeys(RECON_KEYS, float("nan")), "num_clips": 0, "num_frames": 0}
        frames = np.array([r["num_frames"] for r in self.rows], dtype=np.float64)
        out: dict[str, Any] = {}
        for tag in ("22", "77"):
            per = np.array([r[f"mpjpe{tag}_mm"] for r in self.rows])
            pa = np.array([r[f"pa_mpjpe{tag}_mm"] for r in self.rows])
            out[f"mpjpe{tag}_mm"] = float((per * frames).sum() / frames.sum())
            out[f"median_mpjpe{tag}_mm"] = float(np.median(per))
            out[f"pa_mpjpe{tag}_mm"] = float((pa * frames).sum() / frames.sum())
            out[f"max_mpjpe{tag}_mm"] = float(per.max())
        root = np.array([r["root_error_mm"] for r in self.rows])
        out["root_error_mm"] = float((root * frames).sum() / frames.sum())
        out["num_clips"] = len(self.rows)
        out["num_frames"] = int(frames.sum())
        return out


class PhysicsPool:
    """FootSkate and Jerk pooled over clips exactly as the metric functions pool a list of clips."""

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self.skate_sum = 0.0
        self.contacts = 0
        self.jerk_sum = 0.0
        self.jerk_terms = 0

    def add(self, joints: Tensor) -> None:
        s = foot_skate_stats(joints, self.fps)
        self.skate_sum += s.foot_skate_m_s * s.num_contacts
        self.contacts += s.num_contacts
        if joints.shape[0] >= 4:
            terms = (joints.shape[0] - 3) * joints.shape[1]
            self.jerk_sum += jerk_m_s3(joints, self.fps) * terms
            self.jerk_terms += terms

    def report(self) -> dict[str, float]:
        return {
            "foot_skate_m_s": self.skate_sum / self.contacts if self.contacts else 0.0,
            "foot_contacts": self.contacts,
            "jerk_m_s3": self.jerk_sum / self.jerk_terms if self.jerk_terms else float("nan"),
        }


def codebook_report(codec: Any, counts: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per packet column: usage, perplexity, dead ratios (see the module docstring); ``counts [16, K]``."""
    out = {}
    names = column_names(codec.config)
    for c, book in enumerate(packet_codebooks(codec)):
        n = counts[c]
        total = n.sum()
        p = n / total if total else n.astype(np.float64)
        nz = p[p > 0]
        out[f"c{c:02d}"] = {
            "name": names[c],
            "size": int(book.size),
            "usage": float((n > 0).mean()),
            "perplexity": float(np.exp(-(nz * np.log(nz)).sum())) if total else 0.0,
            "dead_ratio": float((n == 0).mean()),
            "ema_dead_ratio": float((book.cluster_size < book.dead_code_threshold).float().mean()),
            "packets": int(total),
        }
    return out


# --- semantic agreement ------------------------------------------------------------------------


def _windows(num_records: int, key: str) -> list[int]:
    """Starts of the full 64-record windows of a clip (stride 32, at most 4, the reader's choice at epoch 0)."""
    return [s for s in window_starts(num_records, TEACHER_FRAMES, 32, 4, seed=0, epoch=0, key=key)
            if s + TEACHER_FRAMES <= num_records]  # fmt: skip


def _window_joints(joints: Tensor, start: int) -> Tensor:
    """Frames start+1 .. start+64 of a clip, root x, z of frame ``start`` at 0 (the training input)."""
    w = joints[start + 1 : start + 1 + TEACHER_FRAMES].clone()
    origin = joints[start, 0]
    w[..., 0] -= origin[0]
    w[..., 2] -= origin[2]
    return w


def _agreement(query: Tensor, gallery: Tensor) -> dict[str, Any]:
    cos = torch.nn.functional.cosine_similarity(query.double(), gallery.double(), dim=-1)
    ranks = retrieval_ranks(query, gallery, "t2m")
    recall = recall_at_k(ranks, RECALL_KS)
    n = int(query.shape[0])
    return {
        "cos": float(cos.mean()),
        **{f"R@{k}": v for k, v in recall.items()},
        **{f"chance_R@{k}": min(1.0, k / n) for k in RECALL_KS},
        "gallery": n,
    }


def _load_head(checkpoint: str | Path, codec: Any) -> SemanticHead:
    """The semantic head G of a training checkpoint whose codec is the exported one."""
    entry = checkpoint_entry(checkpoint)
    state = entry["state_dict"]
    for k, v in codec.state_dict().items():
        if k not in state or not torch.equal(state[k].to(v.device), v):
            raise MotionInputError(f"{checkpoint}: its codec differs from the exported one (tensor {k})")
    head_state = {k[len("semantic_head.") :]: v for k, v in state.items() if k.startswith("semantic_head.")}
    if not head_state:
        raise MotionInputError(f"{checkpoint}: no semantic head (trained without the semantic loss)")
    c = codec.config
    head = SemanticHead(c.latent_dim, c.semantic_hidden, c.semantic_dim)
    head.load_state_dict(head_state)
    return head.eval()


# --- the evaluation -----------------------------------------------------------------------------------


def _reconstruct(
    codec: Any, stats: Any, skeleton: Any, sample: dict, codes: Tensor, levels: int | None
) -> Tensor:
    n = int(sample["records"].shape[0])
    rec = decode_codes(codec, stats, codes, levels=levels, num_records=n)
    anchor = torch.as_tensor(sample["anchor"], dtype=torch.float32)
    return materialize_motion(rec, anchor, skeleton, codec.config.fps).joints().float()


@dataclass(frozen=True)
class EvaluateOptions:
    """What :func:`evaluate_codec` reads, writes and measures.

    Args:
        codec_dir: exported codec folder (reads).
        corpus_dir: corpus folder (reads).
        out_path: report ``.json`` (writes; the plots go beside it).
        split: the corpus split evaluated.
        levels: kinematic levels used after the semantic code (0..15); None = all.
        per_level: also evaluate every prefix k = 0..15 (reconstruction only) and plot the curve.
        teacher: exported retrieval model for the semantic agreement (optional).
        checkpoint: the training checkpoint of this codec, for the semantic head's cosine (optional).
        max_clips: evaluate only the first N usable clips of the split (N >= 1).
        gif: render the worst / median GIF.
        device: where the codec and the teacher run.
        skip_damaged: skip damaged shards and samples (listed under ``damaged`` in the report)
            instead of stopping at the first.
    """

    codec_dir: str | Path
    corpus_dir: str | Path
    out_path: str | Path
    split: str = "test"
    levels: int | None = None
    per_level: bool = False
    teacher: str | Path | None = None
    checkpoint: str | Path | None = None
    max_clips: int | None = None
    gif: bool = True
    device: str = "cpu"
    skip_damaged: bool = False

    def __post_init__(self) -> None:
        if self.levels is not None and self.levels < 0:
            raise MotionInputError(f"levels {self.levels}: must be at least 0")
        if self.max_clips is not None and self.max_clips < 1:
            raise MotionInputError(f"max clips {self.max_clips}: must be at least 1")


def evaluate_codec(options: EvaluateOptions) -> dict[str, Any]:
    """Evaluate an exported codec on a corpus split and write the report and plots (module docstring).

    Returns:
        the report dictionary (also written to ``options.out_path``).
    """
    o = options
    codec_dir, corpus_dir, split, out_path, device = o.codec_dir, o.corpus_dir, o.split, o.out_path, o.device
    levels, per_level, max_clips = o.levels, o.per_level, o.max_clips
    teacher, checkpoint = o.teacher, o.checkpoint
    codec, stats, meta = load_codec(codec_dir, device)
    config = codec.config
    if levels is not None and not 0 <= levels < config.num_codes:
        raise MotionInputError(f"levels {levels}: must be in 0..{config.num_codes - 1}")
    skeleton = get_skeleton(config.skeleton)
    fps = config.fps
    teacher_model = None
    if teacher is not None:
        from semoco_motion.retrieval.roles import load_teacher

        teacher_model = load_teacher(teacher, device)
    head = (
        _load_head(checkpoint, codec).to(device)
        if checkpoint is not None and teacher_model is not None
        else None
    )

    overall, per_source, per_recording = ReconPool(), defaultdict(ReconPool), defaultdict(ReconPool)
    phys_rec, phys_gt = PhysicsPool(fps), PhysicsPool(fps)
    # FootSkate and Jerk per source, real and reconstructed (a codec may move like its training
    # motion on one source and not on another)
    phys_source: dict[str, tuple[PhysicsPool, PhysicsPool]] = defaultdict(
        lambda: (PhysicsPool(fps), PhysicsPool(fps))
    )
    level_pools = {k: ReconPool() for k in range(config.num_codes)} if per_level else {}
    counts = np.zeros((config.num_codes, config.codebook_size), dtype=np.int64)
    clips: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    desc_rec, desc_gt, desc_head = [], [], []
    damaged = DamageLog() if o.skip_damaged else None
    total = shard_samples(corpus_dir, corpus_shards(corpus_dir, split))
    bar = clip_progress(
        total if max_clips is None or total is None else min(total, max_clips), f"evaluate {split}"
    )
    for sample in iter_split(corpus_dir, split, with_joints=True, damaged=damaged):
        bar.update()
        n = int(sample["records"].shape[0])
        if n < MIN_RECORDS:
            skipped.append(
                {"key": sample["key"], "records": n, "reason": f"fewer than {MIN_RECORDS} records"}
            )
            continue
        if max_clips is not None and len(clips) >= max_clips:
            break
        codes = encode_records(codec, stats, sample["records"])
        for c in range(config.num_codes):
            counts[c] += np.bincount(codes[:, c].numpy(), minlength=config.codebook_size)
        gt = torch.as_tensor(sample["joints"], dtype=torch.float32)
        pred = _reconstruct(codec, stats, skeleton, sample, codes, levels)
        row = overall.add(pred, gt)
        per_source[sample["source"]].add(pred, gt)
        if (sample["meta"].get("provenance") or {}).get("importer") != "synthetic":
            per_recording[str(sample["meta"].get("group") or sample["source"])].add(pred, gt)
        phys_rec.add(pred)
        phys_gt.add(gt)
        phys_source[sample["source"]][0].add(pred)
        phys_source[sample["source"]][1].add(gt)
        clips.append({"key": sample["key"], "shard": sample["shard"], "source": sample["source"],
                      **{k: row[k] for k in ("mpjpe22_mm", "mpjpe77_mm", "pa_mpjpe22_mm")}})  # fmt: skip
        for k, pool in level_pools.items():
            pool.add(pred if k == (levels if levels is not None else config.num_codes - 1)
                     else _reconstruct(codec, stats, skeleton, sample, codes, k), gt)  # fmt: skip
        if teacher_model is not None:
            starts = _windows(n, sample["key"])
            if starts:
                w_gt = torch.stack([_window_joints(gt, s) for s in starts])
                w_rec = torch.stack([_window_joints(pred, s) for s in starts])
                desc_gt.append(teacher_model.window_descriptor(w_gt.to(device), fps).cpu())
                desc_rec.append(teacher_model.window_descriptor(w_rec.to(device), fps).cpu())
                if head is not None:
                    x = torch.stack(
                        [normalise(sample["records"][s : s + TEACHER_FRAMES], stats) for s in starts]
                    )
                    with torch.no_grad():
                        z = semantic_embeddings(codec, codec.encode(x.to(device)))
                        desc_head.append(head(z).cpu())

    bar.close()
    out_path = Path(out_path)
    stem = out_path.with_suffix("")
    files: dict[str, str] = {"report": str(out_path)}
    used = config.num_codes if levels is None else levels + 1
    bits = (config.codebook_size - 1).bit_length()
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "codec_id": meta["codec_id"],
        "codec_dir": str(codec_dir),
        "corpus": {"dir": str(corpus_dir), "manifest_sha256": manifest_sha256(corpus_dir)},
        "split": split,
        "levels": levels,
        "codes_used": used,
        "packet_rate_hz": config.packet_rate,
        "bitrate_bps": config.packet_rate * used * bits,
        "overall": overall.report(),
        "per_source": {s: p.report() for s, p in sorted(per_source.items())},
        "per_recording": {g: p.report() for g, p in sorted(per_recording.items())},
        "physics": {
            "fps": fps,
            "reconstruction": phys_rec.report(),
            "ground_truth": phys_gt.report(),
            "per_source": {
                src: {"reconstruction": rec.report(), "ground_truth": gt_.report()}
                for src, (rec, gt_) in sorted(phys_source.items())
            },
        },
        "codebooks": codebook_report(codec, counts),
        "skipped": {"count": len(skipped), "clips": skipped},
        "damaged": (damaged or DamageLog()).to_dict(),
    }
    if teacher_model is None:
        report["semantic"] = None
        report["semantic_note"] = "no --teacher given"
    elif not desc_gt:
        report["semantic"] = None
        report["semantic_note"] = f"no clip of {split} has a full {TEACHER_FRAMES}-record window"
    else:
        g, r = torch.cat(desc_gt), torch.cat(desc_rec)
        sem: dict[str, Any] = {
            "teacher_id": teacher_model.model_id,
            "training_teacher_id": (meta.get("teacher") or {}).get("id"),
            "windows": int(g.shape[0]),
            "teacher_space": _agreement(r, g),
            "head": _agreement(torch.cat(desc_head), g) if desc_head else None,
        }
        if head is None:
            sem["head_note"] = "pass --checkpoint (the export leaves the semantic head out)"
        report["semantic"] = sem
    if clips:
        order = sorted(range(len(clips)), key=lambda i: clips[i]["mpjpe22_mm"])
        worst, median = clips[order[-1]], clips[order[(len(order) - 1) // 2]]
        report["worst"] = {k: worst[k] for k in ("key", "source", "mpjpe22_mm", "mpjpe77_mm")}
        report["median"] = {k: median[k] for k in ("key", "source", "mpjpe22_mm", "mpjpe77_mm")}
        report["per_sequence"] = [
            {k: c[k] for k in ("key", "source", "mpjpe22_mm", "mpjpe77_mm")} for c in clips
        ]
        files["cdf_png"] = str(plot_cdf(
            f"{stem}.cdf.png",
            {"MPJPE-22": [c["mpjpe22_mm"] for c in clips], "MPJPE-77": [c["mpjpe77_mm"] for c in clips]},
            f"Per-sequence reconstruction error ({split}, n={len(clips)}, {used} codes/packet)",
        ))  # fmt: skip
        if o.gif:
            files["gif"] = str(_render_worst_median(codec, stats, skeleton, corpus_dir, split, worst, median,
                                                    levels, f"{stem}.worst_median.gif"))  # fmt: skip
    if per_level:
        curve = []
        for k, pool in level_pools.items():
            r = pool.report()
            curve.append({"levels": k, "codes": k + 1, "bitrate_bps": config.packet_rate * (k + 1) * bits,
                          **{key: r[key] for key in RECON_KEYS}})  # fmt: skip
        report["per_level"] = curve
        if clips:
            files["levels_png"] = str(plot_levels(f"{stem}.levels.png", curve, config.num_codes,
                                                  f"Reconstruction by packet prefix ({split}, n={len(clips)})"))  # fmt: skip
    run = Path(checkpoint).resolve().parent.parent if checkpoint is not None else None
    if run is not None and (run / "metrics.csv").is_file():
        # the training run this checkpoint came from (<run>/checkpoints/*.ckpt): its loss and perplexity curves
        plots = plot_training(run, stem.parent, prefix=f"{stem.name}.")
        files.update({k: v for k, v in plots.items() if k != "metrics_csv"})
    report["files"] = files
    report["definitions"] = {
        "mpjpe": "pelvis-aligned mean per-joint position error, mm, frame-weighted over clips",
        "median": "median over clips of the per-sequence MPJPE, mm",
        "pa_mpjpe": "MPJPE after one similarity (Procrustes) fit per sequence, mm",
        "root_error_mm": "unaligned root position error, mm, frame-weighted (the path from the first frame)",
        "foot_skate_m_s": "mean horizontal foot speed at detected contacts (speed < 0.15 m/s, height < 0.12 m)",
        "jerk_m_s3": "mean third finite difference of joint positions / dt^3",
        "usage": "fraction of codebook entries used at least once on this split",
        "perplexity": "exp(entropy) of the code histogram on this split",
        "dead_ratio": "fraction of entries never used on this split",
        "ema_dead_ratio": "fraction of entries whose training EMA count is below the dead-code threshold",
        "semantic.teacher_space": "teacher(reconstructed window) vs teacher(ground-truth window): cosine, "
        "and R@k of the ground truth among all windows' ground truths",
        "semantic.head": "SemanticHead(z_sem of the window) vs teacher(ground-truth window): cosine, R@k",
    }
    atomic_write_text(out_path, json.dumps(report, indent=1) + "\n")
    return report


def _render_worst_median(
    codec: Any,
    stats: Any,
    skeleton: Any,
    corpus_dir: str | Path,
    split: str,
    worst: dict,
    median: dict,
    levels: int | None,
    path: str,
    max_seconds: float = 6.0,
) -> Path:
    """One GIF: worst and median clips, each beside its ground truth (first ``max_seconds``)."""
    from semoco_motion.render import RenderClip, render_motions

    wanted = {worst["key"]: "worst", median["key"]: "median"}
    shards = sorted({worst["shard"], median["shard"]})
    found: dict[str, dict] = {}
    for s in iter_split(corpus_dir, split, with_joints=True):
        if s["shard"] in shards and s["key"] in wanted:
            found[s["key"]] = s
        if len(found) == len(wanted):
            break
    panels = []
    for info in (worst, median):
        s = found[info["key"]]
        codes = encode_records(codec, stats, s["records"])
        pred = _reconstruct(codec, stats, skeleton, s, codes, levels)
        caption = s["captions"][0] if s["captions"] else ""
        tag = wanted[info["key"]]
        panels.append(RenderClip(s["joints"], tuple(skeleton.parents), codec.config.fps, caption=caption,
                                 label=f"{tag}: ground truth", joint_names=tuple(skeleton.joint_names)))  # fmt: skip
        panels.append(RenderClip(pred.numpy(), tuple(skeleton.parents), codec.config.fps,
                                 caption=f"MPJPE-22 {info['mpjpe22_mm']:.1f} mm", label=f"{tag}: SeMoCo",
                                 color=(20, 140, 120), joint_names=tuple(skeleton.joint_names)))  # fmt: skip
    # every second frame: a 25 fps GIF, max_seconds long
    return render_motions(panels, path, size=(220, 220), stride=2, max_frames=int(max_seconds * codec.config.fps / 2),
                          title="SeMoCo reconstruction: worst and median clip (MPJPE-22)")  # fmt: skip
