"""The caption grammar: HumanML3D-style paraphrases of a clip's action sequence.

A caption is ``subject + phrase(action 1) [+ connector + phrase(action 2) ...]``.
Every family has several verb-phrase templates, and every template names the
parameters that tell the action apart from its neighbours: direction (left /
right, forward / backward), the hand or foot used, the speed class and the
number of repetitions where it varies. Paraphrases of one clip differ in
subject, phrase templates, synonyms and connectors; :func:`paraphrases`
returns distinct strings.
"""

from __future__ import annotations

import numpy as np

SUBJECTS = (
    ("a person", "their"),
    ("someone", "their"),
    ("the person", "their"),
    ("a man", "his"),
    ("a woman", "her"),
    ("a figure", "its"),
    ("an individual", "their"),
    ("the man", "his"),
    ("the woman", "her"),
    ("a human", "their"),
)

CONNECTORS = (" then ", ", then ", " and then ", ", after that ", ", and afterwards ", ", then ")
FINAL_CONNECTORS = (" and finally ", ", and lastly ", ", then finally ", " and then ")

COUNT_WORDS = {1: "once", 2: "twice", 3: "three times", 4: "four times", 5: "five times", 6: "six times"}
NUMBER_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


def _count(n: int, rng: np.random.Generator) -> str:
    if n == 2 and rng.random() < 0.5:
        return "two times"
    return COUNT_WORDS[n]


def _pick(rng: np.random.Generator, options) -> str:
    return str(options[int(rng.integers(len(options)))])


def _direction(side: str, rng: np.random.Generator) -> str:
    return _pick(rng, (f"to the {side}", f"to the {side}", f"to {{pos}} {side}"))


# each phrase function returns the list of templates; {pos} is the possessive of the subject


def _walk(p: dict, rng: np.random.Generator) -> list[str]:
    fwd = _pick(rng, ("forward", "forward", "ahead", "straight ahead", "forwards"))
    c = p["speed_class"]
    if c == "slow":
        return [
            f"walks {fwd} slowly",
            f"slowly walks {fwd}",
            f"strolls {fwd} at a slow pace",
            f"walks {fwd} leisurely",
            f"takes a slow walk {fwd}",
            f"ambles slowly {fwd}",
        ]
    if c == "fast":
        return [
            f"walks {fwd} quickly",
            f"quickly walks {fwd}",
            f"walks briskly {fwd}",
            f"walks {fwd} at a fast pace",
            f"hurries {fwd} at a brisk walk",
            f"strides {fwd} quickly",
        ]
    return [
        f"walks {fwd}",
        f"walks {fwd} at a normal pace",
        f"walks {fwd} at a steady pace",
        f"takes a few steps {fwd}",
        f"walks {fwd} casually",
        f"moves {fwd} at a walking pace",
    ]


def _jog(p: dict, rng: np.random.Generator) -> list[str]:
    fwd = _pick(rng, ("forward", "ahead", "straight ahead", "forwards"))
    return [
        f"jogs {fwd}",
        f"jogs {fwd} at a light pace",
        f"does a light jog {fwd}",
        f"jogs {fwd} steadily",
        f"goes for a short jog {fwd}",
        f"runs {fwd} at a jogging pace",
    ]


def _run(p: dict, rng: np.random.Generator) -> list[str]:
    fwd = _pick(rng, ("forward", "ahead", "straight ahead", "forwards"))
    return [
        f"runs {fwd}",
        f"runs {fwd} fast",
        f"sprints {fwd}",
        f"dashes {fwd}",
        f"runs quickly {fwd}",
        f"breaks into a run {fwd}",
    ]


def _walk_backward(p: dict, rng: np.random.Generator) -> list[str]:
    slow = p["speed_class"] == "slow"
    adv = _pick(rng, ("slowly", "carefully", "cautiously")) if slow else ""
    back = _pick(rng, ("backward", "backwards"))
    phrases = [
        f"walks {back}",
        f"steps {back}",
        f"moves {back} step by step",
        f"backs up, walking {back}",
        f"walks {back} without turning around",
        f"retreats {back}",
    ]
    if slow:
        phrases = [f"{ph} {adv}" if i % 2 else f"{adv} {ph}" for i, ph in enumerate(phrases)]
    return phrases


def _side_step(p: dict, rng: np.random.Generator) -> list[str]:
    d = _direction(p["direction"], rng)
    k = NUMBER_WORDS[p["steps"]]
    return [
        f"side-steps {d}",
        f"steps sideways {d}",
        f"shuffles sideways {d}",
        f"takes {k} side steps {d}",
        f"moves sideways {d}",
        f"sidesteps {k} times {d}",
    ]


def _turn(p: dict, rng: np.random.Generator) -> list[str]:
    side = p["direction"]
    d = _direction(side, rng)
    a = p["angle_deg"]
    if a >= 170:
        return [
            f"turns around {d}",
            f"turns 180 degrees {d}",
            f"turns all the way around {d}",
            f"does a half turn {d}",
            f"turns around to face the other way, turning {side}",
            f"turns back {d}",
        ]
    if a >= 120:
        return [
            f"turns sharply {d}",
            f"turns 135 degrees {d}",
            f"makes a sharp turn {d} in place",
            f"turns most of the way around {d}",
            f"pivots sharply {d}",
        ]
    return [
        f"turns {side}",
        f"turns {d}",
        f"turns 90 degrees {d}",
        f"makes a quarter turn {d}",
        f"turns {d} in place",
        f"pivots {d}",
    ]


def _walk_curve(p: dict, rng: np.random.Generator) -> list[str]:
    side = p["direction"]
    d = _direction(side, rng)
    if p["shape"] == "circle":
        return [
            f"walks in a circle {d}",
            f"walks around in a full circle, turning {side}",
            f"circles around {d}",
            f"walks a complete circle {d}",
            f"walks in a loop curving {d}",
        ]
    if p["shape"] == "half":
        return [
            f"walks in a half circle {d}",
            f"walks in a semicircle {d}",
            f"makes a u-turn {d} while walking",
            f"walks along a curve {d} until facing back",
            f"walks a wide u-turn {d}",
        ]
    return [
        f"walks forward and curves {d}",
        f"walks in an arc {d}",
        f"walks along a curved path {d}",
        f"walks and gradually turns {d}",
        f"walks forward, bending {d}",
        f"follows a curve {d} while walking",
    ]


def _crouch_walk(p: dict, rng: np.random.Generator) -> list[str]:
    fwd = _pick(rng, ("forward", "ahead", "forwards"))
    return [
        f"sneaks {fwd} in a crouch",
        f"walks {fwd} crouched down",
        f"crouches and walks {fwd}",
        f"creeps {fwd} bent low",
        f"moves {fwd} in a low crouch",
        f"tiptoes {fwd} while crouching",
    ]


def _spin(p: dict, rng: np.random.Generator) -> list[str]:
    d = _direction(p["direction"], rng)
    return [
        f"spins around {d}",
        f"spins in a full circle {d}",
        f"twirls around {d}",
        f"does a full 360 degree turn {d}",
        f"turns around in a complete circle {d}",
        f"quickly spins once {d}",
    ]


def _jump_forward(p: dict, rng: np.random.Generator) -> list[str]:
    r = p["reps"]
    if r == 1:
        return [
            "jumps forward",
            "leaps forward",
            "jumps forward with both feet",
            "does a jump forward",
            "hops forward with both feet together",
            "takes a jump ahead",
        ]
    c = _count(r, rng)
    k = NUMBER_WORDS[r]
    return [
        f"jumps forward {c}",
        f"leaps forward {c}",
        f"does {k} jumps forward",
        f"jumps ahead with both feet {c}",
        f"makes {k} forward jumps",
    ]


def _jump_in_place(p: dict, rng: np.random.Generator) -> list[str]:
    r = p["reps"]
    where = _pick(rng, ("in place", "on the spot"))
    if r == 1:
        return [
            f"jumps {where}",
            f"jumps up {where}",
            "does a vertical jump",
            "jumps straight up once",
            f"leaps up {where}",
        ]
    c = _count(r, rng)
    k = NUMBER_WORDS[r]
    return [
        f"jumps {where} {c}",
        f"jumps up and down {c}",
        f"does {k} jumps {where}",
        f"hops up {c} {where}",
        f"jumps straight up {c}",
    ]


def _squat(p: dict, rng: np.random.Generator) -> list[str]:
    r = p["reps"]
    arms = " with arms stretched forward" if p["arms_forward"] else " with hands on the hips"
    if r == 1:
        return [
            "squats down and stands back up",
            "does a squat",
            f"does a deep squat{arms}",
            "bends the knees into a squat and rises again",
            "squats once",
        ]
    c = _count(r, rng)
    k = NUMBER_WORDS[r]
    return [
        f"squats {c}",
        f"does {k} squats",
        f"does {k} squats{arms}",
        f"squats down and up {c}",
        f"performs {k} squats in a row",
    ]


def _kneel(p: dict, rng: np.random.Generator) -> list[str]:
    k = p["knee"]
    if p["variant"] == "down":
        return [
            f"kneels down on the {k} knee",
            f"goes down on {{pos}} {k} knee",
            f"kneels on one knee, the {k} one",
            f"drops to the {k} knee",
            f"lowers onto {{pos}} {k} knee",
        ]
    return [
        f"kneels down on the {k} knee and stands back up",
        f"goes down on {{pos}} {k} knee, then gets up again",
        f"kneels on the {k} knee and rises",
        f"drops to the {k} knee before standing up",
        f"briefly kneels on {{pos}} {k} knee and stands up",
    ]


def _sit(p: dict, rng: np.random.Generator) -> list[str]:
    v = p["variant"]
    if v == "down":
        return [
            "sits down",
            "sits down on a chair",
            "takes a seat",
            "lowers into a seat",
            "sits down slowly",
        ]
    if v == "up":
        return [
            "stands up from a chair",
            "gets up from a seated position",
            "rises from sitting",
            "stands up after sitting",
            "gets up out of a chair",
        ]
    return [
        "sits down and then stands back up",
        "sits down on a chair and gets up again",
        "takes a seat and then rises",
        "sits for a moment and stands up",
        "sits down briefly before standing again",
    ]


def _wave(p: dict, rng: np.random.Generator) -> list[str]:
    h = p["hand"]
    high = p["high"]
    over = _pick(rng, (" above the head", " high above the head")) if high else ""
    return [
        f"waves with the {h} hand{over}",
        f"waves {{pos}} {h} hand{over}",
        f"raises the {h} hand and waves{over}",
        f"waves hello with the {h} hand",
        f"gives a wave with {{pos}} {h} hand",
        f"lifts {{pos}} {h} arm and waves{over}",
    ]


def _punch(p: dict, rng: np.random.Generator) -> list[str]:
    h = p["hand"]
    r = p["reps"]
    if h == "alternate":
        k = NUMBER_WORDS[r]
        return [
            f"throws {k} punches, alternating left and right",
            "punches with both fists, one after the other",
            "boxes, punching with the left and right hands in turn",
            f"throws {k} alternating punches",
            "punches forward alternately with the left and the right",
        ]
    if r == 1:
        return [
            f"punches with the {h} hand",
            f"throws a {h} punch",
            f"punches forward with the {h} fist",
            f"throws a single punch with {{pos}} {h} hand",
            f"jabs forward with the {h} hand",
        ]
    c = _count(r, rng)
    k = NUMBER_WORDS[r]
    return [
        f"punches {c} with the {h} hand",
        f"throws {k} {h} punches",
        f"punches forward with the {h} fist {c}",
        f"jabs {c} with {{pos}} {h} hand",
        f"throws {k} punches using the {h} arm",
    ]


def _kick(p: dict, rng: np.random.Generator) -> list[str]:
    f = p["foot"]
    r = p["reps"]
    if r == 1:
        return [
            f"kicks with the {f} leg",
            f"kicks forward with the {f} foot",
            f"does a front kick with {{pos}} {f} leg",
            f"kicks {{pos}} {f} leg forward",
            f"throws a kick with the {f} foot",
        ]
    c = _count(r, rng)
    return [
        f"kicks {c} with the {f} leg",
        f"kicks forward {c} with the {f} foot",
        f"does two front kicks with {{pos}} {f} leg",
        f"kicks {{pos}} {f} leg forward {c}",
        f"throws {f}-footed kicks {c}",
    ]


def _raise_arms(p: dict, rng: np.random.Generator) -> list[str]:
    a = p["arms"]
    if a == "both":
        return [
            "raises both arms above the head",
            "lifts both arms up high",
            "puts both hands up in the air",
            "raises {pos} arms overhead and lowers them",
            "stretches both arms up above the head",
        ]
    return [
        f"raises the {a} arm above the head",
        f"lifts {{pos}} {a} arm up high",
        f"puts the {a} hand up in the air",
        f"raises {{pos}} {a} hand overhead and lowers it",
        f"reaches up with the {a} arm",
    ]


def _clap(p: dict, rng: np.random.Generator) -> list[str]:
    c = _count(p["claps"], rng)
    k = NUMBER_WORDS[p["claps"]]
    return [
        f"claps {c}",
        f"claps {{pos}} hands {c}",
        f"claps {k} times in front of the chest" if p["claps"] > 1 else "claps once in front of the chest",
        f"brings the hands together {c}",
        f"gives {k} claps" if p["claps"] > 1 else "gives a single clap",
        f"applauds, clapping {c}",
    ]


def _bow(p: dict, rng: np.random.Generator) -> list[str]:
    if p["depth"] == "deep":
        return [
            "bows deeply",
            "takes a deep bow",
            "bends forward at the waist in a deep bow",
            "bows low and straightens up",
            "makes a deep bow",
        ]
    return [
        "bows slightly",
        "gives a slight bow",
        "nods forward in a small bow",
        "bows a little and straightens up",
        "makes a short, shallow bow",
    ]


def _look_around(p: dict, rng: np.random.Generator) -> list[str]:
    a, b = p["first"], ("right" if p["first"] == "left" else "left")
    more = " and repeats" if p["reps"] > 1 else ""
    twice = " twice" if p["reps"] > 1 else ""
    return [
        f"looks around, first to the {a} and then to the {b}{more}",
        f"looks to the {a} and then to the {b}{more}",
        f"turns {{pos}} head {a} and then {b}{twice}",
        f"glances {a}, then {b}{twice}",
        f"looks {a} and {b}{twice}",
    ]


PHRASES = {
    "walk": _walk,
    "jog": _jog,
    "run": _run,
    "walk_backward": _walk_backward,
    "side_step": _side_step,
    "turn": _turn,
    "walk_curve": _walk_curve,
    "crouch_walk": _crouch_walk,
    "spin": _spin,
    "jump_forward": _jump_forward,
    "jump_in_place": _jump_in_place,
    "squat": _squat,
    "kneel": _kneel,
    "sit": _sit,
    "wave": _wave,
    "punch": _punch,
    "kick": _kick,
    "raise_arms": _raise_arms,
    "clap": _clap,
    "bow": _bow,
    "look_around": _look_around,
}


def paraphrases(actions: list[tuple[str, dict]], rng: np.random.Generator, count: int = 4) -> list[str]:
    """``count`` distinct captions (at least 3) for a sequence of ``(family, params)``.

    Args:
        actions: the clip's actions in order.
        rng: the clip's generator (captions are deterministic with the clip).
        count: how many paraphrases to return.
    """
    out: list[str] = []
    subject_order = rng.permutation(len(SUBJECTS))
    # each paraphrase takes a different template of the first action where it can, so they differ
    # even when the subjects happen to match
    offsets = rng.permutation(64)
    for attempt in range(64):
        subject, pos = SUBJECTS[subject_order[attempt % len(SUBJECTS)]]
        parts = []
        for i, (family, params) in enumerate(actions):
            templates = PHRASES[family](params, rng)
            k = (offsets[attempt] + i * 3) % len(templates) if i == 0 else int(rng.integers(len(templates)))
            parts.append(templates[k].replace("{pos}", pos))
        text = subject + " " + parts[0]
        for i, ph in enumerate(parts[1:], start=1):
            last = i == len(parts) - 1 and len(parts) > 2
            text += _pick(rng, FINAL_CONNECTORS if last else CONNECTORS) + ph
        if len(actions) > 1 and rng.random() < 0.2:
            text = text.replace(subject + " ", subject + " first ", 1)
        text = text + "."
        if text not in out:
            out.append(text)
        if len(out) >= count:
            break
    return out
