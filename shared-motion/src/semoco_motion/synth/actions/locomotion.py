"""Locomotion families: walk, jog, run, backward and crouched walks, side steps, turns, spins and curved walks."""

from __future__ import annotations

import numpy as np

from semoco_motion.synth.actions.performer import (
    ELBOW_DOWN,
    SIDES,
    Performer,
    blend,
    frames,
    hand_blend,
    neutral_hand,
    still,
    time_axis,
)
from semoco_motion.synth.body import SHOULDER_IN_CHEST, Channels
from semoco_motion.synth.curves import FPS, gaussian_smooth, heading_vectors, minjerk, window
from semoco_motion.synth.steps import (
    LEFT,
    RIGHT,
    Gait,
    Plant,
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
    t = time_axis(n)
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
    env = window(time_axis(n), 0.0, p["duration"], 0.6)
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
    env = window(time_axis(n), 0.0, duration, 0.4)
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
    env = window(time_axis(ch.num_frames), 0.0, p["duration"], 0.45)
    out = SHOULDER_IN_CHEST + np.array([0.38, -0.32, 0.05])
    for side in (LEFT, RIGHT):
        ch.hand[:, side] = hand_blend(ch.hand[:, side], out, env)
        ch.elbow[:, side] = blend(ch.elbow[:, side], np.tile(ELBOW_DOWN, (ch.num_frames, 1)), env)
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
