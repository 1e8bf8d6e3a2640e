"""The packet cache: equal to a direct encode, disjoint per-rank shards that cover the corpus, skips."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from semoco_motion.corpus import iter_corpus_samples
from semoco_tokenizer import cache as cache_mod
from semoco_tokenizer.cache import CacheOptions, cache_packets
from semoco_tokenizer.inference import encode_records, load_codec
from semoco_tokenizer.packets import iter_packet_samples

SPLITS = ("train", "val", "test")


@pytest.fixture(scope="module")
def packets(tiny_codec, tiny_corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("packets") / "packets"
    result = cache_packets(CacheOptions(tiny_codec, tiny_corpus, out, rank=0, world_size=1, shard_mb=0.05))
    return out, result


def test_cached_packets_equal_a_direct_encode(packets, tiny_codec, tiny_corpus):
    out, result = packets
    assert result["merged"]
    codec, stats, meta = load_codec(tiny_codec)
    for split in SPLITS:
        cached = {s["key"]: s for s in iter_packet_samples(out, split)}
        corpus = list(iter_corpus_samples(tiny_corpus, split, with_joints=False))
        assert sorted(cached) == sorted(s["key"] for s in corpus)
        for s in corpus:
            p = cached[s["key"]]
            assert p["codes"].dtype == np.int16 and p["codes"].shape == (-(-len(s["records"]) // 4), 16)
            assert torch.equal(
                torch.from_numpy(p["codes"].astype(np.int64)), encode_records(codec, stats, s["records"])
            )
            assert np.array_equal(p["anchor"], s["anchor"])
            j = p["meta"]
            assert j["key"] == s["key"] and j["captions"] == s["captions"] and j["split"] == split
            assert j["records"] == len(s["records"]) and j["codec_id"] == meta["codec_id"]
            assert j["provenance"] == s["meta"]["provenance"]
    m = json.loads((out / "meta.json").read_text())
    assert m["codec"]["id"] == meta["codec_id"] and m["codec"]["weights_sha256"] == meta["weights_sha256"]
    assert m["codebook_sizes"] == [64] * 16 and m["packet_rate"] == 12.5 and m["num_codes"] == 16
    assert m["total"]["clips"] == 24 and m["total"]["skipped"] == 0 and m["skipped"] == []
    assert all(sh["path"].split("/")[1].startswith("shard-r0-") for s in SPLITS for sh in m["shards"][s])


def test_two_ranks_write_disjoint_shards_covering_every_clip(tiny_codec, tiny_corpus, tmp_path):
    out = tmp_path / "packets"
    first = cache_packets(CacheOptions(tiny_codec, tiny_corpus, out, rank=1, world_size=2))
    assert not first["merged"] and not (out / "meta.json").exists()  # rank 0 is not done yet
    second = cache_packets(CacheOptions(tiny_codec, tiny_corpus, out, rank=0, world_size=2))
    assert second["merged"]
    m = json.loads((out / "meta.json").read_text())
    assert m["world_size"] == 2 and m["unlisted_files"] == []
    for split in SPLITS:
        keys = {}
        for shard in sorted((out / split).glob("*.tar")):
            assert shard.name.startswith(("shard-r0-", "shard-r1-"))
            for s in iter_packet_samples(out, split):
                if s["shard"] == str(shard):
                    keys.setdefault(s["key"], []).append(shard.name)
        corpus_keys = sorted(s["key"] for s in iter_corpus_samples(tiny_corpus, split, with_joints=False))
        assert sorted(keys) == corpus_keys and all(len(v) == 1 for v in keys.values())
        ranks = {name.split("-")[1] for v in keys.values() for name in v}
        assert ranks == {"r0", "r1"}  # both ranks had work (8 shards per split)
        assert m["counts"][split]["clips"] == len(corpus_keys)
        assert not list((out / split).glob(".staging*"))
    with pytest.raises(FileExistsError):
        cache_packets(CacheOptions(tiny_codec, tiny_corpus, out, rank=0, world_size=2))


def test_short_clips_are_skipped_and_counted(tiny_codec, tiny_corpus, tmp_path, monkeypatch):
    lengths = {
        s["key"]: len(s["records"]) for s in iter_corpus_samples(tiny_corpus, "test", with_joints=False)
    }
    cut = sorted(lengths.values())[3]
    monkeypatch.setattr(cache_mod, "MIN_RECORDS", cut)
    result = cache_packets(CacheOptions(tiny_codec, tiny_corpus, tmp_path / "p", splits=("test",)))
    short = sorted(k for k, n in lengths.items() if n < cut)
    assert short and result["counts"]["test"]["skipped"] == len(short)
    m = json.loads((tmp_path / "p" / "meta.json").read_text())
    assert sorted(s["key"] for s in m["skipped"]) == short and m["counts"]["test"]["clips"] == 8 - len(short)
    assert sorted(s["key"] for s in iter_packet_samples(tmp_path / "p", "test")) == sorted(
        set(lengths) - set(short)
    )


def test_rank_from_environment(monkeypatch):
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("WORLD_SIZE", "4")
    assert cache_mod.resolve_rank() == (3, 4)
    assert cache_mod.resolve_rank(0, 1) == (0, 1)
    with pytest.raises(ValueError):
        cache_mod.resolve_rank(4, 4)
