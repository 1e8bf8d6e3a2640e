"""The fast CPU sampling path (semoco_generator.infer.fast): fp32 equals the reference, bf16/int8 measured."""

from __future__ import annotations

import pytest
import torch

from semoco_generator.infer.fast import (
    DynamicInt8Linear,
    Int8Linear,
    agreement,
    bytes_per_packet,
    check_precision,
    fast_model,
    full_range_int8,
)
from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.models import DualAxisLM, GeneratorConfig
from semoco_motion.errors import MotionInputError

K = 8
TEXT_DIM = 12


def tiny_model(seed: int = 0, **overrides) -> DualAxisLM:
    torch.manual_seed(seed)
    fields = {"codebook_sizes": (K,) * 16, "text_dim": TEXT_DIM, **overrides}
    return DualAxisLM(GeneratorConfig.tiny(**fields)).eval()


def prompts(b: int = 3, ell: int = 5, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    text = torch.randn(b, ell, TEXT_DIM, generator=g)
    mask = torch.ones(b, ell, dtype=torch.bool)
    mask[0, 2:] = False  # a padded caption: positions and visibility must follow the reference
    return text, mask


def close(a: torch.Tensor, b: torch.Tensor) -> None:
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5 * float(b.abs().max()))


@pytest.mark.parametrize("text_conditioned", [True, False])
def test_fp32_temporal_states_equal_the_reference(text_conditioned):
    model = tiny_model(text_conditioned=text_conditioned)
    fast = fast_model(model, "fp32")
    text, mask = prompts() if text_conditioned else (None, None)
    codes = torch.randint(0, K, (3, 6, 16), generator=torch.Generator().manual_seed(2))
    drop = torch.tensor([False, True, False]) if text_conditioned else None
    states = []
    for m in (model, fast):
        cache = m.temporal.new_cache(3, 5 + 1 + 6)
        steps = [m.temporal.prefill(cache, 3, text, mask, drop)]
        steps += [m.temporal.step(cache, codes[:, t]) for t in range(6)]
        states.append(torch.stack(steps, dim=1))
    close(states[1], states[0])
    # and the semantic head on them
    close(fast.semantic_head(states[1]), model.semantic_head(states[0]))


def test_fp32_code_predictor_logits_equal_the_reference():
    model = tiny_model()
    fast = fast_model(model, "fp32")
    h = torch.randn(4, 64)
    codes = torch.randint(0, K, (4, 16))
    logits = []
    for m in (model, fast):
        cache = m.code_predictor.new_cache(4)
        out = [m.code_predictor.start(cache, h, codes[:, 0])]
        out += [m.code_predictor.step(cache, level, codes[:, level]) for level in range(1, 15)]
        logits.append(torch.stack(out, dim=1))
    close(logits[1], logits[0])


@pytest.mark.parametrize("cfg", [1.0, 3.0])
@pytest.mark.parametrize("text_conditioned", [True, False])
def test_fp32_greedy_sampling_gives_the_same_codes(cfg, text_conditioned):
    model = tiny_model(text_conditioned=text_conditioned)
    fast = fast_model(model, "fp32")
    text, mask = prompts() if text_conditioned else (None, None)
    prefix = (
        None
        if text_conditioned
        else torch.randint(0, K, (3, 4, 16), generator=torch.Generator().manual_seed(3))
    )
    settings = SamplingConfig(cfg_scale=cfg, temperature=0.0)
    out = [
        sample_packets(m, text, mask, settings, lengths=[7, 5, 6], batch=3, prefix=prefix)
        for m in (model, fast)
    ]
    assert [x.shape[0] for x in out[1]] == [7, 5, 6]
    for a, b in zip(*out, strict=True):
        assert torch.equal(a, b)


def test_fp32_nucleus_sampling_with_cfg_and_eos_matches_the_reference():
    model = tiny_model()
    fast = fast_model(model, "fp32")
    text, mask = prompts()
    settings = SamplingConfig(cfg_scale=3.0, max_packets=12)
    out = [
        sample_packets(m, text, mask, settings, generator=torch.Generator().manual_seed(5))
        for m in (model, fast)
    ]
    for a, b in zip(*out, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("precision", ["bf16", "int8", "int8-weight"])
def test_low_precision_samples_valid_codes_and_is_measured(precision):
    model = tiny_model()
    fast = fast_model(model, precision)
    text, mask = prompts()
    out = sample_packets(fast, text, mask, SamplingConfig(cfg_scale=3.0), lengths=[4, 4, 4],
                         generator=torch.Generator().manual_seed(0))  # fmt: skip
    assert all(x.shape == (4, 16) and int(x.min()) >= 0 and int(x.max()) < K for x in out)
    report = agreement(model, fast, text, mask, packets=3)
    assert report["steps"] == 3 * 3 * 16
    assert 0.0 <= report["top1_agreement"] <= 1.0 and report["mean_kl"] >= 0.0
    # the weights stream in fewer bytes than fp32's
    full, low = bytes_per_packet(fast_model(model, "fp32")), bytes_per_packet(fast)
    assert low["depth blocks (x15)"] < 0.6 * full["depth blocks (x15)"]


def test_int8_linear_matches_its_dequantised_weights_and_the_fp32_layer():
    torch.manual_seed(3)
    w = torch.randn(48, 32)
    layer = Int8Linear(w)
    assert layer.weight.dtype == torch.int8 and int(layer.weight.abs().max()) == 127
    x = torch.randn(2, 3, 32)
    y = layer(x)
    assert y.shape == (2, 3, 48) and y.dtype == torch.float32
    # the kernel equals its own arithmetic: bf16 input times the dequantised rows, to bf16 rounding
    dequant = layer.weight.float() * layer.scale.float()[:, None]
    torch.testing.assert_close(y, x.bfloat16().float() @ dequant.T, rtol=1e-2, atol=1e-2)
    # and the layer it replaces to within int8 rounding of the weights (~1% of the output's scale)
    ref = x @ w.T
    assert float((y - ref).abs().max()) < 0.03 * float(ref.abs().max())


def test_dynamic_int8_linear_matches_the_fp32_layer_within_its_rounding():
    torch.manual_seed(4)
    w = torch.randn(48, 64)
    layer = DynamicInt8Linear(w)
    assert layer.reduce_range == (not full_range_int8()) and layer.weight_bytes == 48 * 64 + 8 * 48
    x = torch.randn(2, 3, 64)
    y, ref = layer(x), x @ w.T
    assert y.shape == (2, 3, 48) and y.dtype == torch.float32
    # int8 weights per row and 7- or 8-bit activations per call: a few % of the output's scale
    assert float((y - ref).abs().max()) < 0.05 * float(ref.abs().max())


def test_full_range_probe_sees_a_saturating_kernel():
    """Forced onto fbgemm's AVX2 kernels (pairwise 16-bit sums), the probe finds the saturation that full
    8-bit activations would hit, so int8 falls back to 7-bit ones there."""
    import os
    import subprocess
    import sys

    code = "from semoco_generator.infer.fast import full_range_int8 as f; print(f())"
    env = {**os.environ, "FBGEMM_ENABLE_INSTRUCTIONS": "AVX2"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


def test_weight_only_int8_is_closer_to_fp32_than_dynamic():
    model = tiny_model()
    text, mask = prompts()
    fp32 = fast_model(model, "fp32")
    weight, dynamic = (
        agreement(fp32, fast_model(model, p), text, mask, packets=4) for p in ("int8-weight", "int8")
    )
    assert weight["mean_kl"] < dynamic["mean_kl"]


def test_agreement_is_one_for_the_same_model_and_below_for_another():
    model = tiny_model()
    text, mask = prompts()
    same = agreement(model, fast_model(model, "fp32"), text, mask, packets=3)
    assert same["top1_agreement"] == 1.0 and same["mean_kl"] < 1e-6
    other = agreement(model, tiny_model(seed=1), text, mask, packets=3)
    assert other["top1_agreement"] < 1.0 and other["mean_kl"] > 1e-3


def test_bytes_per_packet_counts_each_matrix_per_step():
    model = tiny_model()
    c = model.config
    counted = bytes_per_packet(model)
    depth = sum(p.numel() for n, p in model.code_predictor.blocks.named_parameters() if "norm" not in n)
    assert counted["depth blocks (x15)"] == 15 * 4 * depth
    assert counted["depth heads (1 of 15 per level)"] == 4 * model.code_predictor.heads.numel()
    assert counted["embedding rows gathered"] == 4 * (16 * c.width + 15 * c.depth_width)
    assert bytes_per_packet(fast_model(model, "fp32")) == counted  # fusing moves no byte


def test_precision_is_checked_and_a_fast_model_only_samples_cached():
    with pytest.raises(MotionInputError, match="precision 'fp16'"):
        check_precision("fp16")
    model = tiny_model()
    assert fast_model(model, "reference") is model
    fast = fast_model(model, "fp32")
    text, mask = prompts()
    with pytest.raises(TypeError, match="KV caches"):
        sample_packets(fast, text, mask, SamplingConfig(use_cache=False), lengths=[2, 2, 2])
