"""Action families: parameter draws and renderers.

Each family has a ``draw`` that samples its parameters (a JSON-serialisable
dict with a ``duration`` in seconds) and a ``render`` that turns a start
:class:`~semoco_motion.synth.steps.State`, a :class:`Performer` and those
parameters into the segment's :class:`~semoco_motion.synth.body.Channels`
plus the end state. Renderers are deterministic given their parameters.

Every segment starts and ends in the performer's relaxed stance at rest
(zero velocity, upper body neutral), except the sitting and kneeling
variants that end seated / kneeling (only ever drawn as a clip's last
action) or start seated (only ever the first). Deviations from neutral ramp
in and out with minimum-jerk envelopes, so segments placed end to end join
with continuous positions, velocities and accelerations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from semoco_motion.synth.body import (
    ANKLE_TO_TOE,
    HIP_OFFSET,
    L_FOREARM,
    L_SHIN,
    L_THIGH,
    LEG_REACH,
    SHOULDER_IN_CHEST,
    STAND_HEIGHT,
    Channels,
)
from semoco_motion.synth.curves import (
    FPS,
    apply,
    bump,
    gaussian_smooth,
    heading_vectors,
    hermite,
    keyframes,
    minjerk,
    rot_x,
    smoothstep,
    window,
)
from semoco_motion.synth.steps import (
    LEFT,
    RIGHT,
    Gait,
    Plant,
    Stance,
    State,
    Swing,
    feet_from_swings,
    foot_ground_centroid,
    gait_swings,
    integrate_path,
    neutral_feet,
    plant_at,
    speed_profile,
)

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


def _blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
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


def _time(n: int) -> np.ndarray:
    return np.arange(n) / FPS


# --- locomotion -------------------------------------------------------------------------


def _walk_gait(speed: float, perf: Performer) -> Gait:
    # cadence rises with speed (about 1.65 Hz slow to 2.1 Hz fast), step length follows
    freq = (1.55 + 0.38 * speed) * perf.cadence
    return Gait(
        step_freq=freq,
        stance=0.62,
        clearance=0.065,
        peak=0.45,
        heel_off=0.9,
        heel_strike=0.14,
        bob=0.02,
        crouch=0.04,
        lean=0.03 + 0.02 * speed,
        spine_lean=0.02,
        arm_swing=0.3 * perf.arm_swing,
        arm_bend=0.1,
        sway=0.022,
        twist=0.2,
    )


def _jog_gait(speed: float, perf: Performer) -> Gait:
    return Gait(
        step_freq=(2.45 + 0.1 * speed) * perf.cadence,
        stance=0.42,
        clearance=0.2,
        peak=0.38,
        heel_off=0.85,
        heel_strike=0.1,
        bob=0.025,
        crouch=0.06,
        lean=0.1,
        spine_lean=0.04,
        arm_swing=0.2 * perf.arm_swing,
        arm_bend=0.8,
        sway=0.012,
        twist=0.15,
    )


def _run_gait(speed: float, perf: Performer) -> Gait:
    return Gait(
        step_freq=(2.45 + 0.13 * speed) * perf.cadence,
        stance=0.34,
        clearance=0.32,
        peak=0.35,
        heel_off=0.9,
        heel_strike=0.08,
        bob=0.03,
        crouch=0.07,
        lean=0.16,
        spine_lean=0.06,
        arm_swing=0.19 * perf.arm_swing,
        arm_bend=1.0,
        sway=0.008,
        twist=0.12,
    )


def _locomotion(
    state: State,
    perf: Performer,
    duration: float,
    speed: float,
    direction: tuple[float, float],
    gait: Gait,
    first_side: int,
    turn: float = 0.0,
    curve: bool = False,
    ramp: float = 0.7,
    steps: int | None = None,
    intensity_rise: float | None = None,
    curve_start: float = 0.0,
) -> tuple[Channels, State]:
    """A gait segment: root path from a speed profile (and a turn), swings from the footstep planner.

    Args:
        direction: travel direction in the body frame (left, forward), unit length.
        turn: total heading change (radians, positive = left): along the distance for ``curve``,
            over time otherwise (turning in place when ``speed`` is 0).
        intensity_rise: when given, the gait posture (crouch, lean, bent arms) follows a time envelope
            with this rise (seconds) instead of the speed.
        curve_start: for ``curve``, the fraction of the distance walked straight before the bend
            (which then eases in and out); 0 for a constant curvature.
    """
    n = frames(duration)
    t = _time(n)
    ch = still(n, state, perf)
    tail = 0.14
    sp = speed_profile(n, speed, ramp, ramp, lead=0.0, tail=tail)
    if curve and speed > 0:
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) / FPS)])
        u = dist / max(dist[-1], 1e-9)
        if curve_start > 0:
            u = minjerk((u - curve_start) / (1.0 - curve_start))
        heading = state.heading + turn * u
    elif turn != 0.0:
        heading = state.heading + turn * minjerk((t - 0.05) / (duration - 0.05 - tail - 0.05))
    else:
        heading = np.full(n, state.heading)
    xz = integrate_path(state.root_xz, heading, sp, direction)
    swings = gait_swings(xz, heading, gait, perf.stance, first_side, lead=0.25, start_heel=0.2, steps=steps)
    toe, yaw, pitch, planted = feet_from_swings(n, state.feet, swings, root_xz=xz)
    ch.root_xz, ch.heading = xz, heading
    ch.toe, ch.foot_yaw, ch.foot_pitch, ch.planted = toe, yaw, pitch, planted
    # gait intensity: the speed fraction for travel, a time envelope for turning on the spot
    if intensity_rise is not None:
        g = window(t, 0.0, duration, intensity_rise)
    else:
        g = sp / speed if speed > 0 else window(t, 0.0, duration, 0.35)
    _gait_body(ch, perf, gait, g, heading)
    end = State(xz[-1].copy(), float(heading[-1]), _last_plants(swings, state))
    return ch, end


def _last_plants(swings: list[Swing], state: State) -> list[Plant]:
    last = [state.feet[0].copy(), state.feet[1].copy()]
    for sw in sorted(swings, key=lambda s: s.t1):
        last[sw.side] = sw.target.copy()
    return last


def _gait_body(ch: Channels, perf: Performer, gait: Gait, g: np.ndarray, heading: np.ndarray) -> None:
    """Pelvis bob, sway, roll and twist, trunk lean and arm swing that follow the planned feet."""
    count = gaussian_smooth(ch.planted.sum(axis=1).astype(np.float64), 2.5)
    ch.reach = ch.reach - gait.knee_margin * g
    # fewer feet on the ground -> higher pelvis (walking peaks in single support, running in flight)
    ch.height = ch.height - gait.crouch * g + gait.bob * (2.0 - count) * np.clip(g * 1.5, 0, 1)
    support = gaussian_smooth((ch.planted[:, 0].astype(float) - ch.planted[:, 1].astype(float)), 4.0)
    ch.shift[:, 0] += gait.sway * support * g
    ch.pelvis[:, 1] += 0.05 * support * g
    fwd, _ = heading_vectors(heading)
    toe_xz = ch.toe[:, :, [0, 2]]
    diff = np.sum((toe_xz[:, 1] - toe_xz[:, 0]) * fwd, axis=-1)  # right foot ahead of left, metres
    ch.pelvis[:, 2] += -gait.twist * diff
    ch.spine[:, 2] += 1.5 * gait.twist * diff
    ch.pelvis[:, 0] += gait.lean * g
    ch.spine[:, 0] += gait.spine_lean * g
    bent = SHOULDER_IN_CHEST + np.array([0.02, -0.33, 0.22])
    hang = neutral_hand(perf)
    base = hand_blend(hang, bent, gait.arm_bend * g)
    for side, sgn in ((LEFT, 1.0), (RIGHT, -1.0)):
        # arms swing against the legs: the left hand leads when the right foot does
        z = sgn * gait.arm_swing * diff
        target = base.copy()
        target[:, 2] += z
        target[:, 1] += 0.45 * z * z + 0.1 * np.maximum(z, 0.0) * (1.0 - gait.arm_bend)
        target[:, 0] -= 0.2 * np.maximum(z, 0.0) * gait.arm_bend
        ch.hand[:, side] = target


def _draw_speed(rng: np.random.Generator, classes: dict[str, tuple[float, float]], probs=None):
    names = list(classes)
    name = str(rng.choice(names, p=probs))
    lo, hi = classes[name]
    return name, float(rng.uniform(lo, hi))


WALK_SPEEDS = {"slow": (0.65, 0.95), "normal": (1.05, 1.35), "fast": (1.45, 1.7)}


def draw_walk(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    speed_class, v = _draw_speed(rng, WALK_SPEEDS)
    return {
        "speed_class": speed_class,
        "speed": v * perf.speed,
        "duration": float(rng.uniform(2.4, 4.6)),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_walk(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    gait = _walk_gait(p["speed"], perf)
    return _locomotion(state, perf, p["duration"], p["speed"], (0.0, 1.0), gait, SIDES.index(p["first_foot"]))


def draw_jog(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return {
        "speed": float(rng.uniform(2.1, 2.7)) * perf.speed,
        "duration": float(rng.uniform(2.4, 4.2)),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_jog(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    gait = _jog_gait(p["speed"], perf)
    return _locomotion(
        state, perf, p["duration"], p["speed"], (0.0, 1.0), gait, SIDES.index(p["first_foot"]), ramp=0.9
    )


def draw_run(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return {
        "speed": float(rng.uniform(3.0, 3.8)) * perf.speed,
        "duration": float(rng.uniform(2.6, 4.2)),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_run(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    gait = _run_gait(p["speed"], perf)
    return _locomotion(
        state, perf, p["duration"], p["speed"], (0.0, 1.0), gait, SIDES.index(p["first_foot"]), ramp=1.1
    )


def draw_walk_backward(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    speed_class, v = _draw_speed(rng, {"slow": (0.45, 0.65), "normal": (0.75, 1.0)})
    return {
        "speed_class": speed_class,
        "speed": v * perf.speed,
        "duration": float(rng.uniform(2.2, 4.0)),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_walk_backward(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    gait = _walk_gait(p["speed"], perf)
    gait.step_freq = (1.55 + 0.3 * p["speed"]) * perf.cadence
    gait.heel_off, gait.heel_strike, gait.lean = 0.3, 0.0, -0.03
    gait.arm_swing *= 0.6
    gait.plant_phase = 0.5
    return _locomotion(
        state, perf, p["duration"], p["speed"], (0.0, -1.0), gait, SIDES.index(p["first_foot"])
    )


def draw_crouch_walk(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return {
        "speed": float(rng.uniform(0.45, 0.75)) * perf.speed,
        "duration": float(rng.uniform(2.6, 4.4)),
        "depth": float(rng.uniform(0.2, 0.28)),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_crouch_walk(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    gait = _walk_gait(p["speed"], perf)
    gait.step_freq = 1.55 * perf.cadence
    gait.stance = 0.68
    gait.clearance = 0.06
    gait.heel_off, gait.heel_strike = 0.3, 0.05
    gait.crouch = p["depth"]
    gait.bob = 0.01
    gait.lean, gait.spine_lean = 0.45, 0.3
    gait.arm_bend, gait.arm_swing = 0.75, 0.18
    gait.plant_phase = 0.5
    n = frames(p["duration"])
    # the body crouches before the first step and rises after the last one
    ch, end = _locomotion(
        state,
        perf,
        p["duration"],
        p["speed"],
        (0.0, 1.0),
        gait,
        SIDES.index(p["first_foot"]),
        ramp=0.8,
        intensity_rise=0.6,
    )
    env = window(_time(n), 0.0, p["duration"], 0.6)
    ch.neck[:, 0] -= 0.35 * env
    ch.knee_out[:] = 0.12 * env[:, None]
    return ch, end


def draw_side_step(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    steps = int(rng.integers(2, 5))
    period = float(rng.uniform(0.62, 0.85))
    return {
        "direction": SIDES[int(rng.integers(2))],
        "steps": steps,
        "step_width": float(rng.uniform(0.24, 0.38)),
        "period": period,
        "duration": 0.25 + steps * period + 0.35,
    }


def render_side_step(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    period = p["period"]
    k = p["steps"]
    lead_t = 0.25
    duration = p["duration"]
    n = frames(duration)
    ch = still(n, state, perf)
    lead = LEFT if p["direction"] == "left" else RIGHT
    trail = 1 - lead
    sgn = 1.0 if lead == LEFT else -1.0
    _, left = heading_vectors(np.asarray(state.heading))
    swings = []
    for i in range(k):
        t0 = lead_t + i * period
        offset = state.root_xz + sgn * (i + 1) * p["step_width"] * left
        for side, a, b in ((lead, 0.0, 0.42), (trail, 0.48, 0.9)):
            swings.append(
                Swing(
                    side=side,
                    t0=t0 + a * period,
                    t1=t0 + b * period,
                    target=plant_at(offset, state.heading, side, perf.stance),
                    clearance=0.05,
                    heel_off=0.2,
                    heel_time=0.1,
                    heel_strike=0.0,
                )
            )
    toe, yaw, pitch, planted = feet_from_swings(n, state.feet, swings)
    ch.toe, ch.foot_yaw, ch.foot_pitch, ch.planted = toe, yaw, pitch, planted
    # the pelvis rides between the feet, a little ahead of the trailing foot's catch-up
    ch.root_xz = gaussian_smooth(foot_ground_centroid(toe, yaw), 0.1 * FPS)
    env = window(_time(n), 0.0, duration, 0.4)
    ch.height = ch.height - 0.03 * env
    ch.spine[:, 1] += -0.04 * sgn * env
    end_root = state.root_xz + sgn * k * p["step_width"] * left
    end = State(end_root, state.heading, neutral_feet(end_root, state.heading, perf.stance))
    return ch, end


def draw_turn(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    angle = float(rng.choice([90.0, 90.0, 135.0, 180.0]))
    return {
        "direction": SIDES[int(rng.integers(2))],
        "angle_deg": angle,
        "duration": float(0.9 + angle / 180.0 * rng.uniform(0.9, 1.3)),
    }


def render_turn(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    sgn = 1.0 if p["direction"] == "left" else -1.0
    gait = _walk_gait(0.8, perf)
    gait.clearance, gait.heel_off, gait.heel_strike = 0.045, 0.25, 0.0
    gait.arm_swing, gait.bob, gait.crouch = 0.0, 0.01, 0.02
    steps = int(np.ceil(p["angle_deg"] / 50.0)) + 1
    lead = LEFT if sgn > 0 else RIGHT
    return _locomotion(
        state,
        perf,
        p["duration"],
        0.0,
        (0.0, 1.0),
        gait,
        lead,
        turn=np.radians(p["angle_deg"]) * sgn,
        steps=steps,
    )


def draw_spin(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return {"direction": SIDES[int(rng.integers(2))], "duration": float(rng.uniform(1.8, 2.4))}


def render_spin(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    sgn = 1.0 if p["direction"] == "left" else -1.0
    gait = _walk_gait(1.0, perf)
    gait.clearance, gait.heel_off, gait.heel_strike, gait.stance = 0.05, 0.35, 0.0, 0.55
    gait.arm_swing, gait.bob, gait.crouch = 0.0, 0.01, 0.03
    lead = LEFT if sgn > 0 else RIGHT
    ch, end = _locomotion(
        state, perf, p["duration"], 0.0, (0.0, 1.0), gait, lead, turn=2 * np.pi * sgn, steps=8
    )
    env = window(_time(ch.num_frames), 0.0, p["duration"], 0.45)
    out = SHOULDER_IN_CHEST + np.array([0.38, -0.32, 0.05])
    for side in (LEFT, RIGHT):
        ch.hand[:, side] = hand_blend(ch.hand[:, side], out, env)
        ch.elbow[:, side] = _blend(ch.elbow[:, side], np.tile(ELBOW_DOWN, (ch.num_frames, 1)), env)
    ch.neck[:, 2] += 0.25 * sgn * env
    return ch, end


def draw_walk_curve(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    shape = str(rng.choice(["quarter", "half", "circle"], p=[0.35, 0.3, 0.35]))
    angle = {"quarter": 90.0, "half": 180.0, "circle": 360.0}[shape]
    radius = float(rng.uniform(1.2, 2.2) if shape == "quarter" else rng.uniform(0.75, 1.15))
    speed = float(rng.uniform(0.95, 1.3)) * perf.speed
    length = np.radians(angle) * radius
    # a quarter turn starts with a straight stretch, so that it reads as "walks forward and curves"
    lead_in = float(rng.uniform(0.6, 1.2)) if shape == "quarter" else 0.0
    length += lead_in
    ramp = 0.7
    return {
        "direction": SIDES[int(rng.integers(2))],
        "shape": shape,
        "angle_deg": angle,
        "radius": radius,
        "lead_in": lead_in,
        "speed": speed,
        "duration": float(length / speed + ramp + 0.14),
        "first_foot": SIDES[int(rng.integers(2))],
    }


def render_walk_curve(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    sgn = 1.0 if p["direction"] == "left" else -1.0
    gait = _walk_gait(p["speed"], perf)
    return _locomotion(
        state,
        perf,
        p["duration"],
        p["speed"],
        (0.0, 1.0),
        gait,
        SIDES.index(p["first_foot"]),
        turn=np.radians(p["angle_deg"]) * sgn,
        curve=True,
        curve_start=p["lead_in"] / (p["lead_in"] + np.radians(p["angle_deg"]) * p["radius"]),
    )


# --- stationary upper-body actions -----------------------------------------------------------


def _arm_pose(ch: Channels, side: int, hand: np.ndarray, elbow: np.ndarray, w: np.ndarray) -> None:
    n = ch.num_frames
    hand = np.broadcast_to(hand, (n, 3))
    elbow = np.broadcast_to(elbow, (n, 3))
    ch.hand[:, side] = hand_blend(ch.hand[:, side], hand, w)
    ch.elbow[:, side] = _blend(ch.elbow[:, side], elbow, w)


def draw_wave(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    waves = int(rng.integers(2, 6))
    freq = float(rng.uniform(1.8, 2.6))
    return {
        "hand": SIDES[int(rng.integers(2))],
        "waves": waves,
        "freq": freq,
        "high": bool(rng.random() < 0.4),
        "amplitude": float(rng.uniform(0.35, 0.55)) * perf.energy,
        "duration": 0.15 + 0.55 + waves / freq + 0.6 + 0.15,
    }


def render_wave(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    side = SIDES.index(p["hand"])
    t_up, t_w0 = 0.15, 0.7
    t_w1 = t_w0 + p["waves"] / p["freq"]
    env = window(t, t_up, p["duration"] - 0.15, 0.55, 0.6)
    if p["high"]:
        elbow0 = SHOULDER_IN_CHEST + np.array([0.2, 0.18, 0.08])
    else:
        elbow0 = SHOULDER_IN_CHEST + np.array([0.26, -0.06, 0.1])
    wenv = window(t, t_w0 - 0.1, t_w1 + 0.1, 0.2)
    theta = p["amplitude"] * np.sin(2 * np.pi * p["freq"] * (t - t_w0)) * wenv
    wrist = elbow0 + L_FOREARM * 0.97 * np.stack([np.sin(theta) - 0.15, np.cos(theta), 0.1 + 0 * theta], -1)
    _arm_pose(ch, side, wrist, ELBOW_OUT_DOWN, env)
    ch.curl[:, side] = _blend(ch.curl[:, side], np.full(n, 0.05), env)
    ch.wrist[:, side, 1] += 0.25 * env  # open the palm towards the front
    sgn = 1.0 if side == LEFT else -1.0
    ch.spine[:, 1] += -0.05 * sgn * env
    ch.neck[:, 2] += 0.1 * sgn * env
    return ch, state.copy()


def draw_punch(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    mode = str(rng.choice(["left", "right", "alternate"], p=[0.35, 0.35, 0.3]))
    reps = int(rng.integers(2, 5)) if mode == "alternate" else int(rng.integers(1, 4))
    period = float(rng.uniform(0.45, 0.6))
    return {
        "hand": mode,
        "reps": reps,
        "period": period,
        "duration": 0.15 + 0.5 + reps * period + 0.55 + 0.1,
    }


def render_punch(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    env = window(t, 0.15, p["duration"] - 0.1, 0.5, 0.55)
    guard = SHOULDER_IN_CHEST + np.array([-0.06, 0.02, 0.27])
    reach = SHOULDER_IN_CHEST + np.array([-0.1, 0.0, 0.56])
    for side in (LEFT, RIGHT):
        _arm_pose(ch, side, guard, ELBOW_DOWN, env)
        ch.curl[:, side] = _blend(ch.curl[:, side], np.full(n, 1.35), env)
    twist = np.zeros(n)
    for i in range(p["reps"]):
        if p["hand"] == "alternate":
            side = (LEFT, RIGHT)[i % 2]
        else:
            side = SIDES.index(p["hand"])
        t0 = 0.65 + i * p["period"]
        ext = keyframes(t, [t0, t0 + 0.17, t0 + 0.24, t0 + 0.45], [0.0, 1.0, 1.0, 0.0])
        ch.hand[:, side] = hand_blend(ch.hand[:, side], reach, ext)
        # the punching shoulder drives forward: the chest turns away from the punching side
        twist += (-0.32 if side == LEFT else 0.32) * ext
    ch.spine[:, 2] += twist * perf.energy
    ch.pelvis[:, 2] += 0.3 * twist
    ch.neck[:, 2] -= 0.8 * twist
    ch.spine[:, 0] += 0.06 * env
    return ch, state.copy()


def draw_raise_arms(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    hold = float(rng.uniform(0.4, 1.2))
    return {
        "arms": str(rng.choice(["both", "left", "right"], p=[0.5, 0.25, 0.25])),
        "hold": hold,
        "duration": 0.15 + 0.7 + hold + 0.75 + 0.15,
    }


def render_raise_arms(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    env = window(t, 0.15, p["duration"] - 0.15, 0.7, 0.75)
    up = SHOULDER_IN_CHEST + np.array([0.08, 0.56, 0.04])
    sides = (LEFT, RIGHT) if p["arms"] == "both" else (SIDES.index(p["arms"]),)
    for side in sides:
        _arm_pose(ch, side, up, ELBOW_OUT, env)
        ch.curl[:, side] = _blend(ch.curl[:, side], np.full(n, 0.05), env)
    if len(sides) == 1:
        sgn = 1.0 if sides[0] == LEFT else -1.0
        ch.spine[:, 1] += -0.06 * sgn * env
    else:
        ch.spine[:, 0] -= 0.05 * env
        ch.neck[:, 0] -= 0.2 * env
    return ch, state.copy()


def draw_clap(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    claps = int(rng.integers(2, 7))
    freq = float(rng.uniform(1.8, 2.8))
    return {"claps": claps, "freq": freq, "duration": 0.15 + 0.55 + claps / freq + 0.55 + 0.15}


def render_clap(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    env = window(t, 0.15, p["duration"] - 0.15, 0.55)
    t_c0 = 0.7
    opened = np.array([0.17, -0.1, 0.3])
    closed = np.array([0.045, -0.08, 0.33])
    phase = np.clip(t - t_c0, 0.0, p["claps"] / p["freq"])
    # open at the start and the end of the clapping, closed at every (k + 1/2) / freq
    c = 0.5 - 0.5 * np.cos(2 * np.pi * p["freq"] * phase)
    hand = opened[None] + (closed - opened)[None] * c[:, None]
    for side in (LEFT, RIGHT):
        _arm_pose(ch, side, hand, ELBOW_DOWN, env)
        ch.curl[:, side] = _blend(ch.curl[:, side], np.full(n, 0.05), env)
    return ch, state.copy()


def draw_look_around(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    reps = int(rng.integers(1, 3))
    look = float(rng.uniform(0.5, 0.7))
    hold = float(rng.uniform(0.3, 0.6))
    return {
        "first": SIDES[int(rng.integers(2))],
        "reps": reps,
        "angle_deg": float(rng.uniform(55.0, 75.0)),
        "look": look,
        "hold": hold,
        "duration": 0.1 + 4 * reps * look + 2 * reps * hold + 0.15,
    }


def render_look_around(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    sgn = 1.0 if p["first"] == "left" else -1.0
    a = np.radians(p["angle_deg"]) * sgn
    times, values = [0.1], [0.0]
    cur = 0.1
    for i in range(p["reps"]):
        for v in (a, -a):
            if i == 0 and v == a:
                cur += p["look"]
            else:
                cur += 2 * p["look"]
            times += [cur, cur + p["hold"]]
            values += [v, v]
            cur += p["hold"]
    times.append(cur + p["look"])
    values.append(0.0)
    yaw = keyframes(t, times, values)
    ch.neck[:, 2] += yaw
    ch.spine[:, 2] += 0.3 * yaw
    ch.neck[:, 0] += 0.05 * np.abs(yaw)
    return ch, state.copy()


# --- whole-body stationary actions -------------------------------------------------------------


def draw_bow(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    depth = str(rng.choice(["slight", "deep"]))
    hold = float(rng.uniform(0.3, 0.8))
    return {"depth": depth, "hold": hold, "duration": 0.15 + 0.8 + hold + 0.85 + 0.15}


def render_bow(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    deep = p["depth"] == "deep"
    env = window(t, 0.15, p["duration"] - 0.15, 0.8, 0.85)
    ch.pelvis[:, 0] += (0.6 if deep else 0.3) * env
    ch.spine[:, 0] += (0.45 if deep else 0.22) * env
    ch.neck[:, 0] += (0.2 if deep else 0.15) * env
    ch.shift[:, 2] -= (0.13 if deep else 0.06) * env
    for side in (LEFT, RIGHT):
        _arm_pose(ch, side, neutral_hand(perf) + np.array([-0.03, 0.02, 0.06]), NEUTRAL_ELBOW, env)
    return ch, state.copy()


def draw_squat(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    reps = int(rng.integers(1, 4))
    period = float(rng.uniform(1.3, 1.9))
    return {
        "reps": reps,
        "period": period,
        "depth": float(rng.uniform(0.33, 0.43)),
        "arms_forward": bool(rng.random() < 0.7),
        "duration": 0.15 + reps * period + 0.3,
    }


def render_squat(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    prof = np.zeros(n)
    for i in range(p["reps"]):
        t0 = 0.15 + i * p["period"]
        prof = np.maximum(
            prof,
            keyframes(
                t, [t0, t0 + 0.45 * p["period"], t0 + 0.55 * p["period"], t0 + p["period"]], [0, 1, 1, 0]
            ),
        )
    arms = window(t, 0.1, p["duration"] - 0.1, 0.5)
    d = p["depth"]
    ch.height -= d * prof
    ch.shift[:, 2] -= 0.45 * d * prof
    ch.pelvis[:, 0] += 1.3 * d * prof
    ch.spine[:, 0] += 0.3 * d * prof
    ch.neck[:, 0] -= 0.5 * d * prof
    ch.knee_out[:] = 0.2 * prof[:, None]
    if p["arms_forward"]:
        # level in the world: raise the arms in the chest frame by as much as the trunk pitches
        pitch = ch.pelvis[:, 0] + ch.spine[:, 0] - perf.posture
        front = SHOULDER_IN_CHEST + 0.55 * np.stack([np.full(n, -0.04), np.sin(pitch), np.cos(pitch)], -1)
        for side in (LEFT, RIGHT):
            _arm_pose(ch, side, front, ELBOW_DOWN, arms)
    else:
        # hands on the hips
        hips = np.array([0.2, -0.3, -0.02])
        for side in (LEFT, RIGHT):
            _arm_pose(ch, side, hips, ELBOW_OUT, arms)
    return ch, state.copy()


def draw_sit(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    options = ["down_up"]
    if position in ("last", "only"):
        options.append("down")
    if position in ("first", "only"):
        options.append("up")
    variant = str(rng.choice(options))
    hold = float(rng.uniform(0.8, 2.0))
    seat = float(rng.uniform(0.44, 0.5))
    dur = {"down_up": 0.15 + 1.4 + hold + 1.4 + 0.15, "down": 0.15 + 1.4 + hold, "up": hold + 1.4 + 0.15}
    return {"variant": variant, "hold": hold, "seat_height": seat, "duration": dur[variant]}


def _sit_keys(perf: Performer, seat: float):
    """Channel keys of the stand -> sit transition: (height, shift z, pelvis pitch, spine pitch, hand)."""
    h0 = neutral_height(perf)
    on_thigh = np.array([0.13, -0.27, 0.32])
    forward = SHOULDER_IN_CHEST + np.array([-0.05, -0.05, 0.45])
    hang = neutral_hand(perf)
    return {
        "t": [0.0, 0.55, 1.0, 1.4],
        "height": [h0, h0 - 0.08, seat + 0.06, seat],
        "shift": [0.0, -0.1, -0.36, -0.4],
        "pelvis": [0.0, 0.55, 0.45, 0.08],
        "spine": [perf.posture, perf.posture + 0.25, perf.posture + 0.2, perf.posture + 0.05],
        "hand": [hang, forward, 0.5 * (forward + on_thigh), on_thigh],
    }


def render_sit(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    k = _sit_keys(perf, p["seat_height"] + 0.035)
    kt = np.asarray(k["t"])
    names = ("height", "shift", "pelvis", "spine", "hand")
    down = {name: [np.asarray(v, dtype=np.float64) for v in k[name]] for name in names}
    up = {name: v[::-1] for name, v in down.items()}
    t_ramp = float(kt[-1])
    # (start time, keys) of the stand -> sit and sit -> stand transitions the variant uses
    parts = {
        "down": [(0.15, down)],
        "up": [(p["hold"], up)],
        "down_up": [(0.15, down), (0.15 + t_ramp + p["hold"], up)],
    }[p["variant"]]
    times: list[float] = []
    seq: dict[str, list] = {name: [] for name in names}
    for start, keys in parts:
        times += list(start + (kt if keys is down else t_ramp - kt[::-1]))
        for name in names:
            seq[name] += keys[name]
    ch.height[:] = keyframes(t, times, seq["height"])
    ch.shift[:, 2] = keyframes(t, times, seq["shift"])
    ch.pelvis[:, 0] = keyframes(t, times, seq["pelvis"])
    ch.spine[:, 0] = keyframes(t, times, seq["spine"])
    hand = hand_keyframes(t, times, seq["hand"])
    for side in (LEFT, RIGHT):
        ch.hand[:, side] = hand
    end = state.copy()
    end.posture = "sit" if p["variant"] == "down" else "stand"
    return ch, end


def draw_kneel(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    variant = "down" if position in ("last", "only") and rng.random() < 0.4 else "down_up"
    hold = float(rng.uniform(0.8, 1.8))
    dur = 0.3 + 0.55 + 0.9 + hold + (0.9 + 0.6 + 0.25 if variant == "down_up" else 0.0)
    return {
        "knee": SIDES[int(rng.integers(2))],
        "variant": variant,
        "hold": hold,
        "thigh_tilt": float(rng.uniform(0.1, 0.3)),
        "toe_pitch": float(rng.uniform(0.85, 1.05)),
        "front_reach": float(rng.uniform(0.3, 0.36)),
        "duration": dur,
    }


def render_kneel(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    side = SIDES.index(p["knee"])
    other = 1 - side
    sgn = 1.0 if side == LEFT else -1.0
    fwd, left = heading_vectors(np.asarray(state.heading))
    # kneeling geometry in the heading frame: knee on the floor, thigh tilted forward, toes tucked
    alpha, phi = p["toe_pitch"], p["thigh_tilt"]
    knee_y = 0.055
    hip_y = knee_y + L_THIGH * np.cos(phi)
    ankle_rel_toe = -apply(rot_x(alpha), ANKLE_TO_TOE)  # toe -> ankle in the foot frame
    ankle_y = ankle_rel_toe[1]
    hip_z = -p["front_reach"]
    knee_z = hip_z + L_THIGH * np.sin(phi)
    ankle_z = knee_z - np.sqrt(L_SHIN**2 - (knee_y - ankle_y) ** 2)
    toe_z = ankle_z - ankle_rel_toe[2]
    hw = perf.stance.half_width
    back_toe_xz = state.root_xz + sgn * (hw + 0.02) * left + toe_z * fwd
    yaw = state.heading + sgn * perf.toe_out * 0.5
    back = Plant(np.array([back_toe_xz[0], 0.0, back_toe_xz[1]]), float(yaw))
    t_step0, t_step1 = 0.3, 0.85
    t_down = t_step1 + 0.9
    t_rise = t_down + p["hold"]
    swings = [
        Swing(side, t_step0, t_step1, back, clearance=0.06, heel_off=0.3, heel_time=0.2, heel_strike=0.0)
    ]
    if p["variant"] == "down_up":
        t_up = t_rise + 0.9
        swings.append(
            Swing(
                side, t_up, t_up + 0.6, state.feet[side].copy(), clearance=0.07, heel_off=0.0, heel_time=0.0
            )
        )
    toe, yaw_c, pitch, planted = feet_from_swings(n, state.feet, swings)
    # tuck the toes while going down, roll back onto the flat foot while getting up
    times = [t_step1, t_down]
    vals = [0.0, alpha]
    if p["variant"] == "down_up":
        times += [t_rise, t_rise + 0.9]
        vals += [alpha, 0.0]
    kneel = (t >= t_step1) & ((t <= times[-1] + 1e-9) | (p["variant"] == "down"))
    pitch[kneel, side] = keyframes(t[kneel], times, vals)
    ch.toe, ch.foot_yaw, ch.foot_pitch, ch.planted = toe, yaw_c, pitch, planted
    h0 = neutral_height(perf)
    root_y = hip_y - HIP_Y
    h_keys = [h0, h0 - 0.1, root_y]
    z_keys = [0.0, 0.35 * hip_z, hip_z]
    k_times = [t_step0, t_step1, t_down]
    if p["variant"] == "down_up":
        h_keys += [root_y, h0 - 0.1, h0]
        z_keys += [hip_z, 0.35 * hip_z, 0.0]
        k_times += [t_rise, t_rise + 0.9, t_rise + 1.5]
    ch.height[:] = keyframes(t, k_times, h_keys)
    ch.shift[:, 2] = keyframes(t, k_times, z_keys)
    # weight onto the front foot while the kneeling leg steps back (and forward again)
    ch.shift[:, 0] = -sgn * 0.4 * hw * bump((t - t_step0) / (t_down - t_step0))
    if p["variant"] == "down_up":
        ch.shift[:, 0] -= sgn * 0.4 * hw * bump((t - t_up + 0.2) / 1.0)
    env = window(t, t_step0, p["duration"] + (0.0 if p["variant"] == "down_up" else 10.0), 1.3)
    ch.spine[:, 0] += 0.08 * bump(np.clip((t - t_step1) / 1.0, 0, 1))
    # the front-side hand rests on the front knee
    front_knee = np.array([0.1, -0.32, 0.3])
    ch.hand[:, other] = hand_blend(ch.hand[:, other], front_knee, env)
    end = state.copy()
    if p["variant"] == "down":
        end.posture = "kneel"
        end.feet[side] = Plant(back.toe.copy(), back.yaw, alpha)
    return ch, end


def draw_kick(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    reps = int(rng.integers(1, 3))
    return {
        "foot": SIDES[int(rng.integers(2))],
        "reps": reps,
        "reach": float(rng.uniform(0.72, 0.9)),
        "height": float(rng.uniform(0.5, 0.8)) * min(perf.energy, 1.05),
        "duration": 0.15 + 0.35 + reps * 1.1 + 0.4,
    }


def render_kick(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    side = SIDES.index(p["foot"])
    sgn = 1.0 if side == LEFT else -1.0
    fwd, left = heading_vectors(np.asarray(state.heading))
    f3 = np.array([fwd[0], 0.0, fwd[1]])
    l3 = np.array([left[0], 0.0, left[1]])
    up = np.array([0.0, 1.0, 0.0])
    base = state.feet[side].toe
    root3 = np.array([state.root_xz[0], 0.0, state.root_xz[1]])
    times = [0.0]
    pts = [base]
    pitches = [0.0]
    t_cur = 0.5
    for _ in range(p["reps"]):
        lift = t_cur
        keys = [
            (lift, base, 0.0),
            (lift + 0.1, base + 0.14 * up, 0.15),
            (lift + 0.32, base + 0.22 * f3 + 0.42 * up - 0.03 * sgn * l3, 0.55),
            (lift + 0.5, root3 + sgn * 0.1 * l3 + p["reach"] * f3 + p["height"] * up, 0.05),
            (lift + 0.72, base + 0.22 * f3 + 0.42 * up - 0.03 * sgn * l3, 0.45),
            (lift + 0.92, base + 0.14 * up, 0.05),
            (lift + 1.04, base, 0.0),
        ]
        for kt, kp, kpitch in keys:
            times.append(kt)
            pts.append(kp)
            pitches.append(kpitch)
        t_cur = lift + 1.1
    times.append(p["duration"])
    pts.append(base)
    pitches.append(0.0)
    ch.toe[:, side] = keyframes(t, times, np.stack(pts))
    ch.foot_pitch[:, side] = keyframes(t, times, pitches)
    ch.planted[:, side] = ch.toe[:, side, 1] < 1e-9
    ch.knee_up[:, side] = 0.6 * np.clip(ch.toe[:, side, 1] / 0.4, 0, 1)
    env = window(t, 0.15, p["duration"] - 0.1, 0.35)
    ch.shift[:, 0] += -sgn * 0.075 * env  # weight onto the support foot
    ch.pelvis[:, 1] += sgn * 0.06 * env
    high = np.clip(ch.toe[:, side, 1] / max(p["height"], 0.1), 0, 1)
    ch.pelvis[:, 0] -= 0.18 * high
    ch.spine[:, 0] += 0.05 * high
    guard = SHOULDER_IN_CHEST + np.array([-0.02, -0.05, 0.28])
    for s in (LEFT, RIGHT):
        _arm_pose(ch, s, guard, ELBOW_DOWN, env)
        ch.curl[:, s] = _blend(ch.curl[:, s], np.full(n, 1.3), env)
    return ch, state.copy()


JUMP_PHASES = (0.5, 0.24, 0.3, 0.55)  # crouch, push, absorb, recover (seconds)


def _flight_time(rise: float) -> float:
    return 2.0 * np.sqrt(2.0 * GRAVITY * rise) / GRAVITY


def draw_jump(rng: np.random.Generator, perf: Performer, position: str, forward: bool) -> dict:
    reps = int(rng.integers(1, 3)) if forward else int(rng.integers(1, 4))
    rise = float(rng.uniform(0.14, 0.3)) * perf.energy
    return {
        "reps": reps,
        "distance": float(rng.uniform(0.45, 1.0)) if forward else 0.0,
        "rise": rise,
        "crouch": float(rng.uniform(0.14, 0.22)),
        "duration": 0.15 + reps * (sum(JUMP_PHASES) + _flight_time(rise)) + 0.2,
    }


def draw_jump_forward(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return draw_jump(rng, perf, position, True)


def draw_jump_in_place(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    return draw_jump(rng, perf, position, False)


def render_jump(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    """Crouch, push off rolling onto the toes, ballistic flight, land toes first, absorb, recover."""
    n = frames(p["duration"])
    t = _time(n)
    ch = still(n, state, perf)
    fwd, _ = heading_vectors(np.asarray(state.heading))
    h0 = neutral_height(perf)
    v_up = np.sqrt(2 * GRAVITY * p["rise"])
    t_flight = _flight_time(p["rise"])
    t_crouch, t_push, t_absorb, t_recover = JUMP_PHASES
    push_pitch = 0.75
    root_xz = np.tile(state.root_xz, (n, 1))
    height = np.full(n, h0)
    feet = [f.copy() for f in state.feet]
    toe = np.zeros((n, 2, 3))
    yaw = np.zeros((n, 2))
    pitch = np.zeros((n, 2))
    planted = np.ones((n, 2), dtype=bool)
    hand_keys_t, hand_keys = [0.0], [neutral_hand(perf)]
    lean_t, lean_v = [0.0], [0.0]
    cur_root = state.root_xz.copy()
    toe[:] = np.stack([f.toe for f in feet])[None]
    yaw[:] = np.array([f.yaw for f in feet])[None]
    t_cur = 0.15
    back_hand = neutral_hand(perf) + np.array([0.02, 0.06, -0.28])
    up_hand = SHOULDER_IN_CHEST + np.array([0.05, 0.2, 0.4])
    land_hand = SHOULDER_IN_CHEST + np.array([0.02, -0.2, 0.42])
    for _ in range(p["reps"]):
        c = p["crouch"]
        a0 = t_cur
        a1 = a0 + t_crouch
        a2 = a1 + t_push
        a3 = a2 + t_flight
        a4 = a3 + t_absorb
        a5 = a4 + t_recover
        dist = p["distance"]
        # horizontal speed: up during the push, constant in flight, down while absorbing
        v_h = dist / (0.5 * t_push + t_flight + 0.5 * t_absorb) if dist > 0 else 0.0
        # take-off height: legs straight with the heels up, hips a little ahead of the feet
        heel_lift = -apply(rot_x(push_pitch), ANKLE_TO_TOE)[1]
        y_to = min(h0 + 0.06, heel_lift + np.sqrt(LEG_REACH**2 - (0.5 * v_h * t_push) ** 2) * 0.995 - HIP_Y)
        y_land = y_to
        seg = (t >= a0) & (t < a5)
        ts = t[seg]
        y = np.full(ts.shape, h0)
        m = ts < a1
        y[m] = h0 - c * minjerk((ts[m] - a0) / t_crouch)
        m = (ts >= a1) & (ts < a2)
        y[m] = hermite((ts[m] - a1) / t_push, h0 - c, y_to, 0.0, v_up * t_push)
        m = (ts >= a2) & (ts < a3)
        tf = ts[m] - a2
        y[m] = y_to + v_up * tf - 0.5 * GRAVITY * tf * tf
        m = (ts >= a3) & (ts < a4)
        y[m] = hermite((ts[m] - a3) / t_absorb, y_land, h0 - 0.8 * c, -v_up * t_absorb, 0.0)
        m = ts >= a4
        y[m] = h0 - 0.8 * c + 0.8 * c * minjerk((ts[m] - a4) / t_recover)
        height[seg] = y
        vel = v_h * smoothstep((ts - a1) / t_push) * (1.0 - smoothstep((ts - a3) / t_absorb))
        disp = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) / FPS)])
        root_xz[seg] = cur_root + disp[:, None] * fwd
        end_root = cur_root + disp[-1] * fwd
        land = neutral_feet(end_root, state.heading, perf.stance)
        # feet: heels rise during the push, toes leave at take-off, land toes first, heels come down
        for side in (LEFT, RIGHT):
            start_toe, land_toe = feet[side].toe, land[side].toe
            m = (ts >= a1 + 0.3 * t_push) & (ts < a2)
            idx = np.nonzero(seg)[0]
            pitch[idx[m], side] = push_pitch * smoothstep((ts[m] - a1 - 0.3 * t_push) / (0.7 * t_push))
            m = (ts >= a2) & (ts < a3)
            s = (ts[m] - a2) / t_flight
            travel = minjerk(s)
            pos = start_toe[None] + (land_toe - start_toe)[None] * travel[:, None]
            tf = ts[m] - a2
            rise = v_up * tf - 0.5 * GRAVITY * tf * tf
            pos[:, 1] = rise + 0.16 * bump(s)
            toe[idx[m], side] = pos
            pitch[idx[m], side] = push_pitch - (push_pitch - 0.45) * minjerk(s)
            planted[idx[m], side] = False
            m = ts >= a3
            toe[idx[m], side] = land_toe
            yaw[idx[m], side] = land[side].yaw
            pitch[idx[m], side] = 0.45 * (1.0 - minjerk((ts[m] - a3) / (0.5 * t_absorb)))
            m = (ts >= a2) & (ts < a3)
            yaw[idx[m], side] = feet[side].yaw
        after = t >= a5
        toe[after] = np.stack([f.toe for f in land])[None]
        yaw[after] = np.array([f.yaw for f in land])[None]
        pitch[after] = 0.0
        root_xz[after] = end_root
        feet = land
        cur_root = end_root
        # arms swing back while crouching and forward-up through the push into the flight
        hand_keys_t += [a0, a1 - 0.08, a2 + 0.5 * t_flight, a3 + 0.5 * t_absorb, a5]
        hand_keys += [neutral_hand(perf), back_hand, up_hand, land_hand, neutral_hand(perf)]
        lean_t += [a0, a1, a2, a3, a3 + t_absorb, a5]
        lean_v += [0.0, 0.45, 0.05, 0.1, 0.4, 0.0]
        t_cur = a5
    hand_keys_t.append(p["duration"])
    hand_keys.append(neutral_hand(perf))
    lean_t.append(p["duration"])
    lean_v.append(0.0)
    ch.root_xz, ch.height = root_xz, height
    ch.toe, ch.foot_yaw, ch.foot_pitch, ch.planted = toe, yaw, pitch, planted
    hands = hand_keyframes(t, hand_keys_t, hand_keys)
    for side in (LEFT, RIGHT):
        ch.hand[:, side] = hands
    lean = keyframes(t, lean_t, lean_v)
    ch.pelvis[:, 0] += lean
    ch.spine[:, 0] += 0.4 * lean
    ch.neck[:, 0] -= 0.5 * lean
    ch.knee_out[:] = 0.15 * lean[:, None]
    end = State(cur_root.copy(), state.heading, feet)
    return ch, end


# --- registry -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActionSpec:
    """A family: its parameter draw ``(rng, performer, position) -> params`` and renderer."""

    name: str
    draw: Callable[[np.random.Generator, Performer, str], dict]
    render: Callable[[State, Performer, dict], tuple[Channels, State]]
    locomotion: bool


FAMILIES: dict[str, ActionSpec] = {
    spec.name: spec
    for spec in [
        ActionSpec("walk", draw_walk, render_walk, True),
        ActionSpec("jog", draw_jog, render_jog, True),
        ActionSpec("run", draw_run, render_run, True),
        ActionSpec("walk_backward", draw_walk_backward, render_walk_backward, True),
        ActionSpec("side_step", draw_side_step, render_side_step, True),
        ActionSpec("turn", draw_turn, render_turn, True),
        ActionSpec("walk_curve", draw_walk_curve, render_walk_curve, True),
        ActionSpec("crouch_walk", draw_crouch_walk, render_crouch_walk, True),
        ActionSpec("spin", draw_spin, render_spin, True),
        ActionSpec("jump_forward", draw_jump_forward, render_jump, True),
        ActionSpec("jump_in_place", draw_jump_in_place, render_jump, False),
        ActionSpec("squat", draw_squat, render_squat, False),
        ActionSpec("kneel", draw_kneel, render_kneel, False),
        ActionSpec("sit", draw_sit, render_sit, False),
        ActionSpec("wave", draw_wave, render_wave, False),
        ActionSpec("punch", draw_punch, render_punch, False),
        ActionSpec("kick", draw_kick, render_kick, False),
        ActionSpec("raise_arms", draw_raise_arms, render_raise_arms, False),
        ActionSpec("clap", draw_clap, render_clap, False),
        ActionSpec("bow", draw_bow, render_bow, False),
        ActionSpec("look_around", draw_look_around, render_look_around, False),
    ]
}


__all__ = ["FAMILIES", "ActionSpec", "Performer", "draw_performer", "still"]
