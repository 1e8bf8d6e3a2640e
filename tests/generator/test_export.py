"""Export: the directory's contents, identical logits after loading, the canonical anchor, refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_generator.cli import main
from semoco_generator.export.format import CONFIG_NAME, WEIGHTS_NAME, read_export
from semoco_generator.export.load import anchor_tensor, load_generator
from semoco_generator.export.write import checkpoint_entry, export_checkpoint
from semoco_generator.train.module import GeneratorModule
from semoco_motion.errors import MotionInputError
from semoco_motion.text import TextFeatureStore

from .conftest import ACTIONS, CODEC_ID, TEXT_WIDTH, default_clips, write_packet_cache


@pytest.fixture(scope="module")
def exported(tiny_run, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "model"
    assert main(["export", str(tiny_run["best"]), "--out", str(out)]) == 0
    return out


def _inputs(store: Path):
    g = torch.Generator().manual_seed(1)
    captions = [ACTIONS["walk"][0], ACTIONS["wave"][1]]
    text, text_mask = TextFeatureStore(store).batch(captions)
    codes = torch.randint(8, (2, 7, 16), generator=g)
    code_mask = torch.tensor([[True] * 7, [True] * 4 + [False] * 3])
    return codes, code_mask, text, text_mask, torch.tensor([False, True])


def test_export_then_load_gives_identical_logits(tiny_run, exported, text_store):
    module = GeneratorModule.load_from_checkpoint(tiny_run["best"], map_location="cpu").eval()
    model, meta = load_generator(exported)
    assert not model.training
    inputs = _inputs(text_store)
    with torch.no_grad():
        want, got = module.model(*inputs), model(*inputs)
    for a, b in zip(want, got, strict=True):
        assert torch.equal(a, b)
    assert meta["training"]["global_step"] == checkpoint_entry(tiny_run["best"])["global_step"]


def test_the_export_records_what_sampling_needs(exported, packets):
    meta = json.loads((exported / CONFIG_NAME).read_text())
    assert meta["format"] == "semoco-generator/1" and meta["task"] == "text-to-motion"
    assert meta["model_id"].startswith("semoco-gen-") and meta["model_id"][11:] == meta["weights_sha256"][:16]
    assert meta["codec"]["id"] == CODEC_ID and meta["codec"]["packets"]["codebook_sizes"] == [8] * 16
    assert meta["codec"]["packets"]["packet_rate"] == 12.5 and "shards" not in meta["codec"]["packets"]
    assert meta["text_encoder"]["id"].startswith("hash:16") and meta["text_encoder"]["width"] == TEXT_WIDTH
    assert meta["text_encoder"]["max_tokens"] == 64
    assert (
        meta["architecture"]["codebook_sizes"] == [8] * 16 and meta["architecture"]["text_dim"] == TEXT_WIDTH
    )
    # the canonical anchor: the mean of the train split's clip anchors (the fixture's anchors are
    # constant vectors of the clip's index in its shard), never val or test
    train = default_clips()["train"]
    expected = np.mean([i for s in range(2) for i in range(len(train[s::2]))])
    anchor = anchor_tensor(meta)
    assert anchor.shape == (465,) and torch.allclose(anchor, torch.full((465,), float(expected)))
    assert meta["canonical_anchor"]["clips"] == len(train)
    # safetensors: an 8-byte header length, then a JSON header (no pickle anywhere)
    raw = (exported / WEIGHTS_NAME).read_bytes()
    assert raw[8:9] == b"{" and int.from_bytes(raw[:8], "little") < len(raw)
    state = read_export(exported)[1]
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_export_refuses_packets_of_another_codec_and_bad_checkpoints(tiny_run, tmp_path, capsys):
    other = write_packet_cache(tmp_path / "other", {"train": [("a", "walk", 5)]}, codec_id="semoco-other")
    with pytest.raises(MotionInputError, match="'semoco-other'.*'semoco-test0000codec0'"):
        export_checkpoint(tiny_run["best"], tmp_path / "m1", packet_dir=other)
    assert not (tmp_path / "m1").exists() or not any((tmp_path / "m1").iterdir())
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["export", str(bad), "--out", str(tmp_path / "m2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
    assert main(["export", str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "m3")]) == 2
    assert not (tmp_path / "m2").exists() and not (tmp_path / "m3").exists()


def test_load_refuses_a_damaged_export(exported, tmp_path):
    copy = tmp_path / "model"
    shutil.copytree(exported, copy)
    data = bytearray((copy / WEIGHTS_NAME).read_bytes())
    data[-1] ^= 1
    (copy / WEIGHTS_NAME).write_bytes(bytes(data))
    with pytest.raises(MotionInputError, match="does not match model id"):
        load_generator(copy)
    with pytest.raises(MotionInputError, match="no such model directory"):
        load_generator(tmp_path / "nowhere")


def test_from_pretrained_loads_without_lightning_and_models_never_import_export(exported):
    import ast

    import semoco_generator.models as models
    from semoco_generator.models import DualAxisLM

    model = DualAxisLM.from_pretrained(exported)
    reference, _ = load_generator(exported)
    for (k, a), (k2, b) in zip(model.state_dict().items(), reference.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(a, b)
    # the import direction: models/ reads exports through export/format.py, never through write.py or load.py
    training = {"semoco_generator.export.write", "semoco_generator.export.load", "semoco_generator.train.module", "semoco_generator.train.data",
                "semoco_generator.train.lightning_cli"}  # fmt: skip
    for path in Path(models.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                bad = [n for n in names if n and (n in training or n.startswith("lightning"))]
                assert not bad, (path.name, bad)
