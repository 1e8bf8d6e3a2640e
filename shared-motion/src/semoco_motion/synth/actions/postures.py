"""Whole-body stationary families: bow, squat, sit and kneel (the last two may end seated / kneeling)."""

from __future__ import annotations

import numpy as np

from semoco_motion.synth.actions.performer import (
    ELBOW_DOWN,
    ELBOW_OUT,
    HIP_Y,
    NEUTRAL_ELBOW,
    SIDES,
    Performer,
    arm_pose,
    frames,
    hand_blend,
    hand_keyframes,
    neutral_hand,
    neutral_height,
    still,
    time_axis,
)
from semoco_motion.synth.body import ANKLE_TO_TOE, L_SHIN, L_THIGH, SHOULDER_IN_CHEST, Channels
from semoco_motion.synth.curves import apply, bump, heading_vectors, keyframes, rot_x, window
from semoco_motion.synth.steps import LEFT, RIGHT, Plant, State, Swing, feet_from_swings


def draw_bow(rng: np.random.Generator, perf: Performer, position: str) -> dict:
    depth = str(rng.choice(["slight", "deep"]))
    hold = float(rng.uniform(0.3, 0.8))
    return {"depth": depth, "hold": hold, "duration": 0.15 + 0.8 + hold + 0.85 + 0.15}


def render_bow(state: State, perf: Performer, p: dict) -> tuple[Channels, State]:
    n = frames(p["duration"])
    t = time_axis(n)
    ch = still(n, state, perf)
    deep = p["depth"] == "deep"
    env = window(t, 0.15, p["duration"] - 0.15, 0.8, 0.85)
    ch.pelvis[:, 0] += (0.6 if deep else 0.3) * env
    ch.spine[:, 0] += (0.45 if deep else 0.22) * env
    ch.neck[:, 0] += (0.2 if deep else 0.15) * env
    ch.shift[:, 2] -= (0.13 if deep else 0.06) * env
    for side in (LEFT, RIGHT):
        arm_pose(ch, side, neutral_hand(perf) + np.array([-0.03, 0.02, 0.06]), NEUTRAL_ELBOW, env)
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
    t = time_axis(n)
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
            arm_pose(ch, side, front, ELBOW_DOWN, arms)
    else:
        # hands on the hips
        hips = np.array([0.2, -0.3, -0.02])
        for side in (LEFT, RIGHT):
            arm_pose(ch, side, hips, ELBOW_OUT, arms)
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
    t = time_axis(n)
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
    t = time_axis(n)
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
