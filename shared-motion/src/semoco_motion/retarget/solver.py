"""The retargeting solver: SOMA77 global rotations laid along an imported skeleton's posed bones.

The method is that of :mod:`semoco_motion.retarget` (its module docstring, steps 1-5).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.kinematics import forward_kinematics, global_to_local
from semoco_motion.motion import Motion
from semoco_motion.retarget.geometry import align, angle_deg, parallel, project_so3, twisted, unit, wahba
from semoco_motion.retarget.maps import JointMap, get_joint_map, resolve_joint_map
from semoco_motion.skeleton import Skeleton, soma77

__all__ = ["RetargetReport", "retarget_to_soma77"]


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
    motion: Motion,
    joint_map: JointMap | str | Path | Mapping[str, str],
    positions: Tensor | None = None,
) -> tuple[Motion, RetargetReport]:
    """Retarget ``motion`` (any skeleton, y up) onto SOMA77.

    Args:
        motion: the source clip; ``root_translation [N, 3]`` and ``local_rotations
            [N, J, 3, 3]`` in the source's units (e.g. from ``read_bvh`` with scale 1).
        joint_map: a :class:`JointMap`, a built-in map name, a JSON path or a dict
            ``{SOMA77 name: source name}``.
        positions: ``[N, J, 3]`` the source joints' positions, where they are not the
            forward kinematics of ``motion``: a BVH that animates translations below its
            root (Bandai-Namco-2 walks its ``Hips`` under a fixed ``joint_Root``) has them
            from :meth:`~semoco_motion.io.bvh.BVHData.joints`; ``motion`` keeps its fixed
            offsets, so without them such a take would walk on the spot.

    Returns:
        ``(motion on soma77() at the source fps, with root_translation [N, 3] metres and
        local_rotations [N, 77, 3, 3] in the source dtype, report)``.
    """
    jmap = get_joint_map(joint_map)
    src = motion.skeleton
    tgt = soma77()
    if motion.num_frames == 0:
        raise MotionInputError(f"{motion.source or 'motion'}: no frames to retarget")
    mapping, missing = resolve_joint_map(jmap, src)
    n, J = motion.num_frames, tgt.num_joints

    g_src, p_src = forward_kinematics(
        src, motion.root_translation.detach().double(), motion.local_rotations.detach().double()
    )
    if positions is not None:
        if tuple(positions.shape) != tuple(p_src.shape):
            raise ValueError(f"positions {tuple(positions.shape)}; expected {tuple(p_src.shape)}")
        p_src = positions.detach().double()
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
    rest_agree = float(torch.stack([angle_deg(b.v, b.r) for b in all_bones]).mean()) < _REST_AGREEMENT_DEG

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
            unit((1 - share) * h_rest + share * s_rest),
            unit((1 - share) * h_src + share * s_src),
            unit((1 - share) * h_posed + share * s_posed),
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
        if side is not None and name in _TORSO_SHOULDER_SHARE and parallel([b.r for b in jb]):
            torso_pairs, torso_rest_pairs = [(side[0], side[2], 1.0)], [(side[0], side[1], 1.0)]

        # the position-based solution, and the rotation from the SOMA77 to the source rest frame
        if len(jb) >= 2:
            position_rot = wahba([(b.v, b.u, 1.0) for b in jb] + torso_pairs, parent_rot)
            if name in _TORSO_CHAIN:
                # upright rest poses facing +Z share the torso frames; there the rest bones differ
                # by anatomy (CMU's hip joints sit 20 degrees forward of SOMA77's), not by pose
                rest_rot = eye
            else:
                rest_rot = wahba([(b.v, b.r, 1.0) for b in jb] + torso_rest_pairs, eye)
        elif jb:
            b = jb[0]
            if side is None:
                position_rot, rest_rot = align(parent_rot, b.v, b.u), align(eye, b.v, b.r)
            else:
                # the bone decides; the hip / shoulder line only fixes the twist about it
                position_rot = twisted(parent_rot, b.v, b.u, side[0], side[2])
                rest_rot = twisted(eye, b.v, b.r, side[0], side[1])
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
            calib[j] = project_so3(((g_src[:, k].transpose(-1, -2) @ frame) * weight[:, None, None]).sum(0))
        elif rest_agree:
            # the source rest frame is rest_rot applied to the SOMA77 one
            calib[j] = rest_rot
        else:
            calib[j] = project_so3((g_src[:, k].transpose(-1, -2) @ position_rot).sum(0))
        source_rot = g_src[:, k] @ calib[j]

        if len(jb) >= 2:
            if rest_agree and name in _TORSO_CHAIN:
                glob.append(source_rot)
            else:
                glob.append(wahba([(b.v, b.u, 1.0) for b in jb] + torso_pairs, source_rot))
        elif jb:
            b = jb[0]
            follows = float(angle_deg(unit((source_rot @ b.v[:, None])[..., 0]), b.u).mean())
            glob.append(align(source_rot if follows <= _TWIST_FALLBACK_DEG else position_rot, b.v, b.u))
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
        e = angle_deg(unit(p_tgt[:, b.child] - p_tgt[:, b.joint]), b.u)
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
            u = unit(p_src[:, mapping[d]] - p_src[:, k])
            bones[j].append(_Bone(j, d, unit(vt), unit(vs), u, float(vt.norm()), float(vs.norm())))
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
    frame = twisted(parent_rot, b.v, b.u, rest_axis, normal)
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
    return unit(rest_t[left] - rest_t[right]), unit(rest_source), unit(posed)
