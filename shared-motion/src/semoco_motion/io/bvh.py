"""BVH (Biovision hierarchy) reader and writer.

Reading accepts any hierarchy, any Euler channel order, rotation and position
channels on any joint, and End Sites:

* the hierarchy becomes a :class:`~semoco_motion.skeleton.Skeleton` named
  after the file stem, joints in file (depth-first) order;
* an End Site becomes a joint ``<parent>_End`` without channels, so that
  fingertips, toe ends and head tops exist as joints. An End Site with a zero
  offset carries no geometry and is dropped (:func:`write_bvh` writes one
  only because some parsers want every chain to end in an End Site);
* rotation channels are intrinsic rotations in the order listed
  (``Zrotation Yrotation Xrotation`` gives ``R = Rz Ry Rx``), degrees in the
  file;
* position channels are absolute: on the root they are the root's position
  in the world (an axis without a channel keeps the OFFSET component), on
  any other joint they replace the matching OFFSET components for that
  frame. Readers disagree about the root (Meredith & Maddock's description
  and three.js add the OFFSET; bvhio and Blender do not); files whose root
  OFFSET equals the first frame's channels (LAFAN1 style) show that their
  exporters mean them as absolute, and files with a zero root OFFSET (CMU,
  Boxing) read the same either way. :func:`write_bvh` writes a zero root
  OFFSET, so every reader places its files where this one does.
  :class:`~semoco_motion.motion.Motion` has fixed offsets, so :func:`read_bvh`
  ignores non-root position channels; :func:`read_bvh_full` keeps them as
  per-frame joint translations;
* lengths are multiplied by ``scale`` to give metres (the caller knows the
  file's unit: CMU files are in their own units, others in cm or inches);
* ``Frames:`` is the frame count: fewer frame lines is an error (a truncated
  file), more lines are ignored with a warning (some exporters write one
  line too many).

A malformed file raises :class:`~semoco_motion.errors.MotionInputError`
whose message starts with ``"<file>, line <n>:"``.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semoco_motion.atomic import atomic_path
from semoco_motion.errors import MotionInputError
from semoco_motion.io.bvh_parser import (
    AXIS,
    Tokens,
    parse_error,
    parse_hierarchy,
    parse_motion,
    rotations_from_channels,
)
from semoco_motion.motion import Motion
from semoco_motion.rotations import EULER_ORDERS, matrix_to_euler
from semoco_motion.skeleton import Skeleton


@dataclass(frozen=True)
class BVHData:
    """Everything a BVH file holds, after unit conversion.

    Attributes:
        skeleton: the hierarchy; offsets in metres (file units times ``scale``).
        channels: per joint, its channel names in file order (``()`` for End Sites).
        end_sites: per joint, whether it came from an End Site block.
        frame_time: seconds per frame, as written in the file.
        values: ``[N, C]`` float64 raw channel values (file units, degrees), columns in
            joint order then channel order.
        root_translation: ``[N, 3]`` float32 metres: the root position channels (absolute).
        local_rotations: ``[N, J, 3, 3]`` float32 parent-local rotations.
        joint_translations: ``[N, J, 3]`` float32 metres, each joint's per-frame translation
            from its parent in the parent frame (``[:, 0]`` is the root translation);
            ``None`` when no joint other than the root has position channels.
        source: the file path.
    """

    skeleton: Skeleton
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[bool, ...]
    frame_time: float
    values: np.ndarray
    root_translation: Tensor
    local_rotations: Tensor
    joint_translations: Tensor | None
    source: str

    @property
    def fps(self) -> float:
        """Frames per second; snapped to an integer when the frame time is a rounded 1/n."""
        return _fps_from_frame_time(self.frame_time)

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    def columns(self, joint: int) -> slice:
        """The columns of :attr:`values` that hold ``joint``'s channels."""
        start = sum(len(c) for c in self.channels[:joint])
        return slice(start, start + len(self.channels[joint]))

    def to_motion(self) -> Motion:
        """The motion with fixed offsets (non-root position channels ignored)."""
        return Motion(
            self.skeleton, self.fps, self.root_translation, self.local_rotations, source=self.source
        )

    def joints(self) -> Tensor:
        """Joint positions ``[N, J, 3]`` in metres, honouring non-root position channels."""
        if self.joint_translations is None:
            return self.to_motion().joints()
        parents = self.skeleton.parents
        g_rot = [self.local_rotations[:, 0]]
        pos = [self.joint_translations[:, 0]]
        for j in range(1, self.skeleton.num_joints):
            p = parents[j]
            g_rot.append(g_rot[p] @ self.local_rotations[:, j])
            pos.append(pos[p] + (g_rot[p] @ self.joint_translations[:, j, :, None])[..., 0])
        return torch.stack(pos, dim=1)


def read_bvh_full(path: str | Path, scale: float = 1.0) -> BVHData:
    """Read a BVH file completely (see the module docstring for the conventions).

    Args:
        path: the ``.bvh`` file.
        scale: metres per file unit (0.01 for centimetres, 0.0254 for inches).
    """
    path = Path(path)
    if not (math.isfinite(scale) and scale > 0):
        raise MotionInputError(f"{path}: scale must be a positive number, got {scale}")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MotionInputError(f"{path}: BVH file not found") from None
    except OSError as e:
        raise MotionInputError(f"{path}: cannot read BVH file ({e})") from None
    lines = text.splitlines()
    motion_line = next(
        (k for k, s in enumerate(lines, start=1) if s.split()[:1] in (["MOTION"], ["motion"])), None
    )
    if motion_line is None:
        raise parse_error(path, max(len(lines), 1), "no MOTION section")
    nodes = parse_hierarchy(Tokens(path, lines, motion_line - 1))

    channels = [n.channels for n in nodes]
    columns, start = [], 0
    for chans in channels:
        columns.append(slice(start, start + len(chans)))
        start += len(chans)
    values, frame_time = parse_motion(path, lines, motion_line, start)

    offsets = np.array([n.offset for n in nodes], dtype=np.float64) * scale
    try:
        skeleton = Skeleton(path.stem, tuple(n.name for n in nodes), tuple(n.parent for n in nodes), offsets)
    except MotionInputError as e:
        raise parse_error(path, nodes[0].line, str(e)) from None

    n_frames, J = values.shape[0], len(nodes)
    local = rotations_from_channels(channels, columns, values)
    translations = torch.from_numpy(np.broadcast_to(offsets, (n_frames, J, 3)).copy())
    moving = []
    for j, (chans, cols) in enumerate(zip(channels, columns, strict=True)):
        for i, c in enumerate(chans):
            if c.endswith("position"):
                # absolute on every joint, the root included (module docstring)
                translations[:, j, AXIS[c[0]]] = torch.from_numpy(values[:, cols.start + i] * scale)
                if j > 0:
                    moving.append(j)
    root = translations[:, 0].clone()
    return BVHData(
        skeleton=skeleton,
        channels=tuple(channels),
        end_sites=tuple(n.end_site for n in nodes),
        frame_time=frame_time,
        values=values,
        root_translation=root.float(),
        local_rotations=local.float(),
        joint_translations=translations.float() if moving else None,
        source=str(path),
    )


def read_bvh(path: str | Path, scale: float = 1.0, skeleton: Skeleton | None = None) -> Motion:
    """Read a BVH file as a :class:`Motion` (float32; non-root position channels ignored).

    Args:
        path: the ``.bvh`` file.
        scale: metres per file unit.
        skeleton: optional skeleton the file must match, e.g. ``soma77()`` for a file
            written by :func:`write_bvh`: the same tree in depth-first order, the same
            names (End Sites may carry any leaf name) and the same offsets within 0.1 mm
            (except the root's, a rest placement that :func:`write_bvh` writes as zero).
            The motion is then returned on this skeleton, in its joint order and with its
            names, which End Sites cannot store.

    Returns:
        A motion with ``root_translation [N, 3]`` metres and ``local_rotations
        [N, J, 3, 3]``, at ``1 / frame_time`` fps.
    """
    data = read_bvh_full(path, scale)
    return data.to_motion() if skeleton is None else motion_on_skeleton(data, skeleton)


def motion_on_skeleton(data: BVHData, skeleton: Skeleton) -> Motion:
    """The file's motion on ``skeleton`` (see :func:`read_bvh`), which the file must match.

    Raises:
        MotionInputError: another tree, another joint name, or an offset off by more than 0.1 mm.
    """
    motion = data.to_motion()
    order = _match_skeleton(data, skeleton)
    local = torch.empty_like(motion.local_rotations)
    local[:, order] = motion.local_rotations
    # End Sites were read as identity, which is also what an unrotated leaf means
    return Motion(skeleton, motion.fps, motion.root_translation, local, source=motion.source)


def has_joints_of(data: BVHData, skeleton: Skeleton) -> bool:
    """Whether the file's joints are ``skeleton``'s: the same tree in depth-first order and the same
    names (End Sites may carry any leaf name); offsets are not compared (the file's unit may differ)."""
    return _tree_mismatch(data, skeleton) is None


def _depth_first(skeleton: Skeleton) -> list[int]:
    children: list[list[int]] = [[] for _ in range(skeleton.num_joints)]
    for j, p in enumerate(skeleton.parents[1:], start=1):
        children[p].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def _tree_mismatch(data: BVHData, skeleton: Skeleton) -> str | None:
    """How the file's tree or joint names differ from ``skeleton``'s (``None``: they do not)."""
    file_sk = data.skeleton
    order = _depth_first(skeleton)
    if len(order) != file_sk.num_joints:
        return (
            f"{data.source}: {file_sk.num_joints} joints (End Sites included) but skeleton "
            f"{skeleton.name!r} has {skeleton.num_joints}"
        )
    position = {j: k for k, j in enumerate(order)}
    for k, j in enumerate(order):
        want_parent = -1 if skeleton.parents[j] < 0 else position[skeleton.parents[j]]
        name = file_sk.joint_names[k]
        if file_sk.parents[k] != want_parent or (not data.end_sites[k] and name != skeleton.joint_names[j]):
            return (
                f"{data.source}: joint {k} ({name}) does not match joint {skeleton.joint_names[j]!r} "
                f"of skeleton {skeleton.name!r} (different name or parent)"
            )
    return None


def _match_skeleton(data: BVHData, skeleton: Skeleton) -> list[int]:
    """For each file joint, the index of the matching joint of ``skeleton``."""
    mismatch = _tree_mismatch(data, skeleton)
    if mismatch is not None:
        raise MotionInputError(mismatch)
    file_sk = data.skeleton
    where = data.source
    order = _depth_first(skeleton)
    for k, j in enumerate(order):
        name = file_sk.joint_names[k]
        # the root OFFSET is no bone: write_bvh writes zero for any skeleton
        if k > 0 and not np.allclose(file_sk.offsets[k], skeleton.offsets[j], atol=1e-4):
            raise MotionInputError(
                f"{where}: offset of {name} {file_sk.offsets[k].round(5).tolist()} differs from "
                f"skeleton {skeleton.name!r} ({skeleton.offsets[j].round(5).tolist()})"
            )
    return order


def _fps_from_frame_time(frame_time: float) -> float:
    fps = 1.0 / frame_time
    # frame times are usually written rounded (.0083333 for 120 fps)
    if round(fps) > 0 and abs(fps - round(fps)) < 1e-4 * fps:
        return float(round(fps))
    return fps


# --- writing ----------------------------------------------------------------------------


def _euler_degrees(m: Tensor, order: str) -> np.ndarray:
    """Intrinsic Euler angles in degrees, ``[..., 3, 3] -> [..., 3]``, float64."""
    return np.rad2deg(matrix_to_euler(m.double(), order).numpy())


def write_bvh(
    motion: Motion,
    path: str | Path,
    order: str = "ZYX",
    frame_time: float | None = None,
    *,
    scale: float = 1.0,
) -> None:
    """Write ``motion`` as a BVH file, atomically.

    Layout: the root is ``ROOT`` with 6 channels (``X/Y/Zposition`` then the three
    rotations in ``order``); a leaf whose name ends in ``End`` (``HeadEnd``,
    ``LeftToeEnd``, ``Head_End``) becomes an End Site (its rotation moves nothing and
    is not stored); every other joint is a ``JOINT`` with three rotation channels,
    and a leaf among them (SOMA77's ``Jaw`` and eyes) gets a zero-offset End Site
    that :func:`read_bvh` drops again. Joints are written depth first with children
    in index order, so a skeleton in depth-first order (SOMA77 is) reads back in its
    own order. The root OFFSET is ``0 0 0`` and its position channels hold the
    absolute ``root_translation``, which every BVH reader places alike (module
    docstring; files written before this convention read ``offsets[0]``, 0.96 m
    for SOMA77, too low).

    Args:
        motion: the clip; ``root_translation [N, 3]`` metres, ``local_rotations [N, J, 3, 3]``.
        path: output file.
        order: Euler order of the rotation channels, one of ``XYZ XZY YXZ YZX ZXY ZYX``.
        frame_time: seconds per frame; ``1 / motion.fps`` by default.
        scale: metres per file unit, as in :func:`read_bvh` (0.01 writes centimetres).
    """
    order = order.upper()
    if order not in EULER_ORDERS:
        raise MotionInputError(f"unknown Euler order {order!r}; expected one of {EULER_ORDERS}")
    if not (math.isfinite(scale) and scale > 0):
        raise MotionInputError(f"scale must be a positive number, got {scale}")
    frame_time = 1.0 / motion.fps if frame_time is None else float(frame_time)
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise MotionInputError(f"frame time must be positive, got {frame_time}")
    sk = motion.skeleton
    for name in sk.joint_names:
        if not name or any(ch.isspace() or ch in "{}" for ch in name):
            raise MotionInputError(f"joint name {name!r} cannot be written to BVH (whitespace or braces)")
    children: list[list[int]] = [[] for _ in range(sk.num_joints)]
    for j, p in enumerate(sk.parents[1:], start=1):
        children[p].append(j)
    end_site = [j > 0 and not children[j] and sk.joint_names[j].endswith("End") for j in range(sk.num_joints)]
    rot_channels = " ".join(f"{a}rotation" for a in order)

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x / scale:.6f}" for x in v)

    out = io.StringIO()
    out.write("HIERARCHY\n")
    channel_joints: list[int] = []

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        if end_site[j]:
            out.write(f"{pad}End Site\n{pad}{{\n{pad}\tOFFSET {fmt(sk.offsets[j])}\n{pad}}}\n")
            return
        keyword = "ROOT" if j == 0 else "JOINT"
        out.write(f"{pad}{keyword} {sk.joint_names[j]}\n{pad}{{\n")
        out.write(f"{pad}\tOFFSET {fmt(sk.offsets[j] if j > 0 else np.zeros(3))}\n")
        if j == 0:
            out.write(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}\n")
        else:
            out.write(f"{pad}\tCHANNELS 3 {rot_channels}\n")
        channel_joints.append(j)
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.write(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET 0.000000 0.000000 0.000000\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    emit(0, 0)
    n = motion.num_frames
    root = motion.root_translation.detach().double().cpu().numpy() / scale
    euler = _euler_degrees(motion.local_rotations.detach().cpu()[:, channel_joints], order).reshape(n, -1)
    values = np.concatenate([root, euler], axis=1)
    out.write(f"MOTION\nFrames: {n}\nFrame Time: {frame_time:.10g}\n")
    np.savetxt(out, values, fmt="%.6f", delimiter=" ")
    with atomic_path(path, suffix=".bvh") as tmp:
        tmp.write_text(out.getvalue(), encoding="utf-8")
