"""Scoring motion that another model made (``semoco-generator evaluate-motions``).

The paper scores other methods' SMPL / HumanML3D outputs in the SOMA evaluator's space after
retargeting them, marked as such. This module reads a folder of generated motions with their
prompts, brings each to SOMA77 at 50 fps and scores it with the table of ``evaluate``
(:func:`semoco_generator.eval.text_to_motion.block_results`: FID, R@1/2/3/5, MedR, MM-Dist,
Align, Diversity, FootSkate, Jerk; 256 clips per repeat, 30 repeats, sample std) against the
real clips it was generated for.

The folder::

    DIR/prompts.json     {"FILE": {"clip": "CORPUS KEY", "prompt": "TEXT"}, ...}
                         or {"FILE": "TEXT"}: the clip is FILE's stem
    DIR/FILE ...         one motion per entry, in the format of ``fmt``

Formats:

* ``npz``: our motion files (``semoco-motion/1``) on SOMA77, as they are;
* ``bvh``: read as ``semoco-motion import`` reads them (:func:`semoco_motion.retarget.import_bvh`:
  a SOMA77 file as it is, any other retargeted through ``joint_map``, default ``cmu``);
* ``hml-joints``: ``.npy`` arrays ``[T, 22, 3]`` of SMPL-22 joint positions (metres, y up,
  HumanML3D's frame) at ``fps`` (default 20, HumanML3D's rate), the format MoMask and T2M-GPT
  write; retargeted to SOMA77 by position (:func:`semoco_motion.io.amass.smpl22_positions_soma77`),
  which places the joints SMPL-22 lacks.

Every motion is resampled to 50 fps. Several files for one clip (several captions, or several
samples) are drawn among like a clip's captions: each repeat takes one per clip. The report's
``retargeted_from`` says what was converted and how.
"""

from __future__ import annotations

import datetime
import json
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semoco_generator.eval.scoring import MotionStats, motion_stats
from semoco_generator.eval.text_to_motion import EvalClip, block_results
from semoco_generator.eval.text_to_motion_report import DEFINITIONS, METRICS, _cell, _draw_words
from semoco_generator.options import check_count
from semoco_motion.atomic import atomic_write_text
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.retrieval import load_evaluator
from semoco_motion.retrieval.corpus import iter_clips
from semoco_motion.text.store import TextFeatureStore
from semoco_motion.train.progress import progress

FORMATS = ("npz", "bvh", "hml-joints")
SUFFIXES = {"npz": ".npz", "bvh": ".bvh", "hml-joints": ".npy"}
HML_FPS = 20.0
PROMPTS_FILE = "prompts.json"
REPORT_FORMAT = "semoco-generator-eval-motions/1"
ROWS = ("real", "generated")


@dataclass
class EvaluateMotionsOptions:
    """``semoco-generator evaluate-motions``: score a folder of generated motions.

    Attributes:
        motions_dir: the folder (``prompts.json`` and one file per entry; module docstring).
        evaluator_dir: an exported retrieval evaluator.
        corpus_dir, split: the real clips the motions were generated for.
        text_store: caption features of the evaluator's text encoder (every prompt in it).
        fmt: ``npz``, ``bvh`` or ``hml-joints``.
        joint_map: ``bvh`` only: the map for a file that is not SOMA77 (``semoco-motion import``'s).
        scale: ``bvh`` only: metres per file unit.
        fps: ``hml-joints`` only: the arrays' frame rate (default HumanML3D's 20).
        repeats, gallery_size, clips_per_repeat, seed: the protocol, as ``evaluate``'s.
    """

    motions_dir: str | Path
    evaluator_dir: str | Path
    corpus_dir: str | Path
    text_store: str | Path
    fmt: str = "npz"
    split: str = "test"
    out_path: str | Path = "report.json"
    joint_map: str | None = None
    scale: float = 1.0
    fps: float | None = None
    repeats: int = 30
    gallery_size: int = 32
    clips_per_repeat: int | None = 256
    seed: int = 0
    device: str = "cpu"
    show_progress: bool = True

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise MotionInputError(f"format {self.fmt!r}: expected one of {FORMATS}")
        if self.joint_map is not None and self.fmt != "bvh":
            raise MotionInputError(f"joint map {self.joint_map!r}: for format 'bvh' only")
        if self.fps is not None and (self.fmt != "hml-joints" or not self.fps > 0):
            raise MotionInputError(f"fps {self.fps}: a positive frame rate, for format 'hml-joints' only")
        if not self.scale > 0:
            raise MotionInputError(f"scale {self.scale}: must be positive")
        check_count("repeats", self.repeats)
        check_count("gallery size", self.gallery_size, low=2)
        if self.clips_per_repeat is not None and (
            self.clips_per_repeat < self.gallery_size or self.clips_per_repeat % self.gallery_size
        ):
            raise MotionInputError(
                f"clips per repeat {self.clips_per_repeat}: a positive multiple of the gallery size "
                f"{self.gallery_size} (or none: as many galleries as a block fills)"
            )


@dataclass
class Entry:
    """One generated motion: its file, the corpus clip it was made for and its prompt."""

    file: str
    clip: str
    prompt: str


def read_prompts_json(motions_dir: str | Path) -> list[Entry]:
    """The entries of ``DIR/prompts.json`` (module docstring), in file order."""
    path = Path(motions_dir) / PROMPTS_FILE
    if not path.is_file():
        raise MotionInputError(f"{path}: not found (a JSON object: motion file name -> prompt)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MotionInputError(f"{path}: not JSON ({e})") from None
    if not isinstance(data, dict) or not data:
        raise MotionInputError(f"{path}: expected a non-empty object {{file name: prompt}}")
    entries = []
    for name, value in data.items():
        if isinstance(value, str):
            value = {"prompt": value}
        if (
            not isinstance(value, dict)
            or not isinstance(value.get("prompt"), str)
            or not value["prompt"].strip()
        ):
            raise MotionInputError(
                f"{path}: entry {name!r}: expected a prompt or {{'clip': KEY, 'prompt': TEXT}}"
            )
        clip = value.get("clip", Path(name).stem)
        if not isinstance(clip, str):
            raise MotionInputError(f"{path}: entry {name!r}: clip {clip!r} is not a corpus key")
        entries.append(Entry(name, clip, value["prompt"]))
    return entries


def load_foreign_motion(
    path: Path, fmt: str, joint_map: str | None = None, scale: float = 1.0, fps: float | None = None
) -> tuple[Motion, dict[str, Any]]:
    """One generated motion on SOMA77 at 50 fps, and how it got there (``retargeted``, map, error)."""
    from semoco_motion.resample import resample
    from semoco_motion.skeleton import soma77

    if not path.is_file():
        raise MotionInputError(f"{path}: file not found")
    if path.suffix.lower() != SUFFIXES[fmt]:
        raise MotionInputError(f"{path}: format {fmt!r} reads {SUFFIXES[fmt]} files")
    report = None
    if fmt == "npz":
        from semoco_motion.io.npz import load_motion

        motion = load_motion(path)
    elif fmt == "bvh":
        from semoco_motion.retarget import import_bvh

        motion, report = import_bvh(path, joint_map, scale)
    else:
        from semoco_motion.io.amass import smpl22_positions_soma77

        try:
            joints = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise MotionInputError(f"{path}: not a readable .npy array ({e})") from None
        if not np.issubdtype(joints.dtype, np.floating):
            raise MotionInputError(f"{path}: dtype {joints.dtype}, expected float joint positions [T, 22, 3]")
        motion, report = smpl22_positions_soma77(joints, fps or HML_FPS, str(path))
    if not motion.skeleton.same_topology(soma77()):
        raise MotionInputError(
            f"{path}: skeleton {motion.skeleton.name!r} ({motion.skeleton.num_joints} joints), not SOMA77"
        )
    how = {"retargeted": report is not None}
    if report is not None:
        how.update(
            joint_map=report.joint_map, mean_bone_direction_error_deg=report.mean_bone_direction_error_deg
        )
    return resample(motion, CORPUS_FPS), how


def _retargeted_from(options: EvaluateMotionsOptions, hows: list[dict[str, Any]]) -> dict[str, Any]:
    errors = [h["mean_bone_direction_error_deg"] for h in hows if h["retargeted"]]
    maps = sorted({h["joint_map"] for h in hows if h["retargeted"]})
    fmt = options.fmt
    return {
        "format": fmt,
        "joint_map": {"hml-joints": "smpl22 (positions)", "npz": None}.get(
            fmt, maps[0] if len(maps) == 1 else maps or None
        ),
        "fps": options.fps or HML_FPS if fmt == "hml-joints" else "the file's",
        "resampled_to_fps": CORPUS_FPS,
        "retargeted_files": len(errors),
        "files": len(hows),
        "mean_bone_direction_error_deg": float(np.mean(errors)) if errors else None,
        "method": {
            "npz": "SOMA77 motion files, as they are",
            "bvh": "semoco-motion import's reading: a SOMA77 file as it is, any other retargeted through the joint map",
            "hml-joints": "SMPL-22 joint positions posed on an SMPL-22 skeleton of the clip's bone lengths, then "
            "retargeted by position to SOMA77 (joints SMPL-22 lacks placed by the retargeting)",
        }[fmt],
    }


def evaluate_motions(options: EvaluateMotionsOptions) -> dict[str, Any]:
    """Score ``options.motions_dir``; write the JSON report and the markdown table beside it; return the report."""
    o = options
    started = time.monotonic()
    entries = read_prompts_json(o.motions_dir)
    corpus = {c["key"]: c for c in iter_clips(o.corpus_dir, o.split)}
    unknown = [e for e in entries if e.clip not in corpus]
    if unknown:
        raise MotionInputError(
            f"{Path(o.motions_dir) / PROMPTS_FILE}: entry {unknown[0].file!r}: no clip {unknown[0].clip!r} in "
            f"{o.corpus_dir}/{o.split} ({len(unknown)} such entries)"
        )
    evaluator = load_evaluator(o.evaluator_dir, o.device)
    store = TextFeatureStore(o.text_store, evaluator.config.text_encoder_id,
                             expected_by=f"the evaluator {o.evaluator_dir}")  # fmt: skip
    missing = [e.prompt for e in entries if e.prompt not in store]
    if missing:
        raise MotionInputError(
            f"text store {o.text_store}: {len(missing)} prompts of {o.motions_dir} are missing (first: "
            f"{missing[0]!r}); build a store of them with `semoco-motion text cache`"
        )

    keys = list(dict.fromkeys(e.clip for e in entries))
    by_clip: dict[str, list[Entry]] = {k: [] for k in keys}
    for e in entries:
        by_clip[e.clip].append(e)
    clips = []
    for k in keys:
        c = corpus[k]
        label = c["label"] if c["label"] != k else ""
        # no packets here: EvalClip's codes and anchor stay empty, the blocks read source, label, captions
        clips.append(EvalClip(k, c["source"] or "unknown", [e.prompt for e in by_clip[k]],
                              torch.zeros(0, 0, dtype=torch.long), np.zeros(0, np.float32), 0, label=label,
                              content=str(c["labels"].get("content") or "") if label else ""))  # fmt: skip

    real: list[MotionStats] = []
    for start in range(0, len(keys), 32):
        part = keys[start : start + 32]
        real += motion_stats(evaluator, [torch.from_numpy(corpus[k]["joints"]).float() for k in part],
                             float(corpus[part[0]].get("fps") or CORPUS_FPS))  # fmt: skip
    generated: dict[str, MotionStats] = {}
    hows = []
    with progress(len(entries), f"evaluate-motions {o.fmt}", "motion", enabled=o.show_progress) as bar:
        for e in entries:
            motion, how = load_foreign_motion(
                Path(o.motions_dir) / e.file, o.fmt, o.joint_map, o.scale, o.fps
            )
            hows.append(how)
            generated[e.file] = motion_stats(evaluator, [motion.joints().float()], CORPUS_FPS)[0]
            bar.update(1)

    prompts = sorted({e.prompt for e in entries})
    text_emb = {}
    for start in range(0, len(prompts), 64):
        chunk = prompts[start : start + 64]
        for cap, emb in zip(chunk, evaluator.embed_text(*store.batch(chunk)).cpu(), strict=True):
            text_emb[cap] = emb
    rng = random.Random(o.seed)
    draws = [{i: rng.randrange(len(c.captions)) for i, c in enumerate(clips)} for _ in range(o.repeats)]

    def stats_of(row: str, i: int, r: int) -> MotionStats:
        return real[i] if row == "real" else generated[by_clip[keys[i]][draws[r][i]].file]

    captioned = list(range(len(clips)))
    results = block_results(clips, captioned, stats_of, text_emb, draws, o.gallery_size, o.seed,
                            o.clips_per_repeat, ROWS)  # fmt: skip
    out_path = Path(o.out_path)
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "motions": str(o.motions_dir),
        "retargeted_from": _retargeted_from(o, hows),
        "repeats": o.repeats,
        "protocol": {
            "clips_per_repeat": o.clips_per_repeat,
            "gallery_size": o.gallery_size,
            "repeats": o.repeats,
            "galleries": "distinct labels; a block that cannot fill the draw uses one whole-block gallery",
            "std": "sample standard deviation over the repeats (ddof = 1)",
            "draw": "each repeat takes one generated motion (and its prompt) per clip",
        },
        "gallery_draw": {name: block["gallery_draw"] for name, block in results.items()},
        "seed": o.seed,
        "split": o.split,
        "corpus": str(o.corpus_dir),
        "text_store": str(o.text_store),
        "evaluator": {
            "dir": str(o.evaluator_dir),
            "evaluator_id": evaluator.model_id,
            "text_encoder_id": evaluator.config.text_encoder_id,
            "max_frames_30fps": evaluator.config.max_frames,
        },
        "counts": {"motions": len(entries), "clips": len(clips), "prompts": len(prompts)},
        "results": results,
        "definitions": DEFINITIONS,
        "seconds": round(time.monotonic() - started, 1),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    atomic_write_text(out_path, json.dumps(report, indent=1) + "\n")
    atomic_write_text(out_path.with_suffix(".md"), markdown_motions_report(report))
    report["files"] = {"report": str(out_path), "table": str(out_path.with_suffix(".md"))}
    return report


def markdown_motions_report(report: dict[str, Any]) -> str:
    """The report's tables in markdown, one per block, the retargeting stated above them."""
    r = report["retargeted_from"]
    lines = [
        f"# Generated motions ({report['motions']}) against the {report['split']} split",
        "",
        f"- retargeted from **{r['format']}** ({r['method']}; joint map {r['joint_map']}, source fps {r['fps']}, "
        f"resampled to {r['resampled_to_fps']:g} fps; {r['retargeted_files']} of {r['files']} files retargeted)",
        f"- {report['repeats']} repeats (mean ± sample std), seed {report['seed']}; evaluator "
        f"{report['evaluator']['evaluator_id']}",
        "",
    ]
    heads = ["FID", "R@1", "R@2", "R@3", "R@5", "MedR", "MM-Dist", "Align", "Diversity", "FootSkate (m/s)",
             "Jerk (m/s^3)"]  # fmt: skip
    for name, block in report["results"].items():
        lines += [f"## {name}: {block['clips']} clips, {block['labels']} labels; "
                  f"{_draw_words(block['gallery_draw'])}", "",
                  "| row | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]  # fmt: skip
        for row in ROWS:
            metrics = block["rows"][row]
            digits = {"MedR": 1, "Jerk_m_s3": 0}
            lines.append(
                f"| {row} | " + " | ".join(_cell(metrics[m], digits.get(m, 3)) for m in METRICS) + " |"
            )
        lines.append("")
    return "\n".join(lines)


__all__ = [
    "FORMATS",
    "EvaluateMotionsOptions",
    "evaluate_motions",
    "load_foreign_motion",
    "read_prompts_json",
]
