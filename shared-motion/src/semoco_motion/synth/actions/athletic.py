"""Athletic families: kick, and jumps forward or in place (a ballistic flight between crouch and landing)."""

from __future__ import annotations

import numpy as np

from semoco_motion.synth.actions.performer import (
    ELBOW_DOWN,
    GRAVITY,
    HIP_Y,
    SIDES,
    Performer,
    arm_pose,
    blend,
    frames,
    hand_keyframes,
    neutral_hand,
    neutral_height,
    still,
    time_axis,
)
from semoco_motion.synth.body import ANKLE_TO_TOE, LEG_REACH, SHOULDER_IN_CHEST, Channels
from semoco_motion.synth.curves import (
    FPS,
    apply,
    bump,
    heading_vectors,
    hermite,
    keyframes,
    minjerk,
    rot_x,
    smoothstep,
    window,
)
from semoco_motion.synth.steps import LEFT, RIGHT, State, neutral_feet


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
    t = time_axis(n)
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
        arm_pose(ch, s, guard, ELBOW_DOWN, env)
        ch.curl[:, s] = blend(ch.curl[:, s], np.full(n, 1.3), env)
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
    t = time_axis(n)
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
