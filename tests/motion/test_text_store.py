"""Text feature store: one entry per unique caption, fp16 tokens, refusal of a foreign encoder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.text import (
    HashTextEncoder,
    TextFeatureStore,
    TextStoreMismatchError,
    build_text_store,
    caption_key,
)
from semoco_motion.text.cli import main as text_main
from tests.motion.test_retrieval_data import write_fake_corpus


def test_store_round_trip_and_dedup(tmp_path: Path) -> None:
    enc = HashTextEncoder(16)
    captions = ["a person walks", "a person jumps high", "a person walks", "wave"]
    store = build_text_store(captions, enc, tmp_path / "s", chunk_size=2)
    assert len(store) == 3 and store.encoder_id == enc.encoder_id and store.width == 16
    assert "wave" in store and "swim" not in store
    index = json.loads((tmp_path / "s" / "store.json").read_text())
    assert len(index["chunks"]) == 2 and index["chunks"][0]["keys"][0] == caption_key("a person walks")
    ref, _ = enc.encode(["a person jumps high"])
    row = store.get("a person jumps high")
    assert row.dtype == torch.float16 and row.shape == (4, 16)
    assert torch.allclose(row.float(), ref[0], atol=1e-3)
    feats, mask = store.batch(["wave", "a person jumps high"])
    assert feats.shape == (2, 4, 16) and mask.sum(1).tolist() == [1, 4] and (feats[0, 1:] == 0).all()
    assert torch.allclose(store.pooled(["a person jumps high"])[0], ref[0].mean(0), atol=1e-5)
    with pytest.raises(MotionInputError, match="not in text store"):
        store.get("swim")


def test_store_grows_with_the_same_encoder(tmp_path: Path) -> None:
    build_text_store(["a", "b"], HashTextEncoder(8), tmp_path)
    messages: list[str] = []
    store = build_text_store(["b", "c"], HashTextEncoder(8), tmp_path, log=messages.append)
    assert len(store) == 3
    assert messages[0].startswith("1 new captions")


def test_store_refuses_a_foreign_encoder(tmp_path: Path) -> None:
    build_text_store(["a person walks"], HashTextEncoder(8), tmp_path)
    with pytest.raises(TextStoreMismatchError) as err:
        TextFeatureStore(tmp_path, expected_encoder_id="minilm:all-MiniLM-L6-v2@0123", expected_by="model X")
    msg = str(err.value)
    assert str(tmp_path) in msg and "hash:8@tokens-v1" in msg and "minilm:all-MiniLM-L6-v2@0123" in msg
    with pytest.raises(TextStoreMismatchError):
        build_text_store(["more"], HashTextEncoder(16), tmp_path)
    with pytest.raises(MotionInputError, match="not a text feature store"):
        TextFeatureStore(tmp_path / "nothing")


def test_text_cache_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    corpus = write_fake_corpus(tmp_path / "corpus", {"train": 1, "val": 1}, actions=["jump", "bow"])
    assert (
        text_main(["cache", "--corpus", str(corpus), "--encoder", "hash:8", "--out", str(tmp_path / "t")])
        == 0
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["encoder_id"] == "hash:8@tokens-v1" and out["width"] == 8
    store = TextFeatureStore(tmp_path / "t")
    # 2 actions x 2 splits x 2 captions drawn from each action's 3 paraphrases.
    assert 2 <= len(store) <= 6 and out["captions"] == len(store)
