"""Footstep planning: planted feet, swings between plants, and the gait planner.

A foot is either *planted* -- its toe base at a fixed world position, the
foot flat or, late in stance, rolling up onto the toe base (heel off) -- or
*swinging* from one plant to the next along a lifted arc. During a swing the
toe base first rises, then travels, then settles vertically, so the only
slow frames near the floor (the ones the contact rule can count) have no
horizontal motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semoco_motion.synth.body import ANKLE_HEIGHT, ankle_from_toe, ankle_ground, flat_toe
from semoco_motion.synth.curves import FPS, bump, heading_vectors, hermite, minjerk, wrap_angle

LEFT, RIGHT = 0, 1


@dataclass
class Plant:
    """A planted foot: toe-base world position ``[3]`` (metres), yaw and pitch (radians)."""

    toe: np.ndarray
    yaw: float
    pitch: float = 0.0

    def copy(self) -> Plant:
        return Plant(self.toe.copy(), float(self.yaw), float(self.pitch))


@dataclass
class State:
    """Where an action starts or ends: root (x, z), heading, both plants and the posture."""

    root_xz: np.ndarray
    heading: float
    feet: list[Plant]
    posture: str = "stand"

    def copy(self) -> State:
        return State(self.root_xz.copy(), float(self.heading), [f.copy() for f in self.feet], self.posture)


@dataclass
class Swing:
    """One step of one foot, lifting at ``t0`` and landing at ``t1`` (seconds, segment time)."""

    side: int
    t0: float
    t1: float
    target: Plant
    clearance: float = 0.07
    peak: float = 0.5
    heel_off: float = 0.5
    heel_time: float = 0.15
    heel_strike: float = 0.12
    #: 0: a straight world path; 1: planned relative to the moving root, at rest in the world at
    #: lift-off and touch-down (see :func:`feet_from_swings`)
    follow: float = 0.0


@dataclass
class Stance:
    """Performer stance: half distance between the ankles and toe-out angle."""

    half_width: float = 0.095
    toe_out: float = 0.1


@dataclass
class Gait:
    """Gait style (metres, radians, seconds).

    ``step_freq`` is steps per second (both feet); ``stance`` the fraction of
    one foot's cycle spent on the ground (> 0.5 walking, < 0.5 running, with a
    flight phase); ``clearance`` the swing lift of the toe base; ``heel_off``
    the foot pitch at toe-off; ``bob`` the pelvis rise per foot in the air;
    ``crouch`` / ``lean`` / ``spine_lean`` the travelling posture;
    ``arm_swing`` hand travel per metre of foot separation, ``arm_bend`` 0
    (hanging arms) to 1 (running arms); ``sway`` and ``twist`` the pelvis
    shift over the stance foot and its turn with the legs.
    """

    step_freq: float
    stance: float
    clearance: float
    peak: float = 0.5
    heel_off: float = 0.5
    heel_strike: float = 0.12
    bob: float = 0.02
    crouch: float = 0.01
    lean: float = 0.04
    spine_lean: float = 0.02
    arm_swing: float = 0.35
    arm_bend: float = 0.0
    sway: float = 0.02
    twist: float = 0.18
    #: where in its stance a foot passes below the root (0.5 = mid-stance; less = shorter reach forward)
    plant_phase: float = 0.4
    #: fraction of the stance (at its end) during which the heel rises
    heel_phase: float = 0.5
    #: swing feet move relative to the root and leave / land at rest in the world (see feet_from_swings)
    follow: float = 1.0
    #: extra knee bend kept while travelling: hip-to-ankle stays this much shorter than the reach (m)
    knee_margin: float = 0.008


def neutral_feet(root_xz: np.ndarray, heading: float, stance: Stance) -> list[Plant]:
    """Both plants of a relaxed stance around ``root_xz`` facing ``heading``."""
    _, left = heading_vectors(np.asarray(heading))
    plants = []
    for sgn in (1.0, -1.0):  # left, right
        yaw = heading + sgn * stance.toe_out
        ground = root_xz + sgn * stance.half_width * left
        plants.append(Plant(flat_toe(ground, yaw), float(yaw)))
    return plants


def plant_at(root_xz: np.ndarray, heading: float, side: int, stance: Stance, forward: float = 0.0) -> Plant:
    """The neutral plant of one foot for a root position and heading (optionally shifted forward)."""
    fwd, left = heading_vectors(np.asarray(heading))
    sgn = 1.0 if side == LEFT else -1.0
    yaw = heading + sgn * stance.toe_out
    ground = root_xz + sgn * stance.half_width * left + forward * fwd
    return Plant(flat_toe(ground, yaw), float(yaw))


def feet_from_swings(
    n: int, start: list[Plant], swings: list[Swing], root_xz: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Foot channels from start plants and a list of swings (times in seconds from frame 0).

    A swing with ``follow`` > 0 is planned relative to the root path
    ``root_xz`` ``[n, 2]`` (see :func:`_follow_path`): a fast gait's foot keeps
    up with the hips instead of trailing behind them, out of the leg's reach,
    early in the swing, and still lifts off and lands at rest.

    Returns:
        ``(toe [n, 2, 3], yaw [n, 2], pitch [n, 2], planted [n, 2] bool)``.
    """
    t = np.arange(n) / FPS
    toe = np.zeros((n, 2, 3))
    yaw = np.zeros((n, 2))
    pitch = np.zeros((n, 2))
    planted = np.ones((n, 2), dtype=bool)
    for side in (LEFT, RIGHT):
        cur = start[side]
        toe[:, side] = cur.toe
        yaw[:, side] = cur.yaw
        pitch[:, side] = cur.pitch
        for sw in sorted((s for s in swings if s.side == side), key=lambda s: s.t0):
            tgt = sw.target
            # heel rise before lift-off, rolling about the planted toe base
            pre = (t >= sw.t0 - sw.heel_time) & (t < sw.t0)
            if np.any(pre):
                u = (t[pre] - (sw.t0 - sw.heel_time)) / max(sw.heel_time, 1e-6)
                pitch[pre, side] = cur.pitch + (sw.heel_off - cur.pitch) * minjerk(u)
            during = (t >= sw.t0) & (t < sw.t1)
            s = (t[during] - sw.t0) / (sw.t1 - sw.t0)
            travel = minjerk((s - 0.08) / 0.86)
            toe[during, side] = cur.toe + (tgt.toe - cur.toe) * travel[:, None]
            if sw.follow > 0 and root_xz is not None:
                xz = _follow_path(t, root_xz, sw, cur.toe[[0, 2]], tgt.toe[[0, 2]], s, during)
                toe[np.nonzero(during)[0], side, 0] = xz[:, 0]
                toe[np.nonzero(during)[0], side, 2] = xz[:, 1]
            d_yaw = float(wrap_angle(tgt.yaw - cur.yaw))
            yaw[during, side] = cur.yaw + d_yaw * minjerk((s - 0.05) / 0.9)
            p0 = sw.heel_off if sw.heel_time > 0 else cur.pitch
            pit = p0 + (tgt.pitch - p0) * minjerk(s / 0.55)
            pit = pit - sw.heel_strike * bump((s - 0.35) / 0.65, peak=0.7)
            pitch[during, side] = pit
            # lift, plus whatever keeps the heel above the floor while the toes point up
            base_y = cur.toe[1] + (tgt.toe[1] - cur.toe[1]) * travel + np.maximum(0.0, -0.165 * np.sin(pit))
            idx = np.nonzero(during)[0]
            for clearance in (sw.clearance, min(sw.clearance, 0.012)):
                toe[during, side, 1] = base_y + clearance * bump(s, peak=sw.peak)
                if not _lifted_and_slow(toe[:, side], yaw[:, side], pitch[:, side], idx):
                    break
            planted[during, side] = False
            after = t >= sw.t1
            toe[after, side] = tgt.toe
            yaw[after, side] = tgt.yaw
            pitch[after, side] = tgt.pitch
            cur = tgt
    return toe, yaw, pitch, planted


def _lifted_and_slow(toe: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, idx: np.ndarray) -> bool:
    """Whether a swing has a frame where the foot is clearly off the floor yet slow and low.

    Such a frame reads as a contact under the FootSkate rule (slow and below
    12 cm) with the foot in the air; a short, slow step (turning on the spot)
    then only shuffles, lifting the foot barely off the floor.
    """
    if len(idx) == 0:
        return False
    k = np.concatenate([[max(idx[0] - 1, 0)], idx])
    ankle = ankle_from_toe(toe[k], yaw[k], pitch[k])
    slow_ankle = np.linalg.norm(np.diff(ankle, axis=0), axis=-1) * FPS < 0.2
    slow_toe = np.linalg.norm(np.diff(toe[k], axis=0), axis=-1) * FPS < 0.2
    sole = np.minimum(toe[idx, 1], ankle[1:, 1] - ANKLE_HEIGHT)
    low_ankle, low_toe = ankle[1:, 1] < 0.125, toe[idx, 1] < 0.125
    return bool(np.any((sole > 0.015) & ((slow_ankle & low_ankle) | (slow_toe & low_toe))))


def _follow_path(
    t: np.ndarray,
    root_xz: np.ndarray,
    sw: Swing,
    a: np.ndarray,
    b: np.ndarray,
    s: np.ndarray,
    during: np.ndarray,
) -> np.ndarray:
    """Swing (x, z) ``[m, 2]`` planned relative to the moving root.

    Relative to the root the foot moves on a cubic Hermite from its lift-off
    offset to its landing offset, leaving and arriving with minus the root's
    velocity (times ``follow``), so that in the world it is at rest at both
    ends and in the middle keeps up with the hips.
    """
    span = sw.t1 - sw.t0

    def at(time: float) -> np.ndarray:
        return np.array([np.interp(time, t, root_xz[:, 0]), np.interp(time, t, root_xz[:, 1])])

    h = 1.0 / FPS
    r0, r1 = at(sw.t0), at(sw.t1)
    v0 = (at(sw.t0 + h) - at(sw.t0 - h)) / (2 * h)
    v1 = (at(sw.t1 + h) - at(sw.t1 - h)) / (2 * h)
    rel0, rel1 = a - r0, b - r1
    m0, m1 = -sw.follow * v0 * span, -sw.follow * v1 * span
    rel = np.stack([hermite(s, rel0[c], rel1[c], m0[c], m1[c]) for c in (0, 1)], axis=-1)
    return root_xz[during] + rel


# --- paths ----------------------------------------------------------------------------


def speed_profile(n: int, v: float, ramp_up: float, ramp_down: float, lead: float = 0.0, tail: float = 0.0):
    """Speed ``[n]`` (m/s): 0 until ``lead``, up over ``ramp_up``, down over ``ramp_down``, 0 for ``tail``."""
    t = np.arange(n) / FPS
    end = n / FPS - tail
    return v * minjerk((t - lead) / ramp_up) * (1.0 - minjerk((t - (end - ramp_down)) / ramp_down))


def integrate_path(
    start_xz: np.ndarray, heading: np.ndarray, speed: np.ndarray, direction: tuple[float, float]
) -> np.ndarray:
    """Root (x, z) ``[n, 2]`` from speed ``[n]`` along a body-frame ``direction`` (left, forward)."""
    fwd, left = heading_vectors(heading)
    vel = speed[:, None] * (direction[0] * left + direction[1] * fwd)
    # trapezoid rule: position at frame k integrates velocity over [0, k]
    steps = 0.5 * (vel[1:] + vel[:-1]) / FPS
    return start_xz + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])


def gait_swings(
    root_xz: np.ndarray,
    heading: np.ndarray,
    gait: Gait,
    stance: Stance,
    first_side: int,
    lead: float = 0.1,
    tail: float = 0.12,
    start_heel: float = 0.1,
    steps: int | None = None,
) -> list[Swing]:
    """Alternating swings that follow a root path.

    Each landing puts the foot at its neutral place relative to the root at
    mid-stance; the last landing of each foot is its neutral place at the end
    of the path, so the segment ends in a relaxed stance.
    """
    n = root_xz.shape[0]
    duration = n / FPS
    beta = gait.stance
    usable = duration - lead - tail
    if steps is None:
        steps = int(np.floor(usable * gait.step_freq - (1.0 - 2.0 * beta) + 0.5))
    k = max(2, steps)
    delta = usable / (k - 1 + 2.0 * (1.0 - beta))
    t_swing = 2.0 * (1.0 - beta) * delta
    t_stance = 2.0 * beta * delta
    t = np.arange(n) / FPS
    swings = []
    for i in range(k):
        side = first_side if i % 2 == 0 else 1 - first_side
        t0 = lead + i * delta
        t1 = t0 + t_swing
        tau = duration if i >= k - 2 else min(t1 + gait.plant_phase * t_stance, duration)
        r = np.array([np.interp(tau, t, root_xz[:, 0]), np.interp(tau, t, root_xz[:, 1])])
        h = float(np.interp(tau, t, heading))
        # the first step leaves from standing: a short, partial heel rise; the second foot has been
        # standing since the start and rolls off fully like any later step
        heel_time = min(start_heel if i == 0 else gait.heel_phase * t_stance, gait.heel_phase * t_stance)
        swings.append(
            Swing(
                side=side,
                t0=t0,
                t1=t1,
                target=plant_at(r, h, side, stance),
                clearance=gait.clearance,
                peak=gait.peak,
                heel_off=gait.heel_off * (0.5 if i == 0 else 1.0),
                heel_time=heel_time,
                heel_strike=gait.heel_strike,
                follow=gait.follow,
            )
        )
    return swings


def foot_ground_centroid(toe: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Mean of both feet's ground points below the ankles, ``[n, 2]`` (the root of a neutral stance)."""
    return 0.5 * (ankle_ground(toe[:, 0], yaw[:, 0]) + ankle_ground(toe[:, 1], yaw[:, 1]))
