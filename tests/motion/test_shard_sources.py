"""Shards from every source WebDataset reads: a loopback HTTP server, ``pipe:`` commands, brace
patterns; the same samples as from the local folder, damage named by shard and member, and two DDP
ranks that read disjoint shards and take the same number of steps."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from semoco_motion.corpus import CorpusDataset, build_corpus, iter_corpus_samples
from semoco_motion.corpus.reader import corpus_shards, load_manifest
from semoco_motion.corpus.shard_source import ShardSource
from semoco_motion.corpus.shards import DamagedShardError, DamageLog
from tests.loopback import serve


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sources") / "corpus"
    build_corpus(["synthetic:16"], out, split_ratios=(0.5, 0.0, 0.5), shard_mb=0.2, progress=False)
    return out


def _fingerprint(samples) -> list[tuple]:
    return [(s["key"], s["records"].tobytes(), s["anchor"].tobytes(), s["joints"].tobytes()) for s in samples]


def _windows(source) -> list[tuple]:
    ds = CorpusDataset(source, "train", seed=5, shuffle_buffer=8, heading_augment=True, with_joints=True)
    ds.set_epoch(1)
    return [(w["key"], w["start"], w["records"].numpy().tobytes(), w["joints"].numpy().tobytes()) for w in ds]


def test_http_pipe_and_brace_sources_give_the_local_samples(corpus):
    local = _fingerprint(iter_corpus_samples(corpus, "test"))
    local_windows = _windows(corpus)
    assert len(local) >= 4 and len(local_windows) >= 8
    n_train = len(load_manifest(corpus)["shards"]["train"])
    pattern_tail = f"train/shard-{{000000..{n_train - 1:06d}}}.tar"
    with serve(corpus) as url:
        assert _fingerprint(iter_corpus_samples(url, "test")) == local
        assert _windows(url) == local_windows
        assert _windows(f"{url}/{pattern_tail}") == local_windows  # brace pattern, manifest two levels up
    assert _fingerprint(iter_corpus_samples(f"pipe:cat {corpus}/{{path}}", "test")) == local
    assert _windows(f"pipe:cat {corpus}/{pattern_tail}") == local_windows
    assert _windows(f"pipe:cat {corpus}/{{path}}") == local_windows


def test_shard_urls_carry_the_manifests_counts(corpus):
    listed = load_manifest(corpus)["shards"]["test"]
    shards = corpus_shards(f"pipe:cat {corpus}/{{path}}", "test")
    assert [s.samples for s in shards] == [e["samples"] for e in listed]
    assert shards[0] == f"pipe:cat {corpus}/{listed[0]['path']}"
    with pytest.raises(Exception, match=r"\{path\}"):
        ShardSource("pipe:cat manifest.json")


def test_a_truncated_shard_over_http_is_named_with_its_member(corpus, tmp_path):
    bad = tmp_path / "c"
    shutil.copytree(corpus, bad)
    shard = bad / load_manifest(bad)["shards"]["test"][0]["path"]
    data = shard.read_bytes()
    total = load_manifest(bad)["per_split"]["test"]["motions"]
    with tarfile.open(shard) as tar:
        last = tar.getmembers()[-1]
    for cut in (last.offset_data + 5, last.offset):  # inside a member; between two members
        shard.write_bytes(data[:cut])
        with serve(bad) as url:
            with pytest.raises(DamagedShardError) as e:
                list(iter_corpus_samples(url, "test"))
            assert e.value.shard == f"{url}/{shard.relative_to(bad).as_posix()}"
            assert e.value.shard in str(e.value) and "\n" not in str(e.value)
            log = DamageLog()
            got = list(iter_corpus_samples(url, "test", damaged=log))
            assert len(log) == 1 and len(got) < total
    with serve(bad) as url:  # a missing shard: the server's 404, through curl
        shard.unlink()
        with pytest.raises(DamagedShardError, match="curl exit 22"):
            list(iter_corpus_samples(url, "test"))
        with pytest.raises(Exception, match="manifest.json"):
            load_manifest(f"{url}/nothing-here")


def test_a_truncated_http_shard_is_one_line_and_exit_2(corpus, tmp_path):
    bad = tmp_path / "c"
    shutil.copytree(corpus, bad)
    shard = bad / load_manifest(bad)["shards"]["train"][0]["path"]
    shard.write_bytes(shard.read_bytes()[:3000])
    with serve(bad) as url:
        r = subprocess.run([sys.executable, "-m", "semoco_motion.corpus", "corpus", "coverage", url, "--quiet",
                            "--split", "test", "--reference-split", "train", "--out", str(tmp_path / "cov.json")],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and shard.name in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "cov.json").exists()


_DDP = r"""
import json, os, sys, datetime
import torch, torch.distributed as dist
from semoco_motion.corpus import CorpusDataset
from tests.loopback import serve
rank, world, port, corpus, out = int(sys.argv[1]), 2, sys.argv[2], sys.argv[3], sys.argv[4]
dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world,
                        timeout=datetime.timedelta(seconds=60))
with serve(corpus) as url:
    ds = CorpusDataset(url, "train", mode="clips", batch_size=1, seed=3, max_records=64)
    got = {}
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        steps, keys = 0, []
        for batch in ds:
            dist.all_reduce(torch.ones(1))  # a collective per step: uneven step counts would hang
            steps += 1
            keys += batch["key"]
        got[epoch] = {"steps": steps, "keys": keys, "shards": ds.reader_shards(epoch, 0, 1)}
dist.destroy_process_group()
json.dump(got, open(out, "w"))
"""


def test_two_ddp_ranks_read_disjoint_shards_and_take_the_same_steps(corpus, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    script = tmp_path / "ddp.py"
    script.write_text(_DDP)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    procs = [subprocess.Popen([sys.executable, str(script), str(r), str(port), str(corpus), str(tmp_path / f"r{r}.json")],
                              env=env, stderr=subprocess.PIPE, text=True) for r in range(2)]  # fmt: skip
    for p in procs:
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    r0, r1 = (json.loads((tmp_path / f"r{r}.json").read_text()) for r in range(2))
    listed = {e["path"].rsplit("/", 1)[-1]: e["samples"] for e in load_manifest(corpus)["shards"]["train"]}
    for epoch in ("0", "1"):
        a, b = r0[epoch], r1[epoch]
        assert a["steps"] == b["steps"] > 0
        assert not set(a["shards"]) & set(b["shards"]) and not set(a["keys"]) & set(b["keys"])
        smallest = min(sum(listed[s.rsplit("/", 1)[-1]] for s in x["shards"]) for x in (a, b))
        assert a["steps"] == smallest  # one clip per batch: each rank reads the smaller share
    assert r0["0"]["shards"] != r0["1"]["shards"]  # the seeded order changes with the epoch
