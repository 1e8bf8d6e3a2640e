"""Sequencing: performers and groups, the action plan of a clip, and its rendering.

A clip is one to three actions separated by short idle gaps. Every action
segment begins and ends at rest in the relaxed stance (see
:mod:`semoco_motion.synth.actions`), so joining them needs no cross-fade:
the root path, every channel and therefore every joint stays continuous in
position and velocity across each boundary, and the ramps in and out of each
action (0.3 - 1 s minimum-jerk envelopes) are the transitions. A little
smooth "life" (breathing-like sway of the trunk, head and hands) runs across
the whole clip so that still phases are not frozen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semoco_motion.synth.actions import FAMILIES
from semoco_motion.synth.actions.performer import Performer, draw_performer, frames, still
from semoco_motion.synth.body import Channels
from semoco_motion.synth.curves import FPS
from semoco_motion.synth.steps import State, neutral_feet

#: clips are grouped into performers within blocks of this many consecutive indices
GROUP_BLOCK = 24
MIN_SECONDS, MAX_SECONDS = 2.0, 10.0


def seed32(seed: int) -> int:
    """A non-negative 32-bit version of any integer seed (numpy seed sequences need non-negative words)."""
    return int(seed) & 0xFFFFFFFF


def performer_of(seed: int, index: int) -> int:
    """The performer of clip ``index``: each block of 24 clips splits into 3-6 performers of 4-8 clips."""
    block, pos = divmod(int(index), GROUP_BLOCK)
    rng = np.random.default_rng([seed32(seed), 104729, block])
    k = int(rng.integers(3, 7))
    sizes = np.full(k, 4)
    for _ in range(GROUP_BLOCK - 4 * k):
        open_groups = np.nonzero(sizes < 8)[0]
        sizes[open_groups[int(rng.integers(len(open_groups)))]] += 1
    order = rng.permutation(k)  # so that small and large groups are not always in the same place
    group = int(np.searchsorted(np.cumsum(sizes[order]), pos, side="right"))
    return block * 6 + group


@dataclass
class PlannedAction:
    family: str
    params: dict


@dataclass
class Plan:
    performer: Performer
    actions: list[PlannedAction]
    gaps: list[float]  # idle seconds before each action and after the last (len = actions + 1)

    @property
    def seconds(self) -> float:
        return float(sum(a.params["duration"] for a in self.actions) + sum(self.gaps))


def plan_clip(rng: np.random.Generator, perf: Performer, families: list[str] | None = None) -> Plan:
    """Draw the actions and gaps of one clip.

    Args:
        rng: the clip's generator.
        perf: its performer.
        families: force this action sequence (for tests and previews); random when ``None``.
    """
    names = list(FAMILIES)
    if families is None:
        count = int(rng.choice([1, 2, 3], p=[0.35, 0.4, 0.25]))
        chosen: list[str] = []
        for _ in range(count):
            pool = [f for f in names if not chosen or f != chosen[-1]]
            chosen.append(str(pool[int(rng.integers(len(pool)))]))
    else:
        chosen = list(families)
    actions = []
    for i, fam in enumerate(chosen):
        if len(chosen) == 1:
            position = "only"
        elif i == 0:
            position = "first"
        elif i == len(chosen) - 1:
            position = "last"
        else:
            position = "middle"
        actions.append(PlannedAction(fam, FAMILIES[fam].draw(rng, perf, position)))
    gaps = [float(rng.uniform(0.1, 0.4))]
    gaps += [float(rng.uniform(0.0, 0.3)) for _ in actions[1:]]
    gaps.append(float(rng.uniform(0.1, 0.4)))
    plan = Plan(perf, actions, gaps)
    # keep the clip within 10 s by dropping trailing actions (never the forced ones)
    while families is None and plan.seconds > MAX_SECONDS and len(plan.actions) > 1:
        plan.actions.pop()
        plan.gaps.pop(-2)
    _fix_posture_gaps(plan)
    if plan.seconds > MAX_SECONDS:
        raise ValueError(f"planned clip of {plan.seconds:.2f} s exceeds {MAX_SECONDS} s")
    if plan.seconds < MIN_SECONDS:
        plan.gaps[-1] += MIN_SECONDS - plan.seconds + 0.05
        _fix_posture_gaps(plan, extend_lead=True)
    return plan


def _fix_posture_gaps(plan: Plan, extend_lead: bool = False) -> None:
    """No standing idle before a clip that starts seated, nor after one that ends seated or kneeling."""
    first, last = plan.actions[0], plan.actions[-1]
    if first.family == "sit" and first.params["variant"] == "up":
        if extend_lead:
            first.params["hold"] += plan.gaps[0]
            first.params["duration"] += plan.gaps[0]
        plan.gaps[0] = 0.0
    if last.family in ("sit", "kneel") and last.params["variant"] == "down":
        extra = plan.gaps[-1]
        plan.gaps[-1] = 0.0
        # the remaining time is spent holding the final posture
        last.params["hold"] += extra
        last.params["duration"] += extra


@dataclass
class Rendered:
    channels: Channels
    #: ``(family, start_frame, end_frame)`` of every action, end exclusive
    spans: list[tuple[str, int, int]]


def render_plan(plan: Plan) -> Rendered:
    """Render a plan into channels; the character starts at the origin facing +Z."""
    perf = plan.performer
    state = State(np.zeros(2), 0.0, neutral_feet(np.zeros(2), 0.0, perf.stance))
    parts: list[Channels] = []
    spans = []
    cursor = 0
    for i, action in enumerate(plan.actions):
        gap = frames(plan.gaps[i]) if plan.gaps[i] > 0 else 0
        if gap:
            parts.append(still(gap, state, perf))
            cursor += gap
        ch, state = FAMILIES[action.family].render(state, perf, action.params)
        parts.append(ch)
        spans.append((action.family, cursor, cursor + ch.num_frames))
        cursor += ch.num_frames
    if plan.gaps[-1] > 0:
        parts.append(still(frames(plan.gaps[-1]), state, perf))
    return Rendered(Channels.concatenate(parts), spans)


def add_life(ch: Channels, rng: np.random.Generator) -> None:
    """Add slow, smooth sway (sums of sinusoids, 0.1 - 0.6 Hz) to the trunk, head, hands and pelvis."""
    n = ch.num_frames
    t = np.arange(n) / FPS

    def noise(amplitude: float, shape: tuple[int, ...]) -> np.ndarray:
        out = np.zeros((n, *shape))
        for _ in range(3):
            freq = rng.uniform(0.1, 0.6, size=shape)
            phase = rng.uniform(0, 2 * np.pi, size=shape)
            out += np.sin(2 * np.pi * freq[None] * t.reshape(n, *([1] * len(shape))) + phase[None])
        return amplitude / 3.0 * out

    ch.spine += noise(0.012, (3,))
    ch.neck += noise(0.035, (3,))
    ch.hand += noise(0.008, (2, 3))
    ch.shift[:, [0, 2]] += noise(0.006, (2,))


__all__ = ["GROUP_BLOCK", "Plan", "PlannedAction", "Rendered", "add_life", "draw_performer", "performer_of"]
__all__ += ["plan_clip", "render_plan", "seed32"]
