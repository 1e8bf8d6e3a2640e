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
from dataclasses import dataclass

import numpy as np

from semoco_motion.synth.actions.athletic import (
    draw_jump_forward,
    draw_jump_in_place,
    draw_kick,
    render_jump,
    render_kick,
)
from semoco_motion.synth.actions.gestures import (
    draw_clap,
    draw_look_around,
    draw_punch,
    draw_raise_arms,
    draw_wave,
    render_clap,
    render_look_around,
    render_punch,
    render_raise_arms,
    render_wave,
)
from semoco_motion.synth.actions.locomotion import (
    draw_crouch_walk,
    draw_jog,
    draw_run,
    draw_side_step,
    draw_spin,
    draw_turn,
    draw_walk,
    draw_walk_backward,
    draw_walk_curve,
    render_crouch_walk,
    render_jog,
    render_run,
    render_side_step,
    render_spin,
    render_turn,
    render_walk,
    render_walk_backward,
    render_walk_curve,
)
from semoco_motion.synth.actions.performer import Performer, draw_performer, still
from semoco_motion.synth.actions.postures import (
    draw_bow,
    draw_kneel,
    draw_sit,
    draw_squat,
    render_bow,
    render_kneel,
    render_sit,
    render_squat,
)
from semoco_motion.synth.body import Channels
from semoco_motion.synth.steps import State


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
