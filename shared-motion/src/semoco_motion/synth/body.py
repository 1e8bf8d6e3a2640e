"""Body geometry, two-bone IK and the pose solver of the synthesizer.

A clip is planned as per-frame *channels* (:class:`Channels`): a root path
and heading, pelvis height and tilt, spine and neck angles, hand targets in
the chest frame, and world-space toe-base positions with foot yaw and pitch.
:func:`solve` turns them into SOMA77 global rotations and joint positions:

* pelvis: heading, twist, pitch and roll about the root;
* legs: analytic two-bone IK from the hip to the ankle, which follows from
  the planned toe-base position and the foot orientation, so a planted toe
  base (and a flat planted ankle) is exactly where the plan put it; the
  pelvis is lowered just enough (smoothly) wherever a leg would have to
  stretch beyond its length;
* arms: two-bone IK from the shoulder to the wrist with an elbow pole;
* everything else from local angles.

Sides are indexed 0 = left, 1 = right. Arm targets and poles are given in
"outward" chest coordinates: x points away from the body's midline on that
side (the right side is mirrored), y up, z forward, relative to the chest
joint, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from semoco_motion.skeleton import soma77
from semoco_motion.synth.curves import (
    apply,
    euler_xzy,
    frame_from_columns,
    normalize,
    rot_x,
    rot_y,
    rot_z,
    smoothstep,
    upper_smooth,
)

SKELETON = soma77()
OFFSETS = SKELETON.offsets.copy()
PARENTS = np.array(SKELETON.parents)
NUM_JOINTS = SKELETON.num_joints

# joint indices (reference.md)
HIPS, SPINE1, SPINE2, CHEST, NECK1, NECK2, HEAD = 0, 1, 2, 3, 4, 5, 6
CLAVICLE = (11, 39)
UPPER_ARM = (12, 40)
FOREARM = (13, 41)
HAND = (14, 42)
THIGH = (67, 72)
SHIN = (68, 73)
FOOT = (69, 74)
TOE = (70, 75)
TOE_END = (71, 76)
FINGERS = (tuple(range(15, 39)), tuple(range(43, 67)))
FINGER_BASES = ((15, 19, 24, 29, 34), (43, 47, 52, 57, 62))
SIDE_SIGN = (1.0, -1.0)  # +x is the character's left

L_THIGH = float(np.linalg.norm(OFFSETS[SHIN[0]]))
L_SHIN = float(np.linalg.norm(OFFSETS[FOOT[0]]))
LEG_LENGTH = L_THIGH + L_SHIN
#: the planner keeps hip-to-ankle below this (a knee never locks fully, IK never clamps)
LEG_REACH = LEG_LENGTH - 0.0025
L_UPPER_ARM = float(np.linalg.norm(OFFSETS[FOREARM[0]]))
L_FOREARM = float(np.linalg.norm(OFFSETS[HAND[0]]))
ARM_REACH = (L_UPPER_ARM + L_FOREARM) * 0.995
#: ankle -> toe base in the foot frame (same on both sides)
ANKLE_TO_TOE = OFFSETS[TOE[0]].copy()
ANKLE_HEIGHT = float(-ANKLE_TO_TOE[1])
FOOT_FORWARD = float(ANKLE_TO_TOE[2])
TOE_LENGTH = float(np.linalg.norm(OFFSETS[TOE_END[0]]))
HIP_OFFSET = (OFFSETS[THIGH[0]].copy(), OFFSETS[THIGH[1]].copy())
#: heel point relative to the ankle in the foot frame (no joint; only for keeping the heel above the floor)
HEEL = np.array([0.0, -ANKLE_HEIGHT, -0.03])


def _rest_positions() -> np.ndarray:
    return SKELETON.rest_positions()


_REST = _rest_positions()
#: shoulder (upper-arm joint) in outward chest coordinates, relative to the chest joint
SHOULDER_IN_CHEST = np.array(
    [abs(_REST[UPPER_ARM[0], 0] - _REST[CHEST, 0]), *(_REST[UPPER_ARM[0], 1:] - _REST[CHEST, 1:])]
)
#: root height of a relaxed stance: legs 2.5 mm short of full extension, feet flat under the hips
STAND_HEIGHT = float(ANKLE_HEIGHT + LEG_REACH - 0.001 - HIP_OFFSET[0][1])


@dataclass
class Channels:
    """The per-frame plan of a clip (``N`` frames at 50 fps; metres, radians).

    Attributes:
        root_xz: ``[N, 2]`` world (x, z) of the root path.
        heading: ``[N]`` body facing yaw (0 = +Z, positive = turned left).
        height: ``[N]`` planned root height (lowered by :func:`solve` where a leg cannot reach).
        shift: ``[N, 3]`` root offset in the heading frame (left, up, forward).
        pelvis: ``[N, 3]`` pelvis (pitch forward, roll left-up, twist left) relative to the heading.
        spine: ``[N, 3]`` total spine (pitch, roll, twist), spread over Spine1, Spine2, Chest.
        neck: ``[N, 3]`` total neck and head (pitch, roll, twist), spread over Neck1, Neck2, Head.
        hand: ``[N, 2, 3]`` wrist targets, outward chest coordinates.
        elbow: ``[N, 2, 3]`` elbow pole directions, outward chest coordinates.
        wrist: ``[N, 2, 3]`` hand (pitch, roll, twist) relative to the forearm, mirrored for the right.
        curl: ``[N, 2]`` finger curl per joint, radians.
        toe: ``[N, 2, 3]`` world toe-base positions.
        foot_yaw: ``[N, 2]`` foot yaw (world).
        foot_pitch: ``[N, 2]`` foot pitch (positive: heel up / toes down).
        knee_out: ``[N, 2]`` outward rotation of the knee pole, radians.
        knee_up: ``[N, 2]`` upward tilt of the knee pole (kicks), radians.
        reach: ``[N]`` longest hip-to-ankle distance the pelvis height allows, metres (at most
            :data:`LEG_REACH`; gaits keep a little more knee bend so that landings do not snap the knee).
        planted: ``[N, 2]`` planned foot contact (informative; the solver does not read it).
    """

    root_xz: np.ndarray
    heading: np.ndarray
    height: np.ndarray
    shift: np.ndarray
    pelvis: np.ndarray
    spine: np.ndarray
    neck: np.ndarray
    hand: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    curl: np.ndarray
    toe: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    knee_out: np.ndarray
    knee_up: np.ndarray
    reach: np.ndarray
    planted: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.heading.shape[0])

    @staticmethod
    def concatenate(parts: list[Channels]) -> Channels:
        return Channels(
            **{f.name: np.concatenate([getattr(p, f.name) for p in parts], axis=0) for f in fields(Channels)}
        )


@dataclass
class Pose:
    """Solved clip, metres: ``root [N, 3]``, parent-local rotations ``[N, J, 3, 3]`` (joint 0: world)
    and the joint positions ``[N, J, 3]`` that forward kinematics of those gives."""

    root: np.ndarray
    local: np.ndarray
    positions: np.ndarray


# --- IK -------------------------------------------------------------------------------


def two_bone_ik(
    base: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Analytic two-bone IK.

    Args:
        base, target: ``[..., 3]`` chain start (hip / shoulder) and end target (ankle / wrist).
        l1, l2: bone lengths.
        pole: ``[..., 3]`` direction towards which the middle joint (knee / elbow) is pushed.

    Returns:
        ``(middle [..., 3], end [..., 3], bend [..., 3])``: the middle joint, the reached end (the target
        unless it is out of reach) and the unit direction, perpendicular to base -> end, in which the
        middle joint sits off that line.
    """
    d_vec = target - base
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d_c = np.clip(d, abs(l1 - l2) + 1e-6, (l1 + l2) * (1.0 - 1e-7))
    a = (l1 * l1 - l2 * l2 + d_c * d_c) / (2.0 * d_c)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    n = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    n_len = np.linalg.norm(n, axis=-1, keepdims=True)
    # a pole along the chain: fall back to any perpendicular (never hit by the planner, kept for safety)
    alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
    n = np.where(n_len > 1e-6, n / np.maximum(n_len, 1e-12), normalize(alt))
    middle = base + a * u + h * n
    end = base + d_c * u
    return middle, end, n


def leg_frames(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, bend: np.ndarray):
    """Global thigh and shin rotations ``[N, 3, 3]`` from IK joint positions.

    The rest bones point down (-y), the knee hinge is the local x axis and the
    shin folds back, so a bent knee is a positive rotation about x.
    """
    y = normalize(hip - knee)
    z = normalize(bend - np.sum(bend * y, axis=-1, keepdims=True) * y)
    x = np.cross(y, z)
    thigh = frame_from_columns(x, y, z)
    ys = normalize(knee - ankle)
    zs = np.cross(x, ys)
    shin = frame_from_columns(x, ys, zs)
    return thigh, shin


def arm_frames(side: int, shoulder: np.ndarray, elbow: np.ndarray, wrist: np.ndarray, bend: np.ndarray):
    """Global upper-arm and forearm rotations from IK joint positions.

    The rest arm points along +x (left) or -x (right) with the palm down; the
    elbow hinge is the local y axis and the forearm folds towards local +z
    (forward in the rest pose), so the elbow turns about -y on the left and +y
    on the right.
    """
    sgn = SIDE_SIGN[side]
    x = sgn * normalize(elbow - shoulder)
    z = -normalize(bend - np.sum(bend * x, axis=-1, keepdims=True) * x)
    y = np.cross(z, x)
    upper = frame_from_columns(x, y, z)
    xf = sgn * normalize(wrist - elbow)
    zf = np.cross(xf, y)
    fore = frame_from_columns(xf, y, zf)
    return upper, fore


def foot_rotation(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """World foot rotation ``R_y(yaw) R_x(pitch)``, ``[...] -> [..., 3, 3]``."""
    return rot_y(yaw) @ rot_x(pitch)


def ankle_from_toe(toe: np.ndarray, yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Ankle (foot joint) position ``[..., 3]`` for a toe-base position and foot orientation."""
    return toe - apply(foot_rotation(yaw, pitch), ANKLE_TO_TOE)


def flat_toe(ankle_ground_xz: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Toe-base world position ``[..., 3]`` of a flat foot whose ankle is above ``ankle_ground_xz``."""
    yaw = np.asarray(yaw, dtype=np.float64)
    out = np.zeros((*np.shape(ankle_ground_xz)[:-1], 3))
    out[..., 0] = ankle_ground_xz[..., 0] + FOOT_FORWARD * np.sin(yaw)
    out[..., 2] = ankle_ground_xz[..., 1] + FOOT_FORWARD * np.cos(yaw)
    return out


def ankle_ground(toe: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Inverse of :func:`flat_toe`: the (x, z) below the ankle of a flat foot, ``[..., 2]``."""
    return np.stack([toe[..., 0] - FOOT_FORWARD * np.sin(yaw), toe[..., 2] - FOOT_FORWARD * np.cos(yaw)], -1)


# --- solver ---------------------------------------------------------------------------


def pelvis_rotation(ch: Channels) -> np.ndarray:
    return rot_y(ch.heading + ch.pelvis[:, 2]) @ rot_x(ch.pelvis[:, 0]) @ rot_z(ch.pelvis[:, 1])


def root_positions(ch: Channels, height: np.ndarray | None = None) -> np.ndarray:
    """World root positions ``[N, 3]`` from the path, the heading-frame shift and a height."""
    s, c = np.sin(ch.heading), np.cos(ch.heading)
    sx, sy, sz = ch.shift[:, 0], ch.shift[:, 1], ch.shift[:, 2]
    root = np.empty((ch.num_frames, 3))
    # heading frame: left = (c, -s), forward = (s, c) in world (x, z)
    root[:, 0] = ch.root_xz[:, 0] + sx * c + sz * s
    root[:, 2] = ch.root_xz[:, 1] - sx * s + sz * c
    root[:, 1] = (ch.height if height is None else height) + sy
    return root


def reach_limited_height(ch: Channels, ankles: np.ndarray, r_pelvis: np.ndarray) -> np.ndarray:
    """The planned root height, lowered smoothly wherever a leg would exceed ``ch.reach``."""
    root = root_positions(ch, np.zeros(ch.num_frames))
    limit = np.full(ch.num_frames, np.inf)
    for side in (0, 1):
        hip_rel = apply(r_pelvis, HIP_OFFSET[side])
        hip = root + hip_rel
        dxz = np.hypot(hip[:, 0] - ankles[:, side, 0], hip[:, 2] - ankles[:, side, 2])
        # lowering the hips cannot help a foot that is out of reach horizontally (a planning slip,
        # only ever a swinging foot); leave it to the IK, which then stops that foot short
        reach = np.minimum(ch.reach, LEG_REACH)
        dy = np.sqrt(np.maximum(reach**2 - dxz**2, 0.0))
        foot_limit = np.where(dxz < reach, ankles[:, side, 1] + dy - hip_rel[:, 1], np.inf)
        limit = np.minimum(limit, foot_limit)
    planned = ch.height + ch.shift[:, 1]
    excess = np.maximum(planned - limit, 0.0)
    lowered = upper_smooth(excess, radius=6)
    # the smoothing bounds the excess from above; a final exact clamp absorbs round-off
    return np.minimum(ch.height - lowered, limit - ch.shift[:, 1])


def _clavicle(side: int, hand: np.ndarray) -> np.ndarray:
    """Clavicle local rotation from the wrist target: the shoulder girdle lifts and protracts with reach."""
    rel = hand - SHOULDER_IN_CHEST
    lift = 0.38 * smoothstep((rel[:, 1] + 0.05) / 0.6)
    forward = 0.22 * smoothstep(rel[:, 2] / 0.5) * smoothstep((0.25 - rel[:, 0]) / 0.35)
    sgn = SIDE_SIGN[side]
    return rot_z(sgn * lift) @ rot_y(-sgn * forward)


_HAS_CHILDREN = np.isin(np.arange(NUM_JOINTS), PARENTS)


def solve(ch: Channels) -> Pose:
    """Solve the channels into a SOMA77 pose sequence (see the module docstring)."""
    n = ch.num_frames
    J = NUM_JOINTS
    G = np.zeros((n, J, 3, 3))
    P = np.zeros((n, J, 3))
    local = np.broadcast_to(np.eye(3), (n, J, 3, 3)).copy()
    given = np.zeros(J, dtype=bool)  # G known
    is_global = np.zeros(J, dtype=bool)  # G set by IK / plan; its local rotation is derived at the end

    r_pelvis = pelvis_rotation(ch)
    foot_r = foot_rotation(ch.foot_yaw, ch.foot_pitch)  # [n, 2, 3, 3]
    ankles = ch.toe - apply(foot_r, ANKLE_TO_TOE)
    height = reach_limited_height(ch, ankles, r_pelvis)
    root = root_positions(ch, height)

    # spine, neck and head from spread angles (lower joints take less of the bend)
    for j, w in zip((SPINE1, SPINE2, CHEST), (0.3, 0.33, 0.37), strict=True):
        local[:, j] = euler_xzy(ch.spine * w)
    for j, w in zip((NECK1, NECK2, HEAD), (0.35, 0.3, 0.35), strict=True):
        local[:, j] = euler_xzy(ch.neck * w)
    for side in (0, 1):
        local[:, CLAVICLE[side]] = _clavicle(side, ch.hand[:, side])
        sgn = SIDE_SIGN[side]
        wr = ch.wrist[:, side] * np.array([1.0, sgn, sgn])
        local[:, HAND[side]] = euler_xzy(wr)
        curl = ch.curl[:, side]
        # fingers flex towards the palm (-y in the rest pose): about -z on the left, +z on the right;
        # knuckles and the thumb take half the bend of the finger joints
        full, half = rot_z(-sgn * curl), rot_z(-sgn * 0.5 * curl)
        for j in FINGERS[side]:
            is_thumb = j < FINGER_BASES[side][1]
            local[:, j] = half if is_thumb or j in FINGER_BASES[side] else full

    G[:, HIPS] = r_pelvis
    P[:, HIPS] = root
    given[HIPS] = True
    is_global[HIPS] = True

    def fk_until(last: int) -> None:
        for j in range(1, last + 1):
            if given[j]:
                continue
            p = PARENTS[j]
            G[:, j] = G[:, p] @ local[:, j]
            P[:, j] = P[:, p] + apply(G[:, p], OFFSETS[j])
            given[j] = True

    fk_until(CLAVICLE[0] - 1)  # spine, neck, head and face
    for side in (0, 1):
        c = CLAVICLE[side]
        G[:, c] = G[:, CHEST] @ local[:, c]
        P[:, c] = P[:, CHEST] + apply(G[:, CHEST], OFFSETS[c])
        given[c] = True
        ua = UPPER_ARM[side]
        P[:, ua] = P[:, c] + apply(G[:, c], OFFSETS[ua])
        sgn = SIDE_SIGN[side]
        mirror = np.array([sgn, 1.0, 1.0])
        target = P[:, CHEST] + apply(G[:, CHEST], ch.hand[:, side] * mirror)
        pole = apply(G[:, CHEST], ch.elbow[:, side] * mirror)
        shoulder = P[:, ua]
        # keep the wrist within reach so that the elbow never locks straight
        reach = target - shoulder
        dist = np.linalg.norm(reach, axis=-1, keepdims=True)
        target = shoulder + reach * np.minimum(1.0, ARM_REACH / np.maximum(dist, 1e-9))
        elbow, wrist, bend = two_bone_ik(shoulder, target, L_UPPER_ARM, L_FOREARM, pole)
        upper, fore = arm_frames(side, shoulder, elbow, wrist, bend)
        G[:, ua] = upper
        G[:, FOREARM[side]] = fore
        P[:, FOREARM[side]] = elbow
        given[[ua, FOREARM[side]]] = True
        is_global[[ua, FOREARM[side]]] = True

    for side in (0, 1):
        hip = root + apply(r_pelvis, HIP_OFFSET[side])
        fwd = apply(
            rot_y(ch.foot_yaw[:, side] + SIDE_SIGN[side] * ch.knee_out[:, side]), np.array([0, 0, 1.0])
        )
        pel_fwd = apply(r_pelvis, np.array([0.0, 0.0, 1.0]))
        pole = normalize(fwd + 0.5 * pel_fwd)
        up = ch.knee_up[:, side][:, None]
        pole = normalize(np.cos(up) * pole + np.sin(up) * np.array([0.0, 1.0, 0.0]))
        knee, ankle, bend = two_bone_ik(hip, ankles[:, side], L_THIGH, L_SHIN, pole)
        thigh, shin = leg_frames(hip, knee, ankle, bend)
        th, sh, ft, to = THIGH[side], SHIN[side], FOOT[side], TOE[side]
        G[:, th], G[:, sh], G[:, ft] = thigh, shin, foot_r[:, side]
        # the toe segment stays level unless the toe base is high enough for it to hang
        toe_y = ch.toe[:, side, 1]
        pitch = ch.foot_pitch[:, side]
        hang = np.arcsin(np.clip(toe_y / TOE_LENGTH, 0.0, 1.0))
        # smooth minimum (never above either), so the toe does not flap when the foot lifts
        toe_pitch = 0.5 * (pitch + hang - np.sqrt((pitch - hang) ** 2 + 0.04**2))
        G[:, to] = foot_rotation(ch.foot_yaw[:, side], toe_pitch)
        given[[th, sh, ft, to]] = True
        is_global[[th, sh, ft, to]] = True

    # remaining rotations (hands, fingers), every position, and the local rotations of the IK joints
    local[:, HIPS] = r_pelvis
    for j in range(1, J):
        p = PARENTS[j]
        if is_global[j]:
            local[:, j] = np.swapaxes(G[:, p], -1, -2) @ G[:, j]
        elif not given[j] and _HAS_CHILDREN[j]:
            G[:, j] = G[:, p] @ local[:, j]
        P[:, j] = P[:, p] + G[:, p] @ OFFSETS[j]
    return Pose(root=root, local=local, positions=P)
