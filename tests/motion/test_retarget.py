"""Retargeting to SOMA77: the Debian mocap files, joint maps, and exact cases on SOMA77 itself."""

from __future__ import annotations

import functools
import json
import math
import time
import warnings
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.io.bvh import read_bvh
from semoco_motion.motion import Motion
from semoco_motion.retarget import (
    BUILTIN_JOINT_MAPS,
    JointMap,
    RetargetReport,
    get_joint_map,
    retarget_to_soma77,
    save_joint_map,
)
from semoco_motion.rotations import axis_angle_to_matrix, matrix_to_axis_angle, quaternion_to_matrix
from semoco_motion.skeleton import Skeleton, soma77

BVH_DIR = Path("/usr/share/assimp/models/BVH")


def debian_motion(name: str) -> Motion:
    path = BVH_DIR / name
    if not path.exists():
        pytest.skip(f"{path} not installed (Debian package assimp-testmodels)")
    return _read(path)


@functools.cache
def _read(path: Path) -> Motion:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Boxing_Toes.bvh has one frame line too many (test_bvh.py)
        return read_bvh(path)


@functools.cache
def _retargeted(name: str, joint_map: str) -> tuple[Motion, RetargetReport, float]:
    source = debian_motion(name)
    start = time.perf_counter()
    out, report = retarget_to_soma77(source, joint_map)
    return out, report, time.perf_counter() - start


# --- the Debian files --------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "joint_map"), [("01_01.bvh", "cmu"), ("01_03.bvh", "cmu"),
                                                 ("Boxing_Toes.bvh", "boxing")])  # fmt: skip
def test_debian_clips_retarget_with_small_bone_error(name: str, joint_map: str) -> None:
    source = debian_motion(name)
    out, report, elapsed = _retargeted(name, joint_map)

    assert out.skeleton.same_topology(soma77())
    assert out.num_frames == source.num_frames and out.fps == source.fps
    assert report.mean_bone_direction_error_deg < 5.0
    assert report.rest_poses_agree
    assert len(report.bone_errors_deg) >= 20
    # every limb bone is put exactly on its source bone; only pelvis and chest bones differ by anatomy
    for (joint, _child), err in report.bone_errors_deg.items():
        if joint not in ("Hips", "Chest"):
            assert err < 0.1, (joint, err)
    assert set(report.mapped_joints) | set(report.unmapped_joints) == set(soma77().joint_names)
    assert "Hips" in report.mapped_joints and "LeftHandIndex2" in report.unmapped_joints
    # the scale comes from leg length, the height it implies is close to the rest-pose height
    assert 0.8 < report.source_height / source.skeleton.height() < 1.25
    joints = out.joints()
    hips = joints[:, 0, 1]
    assert 0.2 < float(hips.median()) < 1.3
    feet = joints[:, list(soma77().indices(["LeftToeBase", "RightToeBase"])), 1]
    assert float(feet.min(1).values.median()) < 0.15  # a foot is near the floor most of the time
    # vectorised over frames: under a second on an idle 2-core machine; the bound only catches a
    # per-frame Python loop, not load from other processes
    assert elapsed < 30.0


def test_cmu_elbows_and_knees_become_soma77_hinges() -> None:
    out, _, _ = _retargeted("01_01.bvh", "cmu")
    sk = out.skeleton
    # SOMA77 knees flex about +x, left elbow about -y, right elbow about +y (T-pose, palms down);
    # CMU's own elbow axis is 30 degrees off, which the bend-plane calibration removes
    for name, axis in (("LeftShin", (1, 0, 0)), ("RightShin", (1, 0, 0)),
                       ("LeftForeArm", (0, -1, 0)), ("RightForeArm", (0, 1, 0))):  # fmt: skip
        aa = matrix_to_axis_angle(out.local_rotations[:, sk.index(name)].double())
        bent = aa.norm(dim=-1) > math.radians(20)
        mean_axis = torch.nn.functional.normalize(aa[bent], dim=-1).mean(0)
        assert torch.dot(mean_axis, torch.tensor(axis, dtype=torch.float64)) > 0.98, (name, mean_axis)


def test_cmu_head_turn_comes_from_the_source() -> None:
    source = debian_motion("01_01.bvh")
    out, _, _ = _retargeted("01_01.bvh", "cmu")
    g_out, _ = out.forward_kinematics()
    g_src, _ = source.forward_kinematics()
    head_out = g_out[:, out.skeleton.index("Head")].double()
    head_src = g_src[:, source.skeleton.index("Head")].double()
    gap = torch.rad2deg(matrix_to_axis_angle(head_out.transpose(-1, -2) @ head_src).norm(dim=-1))
    assert float(gap.max()) < 5.0  # the two T-poses agree, so the frames agree up to calibration


# --- exact cases: SOMA77 posing as another rig -------------------------------------------------------


def hinge_motion(frames: int = 48, seed: int = 0) -> Motion:
    """Random SOMA77 poses whose knees and elbows bend like hinges, as real ones do."""
    g = torch.Generator().manual_seed(seed)
    sk = soma77()
    axis = torch.nn.functional.normalize(
        torch.randn(frames, sk.num_joints, 3, generator=g, dtype=torch.float64), dim=-1
    )
    angle = torch.rand(frames, sk.num_joints, 1, generator=g, dtype=torch.float64) * math.radians(50)
    local = axis_angle_to_matrix(axis * angle)
    for name, hinge in (("LeftShin", (1.0, 0, 0)), ("RightShin", (1.0, 0, 0)),
                        ("LeftForeArm", (0, -1.0, 0)), ("RightForeArm", (0, 1.0, 0))):  # fmt: skip
        bend = math.radians(10) + torch.rand(frames, 1, generator=g, dtype=torch.float64) * math.radians(110)
        local[:, sk.index(name)] = axis_angle_to_matrix(torch.tensor(hinge, dtype=torch.float64) * bend)
    local[:, 0] = quaternion_to_matrix(torch.randn(frames, 4, generator=g, dtype=torch.float64))
    root = torch.randn(frames, 3, generator=g, dtype=torch.float64) * 0.3 + torch.tensor([0.0, 0.95, 0.0])
    return Motion(sk, 30.0, root, local)


def without_unmapped(motion: Motion, joint_map: JointMap) -> Motion:
    """``motion`` with the joints the map leaves out held at rest, as a rig without them would."""
    local = motion.local_rotations.clone()
    for j, name in enumerate(motion.skeleton.joint_names):
        if name not in joint_map.joints:
            local[:, j] = torch.eye(3, dtype=local.dtype)
    return Motion(motion.skeleton, motion.fps, motion.root_translation, local)


def renamed_source(motion: Motion, joint_map: JointMap, prefix: str = "", scale: float = 1.0,
                   rest_frames: torch.Tensor | None = None) -> Motion:  # fmt: skip
    """``motion`` on a copy of SOMA77 named as the map's source rig.

    ``rest_frames [J, 3, 3]`` changes every joint's rest frame (the joint positions stay), as a
    rig whose rest pose is no T-pose would: offsets ``A_p^T o`` and rotations ``A_p^T L A_j``.
    """
    sk = motion.skeleton
    names = []
    for n in sk.joint_names:
        names.append(prefix + joint_map.joints[n] if n in joint_map.joints else f"unmapped_{n}")
    offsets = torch.from_numpy(sk.offsets) * scale
    local = motion.local_rotations
    if rest_frames is not None:
        parent_frames = rest_frames[[max(p, 0) for p in sk.parents]]
        offsets = (parent_frames.transpose(-1, -2) @ offsets[..., None])[..., 0]
        offsets[0] = torch.from_numpy(sk.offsets[0]) * scale
        local = parent_frames.transpose(-1, -2) @ local @ rest_frames
        local[:, 0] = motion.local_rotations[:, 0] @ rest_frames[0]
    rig = Skeleton("rig", tuple(names), sk.parents, offsets.numpy())
    return Motion(rig, motion.fps, motion.root_translation * scale, local)


def test_identity_map_reproduces_soma77() -> None:
    motion = hinge_motion()
    identity = {n: n for n in soma77().joint_names}
    out, report = retarget_to_soma77(motion, identity)
    assert report.scale == pytest.approx(1.0)
    assert report.mean_bone_direction_error_deg < 1e-4
    assert (out.joints() - motion.joints()).abs().max() < 1e-6
    sk = soma77()
    moving = [j for j in range(sk.num_joints) if sk.children(j)]  # a leaf's rotation moves nothing
    assert (out.local_rotations[:, moving] - motion.local_rotations[:, moving]).abs().max() < 1e-6


@pytest.mark.parametrize("map_name", sorted(BUILTIN_JOINT_MAPS))
def test_every_builtin_map_on_a_renamed_soma77(map_name: str) -> None:
    joint_map = get_joint_map(map_name)
    motion = without_unmapped(hinge_motion(), joint_map)
    prefix = "mixamorig:" if map_name == "mixamo" else ""
    source = renamed_source(motion, joint_map, prefix=prefix, scale=100.0)  # centimetres
    out, report = retarget_to_soma77(source, map_name)
    assert report.scale == pytest.approx(0.01)
    assert report.missing_optional == ()
    assert report.mean_bone_direction_error_deg < 1e-3
    mapped = soma77().indices(list(joint_map.joints))
    assert (out.joints()[:, mapped] - motion.joints()[:, mapped]).abs().max() < 1e-5


def test_rest_pose_that_is_no_t_pose() -> None:
    """A LAFAN1-like rig: every rest frame turned at random, the posed joints unchanged."""
    joint_map = get_joint_map("lafan1")
    motion = without_unmapped(hinge_motion(frames=64, seed=1), joint_map)
    g = torch.Generator().manual_seed(7)
    frames = quaternion_to_matrix(torch.randn(soma77().num_joints, 4, generator=g, dtype=torch.float64))
    source = renamed_source(motion, joint_map, rest_frames=frames)
    assert (source.joints() - motion.joints()).abs().max() < 1e-9
    out, report = retarget_to_soma77(source, joint_map)
    assert not report.rest_poses_agree
    assert report.mean_bone_direction_error_deg < 1e-3
    mapped = soma77().indices(list(joint_map.joints))
    assert (out.joints()[:, mapped] - motion.joints()[:, mapped]).abs().max() < 1e-6
    # twist of the limbs recovered from the bend planes, the pelvis from the hip line
    g_out, _ = out.forward_kinematics()
    g_true, _ = motion.forward_kinematics()
    for name in ("Hips", "LeftArm", "LeftForeArm", "RightLeg", "RightShin"):
        j = soma77().index(name)
        gap = matrix_to_axis_angle(g_out[:, j].transpose(-1, -2) @ g_true[:, j]).norm(dim=-1)
        assert float(gap.max()) < math.radians(1.0), name


def test_optional_entries_may_be_missing() -> None:
    motion = hinge_motion(frames=8)
    base = get_joint_map("mixamo")
    source = renamed_source(motion, base)
    joints = dict(base.joints, LeftHandIndex1="NotInThisRig")
    _, report = retarget_to_soma77(source, JointMap("partial", joints, frozenset({"LeftHandIndex1"})))
    assert report.missing_optional == ("LeftHandIndex1",)
    assert "LeftHandIndex1" in report.unmapped_joints
    with pytest.raises(MotionInputError, match="NotInThisRig"):
        retarget_to_soma77(source, JointMap("strict", joints))


# --- joint maps -----------------------------------------------------------------------------------------


def test_builtin_maps_name_soma77_joints() -> None:
    names = set(soma77().joint_names)
    for name, joint_map in BUILTIN_JOINT_MAPS.items():
        assert get_joint_map(name) is joint_map
        assert set(joint_map.joints) <= names
        assert "Hips" in joint_map.joints
    assert get_joint_map("cmu").joints["LeftShin"] == "LeftLeg"
    assert get_joint_map("mixamo").joints["LeftHandIndexEnd"] == "LeftHandIndex4"
    assert len(get_joint_map("lafan1").joints) == 22


def test_json_map_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "my_rig.json"
    save_joint_map(get_joint_map("boxing"), path)
    loaded = get_joint_map(path)
    assert loaded.joints == get_joint_map("boxing").joints
    assert loaded.name == str(path)
    assert next(iter(json.loads(path.read_text()))) == "Hips"  # SOMA77 order
    # a JSON map retargets like the built-in one
    source = renamed_source(hinge_motion(frames=8), loaded)
    _, report = retarget_to_soma77(source, str(path))
    assert report.mean_bone_direction_error_deg < 1e-3


def test_unknown_map_name() -> None:
    with pytest.raises(MotionInputError, match="unknown joint map 'cmu2'"):
        get_joint_map("cmu2")


def test_map_naming_an_unknown_joint(tmp_path: Path) -> None:
    path = tmp_path / "bad_map.json"
    path.write_text(json.dumps({"Hips": "Hips", "Tail": "Tail1"}))
    with pytest.raises(MotionInputError) as info:
        get_joint_map(path)
    assert "bad_map.json" in str(info.value) and "'Tail'" in str(info.value)

    source = renamed_source(hinge_motion(frames=4), get_joint_map("cmu"))
    with pytest.raises(MotionInputError) as info:
        retarget_to_soma77(source, {"Hips": "Hips", "LeftShin": "LeftKnee"})
    assert "'LeftKnee'" in str(info.value) and "'<dict>'" in str(info.value)

    with pytest.raises(MotionInputError, match="root 'Hips'"):
        get_joint_map({"LeftLeg": "LeftUpLeg"})


def test_bad_json_map(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"Hips": "Hips",\n "Spine1": }')
    with pytest.raises(MotionInputError, match="line 2"):
        get_joint_map(path)
    path.write_text('["Hips"]')
    with pytest.raises(MotionInputError, match="JSON object"):
        get_joint_map(path)
