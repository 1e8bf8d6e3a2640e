"""The performer (a recording session's style) and the relaxed stance every action family starts and ends in.

Also the blending helpers the families share: wrist targets moved on the shoulder's sphere
(:func:`hand_blend`, :func:`hand_keyframes`) and an arm pose ramped in by a weight (:func:`arm_pose`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from semoco_motion.synth.body import HIP_OFFSET, LEG_REACH, SHOULDER_IN_CHEST, STAND_HEIGHT, Channels
from semoco_motion.synth.curves import FPS, minjerk
from semoco_motion.synth.steps import LEFT, RIGHT, Stance, State

GRAVITY = 9.81
#: height of the hip joints relative to the root with a level pelvis (negative: below)
HIP_Y = float(HIP_OFFSET[0][1])
SIDES = ("left", "right")

# --- performer --------------------------------------------------------------------------


@dataclass
class Performer:
    """Per-"recording session" style shared by all clips of a group (metres, radians, factors)."""

    performer_id: int
    half_width: float
    toe_out: float
    posture: float
    head_pitch: float
    arm_out: float
    arm_swing: float
    speed: float
    cadence: float
    energy: float
    knee_soft: float
    curl: float

    @property
    def stance(self) -> Stance:
        return Stance(half_width=self.half_width, toe_out=self.toe_out)

    def to_dict(self) -> dict:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def draw_performer(seed: int, performer_id: int) -> Performer:
    """A performer's style, deterministic in ``(seed, performer_id)``."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 7919, int(performer_id)])
    return Performer(
        performer_id=int(performer_id),
        half_width=float(rng.uniform(0.085, 0.115)),
        toe_out=float(rng.uniform(0.04, 0.16)),
        posture=float(rng.uniform(-0.02, 0.08)),
        head_pitch=float(rng.uniform(-0.05, 0.08)),
        arm_out=float(rng.uniform(0.0, 0.04)),
        arm_swing=float(rng.uniform(0.75, 1.25)),
        speed=float(rng.uniform(0.9, 1.1)),
        cadence=float(rng.uniform(0.95, 1.05)),
        energy=float(rng.uniform(0.85, 1.15)),
        knee_soft=float(rng.uniform(0.0, 0.012)),
        curl=float(rng.uniform(0.15, 0.35)),
    )


# --- neutral channels -------------------------------------------------------------------

NEUTRAL_ELBOW = np.array([0.25, -0.1, -1.0])
ELBOW_OUT_DOWN = np.array([0.8, -1.0, -0.2])
ELBOW_DOWN = np.array([0.4, -1.0, -0.3])
ELBOW_OUT = np.array([1.0, -0.1, -0.4])


def frames(seconds: float) -> int:
    return max(2, round(seconds * FPS))


def neutral_hand(perf: Performer) -> np.ndarray:
    """Relaxed hanging wrist target, outward chest coordinates ``[3]``."""
    return SHOULDER_IN_CHEST + np.array([0.035 + perf.arm_out, -0.56, 0.035])


def neutral_height(perf: Performer) -> float:
    return STAND_HEIGHT - perf.knee_soft


def still(n: int, state: State, perf: Performer) -> Channels:
    """``n`` frames of relaxed standing at ``state`` (feet on its plants)."""
    toe = np.stack([np.tile(state.feet[s].toe, (n, 1)) for s in (LEFT, RIGHT)], axis=1)
    return Channels(
        root_xz=np.tile(state.root_xz, (n, 1)),
        heading=np.full(n, state.heading),
        height=np.full(n, neutral_height(perf)),
        shift=np.zeros((n, 3)),
        pelvis=np.zeros((n, 3)),
        spine=np.tile([perf.posture, 0.0, 0.0], (n, 1)),
        neck=np.tile([perf.head_pitch - 0.5 * perf.posture, 0.0, 0.0], (n, 1)),
        hand=np.tile(neutral_hand(perf), (n, 2, 1)),
        elbow=np.tile(NEUTRAL_ELBOW, (n, 2, 1)),
        wrist=np.zeros((n, 2, 3)),
        curl=np.full((n, 2), perf.curl),
        toe=toe,
        foot_yaw=np.tile([state.feet[0].yaw, state.feet[1].yaw], (n, 1)),
        foot_pitch=np.tile([state.feet[0].pitch, state.feet[1].pitch], (n, 1)),
        knee_out=np.zeros((n, 2)),
        knee_up=np.zeros((n, 2)),
        reach=np.full(n, LEG_REACH),
        planted=np.ones((n, 2), dtype=bool),
    )


def blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``a + (b - a) w`` with ``w`` ``[n]`` broadcast over trailing axes."""
    w = w.reshape(w.shape + (1,) * (np.ndim(a) - 1)) if np.ndim(a) > 1 else w
    return a + (b - a) * w


def hand_blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Blend wrist targets ``[n, 3]`` (or ``[3]``) about the shoulder: direction by slerp, distance linearly.

    A straight-line blend between, say, a hanging and a raised hand passes next
    to the shoulder and folds the elbow shut; moving on the shoulder's sphere
    keeps the arm's length and lets it swing like an arm.
    """
    n = w.shape[0]
    ra = np.broadcast_to(a - SHOULDER_IN_CHEST, (n, 3))
    rb = np.broadcast_to(b - SHOULDER_IN_CHEST, (n, 3))
    la = np.linalg.norm(ra, axis=-1, keepdims=True)
    lb = np.linalg.norm(rb, axis=-1, keepdims=True)
    ua, ub = ra / la, rb / lb
    cos = np.clip(np.sum(ua * ub, axis=-1, keepdims=True), -0.999, 1.0)
    omega = np.arccos(cos)
    sin = np.sin(omega)
    ww = w[:, None]
    near = sin < 1e-4
    k0 = np.where(near, 1.0 - ww, np.sin((1.0 - ww) * omega) / np.maximum(sin, 1e-4))
    k1 = np.where(near, ww, np.sin(ww * omega) / np.maximum(sin, 1e-4))
    u = k0 * ua + k1 * ub
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return SHOULDER_IN_CHEST + u * (la + (lb - la) * ww)


def hand_keyframes(t: np.ndarray, times: list[float], keys: list[np.ndarray]) -> np.ndarray:
    """Wrist targets ``[n, 3]`` through keys (minimum-jerk in time, :func:`hand_blend` in space)."""
    times_a = np.asarray(times, dtype=np.float64)
    keys_a = np.stack(keys)
    k = np.clip(np.searchsorted(times_a, t, side="right") - 1, 0, len(times_a) - 2)
    w = minjerk((t - times_a[k]) / np.maximum(times_a[k + 1] - times_a[k], 1e-9))
    return hand_blend(keys_a[k], keys_a[k + 1], w)


def time_axis(n: int) -> np.ndarray:
    return np.arange(n) / FPS


def arm_pose(ch: Channels, side: int, hand: np.ndarray, elbow: np.ndarray, w: np.ndarray) -> None:
    n = ch.num_frames
    hand = np.broadcast_to(hand, (n, 3))
    elbow = np.broadcast_to(elbow, (n, 3))
    ch.hand[:, side] = hand_blend(ch.hand[:, side], hand, w)
    ch.elbow[:, side] = blend(ch.elbow[:, side], elbow, w)
