"""The BVH text parser: tokens with line numbers, the HIERARCHY tree, the MOTION block and its rotations.

:func:`semoco_motion.io.bvh.read_bvh_full` reads a file through it; the conventions (channel
orders, End Sites, position channels, frame counts) are described in :mod:`semoco_motion.io.bvh`.
Every error is a :class:`~semoco_motion.errors.MotionInputError` whose message starts with
``"<file>, line <n>:"`` (:func:`parse_error`).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.rotations import EULER_ORDERS, axis_angle_to_matrix, euler_to_matrix

__all__ = ["AXIS", "Tokens", "parse_error", "parse_hierarchy", "parse_motion", "rotations_from_channels"]

_CHANNEL_NAMES = {
    f"{axis}{kind}".lower(): f"{axis}{kind}" for axis in "XYZ" for kind in ("position", "rotation")
}
AXIS = {"X": 0, "Y": 1, "Z": 2}
_FRAMES_RE = re.compile(r"^\s*frames\s*:?\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:?\s*(\S+)\s*$", re.IGNORECASE)


class Tokens:
    """Whitespace tokens of the HIERARCHY section with their 1-based line numbers."""

    def __init__(self, path: Path, lines: list[str], stop: int) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, line in enumerate(lines[:stop], start=1):
            # braces may touch names ("Hips{"), so split them off
            for tok in line.replace("{", " { ").replace("}", " } ").split():
                self.items.append((tok, number))
        self.pos = 0
        self.end_line = stop + 1 if stop < len(lines) else max(len(lines), 1)

    def error(self, line: int, msg: str) -> MotionInputError:
        return parse_error(self.path, line, msg)

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(
                self.end_line, f"unexpected end of HIERARCHY while reading {what} (missing '}}'?)"
            )
        item = self.items[self.pos]
        self.pos += 1
        return item

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def expect(self, word: str, after: str) -> int:
        tok, line = self.next(f"'{word}' {after}")
        if tok.lower() != word.lower():
            raise self.error(line, f"expected '{word}' {after}, found '{tok}'")
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(line, f"bad number '{tok}' in {what}") from None
        if not math.isfinite(value):
            raise self.error(line, f"non-finite number '{tok}' in {what}")
        return value


def parse_error(path: Path, line: int, msg: str) -> MotionInputError:
    return MotionInputError(f"{path}, line {line}: {msg}")


@dataclass
class _Node:
    name: str
    parent: int
    line: int
    end_site: bool
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] = ()


def parse_hierarchy(tokens: Tokens) -> list[_Node]:
    tokens.expect("HIERARCHY", "at the start of the file")
    tokens.expect("ROOT", "after HIERARCHY")
    nodes: list[_Node] = []
    name, line = tokens.next("the ROOT name")
    _parse_joint(tokens, nodes, name, -1, line)
    extra = tokens.peek()
    if extra is not None:
        tok, line = extra
        if tok.upper() == "ROOT":
            raise tokens.error(line, "a second ROOT: only one hierarchy per file is supported")
        raise tokens.error(line, f"unexpected '{tok}' after the ROOT block (expected MOTION)")
    return nodes


def _parse_joint(tokens: Tokens, nodes: list[_Node], name: str, parent: int, line: int) -> None:
    if name in ("{", "}"):
        raise tokens.error(line, f"missing joint name before '{name}'")
    if any(n.name == name for n in nodes):
        raise tokens.error(line, f"duplicate joint name '{name}'")
    index = len(nodes)
    node = _Node(name, parent, line, end_site=False)
    nodes.append(node)
    tokens.expect("{", f"after JOINT {name}")
    while True:
        tok, tline = tokens.next(f"the body of JOINT {name}")
        key = tok.upper()
        if key == "OFFSET":
            if node.offset is not None:
                raise tokens.error(tline, f"second OFFSET in JOINT {name}")
            node.offset = tuple(tokens.number(f"the OFFSET of {name}") for _ in range(3))  # type: ignore[assignment]
        elif key == "CHANNELS":
            if node.channels:
                raise tokens.error(tline, f"second CHANNELS line in JOINT {name}")
            node.channels = _parse_channels(tokens, name, tline)
        elif key == "JOINT":
            child, cline = tokens.next("a JOINT name")
            _parse_joint(tokens, nodes, child, index, cline)
        elif key == "END":
            tokens.expect("Site", "after 'End'")
            _parse_end_site(tokens, nodes, index, tline)
        elif key == "}":
            break
        else:
            raise tokens.error(
                tline,
                f"unexpected '{tok}' in JOINT {name} (expected OFFSET, CHANNELS, JOINT, End Site or '}}')",
            )
    if node.offset is None:
        raise tokens.error(line, f"JOINT {name} has no OFFSET")


def _parse_channels(tokens: Tokens, name: str, line: int) -> tuple[str, ...]:
    count_tok, _ = tokens.next(f"the channel count of {name}")
    try:
        count = int(count_tok)
    except ValueError:
        raise tokens.error(line, f"bad channel count '{count_tok}' for {name}") from None
    if not 0 <= count <= 64:
        raise tokens.error(line, f"channel count {count} for {name} is out of range")
    channels = []
    for k in range(count):
        tok, tline = tokens.next(f"the channels of {name}")
        if tline != line:
            raise tokens.error(line, f"CHANNELS of {name} declares {count} channels but lists {k}")
        canonical = _CHANNEL_NAMES.get(tok.lower())
        if canonical is None:
            raise tokens.error(
                tline, f"unknown channel name '{tok}' for {name} (expected X/Y/Z position or rotation)"
            )
        if canonical.endswith("position") and canonical in channels:
            # a repeated rotation axis (ZXZ) is still a rotation; a repeated position is ambiguous
            raise tokens.error(tline, f"channel {canonical} listed twice for {name}")
        channels.append(canonical)
    nxt = tokens.peek()
    if nxt is not None and nxt[1] == line and nxt[0] not in ("{", "}"):
        raise tokens.error(line, f"CHANNELS of {name} declares {count} channels but lists more")
    return tuple(channels)


def _parse_end_site(tokens: Tokens, nodes: list[_Node], parent: int, line: int) -> None:
    tokens.expect("{", "after End Site")
    tokens.expect("OFFSET", "in End Site")
    offset = tuple(tokens.number(f"the End Site OFFSET of {nodes[parent].name}") for _ in range(3))
    tokens.expect("}", "to close End Site")
    if all(v == 0.0 for v in offset):
        return
    base = f"{nodes[parent].name}_End"
    taken = {n.name for n in nodes}
    name, k = base, 2
    while name in taken:
        name, k = f"{base}{k}", k + 1
    nodes.append(_Node(name, parent, line, end_site=True, offset=offset))  # type: ignore[arg-type]


def parse_motion(
    path: Path, lines: list[str], motion_line: int, num_channels: int
) -> tuple[np.ndarray, float]:
    """Frames, frame time and the ``[N, C]`` value block after the MOTION line."""
    rest = [(k, lines[k - 1]) for k in range(motion_line + 1, len(lines) + 1)]
    body = iter([(k, s) for k, s in rest if s.strip()])
    end = len(lines)

    k, s = next(body, (end, ""))
    m = _FRAMES_RE.match(s)
    if not m:
        raise parse_error(path, k, f"expected 'Frames: <count>' after MOTION, found {s.strip()[:40]!r}")
    try:
        frames = int(m.group(1))
    except ValueError:
        raise parse_error(path, k, f"bad frame count '{m.group(1)}'") from None
    if frames < 0:
        raise parse_error(path, k, f"negative frame count {frames}")
    frames_line = k

    k, s = next(body, (end, ""))
    m = _FRAME_TIME_RE.match(s)
    if not m:
        raise parse_error(path, k, f"expected 'Frame Time: <seconds>', found {s.strip()[:40]!r}")
    try:
        frame_time = float(m.group(1))
    except ValueError:
        raise parse_error(path, k, f"bad frame time '{m.group(1)}'") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise parse_error(path, k, f"frame time must be a positive number of seconds, got {m.group(1)}")

    data = list(body)
    if len(data) > frames:
        # Real exporters get this wrong (Boxing_Toes.bvh has one line too many); the count wins,
        # as in assimp, and the reader says so.
        warnings.warn(
            f"{path}, line {data[frames][0]}: {len(data) - frames} frame line(s) beyond "
            f"'Frames: {frames}' (line {frames_line}) ignored",
            stacklevel=3,
        )
        data = data[:frames]
    if len(data) < frames:
        raise parse_error(path, frames_line, f"'Frames: {frames}' but the file has {len(data)} frame lines")
    tokens: list[str] = []
    for k, s in data:
        parts = s.split()
        if len(parts) != num_channels:
            raise parse_error(
                path,
                k,
                f"{len(parts)} values on a frame line, expected {num_channels} "
                "(the channels declared in HIERARCHY)",
            )
        tokens.extend(parts)
    try:
        values = np.array(tokens, dtype=np.float64).reshape(frames, num_channels)
    except ValueError:
        for k, s in data:
            for tok in s.split():
                try:
                    float(tok)
                except ValueError:
                    raise parse_error(path, k, f"bad number '{tok}' on a frame line") from None
        raise
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise parse_error(path, data[row][0], "NaN or infinite value on a frame line")
    return values, frame_time


def rotations_from_channels(
    channels: list[tuple[str, ...]], columns: list[slice], values: np.ndarray
) -> Tensor:
    """``[N, J, 3, 3]`` float64 rotations, vectorised over frames and grouped by channel order."""
    n, J = values.shape[0], len(channels)
    radians = torch.from_numpy(np.deg2rad(values))
    out = torch.eye(3, dtype=torch.float64).expand(n, J, 3, 3).clone()
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for j, (chans, cols) in enumerate(zip(channels, columns, strict=True)):
        rot_cols = [cols.start + i for i, c in enumerate(chans) if c.endswith("rotation")]
        if rot_cols:
            order = "".join(c[0] for c in chans if c.endswith("rotation"))
            groups.setdefault(order, []).append((j, rot_cols))
    for order, members in groups.items():
        joints = [j for j, _ in members]
        angles = radians[:, [c for _, cols in members for c in cols]].reshape(n, len(joints), len(order))
        if order in EULER_ORDERS:
            rot = euler_to_matrix(angles, order)
        else:
            # fewer than three axes, or a repeated axis: compose elementary rotations one by one
            rot = torch.eye(3, dtype=torch.float64).expand(n, len(joints), 3, 3)
            for k, axis in enumerate(order):
                aa = torch.zeros(n, len(joints), 3, dtype=torch.float64)
                aa[..., AXIS[axis]] = angles[..., k]
                rot = rot @ axis_angle_to_matrix(aa)
        out[:, joints] = rot
    return out
