"""The project's ``.npz`` motion file, read and written by every command.

Format ``semoco-motion/1`` (numpy ``.npz``, loaded with ``allow_pickle=False``):

================== ============== ==========================================
key                dtype, shape   meaning
================== ============== ==========================================
``format``         str            ``"semoco-motion/1"``
``skeleton``       str            skeleton id (``soma77``, ``smpl22``, ...)
``joint_names``    str [J]        joint names
``parents``        int32 [J]      parent index, -1 for the root
``offsets``        float32 [J, 3] rest offsets, metres, in the parent frame
``fps``            float64 []     frames per second
``root_translation`` float32 [N,3] world root position, metres, y up
``local_rotations`` float32 [N,J,4] parent-local unit quaternions (w, x, y, z)
``joints``         float32 [N,J,3] joint positions by FK, metres (convenience
                                  for other tools; recomputed on load)
``captions``       str [C]        zero or more captions
``source``         str            provenance
================== ============== ==========================================
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import torch

from semoco_motion.atomic import atomic_path
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.rotations import matrix_to_quaternion, quaternion_to_matrix
from semoco_motion.skeleton import Skeleton

FORMAT = "semoco-motion/1"
REQUIRED_KEYS = ("format", "skeleton", "joint_names", "parents", "offsets", "fps",
                 "root_translation", "local_rotations")  # fmt: skip


def save_motion(motion: Motion, path: str | Path) -> None:
    """Write ``motion`` to ``path`` atomically."""
    m = motion.to(torch.float32)
    sk = m.skeleton
    arrays = {
        "format": np.array(FORMAT),
        "skeleton": np.array(sk.name),
        "joint_names": np.array(sk.joint_names),
        "parents": np.array(sk.parents, dtype=np.int32),
        "offsets": sk.offsets.astype(np.float32),
        "fps": np.array(float(m.fps)),
        "root_translation": m.root_translation.detach().cpu().numpy(),
        "local_rotations": matrix_to_quaternion(m.local_rotations).detach().cpu().numpy(),
        "joints": m.joints().detach().cpu().numpy(),
        "captions": np.array(list(m.captions), dtype=str),
        "source": np.array(m.source),
    }
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)


def load_motion(path: str | Path) -> Motion:
    """Read a ``semoco-motion/1`` file; errors name the file and the problem."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MotionInputError(f"{path}: file not found") from None
    except (zipfile.BadZipFile, ValueError, OSError) as e:
        raise MotionInputError(f"{path}: not a readable .npz file ({e})") from None
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise MotionInputError(f"{path}: not a {FORMAT} motion file (missing keys {missing})")
    if str(data["format"]) != FORMAT:
        raise MotionInputError(f"{path}: unsupported format {str(data['format'])!r}, expected {FORMAT!r}")
    try:
        skeleton = Skeleton(
            str(data["skeleton"]),
            tuple(str(n) for n in data["joint_names"]),
            tuple(int(p) for p in data["parents"]),
            data["offsets"].astype(np.float64),
        )
    except MotionInputError as e:
        raise MotionInputError(f"{path}: {e}") from None
    quats = torch.from_numpy(np.ascontiguousarray(data["local_rotations"], dtype=np.float32))
    root = torch.from_numpy(np.ascontiguousarray(data["root_translation"], dtype=np.float32))
    J = skeleton.num_joints
    if quats.ndim != 3 or quats.shape[1:] != (J, 4) or root.shape != (quats.shape[0], 3):
        raise MotionInputError(
            f"{path}: local_rotations {tuple(quats.shape)} / root_translation {tuple(root.shape)} "
            f"do not match [N, {J}, 4] / [N, 3]"
        )
    if not (torch.isfinite(quats).all() and torch.isfinite(root).all()):
        raise MotionInputError(f"{path}: motion contains NaN or infinite values")
    norms = quats.norm(dim=-1)
    if (norms < 1e-6).any():
        raise MotionInputError(f"{path}: local_rotations contains zero quaternions")
    captions = [str(c) for c in data.get("captions", np.array([], dtype=str))]
    return Motion(
        skeleton,
        float(data["fps"]),
        root,
        quaternion_to_matrix(quats),
        captions,
        str(data.get("source", path.name)) or path.name,
    )
