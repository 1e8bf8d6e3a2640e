"""Generator data: EOS targets, crops, buckets, caption draws per epoch, refusals, resumable positions."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from semoco_generator.train.data import PacketDataModule, PacketTextStream, eos_targets
from semoco_motion.errors import MotionInputError
from semoco_motion.text import HashTextEncoder, TextFeatureStore, TextStoreMismatchError, build_text_store

from .conftest import ACTIONS, CODEBOOK, CODEC_ID, TEXT_WIDTH, clip_codes, default_clips, write_packet_cache


def _stream(packets: Path, store: Path, **kw) -> PacketTextStream:
    kw.setdefault("batch_size", 4)
    # these tests pin the per_clip draws; the pairs tests below ask for the paper's default
    kw.setdefault("caption_sampling", "per_clip")
    return PacketTextStream(
        packets, kw.pop("split", "train"), TextFeatureStore(store), codec_id=CODEC_ID, **kw
    )


def _all_batches(stream: PacketTextStream, epoch: int) -> list[dict]:
    return [stream.collate(plan) for plan in stream.plan_epoch(epoch)]


def test_eos_targets_by_hand():
    target, mask = eos_targets(torch.tensor([2, 3]), torch.tensor([False, True]), 4)
    assert target.tolist() == [[0, 0, 1, 0], [0, 0, 0, 0]]
    assert mask.tolist() == [[True, True, True, False], [True, True, True, False]]


def test_batches_follow_the_interface(packets, text_store):
    batches = _all_batches(_stream(packets, text_store), 0)
    keys = [k for b in batches for k in b["keys"]]
    assert sorted(keys) == sorted(k for k, _, _ in default_clips()["train"])  # every clip once per epoch
    for b in batches:
        B, T, C = b["codes"].shape
        assert C == 16 and b["codes"].dtype == torch.long and int(b["codes"].max()) < CODEBOOK
        assert b["code_mask"].shape == (B, T) and torch.equal(b["code_mask"].sum(1), b["lengths"])
        assert b["eos_target"].shape == b["eos_mask"].shape == (B, T + 1)
        assert b["text"].shape[0] == B and b["text"].shape[2] == TEXT_WIDTH
        assert bool(b["text_mask"][:, 0].all())  # at least one valid token per row
        for i, key in enumerate(b["keys"]):
            n = int(b["lengths"][i])
            assert float(b["eos_target"][i].sum()) == 1.0 and float(b["eos_target"][i, n]) == 1.0
            assert b["eos_mask"][i].tolist() == [j <= n for j in range(T + 1)]
            assert bool(b["has_text"][i]) == (key != "mocap00")


def test_codes_round_trip_and_the_text_is_the_captions(packets, text_store):
    store = TextFeatureStore(text_store)
    train = {k: (a, n) for k, a, n in default_clips()["train"]}
    for b in _all_batches(_stream(packets, text_store, max_packets=300), 0):
        for i, key in enumerate(b["keys"]):
            action, n = train[key]
            shard_index = [k for k, _, _ in default_clips()["train"]].index(key)
            expected = clip_codes(action or "walk", n, shard_index // 2)  # clips are dealt to 2 shards
            assert torch.equal(b["codes"][i, :n], torch.from_numpy(expected).long())
            if action is None:
                assert not b["has_text"][i] and b["captions"][i] == "" and int(b["text_mask"][i].sum()) == 1
            else:
                feats = store.get(b["captions"][i]).float()
                assert b["captions"][i] in ACTIONS[action]
                assert torch.equal(b["text"][i, : feats.shape[0]], feats)
                assert int(b["text_mask"][i].sum()) == feats.shape[0]


def test_long_clips_are_cropped_without_an_eos_target(packets, text_store):
    stream = _stream(packets, text_store, max_packets=16)
    starts = set()
    for epoch in range(6):
        for b in _all_batches(stream, epoch):
            for i, key in enumerate(b["keys"]):
                if key != "long00":
                    continue
                start, n = int(b["start"][i]), int(b["lengths"][i])
                assert n == 16 and 0 <= start <= 40 - 16
                expected = torch.from_numpy(clip_codes("walk", 40, 6)[start : start + 16]).long()
                assert torch.equal(b["codes"][i, :16], expected)
                truncated = start + 16 < 40
                assert float(b["eos_target"][i].sum()) == (0.0 if truncated else 1.0)
                assert bool(b["eos_mask"][i, 16]) == (not truncated) and bool(b["eos_mask"][i, :16].all())
                starts.add(start)
    assert len(starts) > 1  # a fresh crop per epoch


def test_a_crop_that_reaches_the_end_keeps_its_eos():
    # the window [24, 40) of a 40-packet clip ends at the clip's own end: not truncated
    target, mask = eos_targets(torch.tensor([16]), torch.tensor([False]), 17)
    assert float(target[0, 16]) == 1.0 and bool(mask[0, 16])


def test_captions_are_redrawn_per_epoch_and_reproducible(packets, text_store):
    stream = _stream(packets, text_store)

    def draws(epoch: int) -> dict[str, str]:
        return {
            k: c for b in _all_batches(stream, epoch) for k, c in zip(b["keys"], b["captions"], strict=True)
        }

    first = [draws(e) for e in range(4)]
    assert first == [draws(e) for e in range(4)]  # deterministic by seed and epoch
    assert any(first[0][k] != first[e][k] for e in range(1, 4) for k in first[0] if first[0][k])
    other = _stream(packets, text_store, seed=1)
    assert [{k: c for b in _all_batches(other, e) for k, c in zip(b["keys"], b["captions"], strict=True)}
            for e in range(4)] != first  # fmt: skip


def test_batches_are_bucketed_by_length(packets, text_store):
    stream = _stream(packets, text_store, batch_size=3, bucket_batches=5, max_packets=300)
    batches = _all_batches(stream, 0)
    lengths = sorted(length for b in batches for length in b["lengths"].tolist())
    spans = sorted((min(b["lengths"].tolist()), max(b["lengths"].tolist())) for b in batches)
    # one pool holds the whole epoch: sorting it gives batches of neighbouring lengths
    chunks = [lengths[i : i + 3] for i in range(0, len(lengths), 3)]
    assert spans == sorted((c[0], c[-1]) for c in chunks)
    unbucketed = _stream(packets, text_store, batch_size=3, bucket_batches=1, max_packets=300)
    pad = sum(int(b["code_mask"].numel() - b["code_mask"].sum()) for b in batches)
    pad1 = sum(int(b["code_mask"].numel() - b["code_mask"].sum()) for b in _all_batches(unbucketed, 0))
    assert pad < pad1


def test_uncaptioned_clips_can_be_skipped(packets, text_store):
    stream = _stream(packets, text_store, uncaptioned="skip")
    keys = [k for b in _all_batches(stream, 0) for k in b["keys"]]
    assert "mocap00" not in keys and len(keys) == len(default_clips()["train"]) - 1


def test_two_ranks_read_disjoint_shards(packets, text_store):
    seen = []
    for rank in range(2):
        stream = _stream(packets, text_store, rank=rank, world_size=2)
        seen.append({k for b in _all_batches(stream, 0) for k in b["keys"]})
    assert not seen[0] & seen[1] and len(seen[0] | seen[1]) == len(default_clips()["train"])


def test_refuses_another_codec_naming_both_ids(packets, text_store, tmp_path):
    with pytest.raises(MotionInputError, match=f"'{CODEC_ID}'.*'semoco-other'"):
        PacketDataModule(str(packets), str(text_store), codec_id="semoco-other")
    dm = PacketDataModule(str(packets), str(text_store))
    assert dm.codec_id == CODEC_ID and dm.codebook_sizes == [CODEBOOK] * 16 and dm.text_dim == TEXT_WIDTH
    # a shard of another codec mixed into the cache
    mixed = write_packet_cache(tmp_path / "mixed", {"train": [("a", "walk", 5)]}, codec_id="semoco-other")
    meta = json.loads((mixed / "meta.json").read_text())
    meta["codec"]["id"] = CODEC_ID
    (mixed / "meta.json").write_text(json.dumps(meta))
    stream = _stream(mixed, text_store)
    with pytest.raises(MotionInputError, match="semoco-other.*" + CODEC_ID):
        next(iter(stream))


def test_refuses_a_store_of_another_encoder(packets, text_store, tmp_path):
    with pytest.raises(TextStoreMismatchError, match="hash:16.*'minilm-x'"):
        PacketDataModule(str(packets), str(text_store), text_encoder_id="minilm-x")
    dm = PacketDataModule(str(packets), str(text_store))
    other = tmp_path / "other"
    build_text_store([c for cs in ACTIONS.values() for c in cs], HashTextEncoder(8), other)
    dm2 = PacketDataModule(str(packets), str(other))
    with pytest.raises(MotionInputError, match="text encoder 'hash:16.*holds text encoder 'hash:8"):
        dm2.load_state_dict(dm.state_dict())


def test_refuses_the_test_split_and_too_few_shards(packets, text_store, tmp_path):
    with pytest.raises(MotionInputError, match="test split"):
        PacketDataModule(str(packets), str(text_store), val_split="test")
    dm = PacketDataModule(str(packets), str(text_store), num_workers=3)
    with pytest.raises(
        MotionInputError, match="2 'train' packet shards for 3 readers.*semoco-tokenizer cache --shard-mb"
    ):
        dm.setup("fit")
    empty = tmp_path / "nometa"
    shutil.copytree(packets, empty)
    (empty / "meta.json").unlink()
    with pytest.raises(MotionInputError, match="no meta.json"):
        PacketDataModule(str(empty), str(text_store))


def test_resume_skips_the_consumed_batches(packets, text_store):
    full = _stream(packets, text_store, batch_size=3)
    it = iter(full)
    straight = [next(it) for _ in range(8)]  # 14 clips = 5 batches an epoch: crosses into epoch 1
    worker, epoch, batches, _ = straight[2]["stream"].tolist()
    resumed = iter(_stream(packets, text_store, batch_size=3, start={worker: (epoch, batches)}))
    for want in straight[3:]:
        got = next(resumed)
        assert got["keys"] == want["keys"] and torch.equal(got["codes"], want["codes"])
        assert torch.equal(got["text"], want["text"]) and torch.equal(got["stream"], want["stream"])
    assert straight[-1]["stream"][1] == 1


def test_pairs_give_every_caption_of_a_clip_one_example_per_epoch(packets, text_store):
    stream = _stream(packets, text_store, caption_sampling="pairs")
    assert PacketTextStream.__init__.__kwdefaults__["caption_sampling"] == "pairs"  # the paper's default
    want = sorted((k, c) for k, a, _ in default_clips()["train"] for c in (ACTIONS[a] if a else [""]))
    assert len(want) > len(default_clips()["train"])  # some clips have several captions
    for epoch in range(2):
        got = sorted(
            (k, c) for b in _all_batches(stream, epoch) for k, c in zip(b["keys"], b["captions"], strict=True)
        )
        assert got == want  # each (clip, caption) pair exactly once, uncaptioned clips once
    with pytest.raises(ValueError, match="caption_sampling"):
        _stream(packets, text_store, caption_sampling="sometimes")


def test_resume_with_pairs_is_exact(packets, text_store):
    full = _stream(packets, text_store, batch_size=3, caption_sampling="pairs")
    per_epoch = len(list(full.plan_epoch(0)))
    it = iter(full)
    straight = [next(it) for _ in range(per_epoch + 3)]  # crosses into epoch 1
    worker, epoch, batches, _ = straight[2]["stream"].tolist()
    resumed = iter(_stream(packets, text_store, batch_size=3, caption_sampling="pairs",
                           start={worker: (epoch, batches)}))  # fmt: skip
    for want in straight[3:]:
        got = next(resumed)
        assert got["keys"] == want["keys"] and got["captions"] == want["captions"]
        assert torch.equal(got["codes"], want["codes"]) and torch.equal(got["text"], want["text"])
        assert torch.equal(got["stream"], want["stream"])
    assert straight[-1]["stream"][1] == 1


def test_validation_ranks_run_equal_steps_and_cover_the_split_once(packets, text_store):
    keys, counts = [], []
    for rank in range(2):  # 3 val clips in batches of 1: ranks get 2 and 1 (+ one padding batch)
        stream = _stream(packets, text_store, split="val", train=False, batch_size=1, rank=rank, world_size=2)
        batches = list(stream)
        counts.append(len(batches))
        keys += [k for b in batches if float(b["weight"]) == 1.0 for k in b["keys"]]
    assert counts == [2, 2] and sorted(keys) == sorted(k for k, _, _ in default_clips()["val"])


def test_refuses_to_fit_without_validation_packets(text_store, tmp_path):
    clips = default_clips()
    no_val = write_packet_cache(tmp_path / "noval", {"train": clips["train"]})
    dm = PacketDataModule(str(no_val), str(text_store))
    with pytest.raises(MotionInputError, match="no 'val' packet shards.*allow_empty_val"):
        dm.setup("fit")
    PacketDataModule(str(no_val), str(text_store), allow_empty_val=True).setup("fit")
    assert PacketDataModule(str(no_val), str(text_store), allow_empty_val=True).val_dataloader() == []
