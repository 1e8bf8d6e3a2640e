"""Importers for real data: AMASS npz, HumanML3D caption files and split lists, timelines and windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from semoco_motion import MotionInputError
from semoco_motion.canonical import standardize
from semoco_motion.io.amass import SMPL22_TO_SOMA77, read_amass, read_amass_soma77
from semoco_motion.io.humanml3d import (
    caption_segments,
    find_split_dir,
    parse_caption_line,
    read_caption_file,
    read_split_lists,
)
from semoco_motion.io.timeline import (
    Segment,
    cut_motion,
    find_timeline,
    fixed_windows,
    read_timeline,
    segment_frames,
)
from semoco_motion.skeleton import SMPL22_IN_SOMA77, smpl22, soma77

from ..conftest import random_motion


def _write_amass(
    path, frames=20, width=156, fps_key="mocap_framerate", root=(math.pi / 2, 0.0, 0.0), trans=None
):
    poses = np.zeros((frames, width))
    poses[:, :3] = root
    if trans is None:
        trans = np.zeros((frames, 3))
        trans[:, 2] = 0.9
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(10), **{fps_key: np.array(30.0)})


def _up(joints, a, b):
    v = joints[b] - joints[a]
    return float(v[1] / v.norm())


def test_amass_z_up_zero_pose_becomes_an_upright_soma77_motion(tmp_path):
    # in a z-up AMASS world, zero body pose + root orientation +90 deg about x is a person standing up
    path = tmp_path / "stand.npz"
    trans = np.zeros((20, 3))
    trans[:, 2] = 0.9 + np.linspace(0.0, 0.2, 20)  # rising along z-up
    _write_amass(path, trans=trans)
    smpl = read_amass(path)
    assert smpl.skeleton.name == "smpl22" and smpl.fps == 30.0 and smpl.num_frames == 20
    j = smpl.joints()[0]
    sk = smpl22()
    assert _up(j, sk.index("pelvis"), sk.index("head")) > 0.99
    assert float(smpl.root_translation[-1, 1] - smpl.root_translation[0, 1]) == pytest.approx(0.2, abs=1e-5)
    motion, report, info = read_amass_soma77(path)
    assert motion.skeleton.same_topology(soma77()) and motion.fps == 30.0
    assert info["body_model"] == "smplh" and info["betas_ignored"]
    assert report.mean_bone_direction_error_deg < 10.0
    js = motion.joints()[0]
    so = soma77()
    hips, head, foot = so.index("Hips"), so.index("Head"), so.index("LeftFoot")
    assert _up(js, hips, head) > 0.97 and _up(js, foot, hips) > 0.97
    assert float(js[head, 1]) > float(js[hips, 1]) > float(js[foot, 1])
    # standardised: floor at 0, standing upright, head about a body height above the floor
    canon, _ = standardize(motion)
    jc = canon.joints()
    assert float(jc[..., 1].min()) == pytest.approx(0.0, abs=1e-5)
    assert 1.3 < float(jc[0, head, 1]) < 1.9


def test_amass_variants_and_errors(tmp_path):
    for width, key in ((165, "mocap_frame_rate"), (66, "mocap_framerate")):
        _write_amass(tmp_path / f"w{width}.npz", width=width, fps_key=key)
        assert read_amass(tmp_path / f"w{width}.npz").num_frames == 20
    bad = tmp_path / "bad.npz"
    np.savez(bad, poses=np.zeros((5, 30)), trans=np.zeros((5, 3)), mocap_framerate=np.array(30.0))
    with pytest.raises(MotionInputError, match="66"):
        read_amass(bad)
    np.savez(bad, trans=np.zeros((5, 3)), mocap_framerate=np.array(30.0))
    with pytest.raises(MotionInputError, match="missing"):
        read_amass(bad)
    poses = np.zeros((5, 156))
    poses[2, 5] = np.nan
    np.savez(bad, poses=poses, trans=np.zeros((5, 3)), mocap_framerate=np.array(30.0))
    with pytest.raises(MotionInputError, match="NaN"):
        read_amass(bad)
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(MotionInputError, match="readable"):
        read_amass(tmp_path / "junk.npz")


def test_smpl22_joint_map_matches_the_reference_subset():
    so, sm = soma77(), smpl22()
    by_smpl = {v: k for k, v in SMPL22_TO_SOMA77.items()}
    assert len(by_smpl) == 22
    assert tuple(so.index(by_smpl[name]) for name in sm.joint_names) == SMPL22_IN_SOMA77


def test_humanml3d_lines_parse_into_separate_caption_pairs(tmp_path):
    c = parse_caption_line("a man walks.#a/DET man/NOUN walk/VERB#0.0#0.0", 1)
    assert c.caption == "a man walks." and c.tokens == ("a/DET", "man/NOUN", "walk/VERB") and c.whole
    c = parse_caption_line("he jumps #2 times#he/PRON#1.5#3.0", 2)
    assert c.caption == "he jumps #2 times" and (c.start_s, c.end_s) == (1.5, 3.0)
    assert parse_caption_line("waves#w/VERB#nan#nan", 3).whole
    assert parse_caption_line("just a caption", 4).whole
    assert parse_caption_line("   ", 5) is None
    with pytest.raises(MotionInputError, match=":7: invalid time range"):
        parse_caption_line("x#t#3.0#1.0", 7)
    path = tmp_path / "000001.txt"
    path.write_text(
        "a person walks.#a/DET#0.0#0.0\n"
        "someone walks forward.#s/PRON#0.0#0.0\n"
        "a person walks.#a/DET#0.0#0.0\n"  # repeated caption: one pair
        "a person waves.#a/DET#1.0#2.5\n"
        "bad#b#x#1.0\n"
        "a person waves twice.#a/DET#1.0#2.5\n"
    )
    errors: list = []
    lines = read_caption_file(path, errors)
    assert [e[0] for e in errors] == [5] and len(lines) == 5
    with pytest.raises(MotionInputError, match=":5:"):
        read_caption_file(path)
    segments = caption_segments(lines)
    assert segments == [
        Segment(0.0, None, ("a person walks.", "someone walks forward."), (), (1, 2)),
        Segment(1.0, 2.5, ("a person waves.", "a person waves twice."), (), (4, 6)),
    ]
    # pairs = captions: 4, over 2 motions
    assert sum(len(s.captions) for s in segments) == 4


def test_split_lists(tmp_path):
    texts = tmp_path / "HumanML3D" / "texts"
    texts.mkdir(parents=True)
    assert find_split_dir(texts) is None
    root = tmp_path / "HumanML3D"
    (root / "train.txt").write_text("000001\n000002\n")
    (root / "test.txt").write_text("000003\n")
    assert find_split_dir(texts) == root
    assert read_split_lists(root) == {"000001": "train", "000002": "train", "000003": "test"}
    one = tmp_path / "split.csv"
    one.write_text("name,split\nS1/a,train\nS2/c,validation\n")
    assert read_split_lists(one) == {"S1/a": "train", "S2/c": "val"}
    one.write_text("a,train\na,test\n")
    with pytest.raises(MotionInputError, match="both"):
        read_split_lists(one)
    one.write_text("a,holdout\n")
    with pytest.raises(MotionInputError, match="unknown split"):
        read_split_lists(one)


def test_timeline_files(tmp_path):
    csv = tmp_path / "take.csv"
    csv.write_text(
        "start,end,caption,action\n"
        '0.0,1.5,"a person walks, then stops",walk;stop\n'
        "0.0,1.5,someone walks and halts,walk\n"
        "1.5,3.0,a person sits,sit\n"
    )
    segs = read_timeline(csv)
    assert segs == [
        Segment(
            0.0, 1.5, ("a person walks, then stops", "someone walks and halts"), ("walk", "stop"), (2, 3)
        ),
        Segment(1.5, 3.0, ("a person sits",), ("sit",), (4,)),
    ]
    tsv = tmp_path / "other.tsv"
    tsv.write_text("0.5\t1.0\twaves\n2\t2.5\tbows\n")
    assert [(s.start_s, s.end_s, s.captions) for s in read_timeline(tsv)] == [
        (0.5, 1.0, ("waves",)),
        (2.0, 2.5, ("bows",)),
    ]
    (tmp_path / "bad.csv").write_text("1.0,0.5,backwards\n")
    with pytest.raises(MotionInputError, match="bad.csv:1"):
        read_timeline(tmp_path / "bad.csv")
    (tmp_path / "take.bvh").write_text("")
    assert find_timeline(tmp_path / "take.bvh", tmp_path) == csv
    assert find_timeline(tmp_path / "none.bvh", tmp_path) is None


def test_cutting_by_segments_and_fixed_windows():
    m = random_motion(101, fps=50.0)  # 2.0 s
    clip = cut_motion(m, Segment(0.5, 1.0, ("part",)))
    assert clip.num_frames == 26 and clip.captions == ["part"]  # frames 25 .. 50, both ends included
    assert torch.equal(clip.root_translation, m.root_translation[25:51])
    assert segment_frames(Segment(1.5, 9.0), 50.0, 101) == (75, 101)  # end clamped to the recording
    with pytest.raises(MotionInputError, match="frame"):
        cut_motion(m, Segment(5.0, 6.0))
    spans = [(s.start_s, s.end_s) for s in fixed_windows(10.0, 4.0, 1.0)]
    assert spans == [(0.0, 4.0), (3.0, 7.0), (6.0, 10.0)]
    spans = [(s.start_s, s.end_s) for s in fixed_windows(9.0, 4.0, 1.0)]
    assert spans == [(0.0, 4.0), (3.0, 7.0), (5.0, 9.0)]  # the last window ends at the recording's end
    assert fixed_windows(3.0, 4.0) == [Segment(0.0, None)]
    windows = [cut_motion(m, s) for s in fixed_windows(2.0, 0.8, 0.4)]
    assert [w.num_frames for w in windows] == [41, 41, 41, 41]
    with pytest.raises(MotionInputError):
        fixed_windows(10.0, 2.0, 2.0)
