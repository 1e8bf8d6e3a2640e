"""Procedural, text-paired SOMA77 motion: the embedded default corpus.

No package ships text-annotated human motion, so this module generates it:
clips of 2 - 10 s at 50 fps that compose one to three of 21 action families
(walking at three speeds, jogging, running, walking backwards, side steps,
turning on the spot, walking in curves and circles, crouch-walking,
spinning, jumping forward or in place, squats, kneeling, sitting down and
standing up, waving, punching, kicking, raising the arms, clapping, bowing,
looking around), each with its distinguishing parameters (direction, hand
or foot, speed class, repetitions, amplitude, duration) drawn per clip and
named in at least three paraphrased captions.

A per-clip posture style (head turns and nods, trunk bends and twists,
wrist rotations, finger curls, idle arm poses; :mod:`semoco_motion.synth.style`)
is layered on the channels the actions leave free; ``variety`` sets its
amount (0 reproduces generator version 1).

Everything is deterministic in ``(seed, index, variety)``. Clips are grouped into
"performers" (style shared by 4 - 8 clips, the recording groups that splits
keep together).

Plausibility by construction: locomotion comes from a footstep planner whose
planted toe bases stay exactly fixed; legs are placed by analytic two-bone IK
(knees flex one way only) with the pelvis lowered wherever a leg could not
reach; arms by two-bone IK with elbow poles; actions start and end at rest
with minimum-jerk ramps. See ``tests/motion/test_synth.py`` for the measured
properties (FootSkate, floor contact, leg length, joint limits, smoothness).

Example::

    from semoco_motion.synth import synthesize_corpus
    for clip in synthesize_corpus(1000, seed=0):
        clip.motion        # Motion, soma77, 50 fps, captions set
        clip.captions      # >= 3 paraphrases
        clip.actions       # e.g. ["walk", "turn", "wave"]
        clip.group         # e.g. "synth-s0-p000003"
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from semoco_motion.motion import Motion
from semoco_motion.synth.actions import FAMILIES, draw_performer
from semoco_motion.synth.body import SKELETON, Pose, solve
from semoco_motion.synth.captions import paraphrases
from semoco_motion.synth.compose import add_life, performer_of, plan_clip, render_plan, seed32
from semoco_motion.synth.curves import FPS
from semoco_motion.synth.style import add_posture_style, style_rng

#: the action families, in a fixed order
ACTION_FAMILIES: tuple[str, ...] = tuple(FAMILIES)
#: version 2 added the posture style (``variety``; 0 reproduces version 1)
GENERATOR_ID = "semoco-synth/2"
DEFAULT_VARIETY = 1.0


@dataclass
class SynthClip:
    """One synthesized clip.

    Attributes:
        motion: the SOMA77 motion at 50 fps (float32), its ``captions`` set to :attr:`captions`.
        captions: at least three distinct paraphrases.
        actions: the action family of every segment, in order.
        group: recording-group id shared by the clips of one performer.
        params: the drawn parameters (JSON-serialisable): seed, index, performer style, and per
            action its family, parameters and ``start_s`` / ``end_s`` within the clip.
        spans: ``(family, start_frame, end_frame)`` per action (end exclusive).
    """

    motion: Motion
    captions: list[str]
    actions: list[str]
    group: str
    params: dict
    spans: list[tuple[str, int, int]]


def _clip_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([seed32(seed), 1, int(index)])


def synthesize_clip(
    seed: int, index: int, families: list[str] | None = None, variety: float = DEFAULT_VARIETY
) -> SynthClip:
    """Clip ``index`` of the corpus with seed ``seed`` (the same arguments always give the same clip).

    Args:
        seed: corpus seed (any integer; taken modulo 2^32).
        index: clip index, >= 0.
        families: optionally force the action sequence (names from :data:`ACTION_FAMILIES`), keeping
            everything else as drawn; used for tests and previews.
        variety: amount of posture style (head turns and nods, trunk bends and twists, wrist
            rotations, finger curls, idle arm poses; :mod:`semoco_motion.synth.style`) layered on
            the actions; 0 gives the clips of ``semoco-synth/1`` exactly, 1 the default.
    """
    if index < 0:
        raise ValueError(f"clip index must be >= 0, got {index}")
    if families is not None:
        unknown = [f for f in families if f not in FAMILIES]
        if unknown or not 1 <= len(families) <= 3:
            raise ValueError(f"families must be 1-3 of {ACTION_FAMILIES}; got {families}")
    pid = performer_of(seed, index)
    perf = draw_performer(seed, pid)
    rng = _clip_rng(seed, index)
    plan = plan_clip(rng, perf, families)
    rendered = render_plan(plan)
    # the style has its own stream, so the plan, the life sway and the captions stay as drawn
    style = add_posture_style(rendered.channels, perf, style_rng(seed32(seed), index), variety)
    add_life(rendered.channels, rng)
    pose = solve(rendered.channels)
    captions = paraphrases([(a.family, a.params) for a in plan.actions], rng)
    motion = motion_from_pose(pose, captions, source=f"synth:{seed}:{index}")
    spans = rendered.spans
    params = {
        "generator": GENERATOR_ID,
        "seed": int(seed),
        "index": int(index),
        "fps": FPS,
        "num_frames": motion.num_frames,
        "duration_s": round(motion.num_frames / FPS, 4),
        "performer": perf.to_dict(),
        "style": style,
        "actions": [
            {
                "family": a.family,
                "params": _jsonable(a.params),
                "start_s": round(s / FPS, 4),
                "end_s": round(e / FPS, 4),
            }
            for a, (_, s, e) in zip(plan.actions, spans, strict=True)
        ],
    }
    return SynthClip(
        motion=motion,
        captions=captions,
        actions=[a.family for a in plan.actions],
        group=f"synth-s{seed32(seed)}-p{pid:06d}",
        params=params,
        spans=spans,
    )


def synthesize_corpus(
    n: int, seed: int, start: int = 0, variety: float = DEFAULT_VARIETY
) -> Iterator[SynthClip]:
    """Clips ``start .. start + n - 1`` of the corpus with seed ``seed``, lazily (``variety``: see
    :func:`synthesize_clip`)."""
    for i in range(start, start + n):
        yield synthesize_clip(seed, i, variety=variety)


def motion_from_pose(pose: Pose, captions: list[str], source: str) -> Motion:
    """A float32 :class:`Motion` from a solved pose (parent-local rotations, root translation)."""
    local = torch.from_numpy(pose.local.astype(np.float32))
    root = torch.from_numpy(pose.root.astype(np.float32))
    return Motion(SKELETON, FPS, root, local, list(captions), source)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return round(value, 5)
    return value


__all__ = [
    "ACTION_FAMILIES",
    "DEFAULT_VARIETY",
    "GENERATOR_ID",
    "SynthClip",
    "motion_from_pose",
    "synthesize_clip",
]
__all__ += ["synthesize_corpus"]
