"""The fast CPU sampling path (semoco_generator.infer.fast): fp32 equals the reference, bf16/int8 measured."""

from __future__ import annotations

import pytest
import torch

from semoco_generator.infer.fast import (
    DynamicInt8Linear,
    FusedBlock,
    Int8Linear,
    PackedLinear,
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


@pytest.mark.parametrize("precision", ["bf16", "int8", "int8-dynamic"])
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


@pytest.mark.parametrize("shape", [(48, 32), (1030, 1000), (7, 20)])  # whole blocks, padded rows and inputs
def test_packed_linear_equals_the_fp32_layer(shape):
    torch.manual_seed(3)
    w = torch.randn(*shape)
    layer = PackedLinear(w)
    assert layer.weight_bytes == w.numel() * 4
    for rows in (1, 2, 3, 130):  # the matrix-vector shapes, an odd row and a prefill's
        x = torch.randn(rows, 1, shape[1])
        y, ref = layer(x), x @ w.T
        assert y.shape == (rows, 1, shape[0]) and y.dtype == torch.float32
        torch.testing.assert_close(y, ref, rtol=1e-5, atol=1e-5 * float(ref.abs().max()))


@pytest.mark.parametrize("shape", [(48, 32), (1030, 1000), (7, 20)])
def test_int8_linear_is_its_own_rounding_exactly(shape):
    torch.manual_seed(3)
    w = torch.randn(*shape)
    layer = Int8Linear(w)
    groups = -(-shape[1] // 64)
    assert layer.weight_bytes == w.numel() + 4 * shape[0] * groups
    x = torch.randn(3, 2, shape[1]) * torch.logspace(-2, 2, shape[1])  # a spread of magnitudes
    y = layer(x)
    assert y.shape == (3, 2, shape[0]) and y.dtype == torch.float32
    # what the kernel computes: weights rounded to int8 per row and 64 inputs, activations per row to
    # int16, and the products summed exactly; the simulation in float64 gives it to fp32 rounding
    padded = torch.nn.functional.pad(w, (0, groups * 64 - shape[1])).view(shape[0], groups, 64)
    scale = padded.abs().amax(2, keepdim=True).clamp_min(1e-12) / 127
    qw = ((padded / scale).round().clamp(-127, 127) * scale).view(shape[0], -1)[:, : shape[1]].double()
    flat = x.reshape(-1, shape[1])
    xs = flat.abs().amax(1, keepdim=True) / 32767
    qx = ((flat / xs).round() * xs).double()
    expected = (qx @ qw.T).float().view_as(y)
    torch.testing.assert_close(y, expected, rtol=1e-5, atol=1e-5 * float(expected.abs().max()))
    # and the layer it replaces to within the weights' int8 rounding (~1% of the output's scale)
    ref = x @ w.T
    assert float((y - ref).abs().max()) < 0.03 * float(ref.abs().max())


@pytest.mark.parametrize("layer", [PackedLinear, Int8Linear])
def test_block_step_kernel_equals_the_block(layer):
    """One-position steps in the kernel's block_step against the same fused block in torch ops: the
    temporal axis's masked keys and per-row rotary rows, and the depth axis's unmasked ones."""
    model = tiny_model()
    block = model.temporal.blocks[0]
    torch.manual_seed(5)
    ops, kernel = FusedBlock(block), FusedBlock(block)
    for fused in (ops, kernel):
        for name in ("qkv", "o_proj", "gate_up", "down"):
            setattr(fused, name, layer(getattr(fused, name).weight))
    kernel.use_kernel_step()
    b, c = 2, model.config
    caches = [model.temporal.new_cache(b, 9).layers[0] for _ in range(2)]
    valid = torch.ones(b, 9, dtype=torch.bool)
    valid[0, 1] = False  # a padded text position: never attended
    for step in range(6):
        x = torch.randn(b, 1, c.width)
        cos, sin = torch.randn(b, 1, 1, c.head_dim // 2), torch.randn(b, 1, 1, c.head_dim // 2)
        mask = valid[:, None, None, : step + 1] if step % 2 else None
        a = ops(x, cos, sin, caches[0], mask, False)
        k = kernel(x, cos, sin, caches[1], mask, False)
        torch.testing.assert_close(k, a, rtol=1e-5, atol=1e-5 * float(a.abs().max()))
    assert caches[1].length == caches[0].length == 6
    torch.testing.assert_close(caches[1].k, caches[0].k, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(caches[1].v, caches[0].v, rtol=1e-5, atol=1e-6)
    with pytest.raises(RuntimeError, match="KV cache full"):
        full = model.temporal.new_cache(b, 1).layers[0]
        full.length = 1
        kernel(x, cos, sin, full, None, False)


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


def test_int8_with_int16_activations_is_closer_to_fp32_than_dynamic_int8():
    model = tiny_model()
    text, mask = prompts()
    fp32 = fast_model(model, "fp32")
    int8, dynamic = (
        agreement(fp32, fast_model(model, p), text, mask, packets=4) for p in ("int8", "int8-dynamic")
    )
    assert int8["mean_kl"] < dynamic["mean_kl"]


def test_fp32_and_int8_run_their_steps_in_the_kernel():
    model = tiny_model()
    for precision, layer in (("fp32", PackedLinear), ("int8", Int8Linear)):
        fast = fast_model(model, precision)
        blocks = [*fast.temporal.blocks, *fast.code_predictor.blocks]
        assert all(isinstance(b.qkv, layer) and b.kernel_weights is not None for b in blocks)
    assert all(b.kernel_weights is None for b in fast_model(model, "int8-dynamic").temporal.blocks)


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


def test_without_the_kernel_fp32_falls_back_and_int8_says_why(monkeypatch):
    from semoco_generator.infer import kernels

    def broken():
        raise kernels.KernelBuildError("building gemv.cpp failed: no compiler")

    monkeypatch.setattr(kernels, "gemv", broken)
    kernels.available.cache_clear()
    try:
        model = tiny_model()
        fast = fast_model(model, "fp32")
        assert isinstance(fast.temporal.blocks[0].qkv, torch.nn.Linear)
        assert fast.temporal.blocks[0].kernel_weights is None
        text, mask = prompts()
        settings = SamplingConfig(cfg_scale=3.0, temperature=0.0)
        out = [sample_packets(m, text, mask, settings, lengths=[3, 3, 3]) for m in (model, fast)]
        assert all(torch.equal(a, b) for a, b in zip(*out, strict=True))
        with pytest.raises(MotionInputError, match="precision int8: building gemv.cpp failed: no compiler"):
            fast_model(model, "int8")
    finally:
        kernels.available.cache_clear()
