"""DualAxisLM: paper sizes on the meta device, attention structure, caches, guidance, sampling."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from semoco_generator.infer.sampling import SamplingConfig, filter_logits, guide, sample_packets
from semoco_generator.models import Attention, DualAxisLM, GeneratorConfig, RotaryEmbedding

K = 8
TEXT_DIM = 12


def tiny_model(seed: int = 0, **overrides) -> DualAxisLM:
    torch.manual_seed(seed)
    fields = {"codebook_sizes": (K,) * 16, "text_dim": TEXT_DIM, **overrides}
    return DualAxisLM(GeneratorConfig.tiny(**fields)).eval()


def batch(b: int = 3, t: int = 6, ell: int = 5, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    codes = torch.randint(0, K, (b, t, 16), generator=g)
    code_mask = torch.ones(b, t, dtype=torch.bool)
    text = torch.randn(b, ell, TEXT_DIM, generator=g)
    text_mask = torch.ones(b, ell, dtype=torch.bool)
    if b > 1:
        code_mask[1, t - 2 :] = False
        text_mask[0, 2:] = False
    return codes, code_mask, text, text_mask


# --- sizes -------------------------------------------------------------------------------


@pytest.mark.parametrize(("preset", "expected"), [("lite", 188.0e6), ("base", 391.1e6)])
def test_paper_parameter_counts_on_meta(preset, expected):
    """Flan-T5-XL's 2,048-D text, 16 x 1,024 codebooks; text encoder excluded (reference.md)."""
    config = getattr(GeneratorConfig, preset)(text_dim=2048, codebook_sizes=(1024,) * 16)
    with torch.device("meta"):
        model = DualAxisLM(config)
    n = model.count_parameters()
    assert abs(n - expected) / expected < 0.005
    # where they go: the temporal layer as reference.md itemises it
    layer = sum(p.numel() for p in model.temporal.blocks[0].parameters())
    assert layer == {"lite": 6_489_856, "base": 11_534_592}[preset]
    assert sum(p.numel() for p in model.code_predictor.blocks[0].parameters()) == 12_585_216
    assert isinstance(model.code_predictor.bridge, torch.nn.Linear) == (preset == "lite")


def test_predictor_has_no_text_path():
    with torch.device("meta"):
        model = DualAxisLM(GeneratorConfig.lite(text_conditioned=False))
    assert not hasattr(model.temporal, "text_proj") and not hasattr(model.temporal, "null_text")
    assert abs(model.count_parameters() - 186.4e6) / 186.4e6 < 0.005


def test_config_round_trip_and_checks():
    c = GeneratorConfig.tiny(codebook_sizes=[4] * 16)
    assert GeneratorConfig.from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="multiple"):
        GeneratorConfig.tiny(heads=3, kv_heads=2)
    with pytest.raises(ValueError, match="unknown"):
        GeneratorConfig.from_dict({**c.to_dict(), "wat": 1})


def test_dropout_is_off_by_default_and_only_acts_in_training():
    plain, dropped = tiny_model(seed=4), tiny_model(seed=4, dropout=0.3)
    # the paper's default holds no dropout module; with it the weights are the same parameters
    assert not any(isinstance(m, torch.nn.Dropout) for m in plain.modules())
    assert sum(isinstance(m, torch.nn.Dropout) for m in dropped.modules()) == 2 + 2  # one per block
    assert plain.state_dict().keys() == dropped.state_dict().keys()
    codes, code_mask, text, text_mask = batch()
    ref = plain(codes, code_mask, text, text_mask).semantic_logits
    torch.testing.assert_close(dropped(codes, code_mask, text, text_mask).semantic_logits, ref)  # eval
    dropped.train()
    torch.manual_seed(0)
    a = dropped(codes, code_mask, text, text_mask).semantic_logits
    b = dropped(codes, code_mask, text, text_mask).semantic_logits
    assert not torch.allclose(a, b) and not torch.allclose(a, ref)
    with pytest.raises(ValueError, match="dropout"):
        GeneratorConfig.tiny(dropout=1.0)


# --- attention ---------------------------------------------------------------------------


def test_gqa_matches_explicit_head_repeat():
    """Each KV head serves a contiguous group of query heads (repeat_interleave order)."""
    torch.manual_seed(0)
    attn = Attention(width=32, heads=4, kv_heads=2, head_dim=8, eps=1e-6)
    rope = RotaryEmbedding(8, 16, 1e6)
    x = torch.randn(2, 5, 32)
    pos = torch.arange(5).expand(2, 5)
    got = attn(x, rope, pos, is_causal=True)
    q = rope(attn.q_norm(attn.q_proj(x).view(2, 5, 4, 8).transpose(1, 2)), pos)
    k = rope(attn.k_norm(attn.k_proj(x).view(2, 5, 2, 8).transpose(1, 2)), pos)
    v = attn.v_proj(x).view(2, 5, 2, 8).transpose(1, 2)
    k, v = k.repeat_interleave(2, dim=1), v.repeat_interleave(2, dim=1)
    scores = (q @ k.transpose(-1, -2)) / 8**0.5
    scores = scores.masked_fill(torch.ones(5, 5, dtype=torch.bool).triu(1), float("-inf"))
    ref = attn.o_proj((scores.softmax(-1) @ v).transpose(1, 2).reshape(2, 5, 32))
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)


def test_block_mask_structure():
    valid = torch.tensor([[True, True, False], [True, False, False]])
    from semoco_generator.models.temporal import TemporalTransformer

    mask = TemporalTransformer.attention_mask(valid, 3)[:, 0]  # [B, 6, 6]
    assert mask[0, :, :2].all() and not mask[0, :, 2].any()  # valid text seen by all, padding by none
    assert not mask[:, :3, 3:].any()  # text never sees motion
    assert torch.equal(mask[0, 3:, 3:], torch.ones(3, 3, dtype=torch.bool).tril())  # motion causal


def test_no_leak_text_never_sees_motion_and_no_future():
    model = tiny_model()
    codes, code_mask, text, text_mask = batch()
    out = model(codes, code_mask, text, text_mask).hidden
    # changing packet 3 changes no state before it (h_0..h_3 have seen packets < 3 only)
    changed = codes.clone()
    changed[:, 3] = (changed[:, 3] + 1) % K
    out2 = model(changed, code_mask, text, text_mask).hidden
    torch.testing.assert_close(out[:, :4], out2[:, :4])
    assert not torch.allclose(out[:, 4:], out2[:, 4:])
    # the text block's states do not depend on motion: check through the code predictor's logits too
    kin = model(codes, code_mask, text, text_mask).kinematic_logits
    kin2 = model(changed, code_mask, text, text_mask).kinematic_logits
    torch.testing.assert_close(kin[:, :3], kin2[:, :3])


def test_padded_text_is_invisible():
    model = tiny_model()
    codes, code_mask, text, text_mask = batch()
    noisy = text.clone()
    noisy[~text_mask] = 100.0
    a = model(codes, code_mask, text, text_mask)
    b = model(codes, code_mask, noisy, text_mask)
    torch.testing.assert_close(a.semantic_logits, b.semantic_logits)
    # and a row alone, with its text cut to its valid length, gives the same logits as in the batch
    alone = model(codes[:1], code_mask[:1], text[:1, :2], text_mask[:1, :2])
    torch.testing.assert_close(alone.semantic_logits, a.semantic_logits[:1], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(alone.kinematic_logits, a.kinematic_logits[:1], atol=1e-5, rtol=1e-5)


def test_code_predictor_is_causal_over_levels():
    model = tiny_model()
    codes, code_mask, text, text_mask = batch(b=1)
    kin = model(codes, code_mask, text, text_mask).kinematic_logits
    changed = codes.clone()
    # q_kin5 of the last packet feeds only that packet's predictions of q_kin6 and later
    changed[:, -1, 5] = (changed[:, -1, 5] + 1) % K
    kin2 = model(changed, code_mask, text, text_mask).kinematic_logits
    torch.testing.assert_close(kin[:, :-1], kin2[:, :-1])
    torch.testing.assert_close(kin[:, -1, :5], kin2[:, -1, :5])
    assert not torch.allclose(kin[:, -1, 5:], kin2[:, -1, 5:])


def test_depth_mask_runs_the_code_predictor_where_asked_only():
    model = tiny_model()
    codes, code_mask, text, text_mask = batch()
    full = model(codes, code_mask, text, text_mask)
    depth_mask = code_mask.clone()
    depth_mask[:, :2] = False  # e.g. the predictor's observed prefix, which gets no loss
    part = model(codes, code_mask, text, text_mask, depth_mask=depth_mask)
    # the temporal axis is untouched; the kinematic logits equal the full run's where asked, zero elsewhere
    torch.testing.assert_close(part.semantic_logits, full.semantic_logits)
    torch.testing.assert_close(part.eos_logits, full.eos_logits)
    torch.testing.assert_close(part.kinematic_logits[depth_mask], full.kinematic_logits[depth_mask])
    assert part.kinematic_logits[~depth_mask].abs().max() == 0
    assert full.kinematic_logits[code_mask].abs().max() > 0


def test_drop_text_uses_null_token_whatever_the_text():
    model = tiny_model()
    codes, code_mask, text, text_mask = batch()
    drop = torch.tensor([True, False, True])
    a = model(codes, code_mask, text, text_mask, drop).semantic_logits
    b = model(codes, code_mask, torch.randn_like(text), text_mask, drop).semantic_logits
    torch.testing.assert_close(a[drop], b[drop])
    assert not torch.allclose(a[~drop], b[~drop])


# --- caches ------------------------------------------------------------------------------


@pytest.mark.parametrize("text_conditioned", [True, False])
def test_cached_temporal_states_equal_full_forward(text_conditioned):
    model = tiny_model(text_conditioned=text_conditioned)
    codes, _, text, text_mask = batch()
    mask = torch.ones(codes.shape[:2], dtype=torch.bool)
    if not text_conditioned:
        text = text_mask = None
    full = model.temporal(codes, mask, text, text_mask)  # [B, T + 1, W]
    cache = model.temporal.new_cache(3, 5 + 1 + codes.shape[1])
    steps = [model.temporal.prefill(cache, 3, text, text_mask)]
    for t in range(codes.shape[1]):
        steps.append(model.temporal.step(cache, codes[:, t]))
    torch.testing.assert_close(torch.stack(steps, dim=1), full, atol=1e-5, rtol=1e-5)


def test_cached_code_predictor_equals_teacher_forced():
    model = tiny_model()
    h = torch.randn(4, 64)
    codes = torch.randint(0, K, (4, 16))
    full = model.code_predictor(h, codes)  # [4, 15, K]
    cache = model.code_predictor.new_cache(4)
    logits = [model.code_predictor.start(cache, h, codes[:, 0])]
    for level in range(1, 15):
        logits.append(model.code_predictor.step(cache, level, codes[:, level]))
    torch.testing.assert_close(torch.stack(logits, dim=1), full, atol=1e-5, rtol=1e-5)


def test_cached_and_uncached_sampling_agree():
    model = tiny_model()
    _, _, text, text_mask = batch()
    kw = {"lengths": [5, 3, 4]}
    a = sample_packets(
        model,
        text,
        text_mask,
        SamplingConfig(cfg_scale=2.0),
        generator=torch.Generator().manual_seed(7),
        **kw,
    )
    b = sample_packets(
        model,
        text,
        text_mask,
        SamplingConfig(cfg_scale=2.0, use_cache=False),
        generator=torch.Generator().manual_seed(7),
        **kw,
    )
    assert [x.shape[0] for x in a] == [5, 3, 4]
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


# --- guidance and sampling ---------------------------------------------------------------


def test_guidance_formula_and_scale_one():
    cond, uncond = torch.randn(2, 5), torch.randn(2, 5)
    torch.testing.assert_close(guide(torch.cat([cond, uncond]), 2, 3.0), uncond + 3.0 * (cond - uncond))
    torch.testing.assert_close(guide(torch.cat([cond, uncond]), 2, 1.0), cond)


def test_cfg_scale_one_equals_conditional_sampling():
    """Guidance at scale 1 gives the conditional logits: the null rows change nothing in the cond rows.

    ``cfg_scale=1`` skips the null rows; a scale a hair above 1 forces the ``[cond; uncond]``
    batch, whose guided logits must match the conditional-only run at every step (logits, not samples).
    """
    model = tiny_model()
    _, _, text, text_mask = batch()
    seen: list[torch.Tensor] = []
    handle = model.semantic_head.register_forward_hook(lambda _m, _i, out: seen.append(out.detach().clone()))
    conditional = sample_packets(model, text, text_mask, SamplingConfig(cfg_scale=1.0), lengths=[4, 4, 4],
                                 generator=torch.Generator().manual_seed(3))  # fmt: skip
    cond_logits, seen[:] = list(seen), []
    paired = sample_packets(model, text, text_mask, SamplingConfig(cfg_scale=1.0 + 1e-9), lengths=[4, 4, 4],
                            generator=torch.Generator().manual_seed(3))  # fmt: skip
    handle.remove()
    assert [x.shape[0] for x in seen] == [6] * 4  # cond and null rows in one batch
    for single, both in zip(cond_logits, seen, strict=True):
        torch.testing.assert_close(guide(both, 3, 1.0), single, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(both[:3], single, atol=1e-5, rtol=1e-5)
    for x, y in zip(conditional, paired, strict=True):
        assert torch.equal(x, y)


def test_sampling_reproducible_by_seed_and_eos_stops_rows():
    model = tiny_model()
    _, _, text, text_mask = batch()
    s = SamplingConfig(max_packets=12)
    a = sample_packets(model, text, text_mask, s, generator=torch.Generator().manual_seed(11))
    b = sample_packets(model, text, text_mask, s, generator=torch.Generator().manual_seed(11))
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    c = sample_packets(model, text, text_mask, s, generator=torch.Generator().manual_seed(12))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))
    # an EOS head that always fires stops every row at the minimum length
    model.eos_head.register_forward_hook(lambda _m, _i, out: torch.full_like(out, 10.0))
    stopped = sample_packets(
        model, text, text_mask, SamplingConfig(min_packets=2), generator=torch.Generator()
    )
    assert [x.shape[0] for x in stopped] == [2, 2, 2]


def test_top_p_and_top_k_filtering():
    logits = torch.log(torch.tensor([[0.5, 0.3, 0.15, 0.05]]))
    kept = filter_logits(logits, None, 0.7).isfinite()
    assert kept.tolist() == [[True, True, False, False]]
    assert filter_logits(logits, 1, 1.0).isfinite().sum() == 1
    assert filter_logits(logits, None, 1.0).isfinite().all()


def test_overfit_and_sample_back():
    """A tiny model that memorises two clips reproduces their codes from their captions (greedy).

    It can only succeed if the dual-axis alignment is right: h_t predicts packet t, packet t
    enters the temporal axis one position later, the depth axis reads packet t's own q_sem.
    """
    torch.manual_seed(0)
    model = DualAxisLM(GeneratorConfig.tiny(codebook_sizes=(K,) * 16, text_dim=TEXT_DIM, null_text_prob=0.0))
    g = torch.Generator().manual_seed(5)
    codes = torch.randint(0, K, (2, 6, 16), generator=g)
    code_mask = torch.ones(2, 6, dtype=torch.bool)
    text = torch.randn(2, 3, TEXT_DIM, generator=g)
    text_mask = torch.ones(2, 3, dtype=torch.bool)
    eos = torch.zeros(2, 7)
    eos[:, 6] = 1
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(300):
        out = model(codes, code_mask, text, text_mask)
        loss = (
            F.cross_entropy(out.semantic_logits.flatten(0, 1), codes[..., 0].flatten())
            + F.cross_entropy(out.kinematic_logits.flatten(0, 2), codes[..., 1:].flatten())
            + F.binary_cross_entropy_with_logits(out.eos_logits, eos)
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    samples = sample_packets(model, text, text_mask, SamplingConfig(cfg_scale=1.0, temperature=0.0),
                             generator=torch.Generator())  # fmt: skip
    for i in range(2):
        assert torch.equal(samples[i], codes[i])
