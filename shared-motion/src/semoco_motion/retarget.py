"""Retargeting an imported skeleton to SOMA77 through a joint-name map.

A joint map pairs SOMA77 joints with source joints (``{"LeftShin": "LeftLeg"}``).
Built in: ``cmu`` (CMU BVH conversion, 31 joints), ``lafan1`` (Ubisoft LAFAN1,
22 joints), ``mixamo`` (with or without the ``mixamorig:`` prefix, fingers
included) and ``boxing`` (assimp's ``Boxing_Toes.bvh``); any other map loads
from a JSON file ``{"SOMA77 name": "source name", ...}``.

The method is position based: the bones of SOMA77 are laid along the
source's posed bones, so the source rest pose matters only for calibrating
twist (LAFAN1's rest pose is not a T-pose at all):

1. Forward kinematics gives the source joint positions and global rotations.
2. ``scale`` (metres per source unit) is the SOMA77 leg length (thigh plus
   shin) over the source's, from the rest offsets; without mapped legs, the
   same ratio over every mapped bone. Leg length sets stride length, so the
   SOMA77 feet keep the source's steps; a vertical rest height would need an
   upright rest pose.
3. A *bone* is a mapped SOMA77 joint and its nearest mapped descendant; the
   unmapped joints between them stay at rest. Its SOMA77 rest vector must
   point along the source vector between the two matched source joints.
   Bones whose source joints coincide (CMU puts ``Neck`` and both
   ``Shoulder`` joints on ``Spine1``) have no direction and are left out.
4. SOMA77 joints are solved in topological order, as global rotations:

   * one bone (limbs, spine segments): the source joint's global rotation,
     carried into the SOMA77 frame by a constant per-joint calibration, then
     turned by the smallest rotation that lays the bone exactly on the source
     bone. The twist about the bone thus comes from the source (a head turn,
     a forearm roll), which positions cannot give. Where the source rotation
     does not follow the bone (more than 30 degrees off on average) the twist
     is that of the parent, or of the hip / shoulder line on spine and neck;
   * two or more bones (pelvis, chest, a hand with fingers): the
     least-squares rotation of Wahba's problem over the bone directions, with
     the hip / shoulder line added on the pelvis and spine when the source
     bones are parallel (Boxing's neck and collars). If the rest poses agree
     (below), pelvis, spine, neck and head take the source frame instead: the
     torso frames of two upright rest poses agree, and their bones differ by
     anatomy (CMU's hip joints sit 20 degrees forward of SOMA77's), not pose;
   * no bone (a LAFAN1 hand or head): the calibrated source rotation;
   * unmapped joints (fingers, face) keep the rest local rotation (identity).

   Calibration, per joint: for thighs, shins, upper arms and forearms, the
   knee / elbow bend plane, whose normal is the hinge axis in SOMA77's rest
   frame (+x for knees, -y / +y for the left / right elbow), weighted by how
   far the limb bends; this makes SOMA77 knees and elbows flex about their own
   axes whatever the source's convention (CMU's elbow axis is 30 degrees off).
   Otherwise, when the rest poses agree (mean angle between matched rest
   bones under 30 degrees: the T-poses of CMU, Mixamo, ``Boxing_Toes``), the
   rotation between the rest bones; otherwise the mean over the clip of the
   rotation from the source joint to the position-based solution. A joint
   without bones takes its nearest mapped ancestor's calibration.
5. The root translation is the matched source root position times ``scale``.

The source world must be y-up like SOMA77 (BVH files usually are).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.errors import MotionInputError
from semoco_motion.kinematics import forward_kinematics, global_to_local
from semoco_motion.motion import Motion
from semoco_motion.rotations import axis_angle_to_matrix, skew
from semoco_motion.skeleton import Skeleton, soma77

if TYPE_CHECKING:
    from semoco_motion.io.bvh import BVHData

# --- joint maps -------------------------------------------------------------------------


@dataclass(frozen=True)
class JointMap:
    """SOMA77 joint name -> source joint name.

    ``optional`` lists SOMA77 joints whose source joint may be absent from a
    particular rig (Mixamo fingers and end joints); any other missing source joint
    is an error.
    """

    name: str
    joints: dict[str, str]
    optional: frozenset[str] = field(default_factory=frozenset)


def _sided(template: dict[str, str]) -> dict[str, str]:
    """Expand ``{S}`` (Left/Right) and ``{s}`` (L/R) into both sides."""
    out: dict[str, str] = {}
    for target, source in template.items():
        if "{S}" not in target:
            out[target] = source
            continue
        for side in ("Left", "Right"):
            out[target.format(S=side)] = source.format(S=side, s=side[0])
    return out


_CMU = _sided({
    "Hips": "Hips", "Spine1": "LowerBack", "Spine2": "Spine", "Chest": "Spine1",
    "Neck1": "Neck", "Neck2": "Neck1", "Head": "Head", "HeadEnd": "Head_End",
    "{S}Shoulder": "{S}Shoulder", "{S}Arm": "{S}Arm", "{S}ForeArm": "{S}ForeArm", "{S}Hand": "{S}Hand",
    "{S}HandMiddle1": "{S}FingerBase", "{S}HandMiddleEnd": "{s}Fingers_End",
    "{S}HandThumb1": "{s}Thumb", "{S}HandThumbEnd": "{s}Thumb_End",
    "{S}Leg": "{S}UpLeg", "{S}Shin": "{S}Leg", "{S}Foot": "{S}Foot",
    "{S}ToeBase": "{S}ToeBase", "{S}ToeEnd": "{S}ToeBase_End",
})  # fmt: skip

_LAFAN1 = _sided({
    "Hips": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Chest": "Spine2", "Neck1": "Neck", "Head": "Head",
    "{S}Shoulder": "{S}Shoulder", "{S}Arm": "{S}Arm", "{S}ForeArm": "{S}ForeArm", "{S}Hand": "{S}Hand",
    "{S}Leg": "{S}UpLeg", "{S}Shin": "{S}Leg", "{S}Foot": "{S}Foot", "{S}ToeBase": "{S}Toe",
})  # fmt: skip

_MIXAMO_FINGERS = _sided(
    {
        **{f"{{S}}HandThumb{k}": f"{{S}}HandThumb{k}" for k in (1, 2, 3)},
        "{S}HandThumbEnd": "{S}HandThumb4",
        **{
            f"{{S}}Hand{f}{k}": f"{{S}}Hand{f}{k}"
            for f in ("Index", "Middle", "Ring", "Pinky")
            for k in (1, 2, 3)
        },
        **{f"{{S}}Hand{f}End": f"{{S}}Hand{f}4" for f in ("Index", "Middle", "Ring", "Pinky")},
    }
)
_MIXAMO_ENDS = _sided({"HeadEnd": "HeadTop_End", "{S}ToeEnd": "{S}Toe_End"})
_MIXAMO = {
    **_sided({
        "Hips": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Chest": "Spine2", "Neck1": "Neck", "Head": "Head",
        "{S}Shoulder": "{S}Shoulder", "{S}Arm": "{S}Arm", "{S}ForeArm": "{S}ForeArm", "{S}Hand": "{S}Hand",
        "{S}Leg": "{S}UpLeg", "{S}Shin": "{S}Leg", "{S}Foot": "{S}Foot", "{S}ToeBase": "{S}ToeBase",
    }),
    **_MIXAMO_ENDS,
    **_MIXAMO_FINGERS,
}  # fmt: skip

_BOXING = _sided({
    "Hips": "Hips", "Spine1": "Ab", "Chest": "Chest", "Neck1": "Neck", "Head": "Head", "HeadEnd": "Head_End",
    "{S}Shoulder": "{S}Collar", "{S}Arm": "{S}Shoulder", "{S}ForeArm": "{S}Elbow", "{S}Hand": "{S}Wrist",
    "{S}HandMiddleEnd": "{S}Wrist_End",
    "{S}Leg": "{S}Hip", "{S}Shin": "{S}Knee", "{S}Foot": "{S}Ankle", "{S}ToeBase": "{S}Toes",
    "{S}ToeEnd": "{S}Toes_End",
})  # fmt: skip

BUILTIN_JOINT_MAPS: dict[str, JointMap] = {
    "cmu": JointMap("cmu", _CMU),
    "lafan1": JointMap("lafan1", _LAFAN1),
    "mixamo": JointMap("mixamo", _MIXAMO, frozenset(_MIXAMO_FINGERS) | frozenset(_MIXAMO_ENDS)),
    "boxing": JointMap("boxing", _BOXING),
}


def _validated(joint_map: JointMap) -> JointMap:
    names = set(soma77().joint_names)
    for target, source in joint_map.joints.items():
        if target not in names:
            raise MotionInputError(f"joint map {joint_map.name!r}: {target!r} is not a SOMA77 joint")
        if not isinstance(source, str) or not source:
            raise MotionInputError(
                f"joint map {joint_map.name!r}: SOMA77 joint {target!r} maps to {source!r}, "
                "expected a source joint name"
            )
    if "Hips" not in joint_map.joints:
        raise MotionInputError(f"joint map {joint_map.name!r} does not map the SOMA77 root 'Hips'")
    return joint_map


def load_joint_map(path: str | Path) -> JointMap:
    """A map from a JSON file ``{"SOMA77 name": "source name", ...}``, named after the file."""
    path = Path(path)
    data = read_json(path, missing=f"{path}: joint map file not found")
    if not isinstance(data, dict):
        raise MotionInputError(f'{path}: a joint map must be a JSON object {{"SOMA77 name": "source name"}}')
    return _validated(JointMap(str(path), dict(data)))


def save_joint_map(joint_map: JointMap | Mapping[str, str], path: str | Path) -> None:
    """Write a map as JSON in SOMA77 joint order (``optional`` is not stored)."""
    joints = joint_map.joints if isinstance(joint_map, JointMap) else dict(joint_map)
    order = {n: i for i, n in enumerate(soma77().joint_names)}
    ordered = dict(sorted(joints.items(), key=lambda kv: order.get(kv[0], len(order))))
    atomic_write_text(path, json.dumps(ordered, indent=1) + "\n")


def get_joint_map(name_or_path: str | Path | JointMap | Mapping[str, str]) -> JointMap:
    """A built-in map by name (``cmu``, ``lafan1``, ``mixamo``, ``boxing``), a JSON file, or a dict."""
    if isinstance(name_or_path, JointMap):
        return _validated(name_or_path)
    if isinstance(name_or_path, Mapping):
        return _validated(JointMap("<dict>", dict(name_or_path)))
    key = str(name_or_path)
    if key in BUILTIN_JOINT_MAPS:
        return BUILTIN_JOINT_MAPS[key]
    if key.endswith(".json") or Path(key).is_file():
        return load_joint_map(key)
    raise MotionInputError(
        f"unknown joint map {key!r}: use one of {sorted(BUILTIN_JOINT_MAPS)} or a JSON file"
    )


def _strip_namespace(name: str) -> str:
    return re.split(r"[:|]", name)[-1]


def _resolve(joint_map: JointMap, skeleton: Skeleton) -> tuple[dict[int, int], list[str]]:
    """SOMA77 index -> source index, and the optional SOMA77 joints the source lacks.

    Names match exactly, or else up to a namespace prefix (``mixamorig:Hips``,
    ``Armature|Hips``), so one map serves rigs exported with and without one.
    """
    target = soma77()
    by_base: dict[str, list[int]] = {}
    for i, n in enumerate(skeleton.joint_names):
        by_base.setdefault(_strip_namespace(n), []).append(i)
    mapping: dict[int, int] = {}
    missing: list[str] = []
    for t_name, s_name in joint_map.joints.items():
        if s_name in skeleton.joint_names:
            mapping[target.index(t_name)] = skeleton.joint_names.index(s_name)
            continue
        hits = by_base.get(_strip_namespace(s_name), [])
        if len(hits) == 1:
            mapping[target.index(t_name)] = hits[0]
        elif len(hits) > 1:
            raise MotionInputError(
                f"joint map {joint_map.name!r}: {s_name!r} (for SOMA77 {t_name!r}) matches several joints of "
                f"skeleton {skeleton.name!r}: {[skeleton.joint_names[h] for h in hits]}"
            )
        elif t_name in joint_map.optional:
            missing.append(t_name)
        else:
            raise MotionInputError(
                f"joint map {joint_map.name!r}: source joint {s_name!r} (for SOMA77 {t_name!r}) is not in "
                f"skeleton {skeleton.name!r}"
            )
    return mapping, missing


# --- rotation helpers (batched over frames, float64) -------------------------------------


def _unit(x: Tensor) -> Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _rotation_between(a: Tensor, b: Tensor) -> Tensor:
    """Smallest rotation taking unit ``a`` to unit ``b``, ``[..., 3] -> [..., 3, 3]``."""
    a, b = torch.broadcast_tensors(a, b)
    c = torch.cross(a, b, dim=-1)
    d = (a * b).sum(-1)
    k = skew(c)
    eye = torch.eye(3, dtype=a.dtype).expand(k.shape)
    rot = eye + k + (k @ k) / (1 + d).clamp_min(1e-12)[..., None, None]
    opposite = d < -1 + 1e-9
    if opposite.any():
        # any half turn about an axis perpendicular to a will do
        helper = torch.zeros_like(a)
        helper.scatter_(-1, a.abs().argmin(-1, keepdim=True), 1.0)
        axis = _unit(torch.cross(a, helper, dim=-1))
        half_turn = 2 * axis[..., :, None] * axis[..., None, :] - eye
        rot = torch.where(opposite[..., None, None], half_turn, rot)
    return rot


def _align(rot: Tensor, v: Tensor, u: Tensor) -> Tensor:
    """``rot`` turned by the smallest rotation that makes ``rot @ v`` equal ``u`` (unit vectors)."""
    return _rotation_between(_unit((rot @ v[:, None])[..., 0]), u) @ rot


def _twisted(rot: Tensor, v: Tensor, u: Tensor, s_rest: Tensor, s_posed: Tensor) -> Tensor:
    """``rot`` aligned so that ``v -> u`` exactly and ``s_rest`` turns towards ``s_posed`` about ``u``.

    The two-vector (TRIAD) frame: the bone fixes the direction, the side vector only
    the twist about it. Where ``s_posed`` is parallel to ``u`` it says nothing, and
    the twist of ``rot`` stays.
    """
    aligned = _align(rot, v, u)
    s_from = (aligned @ s_rest[:, None])[..., 0]
    # both side vectors projected onto the plane across the bone
    a = s_from - (s_from * u).sum(-1, keepdim=True) * u
    b = s_posed - (s_posed * u).sum(-1, keepdim=True) * u
    usable = (a.norm(dim=-1) > 1e-6) & (b.norm(dim=-1) > 1e-6)
    a, b = _unit(a), _unit(b)
    twist = torch.atan2((torch.cross(a, b, dim=-1) * u).sum(-1), (a * b).sum(-1))
    twist = torch.where(usable, twist, torch.zeros_like(twist))
    return axis_angle_to_matrix(u * twist[..., None]) @ aligned


def _project_so3(m: Tensor) -> Tensor:
    """The rotation nearest to ``m`` in the Frobenius norm, ``[..., 3, 3]``."""
    u, _, vh = torch.linalg.svd(m)
    d = torch.linalg.det(u @ vh)
    fix = torch.ones_like(u[..., 0])
    fix[..., 2] = d
    return (u * fix[..., None, :]) @ vh


def _wahba(pairs: list[tuple[Tensor, Tensor, float]], prior: Tensor, prior_weight: float = 1e-6) -> Tensor:
    """Rotation ``R`` maximising ``sum w u.(R v)`` for ``(v [3], u [..., 3], w)`` pairs.

    A faint pull towards ``prior [..., 3, 3]`` decides the rotation only where the
    pairs leave it free (all directions parallel); elsewhere it moves the answer by
    about ``prior_weight`` radians.
    """
    b = prior_weight * prior
    for v, u, w in pairs:
        b = b + w * u[..., :, None] * v[None, :]
    return _project_so3(b)


def _parallel(directions: list[Tensor]) -> bool:
    """Whether unit vectors ``[3]`` lie (nearly) along one line, which leaves a fit a free twist."""
    if len(directions) < 2:
        return True
    spread = torch.linalg.svdvals(torch.stack(directions))
    return bool(spread[1] < _PARALLEL_SIN * spread[0])


def _angle_deg(a: Tensor, b: Tensor) -> Tensor:
    """Angle between unit vectors in degrees (atan2 form: accurate near 0 and 180)."""
    return torch.rad2deg(torch.atan2(torch.cross(a, b, dim=-1).norm(dim=-1), (a * b).sum(-1)))


# --- retargeting ------------------------------------------------------------------------


@dataclass(frozen=True)
class RetargetReport:
    """How well the retargeted SOMA77 bones follow the source bones.

    Attributes:
        joint_map: name of the map used.
        source_skeleton: name of the source skeleton.
        scale: metres per source unit.
        source_height: the source's standing height implied by ``scale``, source units.
        rest_poses_agree: whether the calibration used the rest poses (see module docstring).
        mapped_joints: SOMA77 joints with a source joint.
        unmapped_joints: SOMA77 joints without one (they keep their rest local rotation).
        missing_optional: optional map entries the source skeleton lacks.
        bone_errors_deg: ``(SOMA77 joint, SOMA77 descendant) -> mean angle over frames``
            between the SOMA77 bone and its source bone, degrees.
        mean_bone_direction_error_deg: mean of that angle over frames and bones.
        max_bone_direction_error_deg: its maximum over frames and bones.
    """

    joint_map: str
    source_skeleton: str
    scale: float
    source_height: float
    rest_poses_agree: bool
    mapped_joints: tuple[str, ...]
    unmapped_joints: tuple[str, ...]
    missing_optional: tuple[str, ...]
    bone_errors_deg: dict[tuple[str, str], float]
    mean_bone_direction_error_deg: float
    max_bone_direction_error_deg: float


# Joints whose twist the hip and shoulder lines set, with the share of the shoulder line.
_TORSO_SHOULDER_SHARE = {"Hips": 0.0, "Spine1": 1 / 3, "Spine2": 2 / 3, "Chest": 1.0}
_HEAD_CHAIN = ("Neck1", "Neck2", "Head")
_TORSO_CHAIN = (*_TORSO_SHOULDER_SHARE, *_HEAD_CHAIN)
_LEG_JOINTS = ("LeftLeg", "LeftShin", "RightLeg", "RightShin")
_REST_AGREEMENT_DEG = 30.0
_PARALLEL_SIN = 0.2  # bones within ~11 degrees of one line leave the twist about it to other cues
_TWIST_FALLBACK_DEG = 30.0
# Knees and elbows: the limb joint, the SOMA77 joint whose bone is the lower segment, and the
# hinge axis in the SOMA77 rest frame (cross product of the upper and the flexed lower bone).
_HINGES = {
    **{f"{side}{j}": (f"{side}Shin", (1.0, 0.0, 0.0)) for side in ("Left", "Right") for j in ("Leg", "Shin")},
    **{f"Left{j}": ("LeftForeArm", (0.0, -1.0, 0.0)) for j in ("Arm", "ForeArm")},
    **{f"Right{j}": ("RightForeArm", (0.0, 1.0, 0.0)) for j in ("Arm", "ForeArm")},
}
_MIN_HINGE_WEIGHT = 0.03  # sin^2 of 10 degrees: a limb never bent that far says nothing about twist


@dataclass
class _Bone:
    joint: int  # SOMA77
    child: int  # SOMA77, the nearest mapped descendant
    v: Tensor  # [3] unit SOMA77 rest direction
    r: Tensor  # [3] unit source rest direction
    u: Tensor  # [N, 3] unit source posed direction
    target_length: float  # metres
    source_length: float  # source units


def retarget_to_soma77(
    motion: Motion, joint_map: JointMap | str | Path | Mapping[str, str]
) -> tuple[Motion, RetargetReport]:
    """Retarget ``motion`` (any skeleton, y up) onto SOMA77.

    Args:
        motion: the source clip; ``root_translation [N, 3]`` and ``local_rotations
            [N, J, 3, 3]`` in the source's units (e.g. from ``read_bvh`` with scale 1).
        joint_map: a :class:`JointMap`, a built-in map name, a JSON path or a dict
            ``{SOMA77 name: source name}``.

    Returns:
        ``(motion on soma77() at the source fps, with root_translation [N, 3] metres and
        local_rotations [N, 77, 3, 3] in the source dtype, report)``.
    """
    jmap = get_joint_map(joint_map)
    src = motion.skeleton
    tgt = soma77()
    if motion.num_frames == 0:
        raise MotionInputError(f"{motion.source or 'motion'}: no frames to retarget")
    mapping, missing = _resolve(jmap, src)
    n, J = motion.num_frames, tgt.num_joints

    g_src, p_src = forward_kinematics(
        src, motion.root_translation.detach().double(), motion.local_rotations.detach().double()
    )
    rest_t = torch.from_numpy(tgt.rest_positions())
    rest_s = torch.from_numpy(src.rest_positions())
    extent = float((rest_s.max(0).values - rest_s.min(0).values).norm())
    children = [tgt.children(j) for j in range(J)]

    bones = _find_bones(tgt, mapping, rest_t, rest_s, p_src, extent)
    all_bones = [b for j in sorted(bones) for b in bones[j]]
    if not all_bones:
        raise MotionInputError(
            f"joint map {jmap.name!r}: no mapped bone of skeleton {src.name!r} has a length; "
            "map at least two joints that are apart"
        )

    legs = [b for b in all_bones if tgt.joint_names[b.joint] in _LEG_JOINTS]
    chosen = legs or all_bones
    scale = sum(b.target_length for b in chosen) / sum(b.source_length for b in chosen)
    rest_agree = float(torch.stack([_angle_deg(b.v, b.r) for b in all_bones]).mean()) < _REST_AGREEMENT_DEG

    hip_line = _side_line(tgt, mapping, rest_t, rest_s, p_src, extent, ("LeftLeg", "RightLeg"))
    shoulder_line = (
        _side_line(tgt, mapping, rest_t, rest_s, p_src, extent, ("LeftArm", "RightArm"))
        or _side_line(tgt, mapping, rest_t, rest_s, p_src, extent, ("LeftShoulder", "RightShoulder"))
        or _side_line(tgt, mapping, rest_t, rest_s, p_src, extent, ("LeftForeArm", "RightForeArm"))
    )

    def side_reference(name: str) -> tuple[Tensor, Tensor, Tensor] | None:
        """(SOMA77 rest, source rest, source posed) unit left-right vectors for torso and neck joints."""
        share = 1.0 if name in _HEAD_CHAIN else _TORSO_SHOULDER_SHARE.get(name)
        if share is None or hip_line is None or shoulder_line is None:
            return None if share is None else (hip_line or shoulder_line)
        h_rest, h_src, h_posed = hip_line
        s_rest, s_src, s_posed = shoulder_line
        return (
            _unit((1 - share) * h_rest + share * s_rest),
            _unit((1 - share) * h_src + share * s_src),
            _unit((1 - share) * h_posed + share * s_posed),
        )

    eye = torch.eye(3, dtype=torch.float64)
    glob: list[Tensor] = []
    calib: dict[int, Tensor] = {}
    for j in range(J):
        p = tgt.parents[j]
        parent_rot = glob[p] if p >= 0 else eye.expand(n, 3, 3)
        if j not in mapping:
            glob.append(parent_rot)
            continue
        k = mapping[j]
        name = tgt.joint_names[j]
        jb = bones[j]
        side = side_reference(name)
        # On the pelvis and spine the hip / shoulder line joins the bone fit only where the source
        # bones are parallel (Boxing's neck and collars leave the chest's twist free): the shoulder
        # line moves with the clavicles, so it must not pull on a chest that the bones fix.
        torso_pairs, torso_rest_pairs = [], []
        if side is not None and name in _TORSO_SHOULDER_SHARE and _parallel([b.r for b in jb]):
            torso_pairs, torso_rest_pairs = [(side[0], side[2], 1.0)], [(side[0], side[1], 1.0)]

        # the position-based solution, and the rotation from the SOMA77 to the source rest frame
        if len(jb) >= 2:
            position_rot = _wahba([(b.v, b.u, 1.0) for b in jb] + torso_pairs, parent_rot)
            if name in _TORSO_CHAIN:
                # upright rest poses facing +Z share the torso frames; there the rest bones differ
                # by anatomy (CMU's hip joints sit 20 degrees forward of SOMA77's), not by pose
                rest_rot = eye
            else:
                rest_rot = _wahba([(b.v, b.r, 1.0) for b in jb] + torso_rest_pairs, eye)
        elif jb:
            b = jb[0]
            if side is None:
                position_rot, rest_rot = _align(parent_rot, b.v, b.u), _align(eye, b.v, b.r)
            else:
                # the bone decides; the hip / shoulder line only fixes the twist about it
                position_rot = _twisted(parent_rot, b.v, b.u, side[0], side[2])
                rest_rot = _twisted(eye, b.v, b.r, side[0], side[1])
        else:
            position_rot, rest_rot = parent_rot, None

        hinge = _hinge_frame(tgt, name, bones, parent_rot)
        if rest_rot is None:
            # no bone to calibrate on: the frames relate as the nearest mapped ancestor's do
            a = p
            while a >= 0 and a not in calib:
                a = tgt.parents[a]
            calib[j] = calib[a] if a >= 0 else eye
        elif hinge is not None:
            # the elbow / knee axis is fixed in the limb, so the bend plane gives the twist
            # whatever the source rest pose (CMU's elbow axis is 30 degrees off SOMA77's -Y)
            frame, weight = hinge
            calib[j] = _project_so3(((g_src[:, k].transpose(-1, -2) @ frame) * weight[:, None, None]).sum(0))
        elif rest_agree:
            # the source rest frame is rest_rot applied to the SOMA77 one
            calib[j] = rest_rot
        else:
            calib[j] = _project_so3((g_src[:, k].transpose(-1, -2) @ position_rot).sum(0))
        source_rot = g_src[:, k] @ calib[j]

        if len(jb) >= 2:
            if rest_agree and name in _TORSO_CHAIN:
                glob.append(source_rot)
            else:
                glob.append(_wahba([(b.v, b.u, 1.0) for b in jb] + torso_pairs, source_rot))
        elif jb:
            b = jb[0]
            follows = float(_angle_deg(_unit((source_rot @ b.v[:, None])[..., 0]), b.u).mean())
            glob.append(_align(source_rot if follows <= _TWIST_FALLBACK_DEG else position_rot, b.v, b.u))
        elif not children[j] and name.endswith("End"):
            # an end point (head top, finger tip) has no rotation of its own to carry
            glob.append(parent_rot)
        else:
            glob.append(source_rot)

    g_tgt = torch.stack(glob, dim=1)
    local = global_to_local(tgt, g_tgt)
    root = p_src[:, mapping[0]] * scale
    dtype = motion.local_rotations.dtype
    out = Motion(tgt, motion.fps, root.to(dtype), local.to(dtype), list(motion.captions), motion.source)

    _, p_tgt = forward_kinematics(tgt, root, local)
    errors = {}
    per_frame = []
    for b in all_bones:
        e = _angle_deg(_unit(p_tgt[:, b.child] - p_tgt[:, b.joint]), b.u)
        per_frame.append(e)
        errors[(tgt.joint_names[b.joint], tgt.joint_names[b.child])] = float(e.mean())
    stacked = torch.stack(per_frame)
    report = RetargetReport(
        joint_map=jmap.name,
        source_skeleton=src.name,
        scale=scale,
        source_height=tgt.height() / scale,
        rest_poses_agree=rest_agree,
        mapped_joints=tuple(tgt.joint_names[j] for j in sorted(mapping)),
        unmapped_joints=tuple(n_ for j, n_ in enumerate(tgt.joint_names) if j not in mapping),
        missing_optional=tuple(missing),
        bone_errors_deg=errors,
        mean_bone_direction_error_deg=float(stacked.mean()),
        max_bone_direction_error_deg=float(stacked.max()),
    )
    return out, report


def _find_bones(
    tgt: Skeleton, mapping: dict[int, int], rest_t: Tensor, rest_s: Tensor, p_src: Tensor, extent: float
) -> dict[int, list[_Bone]]:
    """For each mapped SOMA77 joint, the bones to its nearest mapped descendants."""
    children = [tgt.children(j) for j in range(tgt.num_joints)]
    bones: dict[int, list[_Bone]] = {j: [] for j in mapping}
    for j, k in mapping.items():
        stack = list(children[j])
        while stack:
            d = stack.pop()
            if d not in mapping:
                stack.extend(children[d])
                continue
            vt = rest_t[d] - rest_t[j]
            vs = rest_s[mapping[d]] - rest_s[k]
            if float(vs.norm()) <= 1e-4 * extent or float(vt.norm()) <= 1e-9:
                continue  # the two source joints coincide: the bone has no direction
            u = _unit(p_src[:, mapping[d]] - p_src[:, k])
            bones[j].append(_Bone(j, d, _unit(vt), _unit(vs), u, float(vt.norm()), float(vs.norm())))
    return bones


def _hinge_frame(
    tgt: Skeleton, name: str, bones: dict[int, list[_Bone]], parent_rot: Tensor
) -> tuple[Tensor, Tensor] | None:
    """Limb frame from the bend plane of a knee or elbow, with per-frame weights.

    Returns ``(rotations [N, 3, 3], weights [N])`` or ``None``. The bend plane fixes
    the twist of the upper and the lower limb wherever the joint is flexed; the
    weight, sin^2 of the flexion, drops to zero where the limb is straight and
    the plane is undefined.
    """
    if name not in _HINGES:
        return None
    lower_name, axis = _HINGES[name]
    upper_name = tgt.joint_names[tgt.parents[tgt.index(lower_name)]]
    upper = bones.get(tgt.index(upper_name), [])
    lower = bones.get(tgt.index(lower_name), [])
    if len(upper) != 1 or len(lower) != 1:
        return None
    normal = torch.cross(upper[0].u, lower[0].u, dim=-1)
    weight = (normal * normal).sum(-1)
    if float(weight.max()) < _MIN_HINGE_WEIGHT:
        return None
    b = bones[tgt.index(name)][0]
    rest_axis = torch.tensor(axis, dtype=torch.float64)
    frame = _twisted(parent_rot, b.v, b.u, rest_axis, normal)
    return frame, weight


def _side_line(
    tgt: Skeleton,
    mapping: dict[int, int],
    rest_t: Tensor,
    rest_s: Tensor,
    p_src: Tensor,
    extent: float,
    names: tuple[str, str],
) -> tuple[Tensor, Tensor, Tensor] | None:
    """Unit right-to-left vectors (SOMA77 rest, source rest, source posed [N, 3]) between two joints."""
    left, right = tgt.index(names[0]), tgt.index(names[1])
    if left not in mapping or right not in mapping:
        return None
    rest_source = rest_s[mapping[left]] - rest_s[mapping[right]]
    if float(rest_source.norm()) <= 1e-4 * extent:
        return None
    posed = p_src[:, mapping[left]] - p_src[:, mapping[right]]
    return _unit(rest_t[left] - rest_t[right]), _unit(rest_source), _unit(posed)


# --- reading a BVH file onto SOMA77 ------------------------------------------------------------

#: The map for a BVH file when none is named and its joints are not SOMA77's.
DEFAULT_BVH_MAP = "cmu"


def soma77_as_is(data: BVHData) -> Motion | None:
    """A BVH file's motion on SOMA77 when its joints are SOMA77's by name and tree (a file that
    :func:`~semoco_motion.io.bvh.write_bvh` wrote), else None.

    Such a file is read as it is, not retargeted: retargeting SOMA77 onto itself
    would only add the solver's error. The one test of "is this our rig" for every
    BVH reader (:func:`import_bvh`, the corpus's ``bvh:DIR`` source).

    Raises:
        MotionInputError: SOMA77's joints, but an offset off by more than 0.1 mm
            (:func:`~semoco_motion.io.bvh.motion_on_skeleton`).
    """
    from semoco_motion.io.bvh import has_joints_of, motion_on_skeleton

    return motion_on_skeleton(data, soma77()) if has_joints_of(data, soma77()) else None


def import_bvh(
    path: str | Path, joint_map: str | Path | None = None, scale: float = 1.0
) -> tuple[Motion, RetargetReport | None]:
    """A BVH file as a motion, the map decided as ``semoco-motion import`` and ``semoco-generator predict`` do.

    Args:
        joint_map: ``None``: a file whose joints are SOMA77's by name and tree (one that
            :func:`~semoco_motion.io.bvh.write_bvh` wrote, e.g. a ``sample`` or ``predict``
            output) is read as SOMA77 as it is, any other is retargeted with
            :data:`DEFAULT_BVH_MAP`; ``"none"``: the file's own skeleton, not retargeted; else a
            map for :func:`get_joint_map` (a built-in name or a JSON file).
        scale: metres per file unit.

    Returns:
        ``(motion, the retarget report, or None when nothing was retargeted)``.
    """
    from semoco_motion.io.bvh import read_bvh_full

    data = read_bvh_full(path, scale)
    if joint_map is None and (as_is := soma77_as_is(data)) is not None:
        return as_is, None
    if joint_map == "none":
        return data.to_motion(), None
    return retarget_to_soma77(data.to_motion(), get_joint_map(joint_map or DEFAULT_BVH_MAP))


__all__ = [
    "BUILTIN_JOINT_MAPS",
    "DEFAULT_BVH_MAP",
    "JointMap",
    "RetargetReport",
    "get_joint_map",
    "import_bvh",
    "load_joint_map",
    "retarget_to_soma77",
    "save_joint_map",
    "soma77_as_is",
]
