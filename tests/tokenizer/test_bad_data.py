"""The tokenizer's readers and decoders on bad data: packets checked before decoding, damaged corpus and
packet shards named (or skipped and counted), fit refusing an empty validation split."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion.corpus.shards import DamagedShardError, DamageLog
from semoco_motion.errors import MotionInputError
from semoco_tokenizer.cache import CacheOptions, cache_packets
from semoco_tokenizer.inference import check_packets
from semoco_tokenizer.models import SeMoCo
from semoco_tokenizer.packets import iter_packet_samples, packet_shards, read_packet_sample
from semoco_tokenizer.train.data import CodecDataModule
from semoco_tokenizer.train.module import build_codec_config


@pytest.fixture(scope="module")
def codec() -> SeMoCo:
    torch.manual_seed(0)
    return SeMoCo(build_codec_config("tiny", {"semantic_loss": False})).eval()


def test_packets_are_checked_before_decoding(codec):
    K = codec.config.codebook_size
    good = np.zeros((5, 16), np.int16)
    check_packets(codec, good, num_records=17)
    bad = good.copy()
    bad[3, 5] = 9999
    with pytest.raises(
        MotionInputError, match=r"p\.npz: packet 3, column 5 \(kin5\): code 9999 outside the codebook"
    ):
        check_packets(codec, bad, source="p.npz")
    bad[3, 5] = -1
    with pytest.raises(MotionInputError, match="code -1"):
        check_packets(codec, bad)
    with pytest.raises(MotionInputError, match="dtype"):
        check_packets(codec, good.astype(np.float32))
    with pytest.raises(MotionInputError, match="shape"):
        check_packets(codec, good[:, :, None])
    with pytest.raises(MotionInputError, match="shape"):
        check_packets(codec, np.zeros((0, 16), np.int16))
    with pytest.raises(MotionInputError, match="levels=16"):
        check_packets(codec, good, levels=16)
    with pytest.raises(MotionInputError, match="records do not fit"):
        check_packets(codec, good, num_records=40)
    check_packets(codec, np.full((2, 4), K - 1, np.int64), levels=3)  # a prefix of the columns is fine


def _without_split(corpus: Path, dst: Path, split: str = "val") -> Path:
    shutil.copytree(corpus, dst)
    m = json.loads((dst / "manifest.json").read_text())
    m["shards"][split] = []
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


def test_fit_refuses_an_empty_validation_split_unless_told(tiny_corpus, tmp_path):
    corpus = _without_split(tiny_corpus, tmp_path / "c")
    with pytest.raises(MotionInputError, match="'val' split is empty.*allow_empty_val"):
        CodecDataModule(str(corpus), batch_size=4).setup("fit")
    CodecDataModule(str(corpus), batch_size=4, allow_empty_val=True).setup("fit")
    with pytest.raises(MotionInputError, match="no such corpus directory"):
        CodecDataModule(str(tmp_path / "nowhere"))


def _truncate(shard: Path) -> None:
    with tarfile.open(shard) as tar:
        last = tar.getmembers()[-1]
    shard.write_bytes(shard.read_bytes()[: last.offset_data + 3])


def test_damaged_packet_shards_are_named_or_skipped(tiny_codec, tiny_corpus, tmp_path):
    out = tmp_path / "p"
    cache_packets(CacheOptions(tiny_codec, tiny_corpus, out, splits=("test",)))
    shards = packet_shards(out, "test")
    total = sum(1 for _ in iter_packet_samples(out, "test"))
    first_key = next(iter(iter_packet_samples(out, "test")))["key"]
    with pytest.raises(MotionInputError, match=r"no sample with key 'nokey' \(\d+ samples"):
        read_packet_sample(shards[0], "nokey")
    _truncate(shards[0])
    with pytest.raises(DamagedShardError) as e:
        list(iter_packet_samples(out, "test"))
    assert e.value.shard == str(shards[0]) and str(shards[0]) in str(e.value)
    assert e.value.member is not None and e.value.member in str(e.value)
    log = DamageLog()
    got = list(iter_packet_samples(out, "test", damaged=log))
    assert len(log) == 1 and len(got) == total - 1  # the cut sample, and only it, is missing
    # a sample before the cut still reads; looking for one beyond it meets the damage and says so
    assert read_packet_sample(shards[0], first_key)["codes"].dtype == np.int16
    with pytest.raises(DamagedShardError, match=str(shards[0])):
        read_packet_sample(shards[0], "a-key-after-the-cut")


def _corrupt_first_test_member(corpus: Path, dst: Path) -> tuple[Path, str]:
    shutil.copytree(corpus, dst)
    m = json.loads((dst / "manifest.json").read_text())
    shard = dst / m["shards"]["test"][0]["path"]
    with tarfile.open(shard) as tar:
        members = [(x, tar.extractfile(x).read()) for x in tar.getmembers()]
    victim = next(x.name for x, _ in members if x.name.endswith(".anchor.npy"))
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for x, d in members:
            if x.name == victim:
                d, x.size = b"garbage", 7
            tar.addfile(x, io.BytesIO(d))
    shard.write_bytes(buf.getvalue())
    return dst, victim


def test_cache_stops_cleanly_on_a_damaged_corpus_or_skips_and_counts(tiny_codec, tiny_corpus, tmp_path):
    corpus, victim = _corrupt_first_test_member(tiny_corpus, tmp_path / "c")
    out = tmp_path / "p"
    with pytest.raises(DamagedShardError, match=victim.replace(".", r"\.")):
        cache_packets(CacheOptions(tiny_codec, corpus, out, splits=("train", "test")))
    assert not out.exists()  # the train shards written before the damage went with it
    result = cache_packets(CacheOptions(tiny_codec, corpus, out, splits=("test",), skip_damaged=True))
    assert result["counts"]["test"]["damaged"] == 1 and result["damaged"][0]["member"] == victim
    meta = json.loads((out / "meta.json").read_text())
    assert meta["total"]["damaged"] == 1 and meta["damaged"][0]["member"] == victim
    assert meta["counts"]["test"]["clips"] == 7
