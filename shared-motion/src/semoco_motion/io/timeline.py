"""Cutting long recordings into clips: timeline files and fixed windows.

A *timeline* is a CSV (``,``) or TSV (tab) file with one row per clip::

    start,end,caption[,action]
    0.0,3.2,a person walks forward
    3.2,7.5,"a person turns, then sits down",sit

``start`` and ``end`` are seconds from the first frame of the recording. The
header row is optional (it is recognised by a non-numeric first field); with
a header the columns are found by name (``start``, ``end``, ``caption`` or
``text``, optional ``action`` or ``actions``; ``;`` separates several
actions). Rows with the same ``(start, end)`` are one clip with several
captions. Without a timeline, :func:`fixed_windows` cuts a recording into
windows of a fixed length with a fixed overlap.

Frame convention: frame ``i`` sits at time ``i / fps``; a segment
``[start, end]`` holds the frames whose time lies inside it (both ends
included, with a tolerance of 1e-6 frame).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion

#: Tolerance, in frames, when turning seconds into frame indices.
_FRAME_EPS = 1e-6


@dataclass(frozen=True)
class Segment:
    """A time range of a recording with its annotations.

    Attributes:
        start_s: start time in seconds (>= 0).
        end_s: end time in seconds, or ``None`` for "to the end of the recording".
        captions: captions of this range (may be empty).
        actions: action labels of this range (may be empty).
        lines: 1-based line numbers in the annotation file, one per caption
            (empty for windows that no file described).
    """

    start_s: float
    end_s: float | None = None
    captions: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()
    lines: tuple[int, ...] = field(default=())

    @property
    def whole(self) -> bool:
        return self.start_s == 0.0 and self.end_s is None

    def label(self) -> str:
        """A short readable id of the range, e.g. ``0.00-3.20`` or ``all``."""
        if self.whole:
            return "all"
        end = "end" if self.end_s is None else f"{self.end_s:.2f}"
        return f"{self.start_s:.2f}-{end}"


def segment_frames(segment: Segment, fps: float, num_frames: int) -> tuple[int, int]:
    """Frame slice ``[start, stop)`` of ``segment`` in a recording of ``num_frames`` frames at ``fps``.

    An end past the recording is clamped to its last frame (annotations are
    often rounded up); a start past it gives an empty slice.
    """
    start = max(0, math.ceil(segment.start_s * fps - _FRAME_EPS))
    if segment.end_s is None:
        stop = num_frames
    else:
        stop = min(num_frames, math.floor(segment.end_s * fps + _FRAME_EPS) + 1)
    return start, max(start, stop)


def cut_motion(motion: Motion, segment: Segment) -> Motion:
    """The frames of ``motion`` inside ``segment`` (captions replaced by the segment's).

    Raises:
        MotionInputError: the segment holds fewer than 2 frames of the recording.
    """
    start, stop = segment_frames(segment, motion.fps, motion.num_frames)
    if stop - start < 2:
        raise MotionInputError(
            f"{motion.source or 'motion'}: segment {segment.label()} s holds {stop - start} frame(s) "
            f"of a {motion.seconds:.2f} s recording"
        )
    clip = motion.slice(start, stop)
    clip.captions = list(segment.captions)
    return clip


def fixed_windows(duration_s: float, window_s: float, overlap_s: float = 0.0) -> list[Segment]:
    """Cut ``[0, duration_s]`` into windows of ``window_s`` seconds overlapping by ``overlap_s``.

    Windows start at ``0, step, 2 step, ...`` (``step = window_s - overlap_s``)
    while they fit; when the last one ends before the recording does, one more
    window ending exactly at ``duration_s`` is added so that no frame is lost.
    A recording no longer than one window gives one segment covering it all.
    """
    if not window_s > 0:
        raise MotionInputError(f"window length must be positive, got {window_s} s")
    if not 0 <= overlap_s < window_s:
        raise MotionInputError(f"overlap must be in [0, window), got {overlap_s} s for a {window_s} s window")
    if duration_s <= window_s + 1e-9:
        return [Segment(0.0, None)]
    step = window_s - overlap_s
    out: list[Segment] = []
    k = 0
    while k * step + window_s <= duration_s + 1e-9:
        start = k * step
        out.append(Segment(round(start, 6), round(start + window_s, 6)))
        k += 1
    last_end = out[-1].end_s or 0.0
    if duration_s - last_end > 1e-6:
        out.append(Segment(round(duration_s - window_s, 6), round(duration_s, 6)))
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _split_actions(text: str) -> tuple[str, ...]:
    return tuple(a.strip() for a in text.split(";") if a.strip())


def read_timeline(path: str | Path) -> list[Segment]:
    """Parse a CSV/TSV timeline into segments, in order of first appearance.

    Rows that share ``(start, end)`` merge into one segment with several
    captions (repeated identical captions are kept once).

    Raises:
        MotionInputError: unreadable file, missing columns, non-numeric or
            negative times, ``end <= start``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MotionInputError(f"{path}: timeline file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MotionInputError(f"{path}: cannot read timeline ({e})") from None
    delimiter = (
        "\t" if path.suffix.lower() == ".tsv" or ("\t" in text and "," not in text.split("\n")[0]) else ","
    )
    rows = [(i, r) for i, r in enumerate(csv.reader(text.splitlines(), delimiter=delimiter), start=1)]
    rows = [
        (i, [c.strip() for c in r]) for i, r in rows if any(c.strip() for c in r) and not r[0].startswith("#")
    ]
    if not rows:
        return []
    columns = {"start": 0, "end": 1, "caption": 2, "action": 3}
    if not _is_number(rows[0][1][0]):
        header = [h.lower() for h in rows[0][1]]
        aliases = {
            "start": ("start", "start_s", "from"),
            "end": ("end", "end_s", "to"),
            "caption": ("caption", "text", "description"),
            "action": ("action", "actions", "label"),
        }
        found = {}
        for name, names in aliases.items():
            for alias in names:
                if alias in header:
                    found[name] = header.index(alias)
                    break
        missing = [n for n in ("start", "end") if n not in found]
        if missing:
            raise MotionInputError(f"{path}: timeline header {rows[0][1]} lacks column(s) {missing}")
        columns = {k: found.get(k, -1) for k in columns}
        rows = rows[1:]
    merged: dict[tuple[float, float], dict] = {}
    for lineno, row in rows:

        def cell(name: str, row: list[str] = row) -> str:
            j = columns[name]
            return row[j] if 0 <= j < len(row) else ""

        try:
            start, end = float(cell("start")), float(cell("end"))
        except ValueError:
            raise MotionInputError(
                f"{path}:{lineno}: start/end must be numbers of seconds, got {cell('start')!r}, {cell('end')!r}"
            ) from None
        if not (math.isfinite(start) and math.isfinite(end)) or start < 0 or end <= start:
            raise MotionInputError(f"{path}:{lineno}: invalid time range {start} .. {end} s")
        entry = merged.setdefault((start, end), {"captions": [], "actions": [], "lines": []})
        caption = cell("caption")
        if caption and caption not in entry["captions"]:
            entry["captions"].append(caption)
            entry["lines"].append(lineno)
        for a in _split_actions(cell("action")):
            if a not in entry["actions"]:
                entry["actions"].append(a)
    return [
        Segment(s, e, tuple(v["captions"]), tuple(v["actions"]), tuple(v["lines"]))
        for (s, e), v in merged.items()
    ]


def find_timeline(recording: Path, root: Path, timeline_dir: Path | None = None) -> Path | None:
    """The timeline of ``recording`` (a file under ``root``), if there is one.

    Looked up, in order: ``timeline_dir/<relative path>.{csv,tsv}`` (when
    given), then beside the recording: ``<stem>.timeline.{csv,tsv}``,
    ``<stem>.{csv,tsv}``.
    """
    rel = recording.relative_to(root).with_suffix("")
    candidates: list[Path] = []
    if timeline_dir is not None:
        candidates += [timeline_dir / rel.with_suffix(ext) for ext in (".csv", ".tsv")]
    for stem in (recording.stem + ".timeline", recording.stem):
        candidates += [recording.with_name(stem + ext) for ext in (".csv", ".tsv")]
    return next((c for c in candidates if c.is_file()), None)


__all__ = ["Segment", "cut_motion", "find_timeline", "fixed_windows", "read_timeline", "segment_frames"]
