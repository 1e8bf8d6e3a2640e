import math

import pytest
import torch

from semoco_motion import Motion, MotionInputError, smpl22
from semoco_motion.canonical import canonicalize, facing_yaw, standardize
from semoco_motion.resample import resample
from semoco_motion.rotations import axis_angle_to_matrix, yaw_matrix
from semoco_motion.skeleton import joint_role
from semoco_motion.umr import (
    MIN_FRAMES,
    SOMA77_LAYOUT,
    UMRLayout,
    canonical_anchor,
    encode_umr,
    materialize_motion,
)

from ..conftest import assimp_file, random_motion


def test_layout_matches_reference():
    L = SOMA77_LAYOUT
    assert L.dim == 499 and L.anchor_dim == 465
    expect = {"root_delta_local": (0, 2), "root_delta_world": (2, 4), "root_height": (4, 5),
              "root_velocity_short": (5, 7), "root_velocity_long": (7, 9), "root_rotation": (9, 15),
              "joint_rotations": (15, 471), "key_displacements": (471, 495), "contacts": (495, 499)}  # fmt: skip
    assert {k: (s.start, s.stop) for k, s in L.slices().items()} == expect
    # any skeleton: 9 + 6 + 6(J-1) + 3K + 4
    assert UMRLayout.for_skeleton(smpl22()).dim == 9 + 6 + 6 * 21 + 3 * 8 + 4


def test_round_trip_reproduces_joints(motion):
    canon, _ = canonicalize(motion)
    clip = encode_umr(canon)
    assert clip.records.shape == (motion.num_frames - 1, 499) and clip.anchor.shape == (465,)
    back = materialize_motion(clip.records, clip.anchor, canon.skeleton)
    assert (back.joints() - canon.joints()).abs().max() < 1e-4


def test_channels_mean_what_the_table_says():
    m, _ = canonicalize(random_motion(n=60))
    clip = encode_umr(m)
    L, r, root = SOMA77_LAYOUT, clip.records, m.root_translation
    assert torch.allclose(r[:, L.root_delta_world], (root[1:] - root[:-1])[:, [0, 2]], atol=1e-6)
    assert torch.allclose(r[:, 4], root[1:, 1], atol=1e-6)
    # local displacement has the world displacement's length
    assert torch.allclose(r[:, 0:2].norm(dim=-1), r[:, 2:4].norm(dim=-1), atol=1e-6)
    # 0.2 s = 10 frames at 50 fps: mean velocity at frame 20 = (p20 - p10) / 0.2
    assert torch.allclose(r[19, 5:7], (root[20] - root[10])[[0, 2]] / 0.2, atol=1e-5)
    assert torch.allclose(r[29, 7:9], (root[30] - root[10])[[0, 2]] / 0.4, atol=1e-5)
    assert set(r[:, L.contacts].unique().tolist()) <= {0.0, 1.0}
    assert torch.allclose(clip.anchor[:3], root[0])


def test_contacts_follow_the_footskate_rule():
    sk = random_motion().skeleton
    n = 30
    rot = torch.eye(3).expand(n, 77, 3, 3).clone()
    root = torch.zeros(n, 3)
    root[:, 1] = sk.offsets[0, 1]
    # standing still: all four foot joints are in contact
    still = encode_umr(Motion(sk, 50.0, root, rot))
    assert still.records[:, SOMA77_LAYOUT.contacts].eq(1).all()
    # gliding at 0.5 m/s: speed above 0.15 m/s, no contact
    glide = root.clone()
    glide[:, 2] = torch.arange(n) * 0.01
    moving = encode_umr(Motion(sk, 50.0, glide, rot))
    assert moving.records[:, SOMA77_LAYOUT.contacts].eq(0).all()
    # lifted 0.2 m: above 0.12 m, no contact
    lifted = root.clone()
    lifted[:, 1] += 0.2
    assert encode_umr(Motion(sk, 50.0, lifted, rot)).records[:, SOMA77_LAYOUT.contacts].eq(0).all()


def test_cmu_round_trip():
    from semoco_motion.io.bvh import read_bvh
    from semoco_motion.retarget import get_joint_map, retarget_to_soma77

    src = read_bvh(assimp_file("01_01.bvh"))
    soma, _ = retarget_to_soma77(src, get_joint_map("cmu"))
    canon, _ = standardize(soma)
    clip = encode_umr(canon)
    back = materialize_motion(clip.records, clip.anchor, canon.skeleton)
    assert (back.joints() - canon.joints()).abs().max() < 1e-4


def test_canonicalisation():
    m = random_motion(n=50)
    canon, anchor = canonicalize(m)
    joints = canon.joints()
    assert joints[..., 1].min().abs() < 1e-6
    assert canon.root_translation[0, [0, 2]].abs().max() < 1e-6
    assert abs(float(facing_yaw(joints[0], joint_role(m.skeleton, "facing")))) < 1e-5
    # undoing the anchor puts the clip back in its world
    rot = yaw_matrix(torch.tensor(-anchor.yaw_rad))
    restored = canon.root_translation @ rot.T + torch.tensor(
        [anchor.origin_xz_m[0], anchor.floor_height_m, anchor.origin_xz_m[1]]
    )
    assert torch.allclose(restored, m.root_translation, atol=1e-5)


def test_resample_to_50fps():
    m = random_motion(n=121, fps=120.0)
    r = resample(m, 50.0)
    assert r.fps == 50.0 and r.num_frames == 51  # 1 s of motion
    # frame 25 of the output is t = 0.5 s = source frame 60 exactly
    assert torch.allclose(r.joints()[25], m.joints()[60], atol=1e-5)
    # midway frames interpolate rotations on the sphere (unit, orthonormal)
    eye = torch.eye(3).expand(77, 3, 3)
    assert torch.allclose(r.local_rotations[3] @ r.local_rotations[3].transpose(-1, -2), eye, atol=1e-5)


def test_rotated_copy_canonicalises_to_the_same_clip():
    m = random_motion(n=40)
    turn = yaw_matrix(torch.tensor(1.234))
    rotated = Motion(m.skeleton, m.fps, m.root_translation @ turn.T + torch.tensor([3.0, 0.5, -2.0]),
                     torch.cat([(turn @ m.local_rotations[:, 0])[:, None], m.local_rotations[:, 1:]], 1))  # fmt: skip
    a = encode_umr(canonicalize(m)[0]).records
    b = encode_umr(canonicalize(rotated)[0]).records
    assert (a - b).abs().max() < 1e-4


def test_bad_input():
    m = random_motion(n=MIN_FRAMES - 1)
    with pytest.raises(MotionInputError, match="too short"):
        encode_umr(m)
    with pytest.raises(MotionInputError, match="expected"):
        materialize_motion(torch.zeros(10, 498), torch.zeros(465), m.skeleton)
    bad = torch.zeros(10, 499)
    bad[3, 7] = math.nan
    with pytest.raises(MotionInputError, match="NaN"):
        materialize_motion(bad, torch.zeros(465), m.skeleton)
    with pytest.raises(MotionInputError, match="NaN"):
        rot = axis_angle_to_matrix(torch.zeros(10, 77, 3))
        Motion(m.skeleton, 50.0, torch.full((10, 3), math.inf), rot)


def test_canonical_anchor_is_a_standing_rest_pose():
    sk = random_motion().skeleton
    anchor = canonical_anchor(sk)
    L = SOMA77_LAYOUT
    records = torch.zeros(9, 499)
    records[:, L.root_height] = anchor[1]
    records[:, L.root_rotation.start :] = torch.cat([anchor[3:], torch.zeros(499 - 9 - 462)])
    joints = materialize_motion(records, anchor, sk).joints()
    assert joints[..., 1].min().abs() < 1e-5
    assert torch.allclose(joints[0], joints[-1])
    assert torch.allclose(joints[0, 0], torch.tensor([0.0, float(sk.offsets[0, 1]), 0.0]))
