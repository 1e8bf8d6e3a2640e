"""Stationary upper-body families: wave, punch, raised arms, clap, looking around."""

from __future__ import annotations

import numpy as np

from semoco_motion.synth.actions.performer import (
    ELBOW_DOWN,
    ELBOW_OUT,
    ELBOW_OUT_DOWN,
    SIDES,
    Performer,
    arm_pose,
    blend,
    frames,
    hand_blend,
    still,
    time_axis,
)
from semoco_motion.synth.body import L_FOREARM, SHOULDER_IN_CHEST, Channels
from semoco_motion.synth.curves import keyframes, window
from semoco_motion.synth.steps import LEFT, RIGHT, State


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
    t = time_axis(n)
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
    arm_pose(ch, side, wrist, ELBOW_OUT_DOWN, env)
    ch.curl[:, side] = blend(ch.curl[:, side], np.full(n, 0.05), env)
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
    t = time_axis(n)
    ch = still(n, state, perf)
    env = window(t, 0.15, p["duration"] - 0.1, 0.5, 0.55)
    guard = SHOULDER_IN_CHEST + np.array([-0.06, 0.02, 0.27])
    reach = SHOULDER_IN_CHEST + np.array([-0.1, 0.0, 0.56])
    for side in (LEFT, RIGHT):
        arm_pose(ch, side, guard, ELBOW_DOWN, env)
        ch.curl[:, side] = blend(ch.curl[:, side], np.full(n, 1.35), env)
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
    t = time_axis(n)
    ch = still(n, state, perf)
    env = window(t, 0.15, p["duration"] - 0.15, 0.7, 0.75)
    up = SHOULDER_IN_CHEST + np.array([0.08, 0.56, 0.04])
    sides = (LEFT, RIGHT) if p["arms"] == "both" else (SIDES.index(p["arms"]),)
    for side in sides:
        arm_pose(ch, side, up, ELBOW_OUT, env)
        ch.curl[:, side] = blend(ch.curl[:, side], np.full(n, 0.05), env)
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
    t = time_axis(n)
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
        arm_pose(ch, side, hand, ELBOW_DOWN, env)
        ch.curl[:, side] = blend(ch.curl[:, side], np.full(n, 0.05), env)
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
    t = time_axis(n)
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
