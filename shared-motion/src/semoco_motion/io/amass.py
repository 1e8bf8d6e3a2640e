"""AMASS-style SMPL-H / SMPL-X ``.npz`` motions, through SMPL-22 to SOMA77.

Keys read (numpy ``.npz``, ``allow_pickle=False``):

==================================== =====================================================
``poses``  float [N, P]              axis-angle per joint, SMPL joint order; P = 156
                                     (SMPL-H, 52 joints), 165 (SMPL-X, 55 joints) or any
                                     P >= 66. The first 66 values are the 22 body joints
                                     (root orientation = the first 3).
``trans``  float [N, 3]              root translation, metres, z up
``mocap_framerate`` or               frames per second
``mocap_frame_rate``  float []
``betas``  float [B]                 body shape: read for the record only (see below)
==================================== =====================================================

Conversion:

* AMASS worlds are z-up; the project is y-up. Every world quantity is rotated
  by -90 degrees about +x (``R = R_x(-90)``: z -> y, y -> -z): root
  translation ``R @ trans`` and root orientation ``R @ R_root``. Joint-local
  rotations do not change (they live in the SMPL body frame, which is already
  y-up, facing +Z, left on +X, like SOMA77).
* The SMPL pelvis sits at ``trans + J_pelvis(betas)``, a per-subject constant
  offset that does not rotate with the body; it is dropped, because
  canonicalisation (floor at y = 0, frame-0 root at x = z = 0) removes any
  constant translation anyway.
* The skeleton is :func:`semoco_motion.skeleton.smpl22`, whose offsets are a
  neutral template. ``betas`` are ignored: turning them into bone lengths
  needs the SMPL body model files (shape blend shapes and joint regressor),
  which are licensed separately and do not ship with this project. Bone
  lengths are then set by retargeting onto the SOMA77 template anyway, so
  shape differences would not survive the corpus in any case.
* Hand joints (SMPL-H / SMPL-X 22..) are not read: the SMPL-22 skeleton has
  no fingers, so SOMA77's fingers stay at rest.
* SMPL-22 -> SOMA77 goes through :func:`semoco_motion.retarget.retarget_to_soma77`
  with :data:`SMPL22_TO_SOMA77`.

Joint positions only (HumanML3D's ``new_joints`` arrays, MoMask / T2M-GPT outputs:
``[T, 22, 3]`` SMPL-22 positions, y up, metres): :func:`smpl22_from_positions` poses
an SMPL-22 skeleton with the clip's own bone lengths on them (each joint's global
rotation the smallest turn of its parent's that lays its rest bone along the posed
bone; Wahba's fit where a joint has several bones, the pelvis and spine3), and the
same retargeting carries it to SOMA77. The retargeting is position based, so the
SOMA77 bones follow the posed bones exactly; joints SMPL-22 lacks (Neck2, the
fingers, the face) are placed by it (rest local rotations under their solved
parents), not copied from neighbours. Twist about a bone is not in positions: it
is the parent's, and the knee / elbow bend planes calibrate the limbs.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.rotations import axis_angle_to_matrix
from semoco_motion.skeleton import smpl22

#: SOMA77 joint name -> SMPL-22 joint name (the SMPL22_IN_SOMA77 subset of reference.md).
SMPL22_TO_SOMA77: dict[str, str] = {
    "Hips": "pelvis",
    "Spine1": "spine1",
    "Spine2": "spine2",
    "Chest": "spine3",
    "Neck1": "neck",
    "Head": "head",
    "LeftShoulder": "left_collar",
    "LeftArm": "left_shoulder",
    "LeftForeArm": "left_elbow",
    "LeftHand": "left_wrist",
    "RightShoulder": "right_collar",
    "RightArm": "right_shoulder",
    "RightForeArm": "right_elbow",
    "RightHand": "right_wrist",
    "LeftLeg": "left_hip",
    "LeftShin": "left_knee",
    "LeftFoot": "left_ankle",
    "LeftToeBase": "left_foot",
    "RightLeg": "right_hip",
    "RightShin": "right_knee",
    "RightFoot": "right_ankle",
    "RightToeBase": "right_foot",
}

#: z-up -> y-up: rotation by -90 degrees about +x.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BODY_JOINTS = 22
FPS_KEYS = ("mocap_framerate", "mocap_frame_rate")


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {}
            for k in z.files:
                try:
                    data[k] = z[k]
                except ValueError:
                    # object arrays (some exports pickle extra metadata): never unpickle,
                    # and only the keys this reader needs must load
                    if k in ("poses", "trans", *FPS_KEYS):
                        raise
            return data
    except FileNotFoundError:
        raise MotionInputError(f"{path}: file not found") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise MotionInputError(f"{path}: not a readable .npz file ({e})") from None


def read_amass(path: str | Path) -> Motion:
    """Read an AMASS ``.npz`` as an SMPL-22 motion (y-up, metres, its own frame rate).

    Returns:
        Motion on :func:`smpl22` with ``root_translation [N, 3]`` and
        ``local_rotations [N, 22, 3, 3]``.

    Raises:
        MotionInputError: unreadable file, missing keys, wrong shapes, NaN or
            infinite values, a non-positive frame rate, fewer than 2 frames.
    """
    path = Path(path)
    return _motion_from_data(_load_npz(path), path)


def _motion_from_data(data: dict[str, np.ndarray], path: Path) -> Motion:
    missing = [k for k in ("poses", "trans") if k not in data]
    fps_key = next((k for k in FPS_KEYS if k in data), None)
    if missing or fps_key is None:
        what = missing + ([] if fps_key else ["mocap_framerate"])
        raise MotionInputError(f"{path}: not an AMASS motion file (missing {what}; keys {sorted(data)})")
    try:
        poses = np.asarray(data["poses"], dtype=np.float64)
        trans = np.asarray(data["trans"], dtype=np.float64)
        fps = float(np.asarray(data[fps_key]).reshape(-1)[0])
    except (TypeError, ValueError, IndexError) as e:
        raise MotionInputError(f"{path}: poses / trans / frame rate are not numeric ({e})") from None
    if poses.ndim != 2 or poses.shape[1] < 3 * BODY_JOINTS:
        raise MotionInputError(
            f"{path}: poses has shape {poses.shape}; expected [N, 66+] axis-angle (SMPL-H 156, SMPL-X 165)"
        )
    n = poses.shape[0]
    if trans.shape != (n, 3):
        raise MotionInputError(f"{path}: trans has shape {trans.shape}, expected [{n}, 3]")
    if n < 2:
        raise MotionInputError(f"{path}: {n} frame(s); a motion needs at least 2")
    if not (np.isfinite(poses[:, : 3 * BODY_JOINTS]).all() and np.isfinite(trans).all()):
        raise MotionInputError(f"{path}: poses or trans contain NaN or infinite values")
    if not (np.isfinite(fps) and fps > 0):
        raise MotionInputError(f"{path}: frame rate {fps} is not positive")
    aa = torch.from_numpy(poses[:, : 3 * BODY_JOINTS].reshape(n, BODY_JOINTS, 3).copy())
    local = axis_angle_to_matrix(aa)
    up = torch.from_numpy(Z_UP_TO_Y_UP)
    local[:, 0] = up @ local[:, 0]
    root = torch.from_numpy(trans) @ up.T
    return Motion(smpl22(), fps, root.float(), local.float(), [], path.name)


def amass_info(path: str | Path) -> dict:
    """Provenance fields of an AMASS file: frame rate, frames, pose width, body model guess, gender."""
    return _info_from_data(_load_npz(Path(path)))


def _info_from_data(data: dict[str, np.ndarray]) -> dict:
    poses = data.get("poses")
    width = int(poses.shape[1]) if poses is not None and poses.ndim == 2 else None
    model = {156: "smplh", 165: "smplx", 72: "smpl"}.get(width or 0, "unknown")
    fps_key = next((k for k in FPS_KEYS if k in data), None)
    info: dict = {
        "source_fps": float(np.asarray(data[fps_key]).reshape(-1)[0]) if fps_key else None,
        "source_frames": int(poses.shape[0]) if poses is not None and poses.ndim == 2 else None,
        "pose_width": width,
        "body_model": model,
        "betas_ignored": "betas" in data,
    }
    if "gender" in data:
        info["gender"] = str(data["gender"])
    return info


def smpl22_from_positions(joints: np.ndarray | torch.Tensor, fps: float, source: str = "") -> Motion:
    """SMPL-22 joint positions ``[T, 22, 3]`` (y up, metres) as a motion on an SMPL-22 skeleton.

    The skeleton is :func:`smpl22`'s topology with frame 0's pose as its rest pose (bone
    directions of frame 0, the clip's median bone lengths); each frame's rotations lay
    those bones along the posed ones (module docstring). Forward kinematics reproduces the positions exactly where
    the clip keeps its bone lengths.
    """
    from semoco_motion.retarget.geometry import align, wahba
    from semoco_motion.skeleton import Skeleton

    where = source or "joints"
    p = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    if p.ndim != 3 or p.shape[1:] != (BODY_JOINTS, 3):
        raise MotionInputError(f"{where}: joint positions of shape {tuple(p.shape)}, expected [T, 22, 3]")
    if p.shape[0] < 2:
        raise MotionInputError(f"{where}: {p.shape[0]} frame(s); a motion needs at least 2")
    if not bool(torch.isfinite(p).all()):
        raise MotionInputError(f"{where}: joint positions contain NaN or infinite values")
    template = smpl22()
    parents = template.parents
    # rest pose: frame 0's bone directions with the clip's median lengths, so that the rigid
    # joints with several bones (pelvis, spine3) fit every frame exactly
    rest_dir = torch.zeros(BODY_JOINTS, 3, dtype=torch.float64)
    offsets = torch.zeros(BODY_JOINTS, 3, dtype=torch.float64)
    offsets[0] = torch.from_numpy(template.offsets[0])
    for j in range(1, BODY_JOINTS):
        bone = p[:, j] - p[:, parents[j]]
        length = bone.norm(dim=-1)
        if float(length.min()) <= 1e-6:
            raise MotionInputError(
                f"{where}: joints {template.joint_names[j]} and {template.joint_names[parents[j]]} coincide; "
                "not SMPL-22 positions"
            )
        rest_dir[j] = bone[0] / length[0]
        offsets[j] = rest_dir[j] * length.median()
    skeleton = Skeleton("smpl22", template.joint_names, parents, offsets.numpy())
    n = p.shape[0]
    eye = torch.eye(3, dtype=torch.float64).expand(n, 3, 3)
    glob: list[torch.Tensor] = []
    for j in range(BODY_JOINTS):
        parent = glob[parents[j]] if parents[j] >= 0 else eye
        kids = [c for c in range(BODY_JOINTS) if parents[c] == j]
        bones = [
            (rest_dir[c], (p[:, c] - p[:, j]) / (p[:, c] - p[:, j]).norm(dim=-1, keepdim=True)) for c in kids
        ]
        if len(bones) >= 2:
            glob.append(wahba([(v, u, 1.0) for v, u in bones], parent))
        elif bones:
            glob.append(align(parent, *bones[0]))
        else:  # a leaf (head, wrists, feet): no bone to turn, the parent's rotation
            glob.append(parent)
    from semoco_motion.kinematics import global_to_local

    local = global_to_local(skeleton, torch.stack(glob, dim=1))
    return Motion(skeleton, float(fps), p[:, 0].float(), local.float(), [], source)


def read_amass_soma77(path: str | Path):
    """Read an AMASS ``.npz`` and retarget it to SOMA77.

    Returns:
        ``(motion, report, info)``: the SOMA77 motion at the file's frame
        rate, the :class:`~semoco_motion.retarget.RetargetReport`, and
        :func:`amass_info`'s provenance dict.
    """
    from semoco_motion.retarget import retarget_to_soma77

    source, info = read_amass_with_info(path)
    motion, report = retarget_to_soma77(source, dict(SMPL22_TO_SOMA77))
    motion.source = source.source
    return motion, report, info


def read_amass_with_info(path: str | Path) -> tuple[Motion, dict]:
    """:func:`read_amass` and :func:`amass_info` from one read of the file: ``(SMPL-22 motion, info)``."""
    path = Path(path)
    data = _load_npz(path)
    return _motion_from_data(data, path), _info_from_data(data)


def smpl22_positions_soma77(joints: np.ndarray | torch.Tensor, fps: float, source: str = ""):
    """SMPL-22 joint positions ``[T, 22, 3]`` retargeted to SOMA77 (:func:`smpl22_from_positions`,
    then the AMASS path's retargeting): ``(SOMA77 motion at fps, RetargetReport)``."""
    from semoco_motion.retarget import retarget_to_soma77

    source_motion = smpl22_from_positions(joints, fps, source)
    motion, report = retarget_to_soma77(source_motion, dict(SMPL22_TO_SOMA77))
    motion.source = source
    return motion, report


__all__ = ["SMPL22_TO_SOMA77", "Z_UP_TO_Y_UP", "amass_info", "read_amass", "read_amass_soma77",
           "read_amass_with_info", "smpl22_from_positions", "smpl22_positions_soma77"]  # fmt: skip
