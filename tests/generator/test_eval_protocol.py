"""The generator evaluation's protocol on fabricated evaluator embeddings: blocks, label-aware
galleries, the paper's 256-clip repeats and their fallback, the report's gallery_draw."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from semoco_generator.eval.scoring import MotionStats, score_block
from semoco_generator.eval.text_to_motion import EvalClip, block_results, eval_blocks
from semoco_motion.errors import MotionInputError

STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
CONTENTS = ("walk", "run", "wave-left-hand", "wave-right-hand", "raise-up-both-hands")


def _clips() -> list[EvalClip]:
    """300 synthetic clips (each its own label), 35 labels x 8 bandai takes, 5 uncaptioned mocap windows."""
    codes, anchor = torch.zeros(4, 16, dtype=torch.long), np.zeros(465, dtype=np.float32)
    out = [EvalClip(f"syn{i}", "synthetic", [f"synthetic {i}", f"synthetic {i} again"], codes, anchor, 15)
           for i in range(300)]  # fmt: skip
    for c in CONTENTS:
        for s in STYLES:
            out += [EvalClip(f"bandai-{c}-{s}-{k}", "bandai", [f"{s} {c}"], codes, anchor, 15,
                             label=f"{c}/{s}", content=c) for k in range(8)]  # fmt: skip
    out += [EvalClip(f"mocap{i}", "mocap", [], codes, anchor, 15) for i in range(5)]
    return out


def _stats(seed: int, n: int) -> list[MotionStats]:
    g = torch.Generator().manual_seed(seed)
    emb = torch.nn.functional.normalize(torch.randn(n, 8, generator=g), dim=-1)
    return [MotionStats(e, 0.1, 10, 50.0, 5) for e in emb]


def _results(clips: list[EvalClip], repeats: int = 3, clips_per_repeat: int | None = 256) -> dict:
    captioned = [i for i, c in enumerate(clips) if c.captions]
    real, other = _stats(0, len(clips)), _stats(1, len(clips))
    captions = sorted({cap for c in clips for cap in c.captions})
    text = dict(zip(captions, _stats(2, len(captions)), strict=True))
    text_emb = {k: v.embedding for k, v in text.items()}

    def stats_of(row: str, i: int, r: int) -> MotionStats:
        return real[i] if row == "real" else other[i]

    draws = [{i: r % len(clips[i].captions) for i in captioned} for r in range(repeats)]
    return block_results(clips, captioned, stats_of, text_emb, draws, 32, 0, clips_per_repeat)


def test_blocks_overall_per_source_and_per_content() -> None:
    clips = _clips()
    blocks = eval_blocks(clips, [i for i, c in enumerate(clips) if c.captions])
    assert list(blocks)[:4] == ["overall", "source:bandai", "source:mocap", "source:synthetic"]
    assert sorted(b for b in blocks if b.startswith("content:")) == sorted(
        f"content:bandai/{c}" for c in CONTENTS
    )
    assert len(blocks["overall"]) == 300 + 280 and len(blocks["content:bandai/walk"]) == 56


def test_gallery_draw_per_block() -> None:
    results = _results(_clips())
    # 256 clips per repeat: 8 galleries of 32 distinct labels, where the block fills them
    for name in ("overall", "source:synthetic"):
        draw = results[name]["gallery_draw"]
        assert (draw["clips_per_repeat"], draw["gallery_size"], draw["galleries"]) == (256, 32, 8), name
        assert draw["chance"] == 1 / 32 and draw["repeats"] == 3 and not draw["whole_block"]
    # bandai: 280 takes but 35 labels of 8 takes: 8 galleries of 32 distinct labels fit (35 x 8 >= 256)
    assert results["source:bandai"]["gallery_draw"]["galleries"] == 8
    # a content block: one gallery of its 7 styles
    walk = results["content:bandai/walk"]["gallery_draw"]
    assert (walk["gallery_size"], walk["galleries"], walk["clips_per_repeat"], walk["whole_block"]) == (
        7,
        1,
        7,
        True,
    )
    assert walk["chance"] == 1 / 7 and results["content:bandai/walk"]["labels"] == 7
    # uncaptioned mocap: no galleries, no model row, the other rows on all its clips
    mocap = results["source:mocap"]
    assert mocap["gallery_draw"]["gallery_size"] is None and mocap["rows"]["model"] is None
    assert mocap["rows"]["null_text"]["FID"] is not None and mocap["rows"]["real"]["R@1"] is None
    # every row of a captioned block: the same metric set, n = repeats
    rows = results["overall"]["rows"]
    assert rows["model"]["R@3"]["n"] == 3 and rows["real"]["FID"] is None and rows["codec"]["FID"]["mean"] > 0


def test_small_blocks_fall_back_to_whole_block_galleries() -> None:
    clips = _clips()[:100] + _clips()[300:]  # 100 synthetic clips: below 256
    results = _results(clips)
    draw = results["source:synthetic"]["gallery_draw"]
    assert (draw["gallery_size"], draw["galleries"], draw["clips_per_repeat"], draw["whole_block"]) == (
        100,
        1,
        100,
        True,
    )
    assert results["source:synthetic"]["gallery_size"] == 100


def test_score_block_scores_any_motions_against_real_clips() -> None:
    # motions that ARE the real ones, and captions on them: perfect retrieval, FID 0; the draw never
    # pits a clip against another of its label (two takes per label share the caption embedding)
    labels = [f"l{i // 2}" for i in range(600)]
    real = _stats(3, 300)
    real = [real[i // 2] for i in range(600)]  # the two takes of a label embed alike
    from semoco_motion.metrics import plan_gallery_draw

    draw = plan_gallery_draw(labels)
    out = score_block(labels, {"real": lambda p, r: real[p], "model": lambda p, r: real[p]},
                      lambda p, r: real[p].embedding, draw, repeats=4, seed=0)  # fmt: skip
    assert out["model"]["R@1"]["mean"] == 1.0 and out["model"]["FID"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert out["model"]["R@1"]["n"] == 4 and out["real"]["FID"] is None


def test_clips_per_repeat_option_is_checked() -> None:
    from semoco_generator.options import EvaluateOptions

    args = ("m", "c", "e", "p", "k", "t")
    assert EvaluateOptions(*args).clips_per_repeat == 256 and EvaluateOptions(*args).repeats == 30
    with pytest.raises(MotionInputError, match="multiple of the gallery size"):
        EvaluateOptions(*args, clips_per_repeat=100)
