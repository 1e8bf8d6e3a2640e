"""The generator objective: paper weights, the SUM over levels, the ramp, masking, EOS terms."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from semoco_generator.models import DualAxisOutput
from semoco_generator.train.data import eos_targets
from semoco_generator.train.losses import PAPER_LEVEL_WEIGHTS, GeneratorLossWeights, generator_loss

K = 8


def _case(seed: int = 0, lengths=(5, 3), truncated=(False, True)):
    g = torch.Generator().manual_seed(seed)
    B, T = len(lengths), max(lengths)
    lengths_t = torch.tensor(lengths)
    code_mask = torch.arange(T)[None] < lengths_t[:, None]
    codes = torch.randint(K, (B, T, 16), generator=g)
    eos_target, eos_mask = eos_targets(lengths_t, torch.tensor(truncated), T + 1)
    out = DualAxisOutput(
        torch.randn(B, T, K, generator=g),
        torch.randn(B, T, 15, K, generator=g),
        torch.randn(B, T + 1, generator=g),
        torch.zeros(B, T + 1, 4),
    )
    batch = {"codes": codes, "code_mask": code_mask, "eos_target": eos_target, "eos_mask": eos_mask}
    return out, batch


def test_paper_weights():
    w = GeneratorLossWeights()
    assert (w.semantic, w.lambda_code, w.lambda_code_ramp_steps, w.eos) == (1.5, 0.3, 5000, 1.0)
    assert w.level_weights == PAPER_LEVEL_WEIGHTS and len(w.level_weights) == 15
    assert (
        w.level_weights[0] == 1.2
        and set(w.level_weights[1:11]) == {1.0}
        and set(w.level_weights[11:]) == {0.7}
    )
    assert sum(w.level_weights) == pytest.approx(14.0)  # a sum, not a mean
    assert GeneratorLossWeights.from_dict({"lambda_code_ramp_steps": 60}).lambda_code_ramp_steps == 60
    with pytest.raises(ValueError, match="unknown loss weight keys"):
        GeneratorLossWeights.from_dict({"lamda": 1})


def test_lambda_code_ramps_linearly_from_zero():
    w = GeneratorLossWeights()
    assert [w.code_weight(s) for s in (0, 2500, 5000, 90_000)] == pytest.approx([0.0, 0.15, 0.3, 0.3])
    assert GeneratorLossWeights(lambda_code_ramp_steps=0).code_weight(0) == 0.3


def test_total_is_the_paper_objective_by_hand():
    out, batch = _case()
    step = 1000
    terms = generator_loss(out, batch, step)
    m = batch["code_mask"]
    codes = batch["codes"][m]
    sem = F.cross_entropy(out.semantic_logits[m], codes[:, 0])
    levels = [F.cross_entropy(out.kinematic_logits[m][:, i], codes[:, i + 1]) for i in range(15)]
    code = sum(w * ce for w, ce in zip(PAPER_LEVEL_WEIGHTS, levels, strict=True))
    em = batch["eos_mask"]
    eos = F.binary_cross_entropy_with_logits(out.eos_logits[em], batch["eos_target"][em])
    want = 1.5 * sem + 0.3 * (step / 5000) * code + 1.0 * eos
    assert float(terms["total"]) == pytest.approx(float(want), rel=1e-6)
    assert float(terms["code"]) == pytest.approx(float(code), rel=1e-6)
    assert float(terms["semantic"]) == pytest.approx(float(sem), rel=1e-6)
    assert float(terms["lambda_code"]) == pytest.approx(0.06)
    for i in range(15):
        assert float(terms[f"ce/kin{i + 1:02d}"]) == pytest.approx(float(levels[i]), rel=1e-6)
        assert 0.0 <= float(terms[f"acc/kin{i + 1:02d}"]) <= 1.0
    # the sum over levels: scaling one level's weight moves the total by exactly that level's CE
    w2 = GeneratorLossWeights(level_weights=(2.2, *PAPER_LEVEL_WEIGHTS[1:]), lambda_code_ramp_steps=0)
    t1 = generator_loss(out, batch, 0, GeneratorLossWeights(lambda_code_ramp_steps=0))["total"]
    t2 = generator_loss(out, batch, 0, w2)["total"]
    assert float(t2 - t1) == pytest.approx(0.3 * float(levels[0]), rel=1e-5)


def test_invalid_tokens_do_not_count():
    out, batch = _case()
    base = generator_loss(out, batch, 10_000)
    m, em = batch["code_mask"], batch["eos_mask"]
    noisy = DualAxisOutput(
        torch.where(m[..., None], out.semantic_logits, torch.full_like(out.semantic_logits, 1e4)),
        torch.where(m[..., None, None], out.kinematic_logits, torch.full_like(out.kinematic_logits, -1e4)),
        torch.where(em, out.eos_logits, torch.full_like(out.eos_logits, 1e4)),
        out.hidden,
    )
    codes = batch["codes"].clone()
    codes[~m] = 7
    changed = generator_loss(noisy, {**batch, "codes": codes}, 10_000)
    for k in base:
        assert float(changed[k]) == pytest.approx(float(base[k]), rel=1e-6), k


def test_eos_terms_and_accuracy():
    out, batch = _case(lengths=(4, 3), truncated=(False, True))
    # the clip's end is certain, everything else clearly not: EOS accuracy 1
    logits = torch.where(batch["eos_target"] > 0, torch.tensor(9.0), torch.tensor(-9.0))
    terms = generator_loss(out._replace(eos_logits=logits), batch, 0)
    assert float(terms["acc/eos"]) == 1.0 and float(terms["acc/eos_end"]) == 1.0
    assert float(terms["eos"]) < 1e-3
    # the truncated row has no positive target, and its position `len` is not scored
    assert batch["eos_target"][1].sum() == 0 and not batch["eos_mask"][1, 3]
    flipped = logits.clone()
    flipped[1, 3] = 9.0  # a confident EOS at the crop point costs nothing: it is masked out
    assert float(generator_loss(out._replace(eos_logits=flipped), batch, 0)["eos"]) == pytest.approx(
        float(terms["eos"])
    )
    only_crops = generator_loss(*_case(lengths=(3, 3), truncated=(True, True)), 0)
    assert "acc/eos_end" not in only_crops and math.isfinite(float(only_crops["eos"]))


def test_gradient_flows_only_through_total():
    out, batch = _case()
    sem = out.semantic_logits.clone().requires_grad_()
    terms = generator_loss(out._replace(semantic_logits=sem), batch, 0)
    terms["total"].backward()
    assert sem.grad is not None and float(sem.grad[~batch["code_mask"]].abs().sum()) == 0.0
    assert all(not v.requires_grad for k, v in terms.items() if k != "total")
