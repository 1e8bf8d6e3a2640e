"""Joint maps: which SOMA77 joint follows which joint of an imported skeleton.

A joint map pairs SOMA77 joints with source joints (``{"LeftShin": "LeftLeg"}``).
Built in: ``cmu`` (CMU BVH conversion, 31 joints), ``lafan1`` (Ubisoft LAFAN1,
22 joints), ``mixamo`` (with or without the ``mixamorig:`` prefix, fingers
included), ``boxing`` (assimp's ``Boxing_Toes.bvh``) and ``bandai``
(Bandai-Namco-Research-Motiondataset-2, 21 joints); any other map loads from a JSON file ``{"SOMA77 name": "source name", ...}``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.errors import MotionInputError
from semoco_motion.skeleton import Skeleton, soma77

__all__ = [
    "BUILTIN_JOINT_MAPS",
    "JointMap",
    "get_joint_map",
    "load_joint_map",
    "resolve_joint_map",
    "save_joint_map",
]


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

# Bandai-Namco-Research-Motiondataset-2: joint_Root (a floor-level parent of Hips) stays
# unmapped; the 21 body joints have one SOMA77 partner each
_BANDAI = _sided({
    "Hips": "Hips", "Spine1": "Spine", "Chest": "Chest", "Neck1": "Neck", "Head": "Head",
    "{S}Shoulder": "Shoulder_{s}", "{S}Arm": "UpperArm_{s}", "{S}ForeArm": "LowerArm_{s}", "{S}Hand": "Hand_{s}",
    "{S}Leg": "UpperLeg_{s}", "{S}Shin": "LowerLeg_{s}", "{S}Foot": "Foot_{s}", "{S}ToeBase": "Toes_{s}",
})  # fmt: skip

BUILTIN_JOINT_MAPS: dict[str, JointMap] = {
    "cmu": JointMap("cmu", _CMU),
    "lafan1": JointMap("lafan1", _LAFAN1),
    "mixamo": JointMap("mixamo", _MIXAMO, frozenset(_MIXAMO_FINGERS) | frozenset(_MIXAMO_ENDS)),
    "boxing": JointMap("boxing", _BOXING),
    "bandai": JointMap("bandai", _BANDAI),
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
    """A built-in map by name (``cmu``, ``lafan1``, ``mixamo``, ``boxing``, ``bandai``), a JSON file, or a dict."""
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


def resolve_joint_map(joint_map: JointMap, skeleton: Skeleton) -> tuple[dict[int, int], list[str]]:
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
