"""``corpus coverage``: how far each clip's poses lie from the training split's.

For every clip of a split (by default the real recordings of the test
split), the per-frame distance to the nearest training pose
(:mod:`semoco_motion.metrics.coverage`), summarised per clip, per recording
group and over all frames. The codec's per-clip MPJPE-22
(``semoco-tokenizer evaluate``'s ``per_sequence``) follows it: what no training pose
comes near, the codec does not reconstruct. With ``jitter_draws`` the reference also holds
pose-augmented copies of every training clip
(:func:`semoco_motion.augment.pose_jitter.jitter_window`, the whole clip as one
window), the poses the tokenizer's ``pose_augment`` adds.

It reads the reference split to measure, never to choose anything: a
diagnosis of the held-out recordings, like the per-joint error.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from semoco_motion.atomic import atomic_write_text
from semoco_motion.augment.pose_jitter import jitter_window
from semoco_motion.corpus.build import progress_bar
from semoco_motion.corpus.info import text_table
from semoco_motion.corpus.reader import iter_corpus_samples, load_manifest
from semoco_motion.errors import MotionInputError
from semoco_motion.metrics.coverage import canonical_body_poses, coverage_summary, nearest_pose_distance_mm
from semoco_motion.skeleton import Skeleton, get_skeleton

FORMAT = "semoco-pose-coverage/1"


def _reference_poses(
    corpus_dir: str | Path, split: str, skeleton: Skeleton, stride: int, jitter_draws: int, jitter_scale: float,
    jitter_legs: bool, seed: int, show: bool,
) -> tuple[torch.Tensor, int]:  # fmt: skip
    poses, clips = [], 0
    with progress_bar(None, f"reading the {split} split", "clip", show) as bar:
        for i, s in enumerate(iter_corpus_samples(corpus_dir, split)):
            poses.append(canonical_body_poses(s["joints"], skeleton)[::stride])
            for k in range(jitter_draws):
                rng = np.random.default_rng([seed, i, k])
                _, _, joints = jitter_window(
                    s["records"], s["anchor"], rng, skeleton, jitter_scale, legs=jitter_legs
                )
                poses.append(canonical_body_poses(joints, skeleton)[::stride])
            clips += 1
            bar.update(1)
    if not poses:
        raise MotionInputError(f"{corpus_dir}: the {split} split has no clips to compare against")
    return torch.cat(poses), clips


def corpus_coverage(
    corpus_dir: str | Path,
    split: str = "test",
    reference_split: str = "train",
    sources: list[str] | None = None,
    stride: int = 1,
    jitter_draws: int = 0,
    jitter_scale: float = 1.0,
    jitter_legs: bool = False,
    seed: int = 0,
    show_progress: bool = True,
) -> dict:
    """The coverage report of ``split`` against ``reference_split`` (module docstring).

    Args:
        sources: the clips' ``source`` values to measure (e.g. ``["mocap"]``); None: every clip.
        stride: keep every ``stride``-th reference frame (1: all of them).
        jitter_draws: pose-augmented copies of each reference clip added to the reference.
        jitter_scale, jitter_legs: the augmentation's angle scale and whether it turns the legs.
        seed: the augmentation's seed.

    Raises:
        MotionInputError: no corpus, no such split, or no clip of ``sources`` in ``split``.
    """
    if stride < 1 or jitter_draws < 0:
        raise MotionInputError(
            f"{corpus_dir}: stride {stride} and jitter draws {jitter_draws}; need >= 1 and >= 0"
        )
    manifest = load_manifest(corpus_dir)
    skeleton = get_skeleton(manifest["representation"]["skeleton"])
    queries = [s for s in iter_corpus_samples(corpus_dir, split) if sources is None or s["source"] in sources]
    if not queries:
        wanted = f" of source {', '.join(sources)}" if sources else ""
        raise MotionInputError(f"{corpus_dir}: no clips{wanted} in the {split} split")
    reference, num_reference = _reference_poses(
        corpus_dir,
        reference_split,
        skeleton,
        stride,
        jitter_draws,
        jitter_scale,
        jitter_legs,
        seed,
        show_progress,
    )
    clips, groups, every = [], {}, []
    with progress_bar(len(queries), "nearest training poses", "clip", show_progress) as bar:
        for s in queries:
            d = nearest_pose_distance_mm(canonical_body_poses(s["joints"], skeleton), reference).numpy()
            clips.append({"key": s["key"], "id": s["meta"].get("id", s["key"]), "group": s["group"],
                          "source": s["source"], **coverage_summary(d)})  # fmt: skip
            groups.setdefault(s["group"], []).append(d)
            every.append(d)
            bar.update(1)
    reference_info = {"split": reference_split, "clips": num_reference, "poses": int(reference.shape[0]),
                      "stride": stride, "jitter_draws": jitter_draws, "jitter_scale": jitter_scale,
                      "jitter_legs": jitter_legs, "seed": seed}  # fmt: skip
    return {
        "format": FORMAT,
        "corpus": str(corpus_dir),
        "split": split,
        "sources": sources,
        "reference": reference_info,
        "clips": clips,
        "per_group": {g: coverage_summary(np.concatenate(ds)) for g, ds in groups.items()},
        "overall": coverage_summary(np.concatenate(every)),
        "definition": "per frame, the MPJPE-22 (mm) between its body pose and the nearest reference pose, both "
        "pelvis-centred and turned to face +Z; summarised over the frames of a clip, a group, all clips",
    }


def format_coverage(report: dict) -> str:
    """The report as a plain-text table: one row per clip, per group, and all frames."""
    ref = report["reference"]
    jitter = f", {ref['jitter_draws']} jittered copies each" if ref["jitter_draws"] else ""
    lines = [
        f"nearest {ref['split']} pose of each {report['split']} frame (mm; {ref['poses']:,} reference poses "
        f"from {ref['clips']:,} clips{jitter})",
        "",
    ]

    def row(name: str, s: dict) -> list[str]:
        return [
            name,
            f"{s['num_frames']:,}",
            f"{s['mean_mm']:.1f}",
            f"{s['median_mm']:.1f}",
            f"{s['p90_mm']:.1f}",
        ]

    header = ["clip", "frames", "mean", "median", "p90"]
    rows = [row(c["id"], c) for c in report["clips"]]
    rows += [row(f"{g} (all)", s) for g, s in report["per_group"].items()]
    lines += text_table(header, [*rows, row("all frames", report["overall"])], right={1, 2, 3, 4})
    return "\n".join(lines)


def write_coverage(report: dict, path: str | Path) -> None:
    """Write the report as JSON (a temporary name, then renamed)."""
    atomic_write_text(path, json.dumps(report, indent=2) + "\n")


__all__ = ["FORMAT", "corpus_coverage", "format_coverage", "write_coverage"]
