import json

import numpy as np
import pytest

from semoco_motion import MotionInputError, Skeleton, get_skeleton, smpl22, soma77
from semoco_motion.skeleton import (
    CONTACT_JOINTS4,
    EVALUATOR30,
    KEY_JOINTS8,
    SMPL22_IN_SOMA77,
    joint_role,
)


def test_soma77_topology_matches_reference():
    sk = soma77()
    assert sk.num_joints == 77
    expect = {0: ("Hips", -1), 3: ("Chest", 2), 6: ("Head", 5), 8: ("Jaw", 6), 11: ("LeftShoulder", 3),
              14: ("LeftHand", 13), 15: ("LeftHandThumb1", 14), 18: ("LeftHandThumbEnd", 17),
              19: ("LeftHandIndex1", 14), 23: ("LeftHandIndexEnd", 22), 39: ("RightShoulder", 3),
              42: ("RightHand", 41), 43: ("RightHandThumb1", 42), 66: ("RightHandPinkyEnd", 65),
              67: ("LeftLeg", 0), 69: ("LeftFoot", 68), 71: ("LeftToeEnd", 70), 72: ("RightLeg", 0),
              76: ("RightToeEnd", 75)}  # fmt: skip
    for j, (name, parent) in expect.items():
        assert sk.joint_names[j] == name
        assert sk.parents[j] == parent


def test_soma77_template_is_a_standing_tpose():
    sk = soma77()
    pos = sk.rest_positions()
    assert sk.height() == pytest.approx(1.75, abs=1e-6)
    assert pos[:, 1].min() == pytest.approx(0.0, abs=1e-9)  # toes on the floor
    assert pos[sk.index("LeftHand"), 0] > 0.5 and pos[sk.index("RightHand"), 0] < -0.5  # left on +X
    assert pos[sk.index("LeftToeEnd"), 2] > pos[sk.index("LeftFoot"), 2]  # facing +Z
    assert np.allclose(pos[sk.index("LeftHand"), 1], pos[sk.index("LeftArm"), 1])  # arms horizontal


def test_subsets_and_roles():
    sk = soma77()
    assert len(SMPL22_IN_SOMA77) == 22 and len(EVALUATOR30) == 30
    assert joint_role(sk, "key") == KEY_JOINTS8
    assert joint_role(sk, "contact") == CONTACT_JOINTS4
    assert [sk.joint_names[j] for j in CONTACT_JOINTS4] == [
        "LeftFoot",
        "LeftToeBase",
        "RightFoot",
        "RightToeBase",
    ]
    assert len(joint_role(smpl22(), "key")) == 8


def test_json_round_trip_and_errors(tmp_path):
    sk = soma77()
    path = tmp_path / "sk.json"
    sk.save_json(path)
    back = get_skeleton(path)
    assert back.same_topology(sk) and np.allclose(back.offsets, sk.offsets)
    # parents by name are accepted
    data = {"name": "two", "joints": [{"name": "a", "parent": None, "offset": [0, 1, 0]},
                                      {"name": "b", "parent": "a", "offset": [0, 1, 0]}]}  # fmt: skip
    (tmp_path / "two.json").write_text(json.dumps(data))
    assert Skeleton.load_json(tmp_path / "two.json").parents == (-1, 0)
    (tmp_path / "bad.json").write_text('{"joints": [{"name": "a"}]}')
    with pytest.raises(MotionInputError, match="bad.json"):
        Skeleton.load_json(tmp_path / "bad.json")
    (tmp_path / "cyc.json").write_text(
        json.dumps(
            {
                "joints": [
                    {"name": "a", "parent": -1, "offset": [0, 0, 0]},
                    {"name": "b", "parent": 1, "offset": [0, 0, 0]},
                ]
            }
        )
    )
    with pytest.raises(MotionInputError, match="topological"):
        Skeleton.load_json(tmp_path / "cyc.json")
    with pytest.raises(MotionInputError, match="unknown skeleton"):
        get_skeleton("soma78")
    with pytest.raises(MotionInputError, match="no joint named"):
        sk.index("Tail")
