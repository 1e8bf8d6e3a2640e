"""Skeletons: joint names, parents and rest offsets.

A skeleton is a tree of joints stored in topological order (every parent
comes before its children). ``offsets[j]`` is the rest-pose vector from the
parent of ``j`` to ``j`` in the parent's frame, in metres; ``offsets[0]`` is
the rest position of the root above the floor and is informative only (the
root position of a motion is its root translation).

Built in:

* ``soma77``: the SOMA77 topology of the paper (reference.md lists it) with
  a project-made anthropometric template, 1.75 m tall, in a T-pose facing +Z
  with y up and the character's left on +X. Segment lengths are fractions of
  body height from the Drillis & Contini (1966) anthropometric table as
  reproduced in Winter, *Biomechanics and Motor Control of Human Movement*,
  Fig. 4.1; fingers follow average adult hand proportions (finger lengths as
  fractions of hand length). The real SOMA body model's offsets are not
  public in a usable form; any other template loads from a JSON file.
* ``smpl22``: the 22-joint SMPL body skeleton (AMASS), SMPL joint order, with
  offsets close to the SMPL neutral template.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.errors import MotionInputError


@dataclass(frozen=True)
class Skeleton:
    """A joint tree. ``offsets`` is ``[J, 3]`` float64 metres."""

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=np.float64)
        object.__setattr__(self, "offsets", offsets)
        n = len(self.joint_names)
        if len(self.parents) != n or offsets.shape != (n, 3):
            raise MotionInputError(
                f"skeleton {self.name!r}: {n} names, {len(self.parents)} parents, "
                f"offsets of shape {offsets.shape} (expected ({n}, 3))"
            )
        if n == 0 or self.parents[0] != -1:
            raise MotionInputError(f"skeleton {self.name!r}: joint 0 must be the root (parent -1)")
        for j, p in enumerate(self.parents[1:], start=1):
            if not 0 <= p < j:
                raise MotionInputError(
                    f"skeleton {self.name!r}: joint {j} ({self.joint_names[j]}) has parent {p}; "
                    "joints must be in topological order"
                )
        if len(set(self.joint_names)) != n:
            raise MotionInputError(f"skeleton {self.name!r}: joint names are not unique")
        if not np.isfinite(offsets).all():
            raise MotionInputError(f"skeleton {self.name!r}: offsets contain NaN or inf")

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise MotionInputError(f"skeleton {self.name!r} has no joint named {name!r}") from None

    def indices(self, names: list[str] | tuple[str, ...]) -> list[int]:
        return [self.index(n) for n in names]

    def children(self, j: int) -> list[int]:
        return [c for c, p in enumerate(self.parents) if p == j]

    def rest_positions(self) -> np.ndarray:
        """Global rest-pose joint positions ``[J, 3]`` with the root at ``offsets[0]``."""
        pos = np.zeros((self.num_joints, 3))
        pos[0] = self.offsets[0]
        for j in range(1, self.num_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def height(self) -> float:
        """Rest-pose standing height in metres (top joint minus lowest joint)."""
        pos = self.rest_positions()
        return float(pos[:, 1].max() - pos[:, 1].min())

    def same_topology(self, other: Skeleton) -> bool:
        return self.joint_names == other.joint_names and self.parents == other.parents

    # --- serialisation -------------------------------------------------------------

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "joints": [
                {"name": n, "parent": p, "offset": [float(v) for v in o]}
                for n, p, o in zip(self.joint_names, self.parents, self.offsets, strict=True)
            ],
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> Skeleton:
        try:
            joints = data["joints"]
            names = tuple(str(j["name"]) for j in joints)
            raw_parents = [j["parent"] for j in joints]
            offsets = np.array([j["offset"] for j in joints], dtype=np.float64)
            name = str(data.get("name", Path(source).stem))
        except (KeyError, TypeError, ValueError) as e:
            raise MotionInputError(
                f"{source}: not a skeleton file ({e}); expected "
                '{"name": ..., "joints": [{"name", "parent", "offset": [x, y, z]}, ...]}'
            ) from None
        # parents may be given by index or by name
        parents = []
        for p in raw_parents:
            if p is None or p == -1:
                parents.append(-1)
            elif isinstance(p, str):
                if p not in names:
                    raise MotionInputError(f"{source}: unknown parent joint {p!r}")
                parents.append(names.index(p))
            else:
                parents.append(int(p))
        try:
            return cls(name, names, tuple(parents), offsets)
        except MotionInputError as e:
            raise MotionInputError(f"{source}: {e}") from None

    def save_json(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load_json(cls, path: str | Path) -> Skeleton:
        path = Path(path)
        data = read_json(path, missing=f"{path}: skeleton file not found")
        return cls.from_dict(data, source=str(path))


# --- SOMA77 -----------------------------------------------------------------------

# Segment fractions of body height H (Drillis & Contini 1966, via Winter Fig. 4.1).
_H = 1.75
_HIP_HEIGHT = 0.530  # greater trochanter ~ hip joint centre
_KNEE_HEIGHT = 0.285
_ANKLE_HEIGHT = 0.039
_SHOULDER_HEIGHT = 0.818
# Drillis & Contini give the biacromial width 0.259 H; the glenohumeral joint
# centre sits medial to the acromion, at about 0.10 H from the midline, which
# gives an arm span of about 1.07 H (span ~ height in adults).
_GLENOHUMERAL_HALF_WIDTH = 0.100
_CHEST_HEIGHT = 0.720
_CHIN_HEIGHT = 0.870
_UPPER_ARM = 0.186
_FOREARM = 0.146
_HAND = 0.108
_FOOT_LENGTH = 0.152
_HIP_JOINT_HALF_WIDTH = 0.052  # hip joint centres, about 0.55 of the trochanter half width


def _finger(prefix: str, side: float, base: tuple[float, float, float], lengths: list[float]):
    """A finger chain: first joint at ``base`` from the hand, then along the finger axis."""
    names = [f"{prefix}{k}" for k in range(1, len(lengths))] + [f"{prefix}End"]
    offsets = [base] + [(side * l_, 0.0, 0.0) for l_ in lengths[1:]]
    return names, offsets


def _soma77_spec() -> list[tuple[str, str | None, tuple[float, float, float]]]:
    h = _H
    hips_y = (_HIP_HEIGHT + 0.02) * h
    spec: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("Hips", None, (0.0, hips_y, 0.0)),
        ("Spine1", "Hips", (0.0, 0.04 * h, -0.005 * h)),
        ("Spine2", "Spine1", (0.0, 0.06 * h, 0.0)),
        ("Chest", "Spine2", (0.0, _CHEST_HEIGHT * h - hips_y - 0.10 * h, 0.005 * h)),
        ("Neck1", "Chest", (0.0, (_SHOULDER_HEIGHT - _CHEST_HEIGHT) * h, -0.005 * h)),
        ("Neck2", "Neck1", (0.0, 0.026 * h, 0.0)),
        ("Head", "Neck2", (0.0, (_CHIN_HEIGHT - _SHOULDER_HEIGHT - 0.026) * h, 0.005 * h)),
        ("HeadEnd", "Head", (0.0, (1.0 - _CHIN_HEIGHT) * h, 0.0)),
        ("Jaw", "Head", (0.0, -0.012 * h, 0.04 * h)),
        ("LeftEye", "Head", (0.018 * h, 0.05 * h, 0.05 * h)),
        ("RightEye", "Head", (-0.018 * h, 0.05 * h, 0.05 * h)),
    ]
    clavicle_y = 0.80 * h
    for side_name, s in (("Left", 1.0), ("Right", -1.0)):
        spec += [
            (f"{side_name}Shoulder", "Chest", (s * 0.02 * h, clavicle_y - _CHEST_HEIGHT * h, 0.0)),
            (
                f"{side_name}Arm",
                f"{side_name}Shoulder",
                (s * (_GLENOHUMERAL_HALF_WIDTH - 0.02) * h, (_SHOULDER_HEIGHT - 0.80) * h, -0.005 * h),
            ),
            (f"{side_name}ForeArm", f"{side_name}Arm", (s * _UPPER_ARM * h, 0.0, 0.0)),
            (f"{side_name}Hand", f"{side_name}ForeArm", (s * _FOREARM * h, 0.0, 0.0)),
        ]
        hand = _HAND * h
        fingers = [
            # name, base (x along hand, y, z across palm), segment lengths as fractions of hand length
            ("Thumb", (0.12, -0.04, 0.16), [0.0, 0.22, 0.17, 0.15]),
            ("Index", (0.45, 0.0, 0.10), [0.0, 0.22, 0.13, 0.10, 0.09]),
            ("Middle", (0.45, 0.0, 0.03), [0.0, 0.24, 0.15, 0.11, 0.09]),
            ("Ring", (0.43, 0.0, -0.04), [0.0, 0.22, 0.14, 0.10, 0.08]),
            ("Pinky", (0.40, 0.0, -0.11), [0.0, 0.17, 0.10, 0.08, 0.07]),
        ]
        for finger, (bx, by, bz), fractions in fingers:
            base = (s * bx * hand, by * hand, bz * hand)
            names, offsets = _finger(f"{side_name}Hand{finger}", s, base, [f * hand for f in fractions])
            parent = f"{side_name}Hand"
            for n, o in zip(names, offsets, strict=True):
                spec.append((n, parent, o))
                parent = n
    for side_name, s in (("Left", 1.0), ("Right", -1.0)):
        thigh_drop = 0.02 * h
        spec += [
            (f"{side_name}Leg", "Hips", (s * _HIP_JOINT_HALF_WIDTH * h, -thigh_drop, 0.0)),
            (f"{side_name}Shin", f"{side_name}Leg", (0.0, -(_HIP_HEIGHT - _KNEE_HEIGHT) * h, 0.0)),
            (f"{side_name}Foot", f"{side_name}Shin", (0.0, -(_KNEE_HEIGHT - _ANKLE_HEIGHT) * h, 0.0)),
            (f"{side_name}ToeBase", f"{side_name}Foot", (0.0, -_ANKLE_HEIGHT * h, 0.5 * _FOOT_LENGTH * h)),
            (f"{side_name}ToeEnd", f"{side_name}ToeBase", (0.0, 0.0, 0.25 * _FOOT_LENGTH * h)),
        ]
    return spec


def _from_spec(name: str, spec) -> Skeleton:
    names = tuple(n for n, _, _ in spec)
    parents = tuple(-1 if p is None else names.index(p) for _, p, _ in spec)
    return Skeleton(name, names, parents, np.array([o for _, _, o in spec]))


def soma77() -> Skeleton:
    """SOMA77 with the project's 1.75 m anthropometric template (T-pose, +Z forward)."""
    return _from_spec("soma77", _soma77_spec())


def smpl22() -> Skeleton:
    """SMPL body skeleton (22 joints, SMPL order), y-up, facing +Z, left on +X."""
    spec = [
        ("pelvis", None, (0.0, 0.93, 0.0)),
        ("left_hip", "pelvis", (0.058, -0.082, -0.018)),
        ("right_hip", "pelvis", (-0.060, -0.091, -0.014)),
        ("spine1", "pelvis", (0.004, 0.124, -0.038)),
        ("left_knee", "left_hip", (0.043, -0.386, 0.008)),
        ("right_knee", "right_hip", (-0.043, -0.383, -0.005)),
        ("spine2", "spine1", (0.004, 0.138, 0.027)),
        ("left_ankle", "left_knee", (-0.015, -0.427, -0.037)),
        ("right_ankle", "right_knee", (0.019, -0.423, -0.035)),
        ("spine3", "spine2", (-0.002, 0.056, 0.002)),
        ("left_foot", "left_ankle", (0.041, -0.060, 0.122)),
        ("right_foot", "right_ankle", (-0.035, -0.063, 0.126)),
        ("neck", "spine3", (-0.013, 0.212, -0.033)),
        ("left_collar", "spine3", (0.072, 0.114, -0.019)),
        ("right_collar", "spine3", (-0.083, 0.112, -0.023)),
        ("head", "neck", (0.010, 0.089, 0.050)),
        ("left_shoulder", "left_collar", (0.123, 0.045, -0.019)),
        ("right_shoulder", "right_collar", (-0.113, 0.047, -0.008)),
        ("left_elbow", "left_shoulder", (0.255, -0.016, -0.021)),
        ("right_elbow", "right_shoulder", (-0.260, -0.014, -0.031)),
        ("left_wrist", "left_elbow", (0.266, 0.009, -0.003)),
        ("right_wrist", "right_elbow", (-0.269, 0.007, -0.006)),
    ]
    return _from_spec("smpl22", spec)


BUILTIN_SKELETONS = {"soma77": soma77, "smpl22": smpl22}


def get_skeleton(name_or_path: str | Path) -> Skeleton:
    """A built-in skeleton by name, or one loaded from a JSON file."""
    key = str(name_or_path)
    if key in BUILTIN_SKELETONS:
        return BUILTIN_SKELETONS[key]()
    if key.endswith(".json") or Path(key).exists():
        return Skeleton.load_json(key)
    raise MotionInputError(f"unknown skeleton {key!r}: use one of {sorted(BUILTIN_SKELETONS)} or a JSON file")


# --- named joint subsets of SOMA77 (reference.md) ----------------------------------

#: SMPL-22 joints inside SOMA77, in SMPL order (MPJPE-22).
SMPL22_IN_SOMA77: tuple[int, ...] = (
    0, 67, 72, 1, 68, 73, 2, 69, 74, 3, 70, 75, 4, 11, 39, 6, 12, 40, 13, 41, 14, 42,
)  # fmt: skip
#: The 30-joint subset that the retrieval model (teacher and evaluator) reads.
EVALUATOR30: tuple[int, ...] = (
    *range(0, 7), *range(8, 15), 18, 28, *range(39, 43), 46, 56, *range(67, 71), *range(72, 76),
)  # fmt: skip
#: The 8 key joints whose displacements fill UMR slice 471:495.
KEY_JOINTS8: tuple[int, ...] = (3, 6, 14, 42, 69, 70, 74, 75)
#: The 4 foot-contact joints: LeftFoot, LeftToeBase, RightFoot, RightToeBase.
CONTACT_JOINTS4: tuple[int, ...] = (69, 70, 74, 75)


# Per-skeleton roles that the UMR layout and canonicalisation need, by joint name
# so that they survive re-ordering; other skeletons pass them explicitly.
_ROLES: dict[str, dict[str, tuple[str, ...]]] = {
    "soma77": {
        "key": ("Chest", "Head", "LeftHand", "RightHand", "LeftFoot", "LeftToeBase", "RightFoot",
                "RightToeBase"),
        "contact": ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"),
        # left thigh, right thigh, left upper arm, right upper arm
        "facing": ("LeftLeg", "RightLeg", "LeftArm", "RightArm"),
        # the SMPL-22 body joints, in SMPL order (SMPL22_IN_SOMA77; MPJPE-22 reads these)
        "body": ("Hips", "LeftLeg", "RightLeg", "Spine1", "LeftShin", "RightShin", "Spine2", "LeftFoot",
                 "RightFoot", "Chest", "LeftToeBase", "RightToeBase", "Neck1", "LeftShoulder",
                 "RightShoulder", "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand",
                 "RightHand"),
    },
    "smpl22": {
        "key": ("spine3", "head", "left_wrist", "right_wrist", "left_ankle", "left_foot", "right_ankle",
                "right_foot"),
        "contact": ("left_ankle", "left_foot", "right_ankle", "right_foot"),
        "facing": ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
        "body": ("pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
                 "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar",
                 "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
                 "right_wrist"),
    },
}  # fmt: skip


def joint_role(skeleton: Skeleton, role: str) -> tuple[int, ...]:
    """Indices of the ``key`` (8), ``contact`` (4), ``facing`` (4) or ``body`` (the 22 SMPL body joints)
    joints of a known skeleton."""
    names = _ROLES.get(skeleton.name, {}).get(role)
    if names is None:
        raise MotionInputError(
            f"skeleton {skeleton.name!r} has no built-in {role!r} joints; pass them explicitly "
            f"(known skeletons: {sorted(_ROLES)})"
        )
    return tuple(skeleton.indices(names))
