"""HumanML3D-style caption files and official split lists.

A caption file holds one caption per line::

    a man walks forward and waves.#a/DET man/NOUN walk/VERB forward/ADV ...#0.0#0.0
    a person waves with the right hand.#a/DET person/NOUN ...#1.5#4.0

The fields are ``caption#tokens#from#to``: ``tokens`` are ``word/POS`` pairs
separated by spaces, ``from`` and ``to`` are seconds of the paired motion.
``0.0 0.0`` (or a NaN in either field, or missing fields) means the whole
clip. The caption itself may contain ``#``: the last three fields are split
off from the right.

Pairing policy (paper, sup:motionverse-composition): every caption stays a
separate text-motion *pair*. Lines that share one time range describe one
motion, so :func:`caption_segments` merges them into one segment with several
captions; the corpus then stores that motion once, with all of its captions
(pair count = number of captions), rather than once per caption.

Split lists: ``train.txt``, ``val.txt``, ``test.txt``, one motion name per
line (HumanML3D's official layout). :func:`find_split_dir` finds them in a
``splits/`` folder beside (or inside) the caption folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from semoco_motion.errors import MotionInputError
from semoco_motion.io.timeline import Segment

SPLITS = ("train", "val", "test")
#: Other spellings of the split names seen in the wild.
_SPLIT_ALIASES = {"validation": "val", "valid": "val", "dev": "val", "eval": "test"}


@dataclass(frozen=True)
class CaptionLine:
    """One parsed caption line.

    Attributes:
        caption: the caption text.
        tokens: ``word/POS`` tokens (may be empty).
        start_s: start of the range in seconds, ``None`` for the whole clip.
        end_s: end of the range in seconds, ``None`` for the whole clip.
        line: 1-based line number in its file.
    """

    caption: str
    tokens: tuple[str, ...]
    start_s: float | None
    end_s: float | None
    line: int

    @property
    def whole(self) -> bool:
        return self.start_s is None


def _seconds(text: str, where: str) -> float:
    try:
        return float(text) if text.strip() else 0.0
    except ValueError:
        raise MotionInputError(f"{where}: time {text!r} is not a number of seconds") from None


def parse_caption_line(line: str, lineno: int = 1, source: str = "<text>") -> CaptionLine | None:
    """Parse one ``caption#tokens#from#to`` line; ``None`` for a blank line.

    Raises:
        MotionInputError: a non-numeric time, a negative start, ``to <= from``
            for a real range, or an empty caption.
    """
    text = line.strip()
    if not text:
        return None
    where = f"{source}:{lineno}"
    parts = text.rsplit("#", 3)
    # Fewer than four fields, or no time in the last two: the line is caption[#tokens] and the
    # range is the whole clip. One time-like field out of two is a damaged range, not prose.
    if len(parts) < 4 or not any(_looks_like_time(p) for p in parts[2:]):
        fields = text.split("#", 1)
        caption, tokens, start, end = fields[0], fields[1] if len(fields) > 1 else "", "", ""
    else:
        caption, tokens, start, end = parts
    caption = caption.strip()
    if not caption:
        raise MotionInputError(f"{where}: empty caption")
    a, b = _seconds(start, where), _seconds(end, where)
    token_list = tuple(t for t in tokens.split() if t)
    if math.isnan(a) or math.isnan(b) or (a == 0.0 and b == 0.0):
        return CaptionLine(caption, token_list, None, None, lineno)
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b <= a:
        raise MotionInputError(f"{where}: invalid time range {a} .. {b} s")
    return CaptionLine(caption, token_list, a, b, lineno)


def _looks_like_time(text: str) -> bool:
    t = text.strip().lower()
    if t in ("", "nan"):
        return True
    try:
        float(t)
    except ValueError:
        return False
    return True


def read_caption_file(path: str | Path, errors: list[tuple[int, str]] | None = None) -> list[CaptionLine]:
    """Read every caption line of ``path``.

    Args:
        path: the caption file (UTF-8).
        errors: when given, malformed lines are appended to it as
            ``(line number, reason)`` and skipped; when ``None`` the first
            malformed line raises.

    Raises:
        MotionInputError: unreadable file, or a malformed line when ``errors`` is ``None``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MotionInputError(f"{path}: caption file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MotionInputError(f"{path}: cannot read caption file ({e})") from None
    out: list[CaptionLine] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        try:
            parsed = parse_caption_line(line, lineno, str(path))
        except MotionInputError as e:
            if errors is None:
                raise
            errors.append((lineno, str(e)))
            continue
        if parsed is not None:
            out.append(parsed)
    return out


def caption_segments(lines: list[CaptionLine]) -> list[Segment]:
    """Group caption lines by time range: one segment per distinct range, in file order.

    Identical captions of one range are kept once (the pair would be a duplicate).
    """
    groups: dict[tuple[float, float | None], tuple[list[str], list[int]]] = {}
    for c in lines:
        key = (0.0, None) if c.whole else (float(c.start_s or 0.0), c.end_s)
        captions, numbers = groups.setdefault(key, ([], []))
        if c.caption not in captions:
            captions.append(c.caption)
            numbers.append(c.line)
    return [Segment(s, e, tuple(caps), (), tuple(nums)) for (s, e), (caps, nums) in groups.items()]


def find_split_dir(texts_dir: str | Path) -> Path | None:
    """``splits/`` beside or inside ``texts_dir`` holding at least one of ``train/val/test.txt``."""
    texts_dir = Path(texts_dir)
    for d in (texts_dir.parent / "splits", texts_dir / "splits", texts_dir.parent):
        if any((d / f"{s}.txt").is_file() for s in SPLITS):
            return d
    return None


def read_split_lists(path: str | Path) -> dict[str, str]:
    """Official split assignment ``{motion name: split}``.

    ``path`` is either a folder with ``train.txt`` / ``val.txt`` / ``test.txt``
    (one name per line), or one file of ``name,split`` / ``name<TAB>split`` /
    ``name split`` lines. Names are matched later against the motion's
    relative path without extension, its stem, or its caption file's stem.

    Raises:
        MotionInputError: missing files, an unknown split name, or one name
            listed in two splits.
    """
    path = Path(path)
    assignment: dict[str, str] = {}

    def put(name: str, split: str, where: str) -> None:
        split = _SPLIT_ALIASES.get(split.lower(), split.lower())
        if split not in SPLITS:
            raise MotionInputError(f"{where}: unknown split {split!r} (use one of {SPLITS})")
        old = assignment.setdefault(name, split)
        if old != split:
            raise MotionInputError(f"{where}: {name!r} is listed in both {old!r} and {split!r}")

    if path.is_dir():
        files = [(s, path / f"{s}.txt") for s in SPLITS if (path / f"{s}.txt").is_file()]
        if not files:
            raise MotionInputError(f"{path}: no train.txt, val.txt or test.txt split list")
        for split, f in files:
            for lineno, line in enumerate(f.read_text(encoding="utf-8-sig").splitlines(), start=1):
                name = line.strip()
                if name and not name.startswith("#"):
                    put(name, split, f"{f}:{lineno}")
        return assignment
    if not path.is_file():
        raise MotionInputError(f"{path}: split file or folder not found")
    for lineno, line in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        for sep in (",", "\t", None):
            fields = [f.strip() for f in text.split(sep)] if sep else text.split()
            if len(fields) == 2:
                break
        else:
            raise MotionInputError(f"{path}:{lineno}: expected 'name,split', got {text!r}")
        if lineno == 1 and fields[1].lower() == "split":
            continue  # header
        put(fields[0], fields[1], f"{path}:{lineno}")
    return assignment


__all__ = [
    "SPLITS",
    "CaptionLine",
    "caption_segments",
    "find_split_dir",
    "parse_caption_line",
    "read_caption_file",
    "read_split_lists",
]
