"""The SeMoCo codec: config, shapes, prefix decoding, state dict, paper-scale size (tiny config on CPU)."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from semoco_tokenizer.models import CodecConfig, LossWeights, SeMoCo, pad_to_packets

KINDS = ("split", "single_chain")


def trained_codec(kind: str = "split", **overrides) -> SeMoCo:
    """A tiny codec whose codebooks have seen two training batches, returned in eval mode."""
    torch.manual_seed(0)
    model = SeMoCo(CodecConfig.tiny(quantizer=kind, **overrides)).train()
    for _ in range(2):
        model(torch.randn(4, 32, 499))
    return model.eval()


# --- config ---------------------------------------------------------------------------


def test_config_defaults_are_the_papers():
    c = CodecConfig.paper()
    assert (c.input_dim, c.width, c.latent_dim, c.downsample, c.down_kernel) == (499, 512, 512, 4, 8)
    assert c.dilations == (1, 3, 9) and c.dropout == 0.2 and c.quantizer == "split"
    assert (c.codebook_size, c.code_dim, c.num_codes, c.kinematic_levels) == (1024, 512, 16, 15)
    assert (c.ema_decay, c.dead_code_threshold, c.quantizer_dropout) == (0.99, 1.0, 0.2)
    assert (c.semantic_hidden, c.semantic_dim) == (512, 256)
    assert c.loss == LossWeights(1.0, 0.5, 0.25, 0.5, 0.02, 0.15)
    assert c.packet_rate == 12.5 and c.bitrate == 2000
    t = CodecConfig.tiny()
    assert (t.width, t.codebook_size, t.code_dim, t.num_codes) == (64, 64, 64, 16)


def test_config_json_round_trip_and_errors():
    c = CodecConfig.tiny(quantizer="single_chain", semantic_levels=(0, 1), loss=LossWeights(semantic=0.3))
    back = CodecConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert back == c
    with pytest.raises(ValueError, match="codec config: unknown config keys"):
        CodecConfig.from_dict({**c.to_dict(), "widht": 3})
    with pytest.raises(ValueError, match="quantizer"):
        CodecConfig(quantizer="chain")
    with pytest.raises(ValueError, match="semantic_levels"):
        CodecConfig(semantic_levels=(1,))


# --- shapes ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_encode_gives_quarter_rate_packets_of_16_codes(kind):
    model = trained_codec(kind)
    x = torch.randn(2, 40, 499)
    codes = model.encode(x)
    assert codes.shape == (2, 10, 16) and codes.dtype == torch.long
    assert codes.min() >= 0 and codes.max() < 64
    latents = model.encoder(x)
    assert latents.shape == (2, 10, 64)
    if kind == "split":  # column 0 is the semantic VQ's code of P_sem_in(h)
        sem = model.quantizer.semantic.quantize(model.quantizer.sem_in(latents))
    else:  # column 0 is the chain's first level
        sem = model.quantizer.chain.codebooks[0].quantize(latents)
    assert torch.equal(codes[..., 0], sem)
    assert model.decode(codes).shape == (2, 40, 499)


def test_lengths_must_be_multiples_of_four_and_pad_to_packets():
    model = trained_codec()
    with pytest.raises(ValueError, match="multiple of 4"):
        model.encode(torch.randn(1, 30, 499))
    padded, mask = pad_to_packets(torch.randn(1, 30, 499))
    assert padded.shape == (1, 32, 499) and mask.sum() == 30 and not mask[0, 30:].any()
    assert torch.equal(padded[0, 30], padded[0, 29])
    assert model.encode(padded).shape == (1, 8, 16)
    out = model(padded, mask)
    assert out.packet_mask.shape == (1, 8) and out.packet_mask.all()


@pytest.mark.parametrize("kind", KINDS)
def test_forward_in_eval_matches_encode_then_decode_and_leaves_codebooks(kind):
    model = trained_codec(kind)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    x = torch.randn(3, 16, 499)
    out = model(x)
    assert torch.equal(out.codes, model.encode(x))
    assert torch.allclose(out.reconstruction, model.decode(out.codes), atol=1e-6)
    assert out.semantic_descriptor.shape == (3, 32)
    assert torch.allclose(out.semantic_descriptor.norm(dim=-1), torch.ones(3))
    assert torch.isfinite(out.commitment) and (out.active_levels == 15).all()
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())


def test_training_forward_backpropagates_into_the_encoder():
    torch.manual_seed(0)
    model = SeMoCo(CodecConfig.tiny()).train()
    model(torch.randn(2, 16, 499))  # initialise the codebooks
    out = model(torch.randn(2, 16, 499))
    (out.reconstruction.pow(2).mean() + out.commitment + out.semantic_descriptor.sum()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


# --- prefix decoding ------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_prefix_decoding_uses_exactly_levels_plus_one_codes(kind):
    model = trained_codec(kind)
    codes = model.encode(torch.randn(2, 16, 499))
    g = torch.Generator().manual_seed(0)
    for k in (0, 1, 7, 15):
        y = model.decode(codes, levels=k)
        assert torch.equal(y, model.decode(codes[..., : k + 1]))
        other = codes.clone()
        other[..., k + 1 :] = torch.randint(0, 64, other[..., k + 1 :].shape, generator=g)
        assert torch.equal(model.decode(other, levels=k), y)
        # ... while code k itself does matter: move it to the farthest entry of its codebook
        changed = codes.clone()
        changed[..., k] = _farthest_code(model, k, codes[..., k])
        assert not torch.allclose(model.decode(changed, levels=k), y)
    with pytest.raises(ValueError, match="levels"):
        model.decode(codes, levels=16)
    with pytest.raises(ValueError, match="levels"):
        model.decode(codes[..., :3], levels=5)


def _farthest_code(model: SeMoCo, column: int, codes: torch.Tensor) -> torch.Tensor:
    q = model.quantizer
    if model.config.quantizer == "split":
        book = q.semantic if column == 0 else q.kinematic.codebooks[column - 1]
    else:
        book = q.chain.codebooks[column]
    e = book.embedding
    return torch.cdist(e[codes.reshape(-1)], e).argmax(-1).reshape(codes.shape)


def test_single_chain_semantic_embeddings_are_the_chosen_prefix():
    model = trained_codec("single_chain", semantic_levels=(0, 1))
    x = torch.randn(2, 16, 499)
    out = model(x)
    chain = model.quantizer.chain
    assert torch.allclose(out.semantic, chain.decode(out.codes[..., :2]), atol=1e-6)


# --- state dict and size ----------------------------------------------------------------


def test_state_dict_is_complete_and_reloads_through_safetensors(tmp_path):
    model = trained_codec()
    sd = model.state_dict()
    for column in range(16):
        prefix = "quantizer.semantic." if column == 0 else f"quantizer.kinematic.codebooks.{column - 1}."
        for name in ("embedding", "cluster_size", "embed_sum", "initialised"):
            assert prefix + name in sd
    save_file(sd, tmp_path / "model.safetensors")
    (tmp_path / "config.json").write_text(json.dumps(model.config.to_dict()))
    config = CodecConfig.from_dict(json.loads((tmp_path / "config.json").read_text()))
    fresh = SeMoCo(config)
    fresh.load_state_dict(load_file(tmp_path / "model.safetensors"))
    fresh.eval()
    x = torch.randn(2, 16, 499)
    codes = model.encode(x)
    assert torch.equal(fresh.encode(x), codes)
    assert torch.equal(fresh.decode(codes), model.decode(codes))


def test_paper_config_size_on_the_meta_device():
    with torch.device("meta"):
        model = SeMoCo(CodecConfig.paper())
    codebook_vectors = 16 * 1024 * 512
    assert sum(b.numel() for n, b in model.named_buffers() if n.endswith(".embedding")) == codebook_vectors
    # encoder 6,800,384 + decoder 6,276,595 + 4 projections 1,048,576 + head G 393,984 = 14,519,539
    assert model.count_parameters(include_codebooks=False) == 14_519_539
    assert model.count_parameters() == 22_908_147  # the paper's "about 22.9M", codebooks included
    assert model.count_parameters(include_head=False) == 22_514_163  # what inference needs
