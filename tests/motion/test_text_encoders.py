"""Text encoders: shapes, masks, ids; MiniLM for real, T5 / SigLIP / Qwen3 as tiny random local models."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.text import (
    MAX_TOKENS,
    HashTextEncoder,
    TextEncoder,
    available_text_encoders,
    get_text_encoder,
    minilm_directory,
    register_text_encoder,
)

CAPTIONS = ["a person walks forward", "hi", " ".join(["jump"] * 100)]
_TOKENIZER_FILES = ("vocab.txt", "tokenizer.json", "tokenizer_config.json", "special_tokens_map.json")


def _check(encoder: TextEncoder, texts: list[str] = CAPTIONS) -> tuple[torch.Tensor, torch.Tensor]:
    feats, mask = encoder.encode(texts)
    assert feats.dtype == torch.float32 and mask.dtype == torch.bool
    assert feats.shape[:2] == mask.shape and feats.shape[0] == len(texts) and feats.shape[2] == encoder.width
    assert mask.shape[1] <= MAX_TOKENS
    assert mask.any(1).all()
    # Valid tokens come first and padding is zero, so a caption's features do not depend on its batch.
    lengths = mask.sum(1)
    assert torch.equal(mask, torch.arange(mask.shape[1])[None] < lengths[:, None])
    assert (feats[~mask] == 0).all()
    alone, alone_mask = encoder.encode(texts[1:2])
    n = int(lengths[1])
    assert int(alone_mask.sum()) == n
    assert torch.allclose(alone[0, :n], feats[1, :n], atol=1e-4)
    return feats, mask


@pytest.fixture(scope="module")
def minilm() -> TextEncoder:
    return get_text_encoder("minilm")


def test_minilm_real_model(minilm: TextEncoder) -> None:
    assert minilm.width == 384
    assert (
        minilm.encoder_id.startswith("minilm:all-MiniLM-L6-v2@")
        and len(minilm.encoder_id.split("@")[1]) == 16
    )
    _, mask = _check(minilm)
    assert mask.sum(1).tolist()[:2] == [6, 3]  # [CLS] a person walks forward [SEP]; [CLS] hi [SEP]
    assert int(mask[2].sum()) == MAX_TOKENS  # truncated
    # The model means something: paraphrases are closer than unrelated captions.
    f, m = minilm.encode(["a man walks forward", "someone is walking ahead", "a person waves with a hand"])
    pooled = torch.nn.functional.normalize((f * m[..., None]).sum(1) / m.sum(1, keepdim=True), dim=-1)
    assert pooled[0] @ pooled[1] > pooled[0] @ pooled[2]


def _tiny_model_dir(tmp_path: Path, name: str, model) -> Path:
    """A random tiny model saved like a real one, with the MiniLM WordPiece tokenizer beside it
    (no T5 / SigLIP / Qwen tokenizer files ship anywhere offline)."""
    directory = tmp_path / name
    model.save_pretrained(directory)
    for f in _TOKENIZER_FILES:
        shutil.copy(minilm_directory() / f, directory / f)
    return directory


def test_t5_tiny_local_model(tmp_path: Path) -> None:
    from transformers import T5Config, T5EncoderModel

    torch.manual_seed(0)
    cfg = T5Config(vocab_size=30522, d_model=32, d_kv=8, d_ff=64, num_layers=2, num_heads=4, pad_token_id=0)
    directory = _tiny_model_dir(tmp_path, "tiny-t5", T5EncoderModel(cfg))
    enc = get_text_encoder(f"t5:{directory}")
    assert enc.width == 32 and enc.encoder_id.startswith("t5:tiny-t5@")
    _check(enc)
    # Another model of the same name gets another id.
    torch.manual_seed(1)
    other = _tiny_model_dir(tmp_path / "b", "tiny-t5", T5EncoderModel(cfg))
    assert get_text_encoder(f"t5:{other}").encoder_id != enc.encoder_id


def test_siglip_and_qwen3_tiny_local_models(tmp_path: Path) -> None:
    from transformers import Qwen3Config, Qwen3Model, SiglipTextConfig, SiglipTextModel

    torch.manual_seed(0)
    siglip = SiglipTextConfig(
        vocab_size=30522,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=4,
        max_position_embeddings=64,
        pad_token_id=0,
    )
    enc = get_text_encoder(f"siglip:{_tiny_model_dir(tmp_path, 'tiny-siglip', SiglipTextModel(siglip))}")
    assert enc.width == 32
    _check(enc)
    qwen = Qwen3Config(
        vocab_size=30522,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        head_dim=8,
        pad_token_id=0,
    )
    enc = get_text_encoder(f"qwen3:{_tiny_model_dir(tmp_path, 'tiny-qwen3', Qwen3Model(qwen))}")
    assert enc.width == 32 and enc.encoder_id.startswith("qwen3:tiny-qwen3@")
    _check(enc)


def test_hash_encoder_is_deterministic() -> None:
    enc = get_text_encoder("hash:16")
    assert isinstance(enc, HashTextEncoder) and enc.width == 16 and enc.encoder_id == "hash:16@tokens-v1"
    feats, _ = _check(enc)
    again, _ = HashTextEncoder(16).encode(CAPTIONS)
    assert torch.equal(feats, again)
    f, _ = enc.encode(["Walk walk"])
    assert torch.equal(f[0, 0], f[0, 1])


def test_registry_prefixes_and_errors(tmp_path: Path) -> None:
    assert {"minilm", "t5", "siglip", "qwen3", "hash"} <= set(available_text_encoders())
    with pytest.raises(MotionInputError, match="unknown text encoder"):
        get_text_encoder("clip:/x")
    with pytest.raises(MotionInputError, match="needs a local model directory"):
        get_text_encoder("t5")
    with pytest.raises(MotionInputError, match="no config.json"):
        get_text_encoder(f"t5:{tmp_path}")
    register_text_encoder("test-hash", lambda arg, device: HashTextEncoder(int(arg or 8)))
    assert get_text_encoder("test-hash:4").width == 4
