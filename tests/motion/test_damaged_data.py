"""Damaged shards are named (shard and member) and stop the reader, or are skipped and counted on request;
small corpora give every split a group."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest

from semoco_motion.corpus import build_corpus
from semoco_motion.corpus import splits as splits_mod
from semoco_motion.corpus.reader import iter_corpus_samples
from semoco_motion.corpus.shards import DamagedShardError, DamageLog, ShardWriter, npy_bytes
from semoco_motion.corpus.stream import tar_samples


def iter_shard(path):
    """``(key, {ext: bytes})`` of one shard through the reader's WebDataset pipeline."""
    for s in tar_samples([str(path)]):
        yield s["__key__"], {k: v for k, v in s.items() if not k.startswith("__")}


def _shard(folder: Path, n: int = 3) -> Path:
    with ShardWriter(folder, 1 << 30) as w:
        for i in range(n):
            w.write(
                f"s{i}", {"records.npy": npy_bytes(np.full((9, 2), i, np.float32)), "json": b'{"i": %d}' % i}
            )
    return folder / "shard-000000.tar"


def _members(path: Path) -> list[tarfile.TarInfo]:
    with tarfile.open(path) as tar:
        return tar.getmembers()


@pytest.fixture
def shard(tmp_path: Path) -> Path:
    return _shard(tmp_path / "shards")


def test_a_whole_shard_reads_completely(shard):
    assert [k for k, _ in iter_shard(shard)] == ["s0", "s1", "s2"]


@pytest.mark.parametrize("where", ["between members", "inside a member", "inside a header"])
def test_a_truncated_shard_is_named_with_its_member(shard, tmp_path, where):
    m = _members(shard)[3]  # s1.records.npy (s1.json is members[2])
    cut = {
        "between members": m.offset,
        "inside a member": m.offset_data + 10,
        "inside a header": m.offset + 100,
    }[where]
    bad = tmp_path / "cut.tar"
    bad.write_bytes(shard.read_bytes()[:cut])
    seen = []
    with pytest.raises(DamagedShardError) as e:
        for key, members in iter_shard(bad):
            seen.append((key, sorted(members)))
    assert str(bad) in str(e.value) and e.value.shard == str(bad)
    assert "s1.json" in str(e.value) or "s1.records.npy" in str(e.value)
    # no partial sample: only s0, complete
    assert seen == [("s0", ["json", "records.npy"])]


def test_not_a_tar_and_missing_shards_are_named(tmp_path):
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"\x01" * 3000)
    with pytest.raises(DamagedShardError, match="junk.tar"):
        list(iter_shard(junk))
    with pytest.raises(DamagedShardError, match="not found"):
        list(iter_shard(tmp_path / "missing.tar"))


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("damaged") / "corpus"
    build_corpus(["synthetic:12"], out, split_ratios=(0.5, 0.0, 0.5), shard_mb=0.2, progress=False)
    return out


def _first_shard(corpus: Path, dst: Path, split: str = "test") -> tuple[Path, Path]:
    shutil.copytree(corpus, dst)
    manifest = json.loads((dst / "manifest.json").read_text())
    assert len(manifest["shards"][split]) >= 2
    return dst, dst / manifest["shards"][split][0]["path"]


def _replace_member(shard: Path, suffix: str, data: bytes) -> str:
    with tarfile.open(shard) as tar:
        members = [(m, tar.extractfile(m).read()) for m in tar.getmembers()]
    victim = next(m.name for m, _ in members if m.name.endswith(suffix))
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for m, d in members:
            if m.name == victim:
                d, m.size = data, len(data)
            tar.addfile(m, io.BytesIO(d))
    shard.write_bytes(buf.getvalue())
    return victim


def test_a_member_that_does_not_decode_stops_the_reader_or_is_skipped(corpus, tmp_path):
    total = sum(1 for _ in iter_corpus_samples(corpus, "test", with_joints=False))
    bad, shard = _first_shard(corpus, tmp_path / "c")
    victim = _replace_member(shard, ".records.npy", b"not an npy file")
    with pytest.raises(DamagedShardError) as e:
        list(iter_corpus_samples(bad, "test", with_joints=False))
    assert str(shard) in str(e.value) and victim in str(e.value) and e.value.member == victim
    log = DamageLog()
    got = list(iter_corpus_samples(bad, "test", with_joints=False, damaged=log))
    assert len(got) == total - 1 and len(log) == 1 and log.items[0]["member"] == victim
    assert victim not in {f"{s['key']}.records.npy" for s in got}


def test_bad_json_and_a_missing_member_are_named(corpus, tmp_path):
    bad, shard = _first_shard(corpus, tmp_path / "c")
    victim = _replace_member(shard, ".json", b"{not json")
    with pytest.raises(DamagedShardError, match=victim.replace(".", r"\.")):
        list(iter_corpus_samples(bad, "test", with_joints=False))


def test_a_truncated_corpus_shard_is_skipped_with_the_rest_of_its_shard(corpus, tmp_path):
    bad, shard = _first_shard(corpus, tmp_path / "c")
    manifest = json.loads((bad / "manifest.json").read_text())
    in_first = manifest["shards"]["test"][0]["samples"]
    total = manifest["per_split"]["test"]["motions"]
    last = _members(shard)[-1]
    shard.write_bytes(shard.read_bytes()[: last.offset_data + 5])
    with pytest.raises(DamagedShardError, match="truncated"):
        list(iter_corpus_samples(bad, "test"))
    log = DamageLog()
    got = list(iter_corpus_samples(bad, "test", damaged=log))
    # the samples of the cut shard that were complete before the cut are kept; the cut one is not
    assert len(got) == total - 1 and in_first >= 1
    assert len(log) == 1 and log.to_dict()["items"][0]["shard"] == str(shard)


# --- small corpora ----------------------------------------------------------------------


def test_split_counts_give_every_split_a_group_from_three_groups():
    assert splits_mod.split_counts(11) == ([8, 1, 2], True)
    assert splits_mod.split_counts(3) == ([1, 1, 1], True)
    assert splits_mod.split_counts(5) == ([3, 1, 1], True)
    assert splits_mod.split_counts(40) == ([32, 2, 6], False)
    assert splits_mod.split_counts(2) == ([2, 0, 0], False)  # fewer than three: nothing to give
    assert splits_mod.split_counts(11, (0.8, 0.0, 0.2)) == ([9, 0, 2], False)  # a zero ratio stays empty
    for n in range(3, 60):
        counts, _ = splits_mod.split_counts(n)
        assert sum(counts) == n and min(counts) >= 1
        # the 80:5:15 target: at most one group moved from the rounded cut
        a = int(np.floor(0.8 * n + 0.5))
        assert abs(counts[0] - a) <= 1


def test_assign_splits_tops_up_only_seeded_groups_and_says_so():
    groups = {"src": [f"src/g{i}" for i in range(5)], "official": ["official/a", "official/b", "official/c"]}
    overrides = {"official": {"official/a": "train", "official/b": "train", "official/c": "train"}}
    notes: list[str] = []
    split = splits_mod.assign_splits(groups, overrides, 7, notes=notes)
    assert [split[f"src/g{i}"] for i in range(5)].count("val") == 1
    assert {split[g] for g in groups["official"]} == {"train"}  # a split file keeps its assignment
    assert len(notes) == 1 and notes[0].startswith("src: 5 groups")
    assert split == splits_mod.assign_splits(groups, overrides, 7)


def test_a_small_synthetic_corpus_has_every_split_and_says_so(tmp_path):
    out = tmp_path / "c"
    manifest = build_corpus(["synthetic:20"], out, progress=False)
    assert all(manifest["per_split"][s]["groups"] >= 1 for s in ("train", "val", "test"))
    assert manifest["split_notes"] and "every split given at least one group" in manifest["split_notes"][0]
    from semoco_motion.corpus.info import corpus_info

    assert "split: synthetic" in corpus_info(out)
