"""Export: safetensors + config.json; loading reproduces codes and reconstructions exactly."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file

from semoco_motion.corpus import iter_corpus_samples
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.codec_folder import file_sha256
from semoco_tokenizer.corpus_pass import manifest_sha256
from semoco_tokenizer.export import checkpoint_entry
from semoco_tokenizer.inference import decode_codes, encode_records, load_codec, num_packets
from semoco_tokenizer.models import CodecConfig, SeMoCo


def _checkpoint_codec(ckpt) -> SeMoCo:
    entry = checkpoint_entry(ckpt)
    model = SeMoCo(CodecConfig.from_dict(entry["semoco"]["codec_config"]))
    model.load_state_dict(entry["state_dict"])
    return model.eval()


def test_export_writes_weights_and_metadata(tiny_codec, tiny_run, tiny_corpus, tiny_teacher):
    meta = json.loads((tiny_codec / "config.json").read_text())
    sha = file_sha256(tiny_codec / "model.safetensors")
    assert meta["format"] == "semoco-codec/1" and meta["weights_sha256"] == sha
    assert meta["codec_id"] == "semoco-" + sha[:16]
    config = CodecConfig.from_dict(meta["architecture"])
    assert config.width == 64 and config.semantic_loss and config.semantic_dim == 32
    assert len(meta["normalization"]["mean"]) == len(meta["normalization"]["std"]) == 499
    teacher_id = json.loads((tiny_teacher / "config.json").read_text())["model_id"]
    assert meta["teacher"]["id"] == teacher_id
    assert meta["corpus"]["manifest_sha256"] == manifest_sha256(tiny_corpus)
    assert meta["packet"]["codebook_sizes"] == [64] * 16 and meta["packet"]["packet_rate_hz"] == 12.5
    weights = load_file(str(tiny_codec / "model.safetensors"))
    assert weights and not any(k.startswith("semantic_head.") for k in weights)
    assert any(k.endswith(".embedding") for k in weights)
    # same weights, same id: exporting twice is byte-identical
    again = tiny_codec.parent / "again"
    from semoco_tokenizer.export import export_checkpoint

    assert export_checkpoint(tiny_run["best"], again)["codec_id"] == meta["codec_id"]


def test_load_reproduces_codes_and_reconstructions_exactly(tiny_codec, tiny_run, tiny_corpus):
    codec, stats, _ = load_codec(tiny_codec)
    assert codec.semantic_head is None and not codec.training
    reference = _checkpoint_codec(tiny_run["best"])
    for sample in list(iter_corpus_samples(tiny_corpus, "test", with_joints=False))[:3]:
        records = sample["records"]
        codes = encode_records(codec, stats, records)
        assert codes.shape == (num_packets(records.shape[0]), 16)
        assert torch.equal(codes, encode_records(reference, stats, records))
        for levels in (None, 0, 7):
            rec = decode_codes(codec, stats, codes, levels=levels, num_records=records.shape[0])
            assert rec.shape == records.shape
            assert torch.equal(
                rec, decode_codes(reference, stats, codes, levels=levels, num_records=len(records))
            )


def test_load_refuses_changed_weights(tiny_codec, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text((tiny_codec / "config.json").read_text())
    data = bytearray((tiny_codec / "model.safetensors").read_bytes())
    data[-1] ^= 1
    (bad / "model.safetensors").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match codec id"):
        load_codec(bad)
    with pytest.raises(MotionInputError, match="no such codec directory"):
        load_codec(tmp_path / "nothing")
