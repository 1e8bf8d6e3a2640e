"""Motion-prediction evaluation of an exported predictor (paper sup:motion-prediction).

For every clip of one corpus split and every start point S (two protocols,
reported separately: ``clip_start`` = S = 0, where the synthetic clips stand
in a relaxed stance; ``inside`` = S = 2.5 s, 5 s, ... inside the clip),
frames ``S .. S + 24`` are observed and frames ``S + 25 .. S + 124`` are
predicted (defaults: observe 0.5 s, predict 2 s), following
:mod:`semoco_generator.prediction_protocol` (cut first, canonicalise and encode the
prefix alone, decode prefix + prediction together from the observed anchor,
score in the clip's world frame against the corpus joints). Rows, all on the
same windows:

    model              K samples (SamplingConfig: temperature 0.9, top-p 0.9, length forced):
                       ADE / FDE = the mean over the samples (what one sample scores),
                       minADE_K / minFDE_K = the best sample per window, each minimum on its own
                       (semoco_motion.metrics), APD = mean pairwise distance of the K samples
    model consensus    the medoid of the K samples (prediction.consensus_sample: SMPL-22 joints,
                       predicted frames): one prediction per window, a real sample
                       chosen without the ground truth
    zero velocity      hold the last observed pose and position
    constant velocity  continue every joint's last observed velocity
    codec ceiling      the ground-truth future encoded with the prefix (in the prefix frame) and
                       decoded with the prefix packets from the observed anchor: what a perfect
                       token predictor would score

Errors in metres on the SMPL-22 joints inside SOMA77 and on all 77 joints,
per source and overall; every figure is a mean over windows. The test split
is read for scoring only; nothing is chosen on it.
"""

from __future__ import annotations

import datetime
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semoco_generator.infer.prediction import load_predictor, sample_continuations_of
from semoco_generator.options import EvaluatePredictionOptions
from semoco_generator.prediction_protocol import (
    JOINT_SETS,
    average_pairwise_distance,
    consensus_sample,
    constant_velocity,
    cut_observed,
    decode_continuation,
    encode_prefix,
    future_codes,
    select_joints,
    zero_velocity,
)
from semoco_generator.train.prediction_data import clip_motion
from semoco_motion.atomic import atomic_write_text
from semoco_motion.corpus.reader import iter_corpus_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics import ade_m, best_of_k_ade_m, best_of_k_fde_m, fde_m
from semoco_motion.train.progress import progress

REPORT_FORMAT = "semoco-prediction-eval/1"
PROTOCOLS = ("clip_start", "inside")
#: Windows whose samples are drawn in one sampling batch (of WINDOWS_PER_BATCH x samples rows): the
#: tiny predictor's sampling cost is per step, so 8 windows of 20 samples take about 3x one window's.
WINDOWS_PER_BATCH = 8
ROWS = ("model", "model_consensus", "zero_velocity", "constant_velocity", "codec_ceiling")
ROW_LABELS = {"model": "model (a sample)", "model_consensus": "model (consensus of K)", "zero_velocity": "zero velocity",
              "constant_velocity": "constant velocity", "codec_ceiling": "codec ceiling"}  # fmt: skip


def start_points(frames: int, needed: int, every: int) -> dict[str, list[int]]:
    """``{"clip_start": [0], "inside": [every, 2 every, ...]}`` for the starts whose window fits."""
    inside = list(range(every, frames - needed + 1, every)) if every > 0 else []
    return {"clip_start": [0] if frames >= needed else [], "inside": inside}


def window_metrics(samples: torch.Tensor, truth: torch.Tensor, observed: torch.Tensor,
                   ceiling: torch.Tensor) -> dict[str, dict[str, float]]:  # fmt: skip
    """Every figure of one window: ``samples [K, T, 77, 3]``, ``truth [T, 77, 3]`` (predicted frames),
    ``observed [N_obs, 77, 3]``, ``ceiling [T, 77, 3]`` -> ``{row: {metric: value}}``."""
    t = truth.shape[0]
    rows: dict[str, dict[str, float]] = {r: {} for r in ROWS}
    k = samples.shape[0]
    # one prediction per window: the model's consensus sample, then the baselines
    single = {"model_consensus": samples[consensus_sample(samples)],
              "zero_velocity": zero_velocity(observed, t), "constant_velocity": constant_velocity(observed, t),
              "codec_ceiling": ceiling}  # fmt: skip
    for js in JOINT_SETS:
        y = select_joints(truth, js)
        p = select_joints(samples, js)
        rows["model"][f"ADE_{js}"] = ade_m(p, y.expand(k, -1, -1, -1))
        rows["model"][f"FDE_{js}"] = fde_m(p, y.expand(k, -1, -1, -1))
        rows["model"][f"minADE_K_{js}"] = best_of_k_ade_m(p, y)
        rows["model"][f"minFDE_K_{js}"] = best_of_k_fde_m(p, y)
        rows["model"][f"APD_{js}"] = average_pairwise_distance(p)
        for name, pred in single.items():
            b = select_joints(pred, js)
            rows[name][f"ADE_{js}"] = ade_m(b, y)
            rows[name][f"FDE_{js}"] = fde_m(b, y)
    return rows


def _mean(values: list[dict[str, dict[str, float]]]) -> dict[str, Any]:
    out: dict[str, Any] = {"windows": len(values)}
    for row in ROWS:
        keys = values[0][row].keys()
        out[row] = {key: float(np.mean([v[row][key] for v in values])) for key in keys}
    return out


def evaluate_prediction(options: EvaluatePredictionOptions) -> dict[str, Any]:
    """Evaluate, write ``options.out_path`` (JSON) and the markdown table beside it (``.md``); return
    the report (ranges checked by :class:`~semoco_generator.options.EvaluatePredictionOptions`)."""
    o = options
    model_dir, codec_dir, corpus_dir, out_path = o.model_dir, o.codec_dir, o.corpus_dir, o.out_path
    split, samples, observe, seconds = o.split, o.samples, o.observe, o.seconds
    start_every, max_clips, seed, settings, device = o.start_every, o.max_clips, o.seed, o.sampling, o.device
    predictor = load_predictor(model_dir, codec_dir, device, command="evaluate-prediction")
    observed, packets = predictor.window(observe, seconds)
    down, fps = predictor.downsample, predictor.fps
    needed = observed + down * packets
    every = round(start_every * fps)
    generator = torch.Generator(device=device).manual_seed(int(seed))
    codec, stats = predictor.codec, predictor.stats

    per: dict[str, dict[str, list]] = {p: defaultdict(list) for p in PROTOCOLS}
    pending: list[tuple[str, str, int, Any, torch.Tensor, Any]] = []

    def score_pending() -> None:
        # one sampling batch for the pending windows (the same prefix length), then each window's metrics
        prefixes = [prefix for *_, prefix in pending]
        all_futures = sample_continuations_of(predictor, prefixes, packets, samples, generator, settings)
        for (protocol, source, s, motion, joints, prefix), futures in zip(pending, all_futures, strict=True):
            decoded = decode_continuation(codec, stats, prefix, futures)
            pred = torch.stack([m.joints()[observed:needed] for m in decoded]).float()
            truth_codes = future_codes(codec, stats, prefix, motion.slice(s, s + needed))
            ceiling = decode_continuation(codec, stats, prefix, truth_codes)[0].joints()[observed:needed]
            m = window_metrics(pred, joints[s + observed : s + needed], joints[s : s + observed],
                               ceiling.float())  # fmt: skip
            per[protocol]["overall"].append(m)
            per[protocol][source].append(m)
        pending.clear()

    clips = skipped = 0
    bar = progress(None, f"evaluate-prediction {split}", "clip")
    with bar:
        for sample in iter_corpus_samples(corpus_dir, split):
            if max_clips is not None and clips >= max_clips:
                break
            bar.update()
            joints = torch.from_numpy(np.asarray(sample["joints"], dtype=np.float32))
            starts = start_points(int(joints.shape[0]), needed, every)
            if not any(starts.values()):
                skipped += 1
                continue
            clips += 1
            motion = clip_motion(sample, codec.config.skeleton)
            source = str(sample["source"] or "unknown")
            for protocol, points in starts.items():
                for s in points:
                    prefix = encode_prefix(codec, stats, cut_observed(motion, s, observed))
                    pending.append((protocol, source, s, motion, joints, prefix))
            if len(pending) >= WINDOWS_PER_BATCH:
                score_pending()
        if pending:
            score_pending()
    if not clips:
        raise MotionInputError(
            f"{corpus_dir}: no {split!r} clip holds {needed} frames (observe {observe:g} s + predict {seconds:g} s)"
        )
    report = {
        "format": REPORT_FORMAT,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "model_id": predictor.meta["model_id"],
        "codec_id": predictor.codec_meta["codec_id"],
        "checkpoint": predictor.meta.get("training", {}).get("checkpoint"),
        "corpus": str(corpus_dir),
        "split": split,
        "protocol": {
            "observe_s": float(observe),
            "observed_frames": observed,
            "predict_s": float(seconds),
            "predicted_frames": down * packets,
            "predicted_packets": packets,
            "start_every_s": float(start_every),
            "samples": int(samples),
            "seed": int(seed),
            "max_clips": max_clips,
            "world_frame": "the corpus clip's frame; predictions decoded from "
            "the observed anchor in the prefix frame and moved back",
        },
        "sampling": settings.to_dict(),
        "clips": clips,
        "clips_too_short": skipped,
        "results": {
            p: {src: _mean(v) for src, v in sorted(per[p].items(), key=lambda kv: kv[0] != "overall")}
            for p in PROTOCOLS
            if per[p]
        },
    }
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_path, json.dumps(report, indent=1) + "\n")
    atomic_write_text(out_path.with_suffix(".md"), markdown_table(report))
    return report


def markdown_table(report: dict[str, Any]) -> str:
    """The report as markdown: one table per protocol and source (metres)."""
    k = report["protocol"]["samples"]
    head = (f"| method | ADE-22 | FDE-22 | ADE-77 | FDE-77 | minADE_{k}-22 | minFDE_{k}-22 | minADE_{k}-77 | "
            f"minFDE_{k}-77 | APD-22 |")  # fmt: skip
    sampling = report["sampling"]
    lines = [f"Motion prediction on {report['split']} (observe {report['protocol']['observe_s']:g} s, predict "
             f"{report['protocol']['predict_s']:g} s, {k} samples at temperature {sampling['temperature']:g}, "
             f"top-p {sampling['top_p']:g}; metres; model {report['model_id']}, {report['clips']} clips)", ""]  # fmt: skip
    titles = {"clip_start": "from the clip start", "inside": f"from start points every "
              f"{report['protocol']['start_every_s']:g} s inside the clips"}  # fmt: skip
    for protocol, blocks in report["results"].items():
        for source, block in blocks.items():
            lines += [f"**{titles[protocol]}, {source}** ({block['windows']} windows)", "", head,
                      "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
            for row in ROWS:
                v = block[row]

                def f(key: str, v: dict = v) -> str:
                    return f"{v[key]:.3f}" if key in v else "-"

                lines.append(f"| {ROW_LABELS[row]} | {f('ADE_smpl22')} | {f('FDE_smpl22')} | {f('ADE_all77')} | "
                             f"{f('FDE_all77')} | {f('minADE_K_smpl22')} | {f('minFDE_K_smpl22')} | "
                             f"{f('minADE_K_all77')} | {f('minFDE_K_all77')} | {f('APD_smpl22')} |")  # fmt: skip
            lines.append("")
    return "\n".join(lines)


__all__ = [
    "PROTOCOLS",
    "REPORT_FORMAT",
    "ROWS",
    "evaluate_prediction",
    "markdown_table",
    "start_points",
    "window_metrics",
]
