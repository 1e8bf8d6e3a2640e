"""The text-to-motion report's words and tables: rows, metrics, notes and the markdown table.

:func:`semoco_generator.eval.text_to_motion.evaluate_generator` computes the figures and writes
the JSON report; this module names what it holds and renders it (:func:`markdown_report`).
"""

from __future__ import annotations

from typing import Any

ROWS = ("real", "codec", "model", "null_text")
ROW_LABELS = {"real": "real motion", "codec": "codec reconstruction", "model": "model",
              "null_text": "model, null text"}  # fmt: skip
METRICS = ("FID", "R@1", "R@2", "R@3", "R@5", "MedR", "MM-Dist", "Align", "Diversity",
           "FootSkate_m_s", "Jerk_m_s3")  # fmt: skip
DIVERSITY_PAIRS = 300


MODE_NOTES = {
    "regenerate": "every repeat samples the model and null-text rows afresh (the paper's protocol)",
    "once": "cheaper demo mode: each caption of each clip (or its first captions_per_clip) sampled once "
    "(and each clip once with the null text) before the repeats; every repeat draws one of those captions "
    "per clip for every row and takes its sample, so only the caption draw and the galleries change between "
    "repeats",
}
UNCAPTIONED_NOTE = (
    "a block with captioned clips is scored on those (text metrics and the model row need a caption), so the "
    "overall block holds the captioned clips only; a source without captions is scored on all its clips in "
    "every repeat, with FID, Diversity, FootSkate and Jerk for the real, codec and null-text rows, and no "
    "model row"
)
DEFINITIONS = {
    "FID": "Frechet distance to the real embeddings of the same clips (evaluator space); the real row is the reference",
    "R@k, MedR": "text -> motion in galleries of distinct labels (a labelled source's takes of one content "
    "and style are one label, any other clip its own), one caption per clip; each repeat draws the block's "
    "gallery_draw (the paper's 256 clips, 8 galleries of 32; a block that cannot fill it: one gallery of all "
    "its distinct labels, one clip of each), and every metric is computed on the drawn clips",
    "MM-Dist": "mean Euclidean distance of (caption, motion) embedding pairs",
    "Align": "mean cosine of (caption, motion) embedding pairs",
    "Diversity": f"mean distance of {DIVERSITY_PAIRS} random pairs of the row's motion embeddings",
    "FootSkate_m_s": "mean horizontal foot speed at contacts (speed < 0.15 m/s, height < 0.12 m), world space, 50 fps",
    "Jerk_m_s3": "mean magnitude of the third finite difference of joint positions / dt^3, 50 fps",
    "std": "sample standard deviation (ddof = 1) over the repeats",
}


def _cell(v: dict[str, float] | None, digits: int) -> str:
    if v is None:
        return "-"
    return f"{v['mean']:.{digits}f} ± {v['std']:.{digits}f}"


def _draw_words(draw: dict[str, Any] | None) -> str:
    if not draw or not draw.get("gallery_size"):
        return "no galleries (every clip in every repeat)"
    whole = ", one whole-block gallery" if draw["whole_block"] else ""
    return (f"{draw['clips_per_repeat']} clips per repeat: {draw['galleries']} galleries of "
            f"{draw['gallery_size']} distinct labels{whole} (chance R@1 {draw['chance']:.3f})")  # fmt: skip


def markdown_report(report: dict[str, Any]) -> str:
    """The report's tables in markdown: one per block (overall first, then per source)."""
    digits = {
        "FID": 3,
        "MedR": 1,
        "MM-Dist": 3,
        "Align": 3,
        "Diversity": 3,
        "FootSkate_m_s": 3,
        "Jerk_m_s3": 0,
    }
    heads = ["FID", "R@1", "R@2", "R@3", "R@5", "MedR", "MM-Dist", "Align", "Diversity",
             "FootSkate (m/s)", "Jerk (m/s^3)"]  # fmt: skip
    lines = [
        f"# Generator evaluation ({report['split']} split)",
        "",
        f"- mode: **{report['mode']}** ({report['mode_note']}); {report['repeats']} repeats (mean ± sample std), "
        f"seed {report['seed']}",
        f"- model {report['model']['model_id']} ({report['model']['dir']}), codec {report['codec']['codec_id']}, "
        f"evaluator {report['evaluator']['evaluator_id']}",
        f"- sampling: CFG {report['sampling']['cfg_scale']}, temperatures {report['sampling']['temperature']}, "
        f"top-p {report['sampling']['top_p']}, top-k {report['sampling']['top_k']}, ground-truth lengths, "
        "canonical anchor",
        f"- uncaptioned clips: {report['uncaptioned']}",
        "",
    ]
    for name, block in report["results"].items():
        kind, _, what = name.partition(":")
        title = "Overall (captioned clips)" if name == "overall" else f"{kind.capitalize()} {what}"
        lines += [f"## {title}: {block['clips']} clips, {block['captioned_clips']} captioned, "
                  f"{block.get('labels', '?')} labels; {_draw_words(block.get('gallery_draw'))}", "",
                  "| row | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]  # fmt: skip
        for row in ROWS:
            metrics = block["rows"][row]
            cells = (
                ["-"] * len(METRICS)
                if metrics is None
                else [_cell(metrics[m], digits.get(m, 3)) for m in METRICS]
            )
            lines.append(f"| {ROW_LABELS[row]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
