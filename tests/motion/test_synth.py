"""The procedural text-paired corpus: determinism, coverage, captions, groups and plausibility.

Plausibility is measured on the synthesized data itself with the project's
own rules: contacts by :func:`semoco_motion.contacts.detect_foot_contacts`
(speed < 0.15 m/s and height < 0.12 m) on LeftFoot, LeftToeBase, RightFoot,
RightToeBase, FootSkate as the mean horizontal speed over those contacts.
"""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
import torch

from semoco_motion.contacts import detect_foot_contacts, joint_speeds
from semoco_motion.rotations import matrix_to_axis_angle
from semoco_motion.skeleton import CONTACT_JOINTS4, soma77
from semoco_motion.synth import ACTION_FAMILIES, SynthClip, synthesize_clip, synthesize_corpus
from semoco_motion.synth.captions import COUNT_WORDS, NUMBER_WORDS

FPS = 50.0
SK = soma77()
THIGH_LEN = float(np.linalg.norm(SK.offsets[68]))
SHIN_LEN = float(np.linalg.norm(SK.offsets[69]))
ANKLE_REST_HEIGHT = float(SK.rest_positions()[69, 1])  # ~0.068 m; the toe base rests at 0
FEET = ((69, 70), (74, 75))  # (ankle, toe base) per foot, left then right
SAMPLE_SEED, SAMPLE_SIZE = 0, 150


def foot_skate(positions: np.ndarray) -> tuple[float, int]:
    """(FootSkate in m/s, number of contact pairs), by the metrics package when it is there."""
    try:
        from semoco_motion.metrics import foot_skate_stats
    except ImportError:  # pragma: no cover - the metrics package is optional here
        feet = torch.as_tensor(positions[:, list(CONTACT_JOINTS4)])
        contact = detect_foot_contacts(feet, FPS)
        speed_xz = joint_speeds(feet * torch.tensor([1.0, 0.0, 1.0], dtype=feet.dtype), FPS)
        n = int(contact.sum())
        return (float(speed_xz[contact].sum()) / n if n else 0.0), n
    stats = foot_skate_stats(torch.as_tensor(positions), FPS)
    return stats.foot_skate_m_s, stats.num_contacts


@cache
def _sample() -> tuple[SynthClip, ...]:
    return tuple(synthesize_corpus(SAMPLE_SIZE, seed=SAMPLE_SEED))


@cache
def _family_clips() -> tuple[SynthClip, ...]:
    # every family alone, twice, with different performers and parameters
    return tuple(
        synthesize_clip(11, 7 * k + 3 * i, [fam]) for k, fam in enumerate(ACTION_FAMILIES) for i in (0, 1)
    )


# id -> (clip, positions); holding the clip keeps its id from being reused by another object
_POSITIONS: dict[int, tuple[SynthClip, np.ndarray]] = {}


def positions_of(clip: SynthClip) -> np.ndarray:
    """World joint positions ``[N, J, 3]`` by forward kinematics of the Motion (float64), cached."""
    key = id(clip)
    if key not in _POSITIONS:
        _POSITIONS[key] = (clip, clip.motion.to(torch.float64).joints().numpy())
    return _POSITIONS[key][1]


def plausibility(clip: SynthClip) -> dict[str, float]:
    """The plausibility numbers of one clip (see the module docstring)."""
    pos = positions_of(clip)
    local = clip.motion.local_rotations.to(torch.float64).numpy()
    feet = torch.as_tensor(pos[:, list(CONTACT_JOINTS4)])
    contact = detect_foot_contacts(feet, FPS).numpy()
    sole_err = 0.0
    for f, (ankle, toe) in enumerate(FEET):
        # the foot's lowest point: the toe base, or the heel (about the ankle's rest height below it)
        sole = np.minimum(pos[:, toe, 1], pos[:, ankle, 1] - ANKLE_REST_HEIGHT)
        on = contact[:, 2 * f] | contact[:, 2 * f + 1]
        if on.any():
            sole_err = max(sole_err, float(np.abs(sole[on]).max()))
    legs = [np.linalg.norm(pos[:, hip] - pos[:, ankle], axis=-1).max() for hip, ankle in ((67, 69), (72, 74))]
    knees = local[:, [68, 73]]
    knee_flex = np.degrees(np.arctan2(knees[..., 2, 1], knees[..., 1, 1]))
    knee_off_axis = np.abs(knees[..., 0, 1:]).max()
    left_elbow, right_elbow = local[:, 13], local[:, 41]
    elbow_flex = np.degrees(
        np.concatenate(
            [
                np.arctan2(-left_elbow[:, 0, 2], left_elbow[:, 0, 0]),
                np.arctan2(right_elbow[:, 0, 2], right_elbow[:, 0, 0]),
            ]
        )
    )
    elbow_off_axis = max(np.abs(left_elbow[:, 1, [0, 2]]).max(), np.abs(right_elbow[:, 1, [0, 2]]).max())
    # rotation angle from the trace (joint 0 is the world rotation of the root, any heading)
    trace = np.trace(local[:, 1:], axis1=-2, axis2=-1)
    angles = np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
    acc = np.linalg.norm(pos[2:] - 2 * pos[1:-1] + pos[:-2], axis=-1) * FPS**2
    transition_acc = 0.0
    for _, start, stop in clip.spans:
        for b in (start, stop):
            lo, hi = max(b - 4, 0), min(b + 3, acc.shape[0])
            if hi > lo:
                transition_acc = max(transition_acc, float(acc[lo:hi].max()))
    skate, contacts = foot_skate(pos)
    return {
        "foot_skate_m_s": skate,
        "contacts": contacts,
        "contact_height_err_m": sole_err,
        "min_height_m": float(pos[..., 1].min()),
        "leg_excess_m": float(max(legs) - (THIGH_LEN + SHIN_LEN)),
        "knee_flex_min_deg": float(knee_flex.min()),
        "knee_off_axis": float(knee_off_axis),
        "elbow_flex_min_deg": float(elbow_flex.min()),
        "elbow_off_axis": float(elbow_off_axis),
        "max_joint_angle_deg": float(angles.max()),
        "max_acc_m_s2": float(acc.max()),
        "transition_acc_m_s2": transition_acc,
    }


def check_plausible(clip: SynthClip) -> None:
    m = plausibility(clip)
    where = f"{clip.actions} ({clip.motion.source})"
    assert m["foot_skate_m_s"] < 0.05, (where, m)
    assert m["contact_height_err_m"] <= 0.02, (where, m)
    assert -0.01 <= m["min_height_m"] <= 0.01, (where, m)  # on the floor, never through it
    assert m["leg_excess_m"] <= 0.001, (where, m)
    assert m["knee_flex_min_deg"] >= 0.0 and m["knee_off_axis"] < 1e-4, (where, m)  # a hinge, one way
    assert m["elbow_flex_min_deg"] >= 0.0 and m["elbow_off_axis"] < 1e-4, (where, m)
    assert m["max_joint_angle_deg"] <= 170.0, (where, m)
    assert m["transition_acc_m_s2"] < 30.0, (where, m)  # joins at rest: no velocity jump
    assert m["max_acc_m_s2"] < 500.0, (where, m)  # no IK flips or pops anywhere


# --- determinism and API -----------------------------------------------------------------


def test_same_seed_and_index_give_identical_clips():
    a, b = synthesize_clip(5, 17), synthesize_clip(5, 17)
    assert torch.equal(a.motion.root_translation, b.motion.root_translation)
    assert torch.equal(a.motion.local_rotations, b.motion.local_rotations)
    assert a.captions == b.captions and a.actions == b.actions and a.group == b.group
    assert json.dumps(a.params, sort_keys=True) == json.dumps(b.params, sort_keys=True)


def test_different_index_or_seed_give_different_clips():
    a, b, c = synthesize_clip(5, 17), synthesize_clip(5, 18), synthesize_clip(6, 17)
    for other in (b, c):
        same_shape = other.motion.local_rotations.shape == a.motion.local_rotations.shape
        assert not (same_shape and torch.equal(other.motion.local_rotations, a.motion.local_rotations))
        assert other.captions != a.captions


def test_corpus_iterates_the_clips():
    clips = list(synthesize_corpus(3, seed=9, start=4))
    assert [c.params["index"] for c in clips] == [4, 5, 6]
    assert torch.equal(clips[1].motion.local_rotations, synthesize_clip(9, 5).motion.local_rotations)


def test_motion_fields_and_params():
    for clip in _sample()[:20]:
        m = clip.motion
        assert m.skeleton.same_topology(SK) and m.skeleton.name == "soma77"
        assert m.fps == FPS
        assert m.captions == clip.captions
        assert m.local_rotations.dtype == torch.float32
        assert 2.0 <= m.seconds <= 10.0
        params = json.loads(json.dumps(clip.params))  # JSON-serialisable
        assert [a["family"] for a in params["actions"]] == clip.actions
        assert params["num_frames"] == m.num_frames
        pos = positions_of(clip)
        # facing +Z at frame 0: up x ((right thigh - left thigh) + (right arm - left arm))
        across = (pos[0, 72] - pos[0, 67]) + (pos[0, 40] - pos[0, 12])
        facing = np.cross([0.0, 1.0, 0.0], across)
        assert facing[2] / np.linalg.norm(facing) > 0.98


def test_bad_arguments():
    with pytest.raises(ValueError):
        synthesize_clip(0, -1)
    with pytest.raises(ValueError):
        synthesize_clip(0, 0, ["moonwalk"])


# --- coverage, durations, groups, captions -------------------------------------------------------


def test_sample_covers_every_family_with_valid_durations():
    seen = {fam for clip in _sample() for fam in clip.actions}
    assert seen == set(ACTION_FAMILIES)
    assert len(ACTION_FAMILIES) >= 16
    for clip in _sample():
        assert 1 <= len(clip.actions) <= 3
        assert 2.0 <= clip.motion.seconds <= 10.0


def test_groups_are_shared_by_four_to_eight_clips():
    sizes: dict[str, int] = {}
    styles: dict[str, dict] = {}
    for clip in _sample()[:144]:  # six whole blocks of 24
        sizes[clip.group] = sizes.get(clip.group, 0) + 1
        style = styles.setdefault(clip.group, clip.params["performer"])
        assert clip.params["performer"] == style  # one performer per group
    assert all(4 <= s <= 8 for s in sizes.values()), sizes
    assert len(sizes) >= 144 // 8


def test_captions_are_distinct_paraphrases():
    for clip in _sample():
        assert len(clip.captions) >= 3
        assert len(set(clip.captions)) == len(clip.captions)
        assert all(len(c.split()) >= 3 and c.endswith(".") for c in clip.captions)


def _required_words(family: str, p: dict) -> list[tuple[str, ...]]:
    """Alternatives of which every caption of a single-action clip must contain one, per parameter."""
    req: list[tuple[str, ...]] = []
    side = p.get("hand") or p.get("foot") or p.get("knee") or p.get("direction") or p.get("arms")
    if side in ("left", "right"):
        req.append((side,))
    if family == "walk" and p["speed_class"] == "slow":
        req.append(("slow", "leisurely"))
    if family == "walk" and p["speed_class"] == "fast":
        req.append(("quick", "brisk", "fast", "hurr"))
    if family == "walk_backward":
        req.append(("backward",))
    if family == "raise_arms" and side == "both":
        req.append(("both", "arms"))
    if family == "punch" and p["hand"] == "alternate":
        req.append(("alternat", "one after the other", "in turn"))
    reps = p.get("claps") if family == "clap" else p.get("reps")
    counted = family in ("clap", "squat", "kick", "jump_forward", "jump_in_place") or (
        family == "punch" and p["hand"] != "alternate"
    )
    if counted and reps > 1:
        req.append((COUNT_WORDS[reps], NUMBER_WORDS[reps], "two times"))
    if family == "look_around":
        req.append(("left",))
        req.append(("right",))
    return req


def test_captions_name_the_distinguishing_parameters():
    for clip in _family_clips():
        (family,) = clip.actions
        p = clip.params["actions"][0]["params"]
        for words in _required_words(family, p):
            for caption in clip.captions:
                assert any(w in caption for w in words), (family, p, caption, words)


# --- plausibility ---------------------------------------------------------------------------------


@pytest.mark.parametrize("family", ACTION_FAMILIES)
def test_every_family_is_plausible(family):
    for clip in _family_clips():
        if clip.actions == [family]:
            check_plausible(clip)


def test_random_sample_is_plausible():
    skate_total, contacts_total = 0.0, 0
    for clip in _sample():
        check_plausible(clip)
        skate, n = foot_skate(positions_of(clip))
        skate_total += skate * n
        contacts_total += n
    assert contacts_total > 0
    assert skate_total / contacts_total < 0.02  # pooled over the sample


# --- semantics the text relies on ------------------------------------------------------------------


def _hand_motion(clip: SynthClip, joint: int) -> float:
    pos = positions_of(clip)
    rel = pos[:, joint] - pos[:, 3]  # relative to the chest
    return float(np.linalg.norm(np.diff(rel, axis=0), axis=-1).sum())


def test_wave_moves_the_named_hand():
    found = {"left": 0, "right": 0}
    for index in range(12):
        clip = synthesize_clip(21, index, ["wave"])
        hand = clip.params["actions"][0]["params"]["hand"]
        found[hand] += 1
        left, right = _hand_motion(clip, 14), _hand_motion(clip, 42)
        waving, other = (left, right) if hand == "left" else (right, left)
        assert waving > 4.0 * other, (hand, left, right)
    assert found["left"] and found["right"]


def _facing_yaw(pos: np.ndarray, frame: int) -> float:
    across = (pos[frame, 72] - pos[frame, 67]) + (pos[frame, 40] - pos[frame, 12])
    facing = np.cross([0.0, 1.0, 0.0], across)
    return float(np.arctan2(facing[0], facing[2]))


def test_directions_match_the_parameters():
    for index in range(4):
        walk = positions_of(synthesize_clip(3, index, ["walk"]))
        assert walk[-1, 0, 2] - walk[0, 0, 2] > 0.5  # forward is +Z
        back = positions_of(synthesize_clip(3, index, ["walk_backward"]))
        assert back[-1, 0, 2] - back[0, 0, 2] < -0.3
        side = synthesize_clip(3, index, ["side_step"])
        sign = 1.0 if side.params["actions"][0]["params"]["direction"] == "left" else -1.0
        sp = positions_of(side)
        assert sign * (sp[-1, 0, 0] - sp[0, 0, 0]) > 0.4  # the character's left is +X
        turn = synthesize_clip(3, index, ["turn"])
        tp = turn.params["actions"][0]["params"]
        yaw = _facing_yaw(positions_of(turn), -1)
        expected = np.radians(tp["angle_deg"]) * (1.0 if tp["direction"] == "left" else -1.0)
        assert abs(np.angle(np.exp(1j * (yaw - expected)))) < np.radians(15)


def test_speed_classes_are_ordered():
    def top_speed(family: str, index: int) -> float:
        root = positions_of(synthesize_clip(4, index, [family]))[:, 0, [0, 2]]
        return float(np.linalg.norm(root[25:] - root[:-25], axis=-1).max() / 0.5)  # over 0.5 s

    for index in range(3):
        assert top_speed("walk", index) < top_speed("jog", index) < top_speed("run", index)


def _unwrapped_facing(pos: np.ndarray) -> np.ndarray:
    return np.unwrap([_facing_yaw(pos, f) for f in range(pos.shape[0])])


def test_curves_and_spins_turn_the_named_way():
    for index in range(4):
        curve = synthesize_clip(8, index, ["walk_curve"])
        p = curve.params["actions"][0]["params"]
        yaw = _unwrapped_facing(positions_of(curve))
        sign = 1.0 if p["direction"] == "left" else -1.0  # turning left is a positive yaw
        assert abs((yaw[-1] - yaw[0]) - sign * np.radians(p["angle_deg"])) < np.radians(20), p
        spin = synthesize_clip(8, index, ["spin"])
        sign = 1.0 if spin.params["actions"][0]["params"]["direction"] == "left" else -1.0
        yaw = _unwrapped_facing(positions_of(spin))
        assert abs((yaw[-1] - yaw[0]) - sign * 2 * np.pi) < np.radians(20)


@pytest.mark.parametrize(
    ("family", "key", "joints", "measure"),
    [
        # the punching hand reaches furthest in front of the chest (the character faces +Z)
        ("punch", "hand", (14, 42), lambda pos, j: (pos[:, j, 2] - pos[:, 3, 2]).max()),
        ("raise_arms", "arms", (14, 42), lambda pos, j: pos[:, j, 1].max()),
        ("kick", "foot", (69, 74), lambda pos, j: pos[:, j, 1].max()),
        ("kneel", "knee", (68, 73), lambda pos, j: -pos[:, j, 1].min()),  # that knee goes to the floor
    ],
)
def test_left_and_right_variants_use_the_named_limb(family, key, joints, measure):
    seen = set()
    for index in range(16):
        clip = synthesize_clip(13, index, [family])
        side = clip.params["actions"][0]["params"][key]
        if side not in ("left", "right"):
            continue
        seen.add(side)
        pos = positions_of(clip)
        named, other = joints if side == "left" else joints[::-1]
        assert measure(pos, named) > measure(pos, other) + 0.15, (family, side)
    assert seen == {"left", "right"}


# --- posture style (variety) ------------------------------------------------------------------------

# (seed, index, families) -> (frames, sum |local rotations|, frame-weighted sum of local rotations,
# sum of root translations) of the clips of semoco-synth/1, recorded before the posture style existed
VERSION_1 = {
    (0, 0, None): (463, 117205.69439420487, 23892945.65430346, 420.24486461077277),
    (0, 1, None): (261, 65083.54093482031, 7619764.863703223, 248.05240053071157),
    (5, 17, None): (340, 85583.45219306946, 12988540.811723594, 323.06502902228794),
    (11, 3, ("wave",)): (160, 40518.89191060567, 2848608.1004643594, 152.6135324171901),
    (2, 40, ("look_around",)): (183, 45769.05647544987, 3754781.8030941207, 174.32523078650047),
}


def test_variety_zero_reproduces_version_1():
    for (seed, index, families), expected in VERSION_1.items():
        fam = list(families) if families else None
        clip = synthesize_clip(seed, index, fam, variety=0.0)
        local = clip.motion.local_rotations.double().numpy()
        root = clip.motion.root_translation.double().numpy()
        frames = np.arange(local.shape[0])[:, None, None, None]
        got = (local.shape[0], np.abs(local).sum(), (local * frames).sum(), root.sum())
        assert got[0] == expected[0]
        np.testing.assert_allclose(got[1:], expected[1:], rtol=1e-9)
        # the style has its own random stream: plan and captions are the same with it on
        styled = synthesize_clip(seed, index, fam)
        assert styled.captions == clip.captions and styled.spans == clip.spans
        assert not torch.equal(styled.motion.local_rotations, clip.motion.local_rotations)


def test_variety_must_be_a_non_negative_number():
    for bad in (-0.5, float("nan")):
        with pytest.raises(ValueError):
            synthesize_clip(0, 0, variety=bad)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Axis-angle vectors ``[..., 3]`` of rotation matrices ``[..., 3, 3]``."""
    return matrix_to_axis_angle(torch.from_numpy(r)).numpy()


def posture_angles(clip: SynthClip) -> dict[str, np.ndarray]:
    """Per-frame posture angles: neck + head and spine (axis-angle of the chained joints, ``[N, 3]``),
    both wrists (``[2N, 3]``, the right mirrored) and both elbows' flexion (``[2N, 1]``), radians."""
    local = clip.motion.local_rotations.double().numpy()
    neck = local[:, 4] @ local[:, 5] @ local[:, 6]
    spine = local[:, 1] @ local[:, 2] @ local[:, 3]
    mirror = np.array([1.0, -1.0, -1.0])
    wrist = np.concatenate([_rotvec(local[:, 14]), _rotvec(local[:, 42]) * mirror])
    elbow = np.linalg.norm(np.concatenate([_rotvec(local[:, 13]), _rotvec(local[:, 41])]), axis=-1)
    return {"neck": _rotvec(neck), "spine": _rotvec(spine), "wrist": wrist, "elbow": elbow[:, None]}


def posture_spread(clips) -> dict[str, float]:
    """How much the sample's postures differ between clips: the standard deviation over clips of each
    clip's mean angles, averaged over the components (radians)."""
    means: dict[str, list[np.ndarray]] = {}
    for clip in clips:
        for name, angles in posture_angles(clip).items():
            means.setdefault(name, []).append(angles.mean(axis=0))
    return {name: float(np.stack(v).std(axis=0).mean()) for name, v in means.items()}


def test_variety_spreads_the_postures():
    plain = posture_spread(synthesize_corpus(60, seed=SAMPLE_SEED, variety=0.0))
    styled = posture_spread(_sample()[:60])
    # measured on these 60 clips: neck 4.0x, spine 3.0x, wrist 15x, elbow 1.5x
    factors = {"neck": 3.0, "spine": 2.0, "wrist": 5.0, "elbow": 1.3}
    for name, factor in factors.items():
        assert styled[name] > factor * plain[name], (name, plain, styled)


def _head_yaw(clip: SynthClip) -> np.ndarray:
    """``[N]`` yaw of the head relative to the chest (positive: turned to the character's left)."""
    local = clip.motion.local_rotations.double().numpy()
    forward = (local[:, 4] @ local[:, 5] @ local[:, 6])[:, :, 2]
    return np.arctan2(forward[:, 0], forward[:, 2])


def test_styled_actions_keep_their_defining_motion():
    for index in range(8):
        # a wave raises the named hand above the shoulder, a high wave above the head
        wave = synthesize_clip(17, index, ["wave"])
        p = wave.params["actions"][0]["params"]
        pos = positions_of(wave)
        hand = 14 if p["hand"] == "left" else 42
        level = pos[:, 6, 1] if p["high"] else pos[:, 12 if p["hand"] == "left" else 40, 1]
        assert (pos[:, hand, 1] - level).max() > 0.05, p
        # looking around turns the head to the named side first, then to the other, most of the way
        look = synthesize_clip(17, index, ["look_around"])
        p = look.params["actions"][0]["params"]
        yaw = _head_yaw(look)
        first = 1.0 if p["first"] == "left" else -1.0
        angle = np.radians(p["angle_deg"])
        assert (first * yaw).max() > 0.75 * angle and (-first * yaw).max() > 0.75 * angle, p
        assert first * yaw[int(np.argmax(np.abs(yaw) > 0.5 * angle))] > 0, p
        # a bow brings the head forward of the hips as far as without the style
        bow = synthesize_clip(17, index, ["bow"])
        plain = synthesize_clip(17, index, ["bow"], variety=0.0)
        reach = [float((positions_of(c)[:, 6, 2] - positions_of(c)[:, 0, 2]).max()) for c in (bow, plain)]
        assert reach[0] > 0.9 * reach[1], reach
        # clapping hands meet
        clap = positions_of(synthesize_clip(17, index, ["clap"]))
        assert np.linalg.norm(clap[:, 14] - clap[:, 42], axis=-1).min() < 0.12


def test_idle_arms_take_varied_poses():
    seen = {name for clip in _sample() for key in clip.params["style"]["arm_poses"] for name in key}
    assert seen == {"sides", "bent", "chest", "guard", "hips", "crossed", "behind"}
