"""HumanML3D's 263-D motion features from SMPL-22 joint positions, and positions back from them.

The official HumanML3D evaluator (shipped with MoMask / T2M-GPT checkouts) reads motion as
``[T-1, 263]`` feature rows at 20 fps. This module writes them from the published feature
definition (Guo et al. 2022, "Generating Diverse and Natural 3D Human Motions from Text", and the
dataset's feature description), so that motion made here can be scored there. Per row ``t``::

    [0]        root angular velocity about y (half-angle, rad / frame, HumanML3D's convention)
    [1:3]      root linear velocity in x, z, in the root's heading frame (m / frame)
    [3]        root height (m)
    [4:67]     21 joint positions relative to the root, turned into its heading frame
    [67:193]   21 joint rotations, 6D (the first two columns of the rotation matrix), from the
               definition's inverse kinematics on its unit rest directions
    [193:259]  22 joint velocities in the root's heading frame (m / frame)
    [259:263]  foot contacts (left ankle, left toe, right ankle, right toe): 1 where the joint's
               squared displacement per frame is below 0.002 m^2

Canonicalisation first, as the dataset's processing does: the motion is put on a reference
skeleton (each bone laid along its posed direction at the reference length, the root height
scaled by the leg-length ratio), on the floor (lowest joint at y = 0), frame 0's root over the
origin, frame 0 facing +Z. Two deviations, both for the definition's own inverse to be exact:

* The reference skeleton's bone lengths default to those of SOMA77's SMPL-22 joints at rest:
  HumanML3D's are read off one of its motion files, which this project cannot ship. A user with
  HumanML3D passes them (``[22, 3]`` rest offsets, ``reference=``).
* Frame 0 is turned to face +Z by its *smoothed* facing direction (the one the features' heading
  frames use; HumanML3D turns by the unsmoothed one), so that the heading frame of row 0 is the
  identity and :func:`hml263_to_positions` recovers the canonical positions to rounding.
"""

from __future__ import annotations

import itertools

import numpy as np

from semoco_motion.errors import MotionInputError

FEATURE_DIM = 263
FPS = 20.0
#: SMPL-22 parents (SMPL joint order).
SMPL22_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
#: HumanML3D's kinematic chains (right leg, left leg, spine, right arm, left arm).
CHAINS = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21), (9, 13, 16, 18, 20))
#: The definition's unit rest direction of each joint's bone (toward the joint from its parent).
RAW_OFFSETS = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
     [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
     [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0]], dtype=np.float64,
)  # fmt: skip
#: Facing: right hip, left hip, right shoulder, left shoulder.
FACE_JOINTS = (2, 1, 17, 16)
FOOT_LEFT, FOOT_RIGHT = (7, 10), (8, 11)
CONTACT_THRESHOLD = 0.002
SMOOTH_SIGMA = 20.0


# --- quaternions (w, x, y, z), numpy, batched over leading dims ---------------------------


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
         aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1,
    )  # fmt: skip


def _qinv(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v [..., 3]`` by unit quaternions ``q [..., 4]``."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _qbetween(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The shortest rotation taking unit vectors ``u`` to ``v`` (``[..., 3]`` -> ``[..., 4]``)."""
    w = 1.0 + np.sum(u * v, axis=-1, keepdims=True)
    q = np.concatenate([w, np.cross(u, v)], axis=-1)
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):  # 180 degrees: about any axis orthogonal to u
        axis = np.cross(u[opposite], np.array([0.0, 1.0, 0.0]))
        small = np.linalg.norm(axis, axis=-1) < 1e-6
        axis[small] = np.cross(u[opposite][small], np.array([1.0, 0.0, 0.0]))
        q[opposite] = np.concatenate([np.zeros_like(axis[:, :1]), axis], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _cont6d(q: np.ndarray) -> np.ndarray:
    """The first two columns of each rotation matrix, concatenated: ``[..., 4] -> [..., 6]``."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    col0 = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)
    col1 = np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=-1)
    return np.concatenate([col0, col1], axis=-1)


# --- canonicalisation --------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0, edges repeated (scipy's ``mode="nearest"``, truncate 4)."""
    radius = int(4.0 * sigma + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    padded = np.concatenate([np.repeat(x[:1], radius, 0), x, np.repeat(x[-1:], radius, 0)])
    return np.stack([np.convolve(padded[:, i], taps, mode="valid") for i in range(x.shape[1])], axis=1)


def facing(joints: np.ndarray) -> np.ndarray:
    """Per frame, the smoothed horizontal facing direction ``[T, 3]`` (unit, y = 0)."""
    r_hip, l_hip, r_sdr, l_sdr = FACE_JOINTS
    across = _unit((joints[:, r_hip] - joints[:, l_hip]) + (joints[:, r_sdr] - joints[:, l_sdr]))
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return _unit(_smooth(forward, SMOOTH_SIGMA) * np.array([1.0, 0.0, 1.0]))


def reference_offsets() -> np.ndarray:
    """``[22, 3]`` rest offsets of SOMA77's SMPL-22 joints (each from its SMPL parent), metres."""
    import torch

    from semoco_motion.kinematics import forward_kinematics
    from semoco_motion.skeleton import SMPL22_IN_SOMA77, soma77

    skeleton = soma77()
    identity = torch.eye(3).expand(1, skeleton.num_joints, 3, 3)
    _, rest = forward_kinematics(skeleton, torch.zeros(1, 3), identity)
    rest = rest[0, list(SMPL22_IN_SOMA77)].double().numpy()
    return np.stack([rest[j] - rest[p] if p >= 0 else np.zeros(3) for j, p in enumerate(SMPL22_PARENTS)])


def canonicalize(joints: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """SMPL-22 positions ``[T, 22, 3]`` (metres, y up) as the features see them (module docstring)."""
    joints = np.asarray(joints, dtype=np.float64)
    offsets = reference_offsets() if reference is None else np.asarray(reference, dtype=np.float64)
    lengths = np.linalg.norm(offsets, axis=-1)
    # the reference skeleton: bones along their posed directions, root height by the leg ratio
    # (left hip -> knee -> ankle, as the dataset measures legs)
    leg = (1, 4, 7)
    src_leg = sum(np.linalg.norm(joints[:, j] - joints[:, SMPL22_PARENTS[j]], axis=-1).mean() for j in leg)
    out = np.empty_like(joints)
    out[:, 0] = joints[:, 0] * (sum(lengths[j] for j in leg) / src_leg)
    for j in range(1, 22):
        p = SMPL22_PARENTS[j]
        out[:, j] = out[:, p] + lengths[j] * _unit(joints[:, j] - joints[:, p])
    out[..., 1] -= out[..., 1].min()
    out -= out[0, 0] * np.array([1.0, 0.0, 1.0])
    turn = _qbetween(facing(out)[:1], np.array([[0.0, 0.0, 1.0]]))
    return _qrot(np.broadcast_to(turn, (*out.shape[:-1], 4)), out)


# --- features ----------------------------------------------------------------------------


def _check(joints: np.ndarray, source: str) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (22, 3):
        raise MotionInputError(f"{source}: expected SMPL-22 joint positions [T, 22, 3], got {joints.shape}")
    if joints.shape[0] < 2:
        raise MotionInputError(f"{source}: {joints.shape[0]} frame(s); the features need at least 2")
    if not np.isfinite(joints).all():
        raise MotionInputError(f"{source}: joint positions hold NaN or infinite values")
    return joints


def positions_to_hml263(
    joints: np.ndarray, reference: np.ndarray | None = None, source: str = "joints"
) -> tuple[np.ndarray, np.ndarray]:
    """``[T, 22, 3]`` SMPL-22 positions at 20 fps -> (``[T-1, 263]`` features, canonical ``[T, 22, 3]``)."""
    positions = canonicalize(_check(joints, source), reference)
    n = positions.shape[0]
    forward = facing(positions)
    # heading rotation of each frame: its facing turned to +Z (the definition's root rotation)
    r_rot = _qbetween(forward, np.broadcast_to([0.0, 0.0, 1.0], forward.shape))
    r_rot_all = np.broadcast_to(r_rot[:, None], (n, 22, 4))

    # inverse kinematics on the unit rest directions, chain by chain from the root's rotation
    quats = np.zeros((n, 22, 4))
    quats[..., 0] = 1.0
    quats[:, 0] = r_rot
    for chain in CHAINS:
        rotation = r_rot
        for parent, child in itertools.pairwise(chain):
            u = np.broadcast_to(RAW_OFFSETS[child], (n, 3))
            v = _unit(positions[:, child] - positions[:, parent])
            local = _qmul(_qinv(rotation), _qbetween(u, v))
            quats[:, child] = local
            rotation = _qmul(rotation, local)

    root_velocity = _qrot(r_rot[1:], positions[1:, 0] - positions[:-1, 0])
    turn = _qmul(r_rot[1:], _qinv(r_rot[:-1]))
    angular = np.arcsin(np.clip(turn[:, 2:3], -1.0, 1.0))
    local = positions - positions[:, :1] * np.array([1.0, 0.0, 1.0])
    local = _qrot(r_rot_all, local)
    velocity = _qrot(r_rot_all[:-1], positions[1:] - positions[:-1])
    feet = []
    for joint in (*FOOT_LEFT, *FOOT_RIGHT):
        step = np.sum((positions[1:, joint] - positions[:-1, joint]) ** 2, axis=-1)
        feet.append((step < CONTACT_THRESHOLD).astype(np.float64))
    features = np.concatenate(
        [angular, root_velocity[:, [0, 2]], positions[:-1, 0, 1:2], local[:-1, 1:].reshape(n - 1, 63),
         _cont6d(quats[:-1, 1:]).reshape(n - 1, 126), velocity.reshape(n - 1, 66), np.stack(feet, axis=1)],
        axis=1,
    )  # fmt: skip
    return features, positions


def hml263_to_positions(features: np.ndarray) -> np.ndarray:
    """``[T-1, 263]`` features -> ``[T-1, 22, 3]`` positions, from the root velocities, height and
    local positions (the rotation and velocity parts are not needed)."""
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != FEATURE_DIM:
        raise MotionInputError(f"expected HumanML3D features [T, {FEATURE_DIM}], got {features.shape}")
    n = features.shape[0]
    angle = np.concatenate([[0.0], np.cumsum(features[:-1, 0])])
    r_rot = np.zeros((n, 4))
    r_rot[:, 0], r_rot[:, 2] = np.cos(angle), np.sin(angle)
    root = np.zeros((n, 3))
    root[1:, [0, 2]] = features[:-1, 1:3]
    root = np.cumsum(_qrot(_qinv(r_rot), root), axis=0)
    root[:, 1] = features[:, 3]
    local = features[:, 4:67].reshape(n, 21, 3)
    joints = _qrot(np.broadcast_to(_qinv(r_rot)[:, None], (n, 21, 4)), local)
    joints[..., [0, 2]] += root[:, None, [0, 2]]
    return np.concatenate([root[:, None], joints], axis=1)


def resample_positions(joints: np.ndarray, fps: float, source: str = "joints") -> np.ndarray:
    """``[T, 22, 3]`` positions at ``fps`` -> at 20 fps (linear in time; unchanged at 20 fps)."""
    joints = _check(joints, source)
    if not (np.isfinite(fps) and fps > 0):
        raise MotionInputError(f"{source}: frame rate {fps} must be a positive number")
    if fps == FPS:
        return joints
    t_in = np.arange(joints.shape[0]) / fps
    t_out = np.arange(int(np.floor(t_in[-1] * FPS + 1e-9)) + 1) / FPS
    flat = joints.reshape(joints.shape[0], -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, i]) for i in range(flat.shape[1])], axis=1)
    return out.reshape(-1, 22, 3)


def soma77_motion_to_smpl22(motion) -> np.ndarray:
    """A SOMA77 :class:`~semoco_motion.motion.Motion` -> SMPL-22 positions ``[T, 22, 3]`` at 20 fps."""
    from semoco_motion.kinematics import joint_positions
    from semoco_motion.resample import resample
    from semoco_motion.skeleton import SMPL22_IN_SOMA77

    if motion.skeleton.name != "soma77":
        raise MotionInputError(
            f"{motion.source or 'motion'}: skeleton {motion.skeleton.name!r}, expected soma77"
        )
    at20 = resample(motion, FPS)
    joints = joint_positions(at20.skeleton, at20.root_translation, at20.local_rotations)
    return joints[:, list(SMPL22_IN_SOMA77)].double().numpy()


__all__ = [
    "FEATURE_DIM",
    "canonicalize",
    "hml263_to_positions",
    "positions_to_hml263",
    "reference_offsets",
    "resample_positions",
    "soma77_motion_to_smpl22",
]
