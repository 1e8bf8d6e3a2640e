"""BVH reader and writer: round trips, the Debian CMU / Boxing files, malformed input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.io.bvh import read_bvh, read_bvh_full, write_bvh
from semoco_motion.motion import Motion
from semoco_motion.rotations import EULER_ORDERS, axis_angle_to_matrix, euler_to_matrix, quaternion_to_matrix
from semoco_motion.skeleton import Skeleton, soma77

BVH_DIR = Path("/usr/share/assimp/models/BVH")


def debian_bvh(name: str) -> Path:
    path = BVH_DIR / name
    if not path.exists():
        pytest.skip(f"{path} not installed (Debian package assimp-testmodels)")
    return path


def random_soma77_motion(frames: int = 16, seed: int = 0) -> Motion:
    g = torch.Generator().manual_seed(seed)
    sk = soma77()
    rot = quaternion_to_matrix(torch.randn(frames, sk.num_joints, 4, generator=g, dtype=torch.float64))
    root = torch.randn(frames, 3, generator=g, dtype=torch.float64) + torch.tensor([0.0, 1.0, 0.0])
    return Motion(sk, 50.0, root, rot, source="random")


def non_end_site_joints(sk: Skeleton) -> list[int]:
    return [j for j in range(sk.num_joints) if sk.children(j) or not sk.joint_names[j].endswith("End")]


# --- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_round_trip_every_euler_order(tmp_path: Path, order: str) -> None:
    motion = random_soma77_motion()
    path = tmp_path / "clip.bvh"
    write_bvh(motion, path, order=order)

    back = read_bvh(path, skeleton=soma77())
    assert back.skeleton.joint_names == motion.skeleton.joint_names
    assert back.fps == 50.0
    assert back.num_frames == motion.num_frames
    assert (back.joints().double() - motion.joints()).abs().max() < 1e-5
    keep = non_end_site_joints(motion.skeleton)
    # End Site rotations move nothing and are not stored; every other rotation comes back
    assert (back.local_rotations[:, keep].double() - motion.local_rotations[:, keep]).abs().max() < 1e-5
    assert (back.root_translation.double() - motion.root_translation).abs().max() < 1e-5

    # without a skeleton: End Sites are named after their parent, same positions
    plain = read_bvh(path)
    assert plain.skeleton.name == "clip"
    assert plain.skeleton.num_joints == 77
    assert "Head_End" in plain.skeleton.joint_names and "LeftToeBase_End" in plain.skeleton.joint_names
    assert "Jaw" in plain.skeleton.joint_names  # a leaf that is no End Site stays a joint
    assert (plain.joints().double() - motion.joints()).abs().max() < 1e-5


def test_round_trip_near_gimbal_lock(tmp_path: Path) -> None:
    sk = soma77()
    angles = torch.zeros(3, sk.num_joints, 3, dtype=torch.float64)
    angles[..., 0], angles[..., 2] = 0.7, -1.2
    angles[:, :, 1] = torch.tensor([math.pi / 2 - 3e-4, math.pi / 2, -math.pi / 2 + 1e-6])[:, None]
    motion = Motion(sk, 30.0, torch.zeros(3, 3, dtype=torch.float64), euler_to_matrix(angles, "ZYX"))
    write_bvh(motion, tmp_path / "lock.bvh", order="ZYX")
    back = read_bvh(tmp_path / "lock.bvh", skeleton=sk)
    keep = non_end_site_joints(sk)
    assert (back.local_rotations[:, keep].double() - motion.local_rotations[:, keep]).abs().max() < 1e-5


def test_round_trip_skeleton_not_in_depth_first_order(tmp_path: Path) -> None:
    # topological but not depth-first: the file lists root, arm, hand, leg
    sk = Skeleton("toy", ("root", "arm", "leg", "hand"), (-1, 0, 0, 1),
                  [[0, 1, 0], [0.3, 0.2, 0], [0.1, -0.5, 0], [0.25, 0, 0]])  # fmt: skip
    g = torch.Generator().manual_seed(3)
    motion = Motion(
        sk, 24.0, torch.randn(5, 3, generator=g), quaternion_to_matrix(torch.randn(5, 4, 4, generator=g))
    )
    write_bvh(motion, tmp_path / "toy.bvh", order="YXZ")
    plain = read_bvh(tmp_path / "toy.bvh")
    assert plain.skeleton.joint_names == ("root", "arm", "hand", "leg")
    back = read_bvh(tmp_path / "toy.bvh", skeleton=sk)
    assert back.fps == 24.0
    assert (back.local_rotations - motion.local_rotations).abs().max() < 1e-5
    assert (back.joints() - motion.joints()).abs().max() < 1e-5


def test_write_in_centimetres(tmp_path: Path) -> None:
    motion = random_soma77_motion(frames=4)
    path = tmp_path / "cm.bvh"
    write_bvh(motion, path, scale=0.01, frame_time=0.02)
    text = path.read_text()
    # the root OFFSET is zero and its channels are the absolute position, in centimetres
    assert text.split("\n")[3].strip() == "OFFSET 0.000000 0.000000 0.000000"
    first = [float(v) for v in text.split("Frame Time: 0.02\n")[1].split("\n")[0].split()[:3]]
    assert first == pytest.approx((motion.root_translation[0] * 100).tolist(), abs=1e-6)
    back = read_bvh(path, scale=0.01, skeleton=soma77())
    assert back.fps == 50.0
    assert (back.joints().double() - motion.joints()).abs().max() < 1e-5


def test_write_rejects_bad_order_and_names(tmp_path: Path) -> None:
    motion = random_soma77_motion(frames=2)
    with pytest.raises(MotionInputError, match="Euler order"):
        write_bvh(motion, tmp_path / "x.bvh", order="XYX")
    sk = Skeleton("s", ("root", "left arm"), (-1, 0), [[0, 1, 0], [1, 0, 0]])
    bad = Motion(sk, 30.0, torch.zeros(2, 3), torch.eye(3).expand(2, 2, 3, 3))
    with pytest.raises(MotionInputError, match="left arm"):
        write_bvh(bad, tmp_path / "y.bvh")
    assert not (tmp_path / "y.bvh").exists()


# --- a small hand-written file ---------------------------------------------------------------

BASE = """\
HIERARCHY
ROOT Hips
{
\tOFFSET 0 1 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 0.5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 0.3 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0 10 20 30
1 0 0 0 90 0 0 0 0
"""


def write_text(tmp_path: Path, text: str, name: str = "small.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_small_file_conventions(tmp_path: Path) -> None:
    data = read_bvh_full(write_text(tmp_path, BASE))
    assert data.skeleton.joint_names == ("Hips", "Spine", "Spine_End")
    assert data.end_sites == (False, False, True)
    assert data.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert data.columns(1) == slice(6, 9)
    assert data.fps == 25.0
    assert data.joint_translations is None
    # intrinsic, in the listed order: Z then X then Y
    want = euler_to_matrix(torch.deg2rad(torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64)), "ZXY")
    assert torch.allclose(data.local_rotations[0, 1].double(), want, atol=1e-6)
    # the root position channels are the absolute root position (the OFFSET is not added)
    assert torch.allclose(data.root_translation, torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    assert data.skeleton.offsets[0].tolist() == [0.0, 1.0, 0.0]  # kept as the rest placement
    # frame 1: root turned 90 degrees about Y, so the spine end is straight above the root
    joints = data.to_motion().joints()
    assert torch.allclose(joints[1, 2], torch.tensor([1.0, 0.8, 0.0]), atol=1e-6)


def test_lafan1_style_root_offset_is_not_added_twice(tmp_path: Path) -> None:
    # LAFAN1-style exporters repeat the first frame's root position in the OFFSET
    text = BASE.replace("\tOFFSET 0 1 0\n", "\tOFFSET 0.5 0.9 0.2\n", 1).replace(
        "0 0 0 0 0 0 10 20 30\n1 0 0 0 90 0 0 0 0", "0.5 0.9 0.2 0 0 0 10 20 30\n0.7 0.95 0.2 0 90 0 0 0 0"
    )
    motion = read_bvh(write_text(tmp_path, text))
    want = torch.tensor([[0.5, 0.9, 0.2], [0.7, 0.95, 0.2]])
    assert torch.allclose(motion.root_translation, want)
    assert torch.allclose(motion.joints()[:, 0], want)


def test_a_root_axis_without_a_channel_keeps_its_offset(tmp_path: Path) -> None:
    text = BASE.replace("CHANNELS 6 Xposition Yposition Zposition", "CHANNELS 5 Xposition Zposition").replace(
        "0 0 0 0 0 0 10 20 30\n1 0 0 0 90 0 0 0 0", "0 0 0 0 0 10 20 30\n1 0 0 90 0 0 0 0"
    )
    data = read_bvh_full(write_text(tmp_path, text))
    assert torch.allclose(data.root_translation, torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]))


def _bvhio_world_positions(path: Path, frames: list[int]) -> dict[str, torch.Tensor]:
    """World joint positions ``name -> [F, 3]`` (file units) as the independent reader bvhio sees them."""
    bvhio = pytest.importorskip("bvhio")  # test-only dependency (requirements-dev.txt)
    root = bvhio.readAsHierarchy(str(path))
    out: dict[str, list[list[float]]] = {}
    for frame in frames:
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            p = joint.PositionWorld
            out.setdefault(joint.Name, []).append([p.x, p.y, p.z])
    return {k: torch.tensor(v, dtype=torch.float64) for k, v in out.items()}


def test_export_reads_the_same_in_bvhio(tmp_path: Path) -> None:
    motion = random_soma77_motion(frames=6, seed=5)
    motion = Motion(motion.skeleton, 50.0, motion.root_translation + torch.tensor([0.3, 0.0, -1.2],
                    dtype=torch.float64), motion.local_rotations)  # fmt: skip
    path = tmp_path / "clip.bvh"
    write_bvh(motion, path)
    theirs = _bvhio_world_positions(path, list(range(motion.num_frames)))
    ours = motion.joints()
    sk = motion.skeleton
    checked = 0
    for j in non_end_site_joints(sk):
        name = sk.joint_names[j]
        assert (theirs[name] - ours[:, j]).abs().max() < 1e-4, name  # metres
        checked += 1
    assert checked == 64


def test_partial_channels_and_joint_positions(tmp_path: Path) -> None:
    text = BASE.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Yposition Zrotation Xrotation Zrotation"
    ).replace("0 0 0 0 0 0 10 20 30\n1 0 0 0 90 0 0 0 0", "0 0 0 0 0 0 0.7 10 20 30\n0 0 0 0 0 0 2 0 0 0")
    data = read_bvh_full(write_text(tmp_path, text))
    z, x = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
    want = (
        axis_angle_to_matrix(z * math.radians(10))
        @ axis_angle_to_matrix(x * math.radians(20))
        @ axis_angle_to_matrix(z * math.radians(30))
    )
    assert torch.allclose(data.local_rotations[0, 1], want, atol=1e-6)
    # a position channel on a non-root joint replaces that OFFSET component for the frame
    assert data.joint_translations is not None
    assert torch.allclose(data.joint_translations[:, 1], torch.tensor([[0.0, 0.7, 0.0], [0.0, 2.0, 0.0]]))
    assert torch.allclose(data.joints()[1, 1], torch.tensor([0.0, 2.0, 0.0]))  # the root is at 0 0 0
    # read_bvh keeps the offsets
    assert torch.allclose(read_bvh(tmp_path / "small.bvh").joints()[1, 1], torch.tensor([0.0, 0.5, 0.0]))


# (replace this, with that, the line number the error must name)
MALFORMED = {
    "missing closing brace": ("\t}\n}\nMOTION", "\t}\nMOTION", 15),
    "missing opening brace": ("JOINT Spine\n\t{\n", "JOINT Spine\n", 7),
    "bad offset number": ("OFFSET 0 0.5 0", "OFFSET 0 0.5x 0", 8),
    "unknown channel": ("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation", 9),
    "channel count": ("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation", 9),
    "value count": ("1 0 0 0 90 0 0 0 0", "1 0 0 0 90 0 0 0", 20),
    "bad frame number": ("10 20 30", "10 2o 30", 19),
    "NaN": ("1 0 0 0 90 0 0 0 0", "1 0 0 0 nan 0 0 0 0", 20),
    "frame count": ("Frames: 2", "Frames: 3", 17),
    "frame count word": ("Frames: 2", "Frames: two", 17),
    "frame time": ("Frame Time: 0.04", "Frame Time: -1", 18),
    "no MOTION": ("MOTION\nFrames: 2\nFrame Time: 0.04\n0 0 0 0 0 0 10 20 30\n1 0 0 0 90 0 0 0 0\n", "", 15),
    "second root": ("}\nMOTION", "}\nROOT Other\n{\n}\nMOTION", 16),
    "no offset": ("\t\tOFFSET 0 0.5 0\n", "", 6),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_files_name_file_and_line(tmp_path: Path, case: str) -> None:
    old, new, line = MALFORMED[case]
    assert old in BASE
    path = write_text(tmp_path, BASE.replace(old, new, 1), name="broken_file.bvh")
    with pytest.raises(MotionInputError) as info:
        read_bvh(path)
    message = str(info.value)
    assert "broken_file.bvh" in message
    assert f"line {line}:" in message, message


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MotionInputError, match="not found"):
        read_bvh(tmp_path / "nothing.bvh")


def test_skeleton_mismatch(tmp_path: Path) -> None:
    path = write_text(tmp_path, BASE)
    with pytest.raises(MotionInputError, match="joints"):
        read_bvh(path, skeleton=soma77())


# --- the Debian files ------------------------------------------------------------------------------


def test_read_cmu_01_01() -> None:
    data = read_bvh_full(debian_bvh("01_01.bvh"))
    sk = data.skeleton
    assert data.num_frames == 2752
    assert data.fps == 120.0
    assert sk.num_joints == 31 + 7
    assert sum(not e for e in data.end_sites) == 31
    for name in ("Hips", "LHipJoint", "LeftToeBase", "LowerBack", "Neck1", "LFingers", "LThumb", "RThumb"):
        assert name in sk.joint_names
    for end in ("Head_End", "LeftToeBase_End", "RightToeBase_End", "LFingers_End", "LThumb_End"):
        assert data.end_sites[sk.index(end)]
    assert data.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert data.values.shape == (2752, 6 + 30 * 3)
    motion = data.to_motion()
    joints = motion.joints()
    # frame 0 is a calibration pose: LeftUpLeg's Zrotation of -17 degrees turns the splayed rest
    # thigh (20 degrees off vertical) upright, which only holds with the right sign convention
    hip, knee = joints[0, sk.index("LeftUpLeg")], joints[0, sk.index("LeftLeg")]
    thigh = knee - hip
    assert abs(math.degrees(math.atan2(abs(float(thigh[0])), -float(thigh[1])))) < 4.0
    assert float(joints[..., 1].min()) > -1.0  # feet stay about on the floor (CMU units)


def test_cmu_round_trip_changes_nothing(tmp_path: Path) -> None:
    motion = read_bvh(debian_bvh("01_01.bvh")).slice(0, 400)
    for order in ("ZYX", "XZY"):
        write_bvh(motion, tmp_path / "again.bvh", order=order)
        back = read_bvh(tmp_path / "again.bvh")
        assert back.skeleton.joint_names == motion.skeleton.joint_names
        assert back.fps == 120.0
        assert (back.joints() - motion.joints()).abs().max() < 1e-4  # CMU units, written with %.6f


def test_boxing_extra_frame_line_warns() -> None:
    path = debian_bvh("Boxing_Toes.bvh")
    with pytest.warns(UserWarning, match="line 3199"):
        motion = read_bvh(path, scale=0.01)
    assert motion.num_frames == 3069
    assert motion.fps == 100.0
    assert motion.skeleton.num_joints == 21 + 5
    assert 1.6 < motion.skeleton.height() < 1.9  # centimetres in the file
