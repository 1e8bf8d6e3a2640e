"""The loaders of the built-in source kinds: one work item (a synthetic clip or an input file) -> clips.

They run in the build's worker processes, named by ``"module:function"`` in each
:class:`~semoco_motion.corpus.sources.WorkItem`. A recording is cut (first that applies) by its
HumanML3D caption file's time ranges (AMASS), its timeline file, fixed windows, else kept whole.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from semoco_motion.corpus.sources import LoadResult, RawClip, display_path, jsonable, timed
from semoco_motion.errors import MotionInputError
from semoco_motion.exports import file_sha256
from semoco_motion.io.humanml3d import caption_segments, read_caption_file
from semoco_motion.io.timeline import (
    Segment,
    cut_motion,
    find_timeline,
    fixed_windows,
    read_timeline,
    segment_frames,
)
from semoco_motion.motion import Motion

if TYPE_CHECKING:
    from semoco_motion.io.bvh import BVHData

#: Built-in BVH joint maps tried, in this order, when a bvh source names none.
BVH_MAP_CANDIDATES = ("cmu", "lafan1", "mixamo", "boxing", "bandai")

__all__ = [
    "BVH_MAP_CANDIDATES",
    "load_amass",
    "load_bandai",
    "load_bvh",
    "load_synthetic",
    "retarget_summary",
]


def load_synthetic(seed: int, index: int, variety: float = 1.0) -> LoadResult:
    """Clip ``index`` of the synthetic corpus with ``seed`` and posture ``variety``."""
    from semoco_motion.synth import synthesize_clip

    seconds: dict[str, float] = {}
    with timed(seconds, "synthesize"):
        clip = synthesize_clip(seed, index, variety=variety)
    captions = [str(c) for c in clip.captions]
    raw = RawClip(
        motion=clip.motion,
        clip_id=f"{index:06d}",
        group=str(clip.group),
        captions=captions,
        actions=[str(a) for a in clip.actions],
        annotations=[{"kind": "synthetic", "index": index} for _ in captions],
        provenance={
            "importer": "synthetic",
            "seed": seed,
            "index": index,
            "params": jsonable(clip.params),
            "spans": jsonable(getattr(clip, "spans", [])),
        },
    )
    return LoadResult([raw], [], {}, seconds)


def _segments_for(
    motion: Motion,
    recording: Path,
    root: Path,
    timeline_dir: str | None,
    window: float | None,
    overlap: float,
    result: LoadResult,
) -> tuple[list[Segment], str, str | None]:
    """Segments of a caption-less recording: ``(segments, cutting method, annotation file)``."""
    timeline = find_timeline(recording, root, Path(timeline_dir) if timeline_dir else None)
    if timeline is not None:
        name = display_path(timeline, Path(timeline_dir) if timeline_dir else None, root)
        result.inputs[f"timeline:{name}"] = file_sha256(timeline)
        return read_timeline(timeline), "timeline", name
    if window is not None:
        duration = (motion.num_frames - 1) / motion.fps
        return fixed_windows(duration, window, overlap), "window", None
    return [Segment(0.0, None)], "whole", None


def _cut(
    motion: Motion,
    segments: list[Segment],
    rel: str,
    method: str,
    annotation_kind: str,
    annotation_file: str | None,
    provenance: dict,
    result: LoadResult,
) -> None:
    """Cut ``motion`` by ``segments`` into :class:`RawClip` s appended to ``result``."""
    group = Path(rel).with_suffix("").as_posix()
    for seg in segments:
        clip_id = f"{rel}#{seg.label()}"
        try:
            clip = cut_motion(motion, seg)
        except MotionInputError as e:
            result.skipped.append({"file": clip_id, "reason": str(e)})
            continue
        start, _ = segment_frames(seg, motion.fps, motion.num_frames)
        annotations = [
            {"kind": annotation_kind, "file": annotation_file, "line": line} for line in seg.lines
        ] or [{"kind": annotation_kind, "file": annotation_file} for _ in seg.captions]
        result.clips.append(
            RawClip(
                motion=clip,
                clip_id=clip_id,
                group=group,
                captions=list(seg.captions),
                actions=list(seg.actions),
                annotations=annotations,
                provenance={
                    **provenance,
                    "cut": method,
                    "range_s": [seg.start_s, seg.end_s],
                    "frames_in_source": [start, start + clip.num_frames],
                },
                window=seg.label(),
            )
        )


def retarget_summary(report: Any) -> dict:
    """The provenance-sized part of a :class:`~semoco_motion.retarget.RetargetReport`."""
    fields = (
        "joint_map",
        "source_skeleton",
        "scale",
        "rest_poses_agree",
        "mean_bone_direction_error_deg",
        "max_bone_direction_error_deg",
    )
    out = {f: jsonable(getattr(report, f)) for f in fields if hasattr(report, f)}
    if isinstance(out.get("joint_map"), str) and out["joint_map"].endswith(".json"):
        out["joint_map"] = Path(out["joint_map"]).name  # no absolute paths in shards
    if hasattr(report, "unmapped_joints"):
        out["unmapped_joints"] = len(report.unmapped_joints)
    return out


def _retarget_guessing(data: BVHData):
    """Retarget with the first built-in map whose joint names the skeleton has."""
    from semoco_motion.retarget import retarget_bvh

    errors = []
    for candidate in BVH_MAP_CANDIDATES:
        try:
            # name resolution runs first and fails fast on a foreign rig
            return retarget_bvh(data, candidate)
        except MotionInputError as e:
            errors.append(f"{candidate}: {e}")
    raise MotionInputError(
        "no built-in joint map fits this skeleton; name one as bvh:DIR:MAP (a built-in name or a JSON file). "
        + " | ".join(errors)
    )


def load_bvh(
    root: str,
    rel: str,
    joint_map: str | None,
    scale: float,
    timeline_dir: str | None,
    window: float | None,
    overlap: float,
) -> LoadResult:
    """One BVH recording -> SOMA77 clips (whole, by timeline, or by fixed windows).

    Without a map, a file on SOMA77 itself (what ``write_bvh`` writes) is read as it
    is (:func:`semoco_motion.retarget.soma77_as_is`, as ``semoco-motion import``
    does; provenance ``retarget: null``), any other is retargeted with the first
    built-in map that fits.
    """
    from semoco_motion.io.bvh import read_bvh_full
    from semoco_motion.retarget import retarget_bvh, soma77_as_is

    root_p = Path(root)
    path = root_p / rel
    result = LoadResult(inputs={rel: file_sha256(path)})
    with timed(result.seconds, "import"):
        data = read_bvh_full(path, scale)
    with timed(result.seconds, "retarget"):
        as_is = soma77_as_is(data) if joint_map is None else None
        if as_is is not None:
            motion, report = as_is, None
        elif joint_map is None:
            motion, report = _retarget_guessing(data)
        else:
            motion, report = retarget_bvh(data, joint_map)
    motion.source = rel
    segments, method, annotation_file = _segments_for(
        motion, path, root_p, timeline_dir, window, overlap, result
    )
    provenance = {
        "importer": "bvh",
        "file": rel,
        "source_fps": float(data.fps),
        "source_frames": data.num_frames,
        "source_skeleton": data.skeleton.name,
        "file_scale": scale,
        "retarget": None if report is None else retarget_summary(report),
    }
    _cut(motion, segments, rel, method, "timeline", annotation_file, provenance, result)
    return result


def load_amass(
    root: str,
    rel: str,
    texts_dir: str | None,
    caption_file: str | None,
    timeline_dir: str | None,
    window: float | None,
    overlap: float,
) -> LoadResult:
    """One AMASS ``.npz`` -> SOMA77 clips, cut by its caption ranges, timeline, windows, or whole.

    With a caption folder, a motion without a caption file is skipped
    (reported as such): a text-motion corpus has no use for it, and leaving it
    out keeps the pair tables honest.
    """
    from semoco_motion.io.amass import SMPL22_TO_SOMA77, read_amass_with_info
    from semoco_motion.retarget import retarget_to_soma77

    root_p = Path(root)
    path = root_p / rel
    result = LoadResult(inputs={rel: file_sha256(path)})
    if texts_dir is not None and caption_file is None:
        result.skipped.append({"file": rel, "reason": f"no caption file in {Path(texts_dir).name}/"})
        return result
    with timed(result.seconds, "import"):
        source_motion, info = read_amass_with_info(path)
    with timed(result.seconds, "retarget"):
        motion, report = retarget_to_soma77(source_motion, dict(SMPL22_TO_SOMA77))
    motion.source = rel
    provenance = {"importer": "amass", "file": rel, **info, "retarget": retarget_summary(report)}
    if caption_file is not None:
        cf = Path(caption_file)
        cf_name = display_path(cf, Path(texts_dir) if texts_dir else None)
        result.inputs[f"captions:{cf_name}"] = file_sha256(cf)
        errors: list[tuple[int, str]] = []
        lines = read_caption_file(cf, errors)
        for lineno, reason in errors:
            result.skipped.append({"file": f"{cf_name}:{lineno}", "reason": reason.split(": ", 1)[-1]})
        if not lines:
            result.skipped.append({"file": rel, "reason": f"{cf_name}: no valid caption lines"})
            return result
        segments = caption_segments(lines)
        _cut(motion, segments, rel, "captions", "humanml3d", cf_name, provenance, result)
        return result
    segments, method, annotation_file = _segments_for(
        motion, path, root_p, timeline_dir, window, overlap, result
    )
    _cut(motion, segments, rel, method, "timeline", annotation_file, provenance, result)
    return result


def load_bandai(root: str, name: str, content: str, style: str, captions: tuple[str, ...]) -> LoadResult:
    """One Bandai-Namco-2 take (``root/data/<name>.bvh``) -> one whole SOMA77 clip with its labels.

    The labels were checked against the take's JSON and file name, and the captions drawn, when
    the spec was parsed (:mod:`semoco_motion.corpus.bandai`), in the main process, so that a
    mislabelled take stops the build instead of becoming a skipped entry.
    """
    from semoco_motion.io.bvh import read_bvh_full
    from semoco_motion.retarget import retarget_bvh

    rel = f"data/{name}.bvh"
    path = Path(root) / rel
    result = LoadResult(inputs={f"bandai:{rel}": file_sha256(path)})
    # centimetres; retargeting rescales to the SOMA77 template's leg length anyway
    with timed(result.seconds, "import"):
        data = read_bvh_full(path, 0.01)
    with timed(result.seconds, "retarget"):
        # the takes walk their Hips under a fixed joint_Root: the Hips position channels carry the path
        motion, report = retarget_bvh(data, "bandai")
    motion.source = rel
    labels = {"content": content, "style": style}
    result.clips.append(
        RawClip(
            motion=motion,
            clip_id=name,
            group=name,
            captions=list(captions),
            actions=[content],
            annotations=[{"kind": "bandai", "file": f"data/{name}.json", "labels": labels} for _ in captions],
            provenance={
                "importer": "bandai",
                "file": rel,
                "source_fps": float(data.fps),
                "source_frames": data.num_frames,
                "source_skeleton": data.skeleton.name,
                "file_scale": 0.01,
                "retarget": retarget_summary(report),
                "cut": "whole",
            },
            labels=labels,
        )
    )
    return result
