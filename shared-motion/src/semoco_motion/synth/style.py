"""Per-clip posture style: head, trunk, wrist, finger and idle-arm variety on top of the actions.

The action renderers move the upper body only where an action needs it and
otherwise hold the performer's relaxed stance, so without this layer every
clip stands with the same hanging arms, level head and straight back, while
real recordings turn and nod the head, bend and twist the back, rotate the
wrists and hold idle hands on the hips, crossed in front, up in a guard or
by the sides. A codec trained on the relaxed stance alone reconstructs such
motion as the relaxed stance.

:func:`add_posture_style` draws, per clip, from its own random stream:

* head (neck) and trunk (spine) angles: a constant offset per clip plus
  "glances", moves of 0.4 - 1.2 s between held values (minimum-jerk, so
  velocity and acceleration stay continuous); soft-limited to
  :data:`NECK_LIMIT` and :data:`SPINE_LIMIT`;
* wrist rotations the same way, per hand, within :data:`WRIST_LIMIT`;
* an idle arm pose per side (:data:`ARM_POSES`: by the sides, elbows bent,
  hands at the chest, a guard at the face, on the hips, arms crossed, hands
  behind the back) with its elbow pole and finger curl, jittered, changing
  every 1.5 - 4 s.

Actions keep their meaning: every channel is blended towards the style only
where the rendered action leaves it near the relaxed stance. How far a
channel is driven is its deviation from that stance (for an arm, of the
wrist target low-passed over 0.4 s, so that a walk's swing about the
relaxed hand does not count but a held pose does), mapped between a "free"
and a "driven" threshold and bounded from above by a smooth envelope
(:func:`~semoco_motion.synth.curves.upper_smooth`, radius 0.5 s), so the
style fades out over about a second before an action takes a channel over
and back in after it lets go: a wave keeps its waving arm, a punch both
arms, a jog its bent arms, a bow its back, "look around" its head turns.
Where an arm stays free during an action, the pose keeps the part of the
action's own arm motion it does not stop (:attr:`ArmPose.hold`): hands on
the hips stop a walk's arm swing, hanging or bent arms keep it. The idle arm poses also only change
while both arms are free (they run on a clock that stops while an action
drives an arm), so the other hand holds still while one hand waves.

``variety`` scales it all: 0 leaves the channels untouched (the generator's
first version, exactly), 1 is the default, above 1 exaggerates (angles stay
within the limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semoco_motion.synth.actions.performer import (
    ELBOW_DOWN,
    ELBOW_OUT,
    NEUTRAL_ELBOW,
    Performer,
    blend,
    hand_blend,
    hand_keyframes,
    neutral_hand,
    still,
)
from semoco_motion.synth.body import SHOULDER_IN_CHEST, Channels
from semoco_motion.synth.curves import FPS, gaussian_smooth, keyframes, upper_smooth
from semoco_motion.synth.steps import State, neutral_feet

#: soft limits of the head (total over Neck1, Neck2, Head): nod, roll, turn (radians)
NECK_LIMIT = np.array([0.4, 0.25, 0.6])
#: soft limits of the trunk (total over Spine1, Spine2, Chest): bend, side bend, twist. The twist
#: stays moderate: the shoulders' line is part of how the body's facing is read.
SPINE_LIMIT = np.array([0.3, 0.12, 0.25])
#: soft limits of the hand relative to the forearm: about the forearm axis (pronation), about the
#: rest pose's forward axis (flexion / extension) and about the palm normal (radial / ulnar deviation)
WRIST_LIMIT = np.array([0.8, 0.8, 0.35])
#: a channel is free below the first deviation from the relaxed stance and driven above the second
#: (radians; metres of wrist target for the arms): a walk's trunk twist leaves most of the style, a
#: punch's, a bow's or a head turn's none
NECK_DRIVE = np.array([[0.1, 0.3], [0.1, 0.3], [0.1, 0.35]])
SPINE_DRIVE = np.array([[0.08, 0.22], [0.03, 0.08], [0.12, 0.3]])
ARM_DRIVE = (0.05, 0.2)
ARM_SMOOTH = 0.4 * FPS
#: the drive envelope's radius: the style fades over about half a second around an action's use
DRIVE_RADIUS = 25


@dataclass(frozen=True)
class ArmPose:
    """An idle arm pose: wrist target and elbow pole in outward chest coordinates, finger curl.

    ``hand`` ``None`` is the performer's relaxed hanging hand; ``both`` poses (crossed arms,
    hands behind the back) are only ever taken with both arms at once.
    """

    name: str
    hand: tuple[float, float, float] | None
    elbow: tuple[float, float, float]
    curl: float
    weight: float
    #: how much of an action's own arm motion (a walk's swing) the pose stops: 0 carries it over
    hold: float
    both: bool = False


_S = SHOULDER_IN_CHEST
ARM_POSES: tuple[ArmPose, ...] = (
    ArmPose("sides", None, tuple(NEUTRAL_ELBOW), 0.3, 0.3, 0.0),
    ArmPose("bent", tuple(_S + np.array([0.02, -0.33, 0.22])), (0.3, -0.3, -1.0), 0.45, 0.14, 0.0),
    ArmPose("chest", (0.07, -0.02, 0.27), tuple(ELBOW_DOWN), 0.6, 0.1, 1.0),
    ArmPose("guard", tuple(_S + np.array([-0.06, 0.03, 0.26])), tuple(ELBOW_DOWN), 1.2, 0.16, 0.7),
    ArmPose("hips", (0.2, -0.3, -0.02), tuple(ELBOW_OUT), 0.35, 0.12, 1.0),
    ArmPose("crossed", (-0.11, -0.03, 0.21), (0.6, -1.0, -0.3), 0.4, 0.1, 1.0, both=True),
    ArmPose("behind", (0.07, -0.31, -0.16), (0.8, -0.3, -0.6), 0.45, 0.08, 1.0, both=True),
)
ARM_POSES_BY_NAME = {p.name: p for p in ARM_POSES}
_POSE_P = np.array([p.weight for p in ARM_POSES]) / sum(p.weight for p in ARM_POSES)


def style_rng(seed32: int, index: int) -> np.random.Generator:
    """The style's own stream of clip ``index``: drawing it leaves every other draw of the clip as it was."""
    return np.random.default_rng([seed32, 3, int(index)])


def add_posture_style(ch: Channels, perf: Performer, rng: np.random.Generator, variety: float = 1.0) -> dict:
    """Layer a drawn posture style over rendered channels, in place (see the module docstring).

    Args:
        ch: the clip's channels as rendered by the actions (``N`` frames).
        perf: the clip's performer (its relaxed stance is what "free" is measured against).
        rng: the style's random stream (:func:`style_rng`).
        variety: amount, >= 0; 0 leaves ``ch`` as it is and draws nothing.

    Returns:
        JSON-serialisable summary: ``variety`` and, when on, the idle arm poses taken per side.
    """
    if not variety >= 0.0 or not np.isfinite(variety):
        raise ValueError(f"variety must be a finite number >= 0, got {variety}")
    if variety == 0.0:
        return {"variety": 0.0}
    n = ch.num_frames
    rest = still(1, State(np.zeros(2), 0.0, neutral_feet(np.zeros(2), 0.0, perf.stance)), perf)
    free_neck = _free(ch.neck - rest.neck, NECK_DRIVE)  # [N, 3]
    free_spine = _free(ch.spine - rest.spine, SPINE_DRIVE)
    # an arm is driven by where the action holds the hand, not by a walk's swing about the relaxed
    # hand: the deviation is low-passed (0.4 s) before it is measured
    arm_motion = ch.hand - rest.hand  # [N, 2, 3]
    arm_dev = np.linalg.norm(gaussian_smooth(arm_motion, ARM_SMOOTH), axis=-1)  # [N, 2]
    free_arm = _free(arm_dev, np.array([ARM_DRIVE, ARM_DRIVE]))  # [N, 2]

    ch.neck += free_neck * _soft(variety * _glances(rng, n, NECK_LIMIT, (0.4, 1.0), (0.3, 1.8)), NECK_LIMIT)
    ch.spine += free_spine * _soft(
        variety * _glances(rng, n, SPINE_LIMIT, (0.7, 1.2), (0.8, 2.5)), SPINE_LIMIT
    )
    for side in (0, 1):
        wrist = _soft(variety * _glances(rng, n, WRIST_LIMIT, (0.4, 1.0), (0.3, 2.0)), WRIST_LIMIT)
        ch.wrist[:, side] += free_arm[:, side, None] * wrist

    # idle arm poses change only while both arms are free (style time stands still otherwise)
    clock = np.concatenate([[0.0], np.cumsum(np.min(free_arm, axis=1)[1:]) / FPS])
    hand, elbow, curl, hold, names = _arm_plan(rng, perf, clock)
    w = min(variety, 1.0) * free_arm
    # the pose's target keeps the part of the action's own arm motion that the pose does not stop
    target = hand + (1.0 - hold[..., None]) * arm_motion
    for side in (0, 1):
        ch.hand[:, side] = hand_blend(ch.hand[:, side], target[:, side], w[:, side])
        ch.elbow[:, side] = blend(ch.elbow[:, side], elbow[:, side], w[:, side])
        ch.curl[:, side] = blend(ch.curl[:, side], curl[:, side], w[:, side])
    return {"variety": float(variety), "arm_poses": names}


def _free(dev: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """``[N, C]`` weight, 1 where each channel stays near the relaxed stance and 0 where it is driven.

    ``dev`` is ``[N, C]`` deviations and ``drive`` ``[C, 2]`` the free / driven thresholds.
    """
    out = np.empty(dev.shape)
    for c in range(dev.shape[1]):
        lo, hi = drive[c]
        driven = np.clip((np.abs(dev[:, c]) - lo) / (hi - lo), 0.0, 1.0)
        # bounded from above and smooth: every hand-over between style and action takes about a second
        out[:, c] = 1.0 - np.minimum(upper_smooth(driven, DRIVE_RADIUS), 1.0)
    return out


def _soft(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Smooth saturation to ``(-limit, limit)`` (about the identity well inside)."""
    return limit * np.tanh(x / limit)


def _glances(
    rng: np.random.Generator,
    n: int,
    limit: np.ndarray,
    move: tuple[float, float],
    hold: tuple[float, float],
) -> np.ndarray:
    """``[N, C]`` held values joined by minimum-jerk moves: a per-clip offset plus varying targets.

    The offset is up to half the limit; how far the targets stray from it (the clip's "activity")
    is drawn per clip, so some performers fidget and some hold still.
    """
    seconds = n / FPS
    c = limit.shape[0]
    centre = rng.uniform(-0.5, 0.5, c) * limit
    activity = rng.uniform(0.15, 0.8)
    times = [0.0]
    values = [centre + activity * rng.uniform(-1.0, 1.0, c) * limit]
    while times[-1] < seconds:
        times.append(times[-1] + rng.uniform(*hold))
        values.append(values[-1])
        times.append(times[-1] + rng.uniform(*move))
        values.append(centre + activity * rng.uniform(-1.0, 1.0, c) * limit)
    return keyframes(np.arange(n) / FPS, times, np.stack(values))


def _arm_plan(
    rng: np.random.Generator, perf: Performer, clock: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[list[str]]]:
    """Idle arm poses along the style clock: wrist targets and poles ``[N, 2, 3]``, curls and holds
    ``[N, 2]`` (:attr:`ArmPose.hold`).

    Returns also the names of the poses taken, per key, ``[[left, right], ...]``.
    """
    times: list[float] = [0.0]
    keys = [_draw_pose(rng, perf)]
    while times[-1] < clock[-1]:
        times.append(times[-1] + rng.uniform(1.5, 4.0))
        keys.append(keys[-1])
        times.append(times[-1] + rng.uniform(0.7, 1.2))
        keys.append(_draw_pose(rng, perf))
    if len(times) == 1:  # no free time at all: hold the first pose
        times.append(1.0)
        keys.append(keys[0])
    hand = np.stack([hand_keyframes(clock, times, [k[0][s] for k in keys]) for s in (0, 1)], axis=1)
    elbow = keyframes(clock, times, np.stack([k[1] for k in keys]))
    curl = keyframes(clock, times, np.stack([k[2] for k in keys]))
    hold = keyframes(clock, times, np.stack([[ARM_POSES_BY_NAME[name].hold for name in k[3]] for k in keys]))
    # the poses actually reached: the first and every one whose move starts within the clip
    names = [keys[0][3]] + [keys[i][3] for i in range(2, len(keys), 2) if times[i - 1] < clock[-1]]
    return hand, elbow, curl, hold, names


def _draw_pose(rng: np.random.Generator, perf: Performer):
    """One key of both arms: ``(hand [2, 3], elbow [2, 3], curl [2], names [2])``, jittered."""
    first = ARM_POSES[int(rng.choice(len(ARM_POSES), p=_POSE_P))]
    if first.both or rng.random() < 0.5:
        poses = [first, first]
    else:
        second = first
        while second.both:
            second = ARM_POSES[int(rng.choice(len(ARM_POSES), p=_POSE_P))]
        poses = [first, second] if rng.random() < 0.5 else [second, first]
    hand = np.zeros((2, 3))
    elbow = np.zeros((2, 3))
    curl = np.zeros(2)
    # crossed arms: one forearm lies above and in front of the other
    upper = float(rng.choice([-1.0, 1.0]))
    for side, pose in enumerate(poses):
        base = neutral_hand(perf) if pose.hand is None else np.asarray(pose.hand)
        hand[side] = base + rng.normal(0.0, 0.02, 3)
        if pose.name == "crossed":
            hand[side] += (upper if side == 0 else -upper) * np.array([0.0, 0.025, 0.025])
        elbow[side] = np.asarray(pose.elbow) + rng.normal(0.0, 0.15, 3)
        base_curl = perf.curl if pose.name == "sides" else pose.curl
        curl[side] = np.clip(base_curl + rng.uniform(-0.25, 0.35), 0.02, 1.4)
    return hand, elbow, curl, [p.name for p in poses]


__all__ = [
    "ARM_POSES",
    "NECK_LIMIT",
    "SPINE_LIMIT",
    "WRIST_LIMIT",
    "ArmPose",
    "add_posture_style",
    "style_rng",
]
