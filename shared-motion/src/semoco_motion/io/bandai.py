"""Bandai-Namco-Research-Motiondataset-2: take names, labels and captions.

The dataset (Bandai Namco Research Inc., CC BY-NC 4.0) has 2,902 BVH takes at 30 fps, each one
*content* (what is done: walk, walk-turn-left, ..., raise-up-right-hand) in one *style* (how:
active, elderly, exhausted, feminine, masculine, normal, youthful). A take's labels come from its
JSON annotation (``{"content": i, "style": j}``, indices into ``cfg/content_label.txt`` and
``cfg/style_label.txt``) and, as a check, from its file name
``dataset-2_{content}_{style}_{take:03d}.bvh``: the two must agree.

Captions: the labels say what and how, so every take gets several paraphrases of its content and
style (:func:`take_captions`), drawn per take from a seeded generator, as the synthesizer's clips
carry several paraphrases of their actions (:mod:`semoco_motion.synth.captions`). A caption
carries the style either in its subject ("an elderly person waves with the right hand") or in an
adverbial ("someone walks forward and turns to the left, exhausted"); "left" and "right" are the
performer's, so the mirror augmentation's word swap keeps them true.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semoco_motion.errors import MotionInputError

#: The folder the archive and the public repository's ``dataset/`` hold.
DATASET_FOLDER = "Bandai-Namco-Research-Motiondataset-2"
#: The archive as the dataset's users pass it around (the folder above, tar + xz).
ARCHIVE_NAME = "dataset-2.tar.xz"
#: Where a ``git clone`` of the public repository keeps the folder.
CLONE_SUBFOLDER = f"dataset/{DATASET_FOLDER}"
REPOSITORY = "https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
CREDIT = "Bandai-Namco-Research-Motiondataset, Bandai Namco Research Inc., CC BY-NC 4.0"

#: The dataset's contents and styles, in the order of its label files (the JSON indices).
CONTENTS = (
    "walk",
    "walk-turn-left",
    "walk-turn-right",
    "run",
    "wave-both-hands",
    "wave-left-hand",
    "wave-right-hand",
    "raise-up-both-hands",
    "raise-up-left-hand",
    "raise-up-right-hand",
)
STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
#: The label files name every label with this prefix (``dataset-2_walk``).
LABEL_PREFIX = "dataset-2_"

TAKE_NAME = re.compile(r"^dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d{3})$")

#: Captions per take: at least three phrasings, as the issue of real labelled motion asks; the
#: synthesizer gives four, but a take's label has fewer distinct phrasings than an action chain.
CAPTIONS_PER_TAKE = 3

__all__ = [
    "ARCHIVE_NAME",
    "CAPTIONS_PER_TAKE",
    "CLONE_SUBFOLDER",
    "CONTENTS",
    "CREDIT",
    "DATASET_FOLDER",
    "REPOSITORY",
    "STYLES",
    "Take",
    "caption_candidates",
    "check_label_files",
    "is_dataset_folder",
    "parse_take",
    "read_annotation",
    "take_captions",
]


@dataclass(frozen=True)
class Take:
    """One take: its file stem and labels."""

    name: str
    content: str
    style: str
    number: int

    @property
    def label(self) -> str:
        """``content/style``: takes with the same label show the same thing done the same way."""
        return f"{self.content}/{self.style}"


def parse_take(stem: str, annotation: dict | None = None, source: str = "") -> Take:
    """The take named ``stem``; ``annotation`` (its JSON) must agree with the name when given.

    Raises:
        MotionInputError: a name that is not ``dataset-2_CONTENT_STYLE_NNN`` with a known content
            and style, an annotation that is not ``{"content": 0-9, "style": 0-6}``, or one that
            names other labels than the file name (the message names ``source``).
    """
    where = source or stem
    m = TAKE_NAME.match(stem)
    if m is None or m["content"] not in CONTENTS or m["style"] not in STYLES:
        raise MotionInputError(f"{where}: not a Bandai-Namco-2 take name (dataset-2_CONTENT_STYLE_NNN)")
    take = Take(stem, m["content"], m["style"], int(m["take"]))
    if annotation is not None:
        try:
            ci, si = annotation["content"], annotation["style"]
            if not (isinstance(ci, int) and isinstance(si, int)) or ci < 0 or si < 0:
                raise ValueError
            content, style = CONTENTS[ci], STYLES[si]
        except (KeyError, TypeError, ValueError, IndexError):
            raise MotionInputError(
                f"{where}: annotation {annotation!r} is not {{'content': 0-9, 'style': 0-6}}"
            ) from None
        if (content, style) != (take.content, take.style):
            raise MotionInputError(
                f"{where}: the annotation says {content}/{style}, the file name {take.label}"
            )
    return take


def read_annotation(path: Path, where: str) -> dict:
    """A take's JSON annotation (a dict), or a user error naming ``where``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MotionInputError(
            f"{where}: missing (every take has a JSON annotation beside its BVH)"
        ) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MotionInputError(f"{where}: not a JSON annotation ({e})") from None
    if not isinstance(data, dict):
        raise MotionInputError(f"{where}: annotation {data!r} is not {{'content': 0-9, 'style': 0-6}}")
    return data


def is_dataset_folder(path: Path) -> bool:
    """Whether ``path`` looks like the unpacked dataset folder (``cfg/`` label files and ``data/``)."""
    return (path / "cfg" / "content_label.txt").is_file() and (path / "data").is_dir()


def check_label_files(folder: Path) -> None:
    """The dataset's label files must list :data:`CONTENTS` and :data:`STYLES` in this order.

    The JSON annotations index into them, so a reordered or extended label file would silently
    relabel every take.
    """
    for name, expected in (("content_label.txt", CONTENTS), ("style_label.txt", STYLES)):
        path = folder / "cfg" / name
        try:
            lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
        except FileNotFoundError:
            raise MotionInputError(f"{path}: missing; not a {DATASET_FOLDER} folder") from None
        got = tuple(ln.removeprefix(LABEL_PREFIX) for ln in lines)
        if got != expected:
            raise MotionInputError(f"{path}: lists {list(got)}, expected {list(expected)}")


# --- captions ---------------------------------------------------------------------------

# verb phrases per content; {pos} is the subject's possessive
_ACTIONS: dict[str, tuple[str, ...]] = {
    "walk": ("walks forward", "walks straight ahead", "takes a few steps forward", "walks ahead"),
    "walk-turn-left": (
        "walks forward and turns to the left",
        "walks and turns left",
        "walks ahead, then turns to {pos} left",
        "makes a left turn while walking",
    ),
    "walk-turn-right": (
        "walks forward and turns to the right",
        "walks and turns right",
        "walks ahead, then turns to {pos} right",
        "makes a right turn while walking",
    ),
    "run": ("runs forward", "runs straight ahead", "jogs forward", "runs ahead"),
    "wave-both-hands": (
        "waves with both hands",
        "waves both hands",
        "waves both arms in greeting",
        "stands and waves with both hands",
    ),
    "wave-left-hand": (
        "waves with the left hand",
        "waves {pos} left hand",
        "raises {pos} left hand and waves",
        "waves hello with the left hand",
    ),
    "wave-right-hand": (
        "waves with the right hand",
        "waves {pos} right hand",
        "raises {pos} right hand and waves",
        "waves hello with the right hand",
    ),
    "raise-up-both-hands": (
        "raises both hands",
        "lifts both arms up",
        "raises both hands above {pos} head",
        "puts both hands up",
    ),
    "raise-up-left-hand": (
        "raises the left hand",
        "lifts {pos} left arm up",
        "raises {pos} left hand above {pos} head",
        "puts the left hand up",
    ),
    "raise-up-right-hand": (
        "raises the right hand",
        "lifts {pos} right arm up",
        "raises {pos} right hand above {pos} head",
        "puts the right hand up",
    ),
}

# per style: subjects that carry the style ("an elderly person"), and adverbials that add it
# to a neutral subject ("..., tired"); "normal" has no marker of its own and only neutral subjects
_NEUTRAL = (("a person", "their"), ("someone", "their"), ("the person", "their"), ("a figure", "its"))
_STYLE_SUBJECTS: dict[str, tuple[tuple[str, str], ...]] = {
    "active": (("an energetic person", "their"), ("a lively person", "their")),
    "elderly": (("an elderly person", "their"), ("an old person", "their"), ("a senior", "their")),
    "exhausted": (("an exhausted person", "their"), ("a tired person", "their")),
    "feminine": (("a woman", "her"), ("a feminine person", "their")),
    "masculine": (("a man", "his"), ("a masculine person", "their")),
    "normal": _NEUTRAL,
    "youthful": (("a young person", "their"), ("a youthful person", "their"), ("a kid", "their")),
}
_STYLE_ADVERBIALS: dict[str, tuple[str, ...]] = {
    "active": ("energetically", "in a lively, active way", "full of energy"),
    "elderly": ("like an elderly person", "slowly, like an old person", "in an elderly manner"),
    "exhausted": ("exhausted", "wearily, as if exhausted", "tiredly"),
    "feminine": ("in a feminine way", "with a feminine manner", "femininely"),
    "masculine": ("in a masculine way", "with a masculine manner", "in a manly way"),
    "normal": ("normally", "in an ordinary way", "casually"),
    "youthful": ("in a youthful way", "youthfully", "with youthful energy"),
}


def _phrase(content: str, rng: np.random.Generator, possessive: str) -> str:
    options = _ACTIONS[content]
    return options[int(rng.integers(len(options)))].format(pos=possessive)


def caption_candidates(content: str, style: str, rng: np.random.Generator) -> list[str]:
    """Every caption form once, each with a random verb phrase: a styled subject, or a neutral
    subject with a style adverbial (``normal``: neutral subjects, adverbial optional)."""
    out = []
    for subject, pos in _STYLE_SUBJECTS[style]:
        out.append(f"{subject} {_phrase(content, rng, pos)}.")
    for adverbial in _STYLE_ADVERBIALS[style]:
        subject, pos = _NEUTRAL[int(rng.integers(len(_NEUTRAL)))]
        out.append(f"{subject} {_phrase(content, rng, pos)}, {adverbial}.")
    return out


def take_captions(take: Take, seed: int, count: int = CAPTIONS_PER_TAKE) -> list[str]:
    """``count`` distinct captions of ``take``, drawn from a generator seeded by ``seed`` and the take.

    The generator's seed is ``[seed, content index, style index, take number]``: a take's captions
    do not depend on which other takes a build holds.
    """
    if count < 1:
        raise MotionInputError(f"captions per take must be >= 1, got {count}")
    rng = np.random.default_rng([seed, CONTENTS.index(take.content), STYLES.index(take.style), take.number])
    candidates = list(dict.fromkeys(caption_candidates(take.content, take.style, rng)))
    order = rng.permutation(len(candidates))
    return [candidates[i][0].upper() + candidates[i][1:] for i in order[:count]]
