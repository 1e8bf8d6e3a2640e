"""Corpus build and reader: determinism, splits, dedup, manifest, statistics, windows, failures."""

from __future__ import annotations

import io
import json
import tarfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from semoco_motion import MotionInputError
from semoco_motion.corpus import CorpusDataset, Source, build_corpus, collate, iter_corpus_samples
from semoco_motion.corpus import build as build_mod
from semoco_motion.corpus import splits as splits_mod
from semoco_motion.corpus.cli import main as corpus_main
from semoco_motion.corpus.reader import corpus_shards, split_shards, window_starts
from semoco_motion.corpus.shards import ShardWriter
from semoco_motion.corpus.sources import LoadResult, RawClip
from semoco_motion.corpus.stream import tar_samples
from semoco_motion.skeleton import soma77
from semoco_motion.stats import CONSTANT_STD, MIN_STD
from semoco_motion.umr import SOMA77_LAYOUT, materialize_motion

from ..conftest import ASSIMP_BVH, random_motion

LOADER = "tests.motion.test_corpus:fake_loader"


def read_shard(path):
    return [
        (s["__key__"], {k: v for k, v in s.items() if not k.startswith("__")})
        for s in tar_samples([str(path)])
    ]


# (frames at 50 fps, group, captions): 8 groups of 2 clips; lengths cover the window cases
CLIPS = [
    (200, "g0", ("walks forward", "a person walks")),
    (101, "g0", ("turns around",)),
    (41, "g1", ()),
    (9, "g1", ("tiny",)),
    (65, "g2", ("sits down",)),
    (97, "g2", ("waves", "waves hello", "greets")),
    (120, "g3", ("jumps",)),
    (80, "g3", ("crouches",)),
    (150, "g4", ("runs",)),
    (60, "g4", ("stops",)),
    (70, "g5", ("kicks",)),
    (90, "g5", ("punches",)),
    (110, "g6", ("dances",)),
    (75, "g6", ("spins",)),
    (85, "g7", ("bows",)),
    (95, "g7", ("claps",)),
]


def fake_loader(
    i: int, frames: int, group: str, captions: tuple[str, ...], seed: int | None = None
) -> LoadResult:
    """One random smooth SOMA77 clip (a stand-in for an importer, spawn-importable)."""
    m = random_motion(frames, fps=50.0, seed=i if seed is None else seed)
    caps = list(captions)
    return LoadResult(
        [
            RawClip(
                m,
                f"clip{i:03d}",
                group,
                caps,
                ["act"],
                [{"kind": "fake", "i": i} for _ in caps],
                {"importer": "fake", "i": i},
            )
        ],
        [],
        {f"fake{i}": f"{i:064d}"},
    )


def fake_source(extra: list[tuple] | None = None, label: str = "fake") -> Source:
    args = [(i, n, g, caps) for i, (n, g, caps) in enumerate(CLIPS)] + list(extra or [])
    return Source.from_loader(label, LOADER, args)


def all_samples(corpus: Path) -> dict[str, list[tuple[str, dict[str, bytes]]]]:
    out = {}
    for split in ("train", "val", "test"):
        out[split] = [s for p in corpus_shards(corpus, split) for s in read_shard(p)]
    return out


def npy(b: bytes) -> np.ndarray:
    return np.load(io.BytesIO(b), allow_pickle=False)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("corpus") / "c"
    # the duplicate: clip 5's motion again, under another name, group and caption
    dup = (99, 97, "dup-group", ("waves", "a new caption"), 5)
    build_corpus([fake_source([dup])], out, shard_mb=0.6, progress=False)
    return out


def file_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_corpus_for_any_worker_count(corpus, tmp_path):
    dup = (99, 97, "dup-group", ("waves", "a new caption"), 5)
    again = tmp_path / "again"
    build_corpus([fake_source([dup])], again, shard_mb=0.6, progress=False, workers=2)
    a, b = file_bytes(corpus), file_bytes(again)
    assert sorted(a) == sorted(b)
    assert any(k.endswith(".tar") for k in a)
    for k in a:
        if k != build_mod.TIMINGS:  # the seconds it took, beside the corpus
            assert a[k] == b[k], k
    # members carry fixed metadata
    with tarfile.open(corpus / next(k for k in a if k.endswith(".tar"))) as tar:
        assert {(m.mtime, m.uid, m.gid, m.uname, m.gname) for m in tar} == {(0, 0, 0, "", "")}
    # the seed decides the split: another seed assigns the groups differently
    groups = {"fake": [f"fake/g{i}" for i in range(40)]}
    assert splits_mod.assign_splits(groups, {}, 20260717) != splits_mod.assign_splits(groups, {}, 7)
    assert splits_mod.assign_splits(groups, {}, 7) == splits_mod.assign_splits(groups, {}, 7)
    counts = list(splits_mod.assign_splits(groups, {}, 7).values())
    assert [counts.count(s) for s in ("train", "val", "test")] == [32, 2, 6]


def test_groups_do_not_cross_splits_and_manifest_matches_shards(corpus):
    manifest = json.loads((corpus / "manifest.json").read_text())
    samples = all_samples(corpus)
    group_split: dict[str, set[str]] = defaultdict(set)
    for split, items in samples.items():
        for key, members in items:
            meta = json.loads(members["json"])
            assert meta["split"] == split and meta["key"] == key
            assert sorted(members) == ["anchor.npy", "joints.npy", "json", "records.npy"]
            group_split[meta["group"]].add(split)
            r, a, j = npy(members["records.npy"]), npy(members["anchor.npy"]), npy(members["joints.npy"])
            assert r.dtype == a.dtype == j.dtype == np.float32
            assert (
                r.shape == (meta["frames"] - 1, 499)
                and a.shape == (465,)
                and j.shape == (meta["frames"], 77, 3)
            )
    assert all(len(s) == 1 for s in group_split.values())
    for split, items in samples.items():
        per = manifest["per_split"][split]
        metas = [json.loads(m["json"]) for _, m in items]
        assert per["motions"] == len(items)
        assert per["pairs"] == sum(len(m["captions"]) for m in metas)
        assert per["groups"] == len({m["group"] for m in metas})
        assert per["frames"] == sum(m["frames"] for m in metas)
        assert per["shards"] == len(manifest["shards"][split])
        assert sum(s["samples"] for s in manifest["shards"][split]) == len(items)
        assert per["hours"] == pytest.approx(sum(m["frames"] for m in metas) / 50 / 3600, abs=1e-5)
    # 8 groups of the fake source: round(6.4) train, round(6.8) - 6 val, the rest test
    assert [manifest["per_split"][s]["groups"] for s in ("train", "val", "test")] == [6, 1, 1]
    totals = manifest["totals"]
    assert totals["motions"] == len(CLIPS)
    assert totals["pairs"] == sum(len(c[2]) for c in CLIPS) + 1  # + the caption merged from the duplicate
    assert manifest["format"] == "semoco-corpus/1" and manifest["seed"] == 20260717
    assert manifest["sources"][0]["inputs"] == len(CLIPS) + 1


def test_duplicate_motion_is_removed_and_its_captions_merged(corpus):
    manifest = json.loads((corpus / "manifest.json").read_text())
    assert manifest["dedup"]["removed"] == 1
    assert manifest["dedup"]["duplicates"] == [{"id": "fake/clip099", "duplicate_of": "fake/clip005"}]
    metas = [json.loads(m["json"]) for items in all_samples(corpus).values() for _, m in items]
    hashes = [m["content_hash"] for m in metas]
    assert len(hashes) == len(set(hashes))
    (kept,) = [m for m in metas if m["id"] == "fake/clip005"]
    assert kept["captions"] == ["waves", "waves hello", "greets", "a new caption"]
    assert kept["annotations"][-1]["merged_from"] == "fake/clip099"
    assert kept["duplicates"] == ["fake/clip099"]
    assert "fake/dup-group" not in {m["group"] for m in metas}


def test_statistics_come_from_the_train_split_alone(corpus):
    stats = json.loads((corpus / "stats.json").read_text())
    samples = all_samples(corpus)
    train = np.concatenate([npy(m["records.npy"]) for _, m in samples["train"]]).astype(np.float64)
    everything = np.concatenate([npy(m["records.npy"]) for items in samples.values() for _, m in items])
    mean, std = train.mean(0), train.std(0, ddof=1)
    std = np.where(std < CONSTANT_STD, 1.0, np.maximum(std, MIN_STD))
    c = SOMA77_LAYOUT.contacts
    mean[c], std[c] = 0.0, 1.0
    assert stats["count"] == train.shape[0]
    np.testing.assert_allclose(stats["mean"], mean, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(stats["std"], std, atol=1e-5, rtol=1e-5)
    assert not np.allclose(stats["mean"], everything.mean(0), atol=1e-4)


def test_reader_windows_follow_the_paper_recipe(corpus):
    stats = json.loads((corpus / "stats.json").read_text())
    mean, std = np.asarray(stats["mean"], np.float32), np.asarray(stats["std"], np.float32)
    raw = {s["key"]: s for s in iter_corpus_samples(corpus, "train")}
    ds = CorpusDataset(corpus, "train", shuffle=False, with_joints=True)
    windows = defaultdict(list)
    for w in ds:
        windows[w["key"]].append(w)
    sk = soma77()
    long_clip = None
    for key, s in raw.items():
        n = s["records"].shape[0]
        got = windows.get(key, [])
        assert [w["start"] for w in got] == window_starts(n, seed=ds.seed, epoch=0, key=key)
        if n < 8:
            assert not got
            continue
        assert 1 <= len(got) <= 4
        if n > 64 + 4 * 32:
            assert len(got) == 4 and long_clip is None
            long_clip = key
        for w in got:
            start, length = w["start"], w["length"]
            assert start % 32 == 0 and w["records"].shape == (64, 499) and length == min(64, n - start)
            assert w["mask"].sum() == length and not w["records"][length:].any()
            expect = (s["records"][start : start + length] - mean) / std
            np.testing.assert_allclose(w["records"][:length].numpy(), expect, atol=1e-5)
            # the window anchor + raw records materialise to the stored joints (window origin)
            m = materialize_motion(
                torch.from_numpy(s["records"][start : start + length]).double(), w["anchor"].double(), sk
            )
            ref = w["joints"][: length + 1].double()
            assert (m.joints() - ref).abs().max() < 2e-3
    assert long_clip is not None  # the 199-record clip: 5 candidates, 4 chosen
    # the choice of 4 of 5 changes with the epoch, and repeats within one
    n = raw[long_clip]["records"].shape[0]
    picks = {tuple(window_starts(n, seed=3407, epoch=e, key=long_clip)) for e in range(6)}
    assert len(picks) > 1
    assert window_starts(n, seed=3407, epoch=2, key=long_clip) == window_starts(
        n, seed=3407, epoch=2, key=long_clip
    )


def test_reader_splits_shards_by_worker_and_rank(corpus):
    shards = corpus_shards(corpus, "train")
    assert len(shards) >= 4
    ds = CorpusDataset(corpus, "train")
    parts = [ds.reader_shards(epoch=1, worker=w, num_workers=2) for w in range(2)]
    assert not set(parts[0]) & set(parts[1]) and sorted(parts[0] + parts[1]) == sorted(shards)
    readers = [
        CorpusDataset(corpus, "train", rank=r, world_size=2).reader_shards(epoch=3, worker=w, num_workers=2)
        for r in range(2)
        for w in range(2)
    ]
    flat = [s for p in readers for s in p]
    assert len(flat) == len(set(flat)) == len(shards)
    assert split_shards(list("abcdefg"), 1, 2, 0, 1) == ["b", "d", "f"]
    # a real two-worker DataLoader sees every clip exactly once
    keys = [s["key"] for s in iter_corpus_samples(corpus, "train") if s["records"].shape[0] >= 8]
    loader = DataLoader(
        CorpusDataset(corpus, "train", mode="clips"), batch_size=3, collate_fn=collate, num_workers=2
    )
    seen = [k for batch in loader for k in batch["key"]]
    assert sorted(seen) == sorted(keys)


def test_clip_batches_are_bucketed_and_padded_with_a_mask(corpus):
    ds = CorpusDataset(corpus, "train", mode="clips", batch_size=4, pad_multiple=4, bucket_batches=8)
    batches = list(ds)
    total = sum(len(b["key"]) for b in batches)
    assert total == sum(1 for s in iter_corpus_samples(corpus, "train") if s["records"].shape[0] >= 8)
    for b in batches:
        L = b["records"].shape[1]
        assert L % 4 == 0 and L - 4 < int(b["lengths"].max()) <= L
        assert (b["mask"].sum(1) == b["lengths"]).all()
        assert not b["records"][~b["mask"]].any()
        assert b["anchor"].shape == (len(b["key"]), 465)
    # sorted into buckets: lengths inside a batch are neighbours in the sorted order
    lengths = sorted(int(x) for b in batches for x in b["lengths"])
    for b in batches:
        ls = sorted(int(x) for x in b["lengths"])
        i = lengths.index(ls[0])
        assert lengths[i : i + len(ls)] == ls


def test_interrupted_build_leaves_no_shard_and_no_manifest(tmp_path, monkeypatch):
    real = ShardWriter.write
    calls = {"n": 0}

    def failing(self, key, members):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("power cut")
        return real(self, key, members)

    monkeypatch.setattr(build_mod.ShardWriter, "write", failing)
    out = tmp_path / "corpus"
    with pytest.raises(RuntimeError, match="power cut"):
        small = Source.from_loader(
            "fake", LOADER, [(i, n, g, caps) for i, (n, g, caps) in enumerate(CLIPS[4:9])]
        )
        build_corpus([small], out, shard_mb=0.3, progress=False)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no staging folder, no temporary shard
    # ShardWriter alone: the open shard's temporary file is removed, finished shards stay whole
    monkeypatch.setattr(build_mod.ShardWriter, "write", real)
    folder = tmp_path / "w"
    with pytest.raises(ValueError), ShardWriter(folder, 2000) as w:
        w.write("a", {"x": b"1" * 1500})
        w.write("b", {"x": b"2" * 1500})
        raise ValueError("stop")
    assert sorted(p.name for p in folder.iterdir()) == ["shard-000000.tar"]
    assert [k for k, _ in read_shard(folder / "shard-000000.tar")] == ["a"]


def test_refuses_to_overwrite_unless_asked(tmp_path):
    out = tmp_path / "c"
    small = Source.from_loader("fake", LOADER, [(i, n, g, caps) for i, (n, g, caps) in enumerate(CLIPS[:3])])
    build_corpus([small], out, progress=False)
    before = (out / "manifest.json").read_bytes()
    with pytest.raises(MotionInputError, match="overwrite option"):
        build_corpus([small], out, progress=False)
    assert (out / "manifest.json").read_bytes() == before
    build_corpus([small], out, progress=False, overwrite=True, seed=1)
    assert json.loads((out / "manifest.json").read_text())["seed"] == 1
    stranger = tmp_path / "home"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("keep me")
    with pytest.raises(MotionInputError, match="not a corpus"):
        build_corpus([small], stranger, progress=False, overwrite=True)
    assert (stranger / "notes.txt").read_text() == "keep me"
    assert corpus_main(["corpus", "build", "--source", "synthetic:0", "--out", str(out), "--quiet"]) == 2


# --- real importers through the build ---------------------------------------------------------


def _small_bvh(src: Path, dst: Path, frames: int, start: int = 0) -> None:
    text = src.read_text()
    head, _, body = text.partition("MOTION")
    lines = body.strip().splitlines()
    motion = lines[2 + start : 2 + start + frames]
    dst.write_text(head + "MOTION\n" + f"Frames: {frames}\n" + lines[1] + "\n" + "\n".join(motion) + "\n")


def _amass(path: Path, frames: int, seed: int, fps: float = 60.0, nan: bool = False) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / fps
    poses = 0.3 * np.sin(2 * np.pi * rng.uniform(0.3, 1.5, (1, 156)) * t + rng.uniform(0, 6, (1, 156)))
    poses[:, :3] = [np.pi / 2, 0.0, 0.0]  # z-up world: SMPL's y-up body turned upright
    trans = np.stack([0.3 * t[:, 0], 0.2 * t[:, 0] * seed, np.full(frames, 0.9)], axis=1)
    if nan:
        poses[frames // 2, 10] = np.nan
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), mocap_framerate=np.array(fps))


def test_corrupt_inputs_are_reported_in_skipped_json(tmp_path):
    cmu = ASSIMP_BVH / "01_01.bvh"
    if not cmu.exists():
        pytest.skip("assimp-testmodels not installed")
    bvh = tmp_path / "bvh"
    bvh.mkdir()
    _small_bvh(cmu, bvh / "good.bvh", 80)  # 0.66 s at 120 fps
    (bvh / "good.csv").write_text("start,end,caption\n0.0,0.3,a person stands\n0.3,0.65,then shifts\n")
    (bvh / "truncated.bvh").write_text(cmu.read_text()[:1500])
    amass = tmp_path / "amass"
    _amass(amass / "S1" / "good.npz", 40, 1)
    _amass(amass / "S1" / "nan.npz", 40, 2, nan=True)
    _amass(amass / "S2" / "short.npz", 4, 3)
    (amass / "S2" / "junk.npz").write_bytes(b"not a zip")
    out = tmp_path / "c"
    manifest = build_corpus([f"bvh:{bvh}:cmu", f"amass:{amass}"], out, progress=False)
    skipped = json.loads((out / "skipped.json").read_text())
    files = {s["file"].split("#")[0]: s["reason"] for s in skipped}
    assert set(files) == {"truncated.bvh", "S1/nan.npz", "S2/short.npz", "S2/junk.npz"}
    assert "NaN" in files["S1/nan.npz"] and "too short" in files["S2/short.npz"]
    assert manifest["skipped"]["count"] == 4 and manifest["totals"]["motions"] == 3
    metas = [json.loads(m["json"]) for items in all_samples(out).values() for _, m in items]
    by_source = {m["source"]: m for m in metas}
    assert set(by_source) == {"bvh:bvh", "amass:amass"}
    cut = sorted(
        (m["provenance"]["range_s"], m["captions"], m["frames"]) for m in metas if m["source"] == "bvh:bvh"
    )
    assert cut == [([0.0, 0.3], ["a person stands"], 16), ([0.3, 0.65], ["then shifts"], 18)]
    lines = {m["captions"][0]: m["annotations"][0] for m in metas if m["source"] == "bvh:bvh"}
    assert lines == {
        "a person stands": {"kind": "timeline", "file": "bvh/good.csv", "line": 2},
        "then shifts": {"kind": "timeline", "file": "bvh/good.csv", "line": 3},
    }
    bvh_meta = by_source["bvh:bvh"]
    prov = bvh_meta["provenance"]
    assert prov["importer"] == "bvh" and prov["source_fps"] == pytest.approx(120.0, rel=1e-3)
    assert prov["retarget"]["joint_map"] == "cmu" and prov["cut"] == "timeline"
    assert by_source["amass:amass"]["group"] == "amass:amass/S1/good"
    # the seconds per build phase, beside the manifest (which depends on the inputs only)
    timings = json.loads((out / build_mod.TIMINGS).read_text())
    assert timings["format"] == build_mod.TIMINGS_FORMAT and timings["items"] == 6
    phases = timings["phase_s"]
    assert list(phases) == ["sources", "synthesize", "import", "retarget", "umr", "shards"]
    assert phases["synthesize"] == 0.0 and all(phases[k] > 0 for k in ("import", "retarget", "umr", "shards"))
    assert sum(timings["phase_share"].values()) == pytest.approx(1.0, abs=1e-3)
    # each figure is rounded to the millisecond on its own: the two parts may exceed the whole by that
    steps = timings["steps_wall_s"]
    assert timings["wall_s"] >= steps["import_loop"] + steps["shards"] - 0.0015
    assert "timings" not in manifest and "phase_s" not in json.dumps(manifest)


def test_bvh_source_reads_our_own_soma77_bvh_without_a_map(tmp_path):
    """A BVH that ``write_bvh`` wrote (SOMA77 itself) is read as it is, as ``semoco-motion import`` does:
    no map needed, not retargeted, the corpus clip is the written motion standardised."""
    from semoco_motion.canonical import standardize
    from semoco_motion.io.bvh import write_bvh

    clip = random_motion(60, seed=3)
    bvh = tmp_path / "bvh"
    bvh.mkdir()
    write_bvh(clip, bvh / "ours.bvh")
    (tmp_path / "split.csv").write_text("ours,train\n")
    out = tmp_path / "c"
    manifest = build_corpus([f"bvh:{bvh}:split={tmp_path / 'split.csv'}"], out, progress=False)
    assert manifest["totals"]["motions"] == 1 and not json.loads((out / "skipped.json").read_text())
    [(_, member)] = all_samples(out)["train"]
    prov = json.loads(member["json"])["provenance"]
    assert prov["retarget"] is None and prov["source_skeleton"] == "ours"
    expected = standardize(clip, 50.0)[0].joints().numpy()
    assert np.abs(npy(member["joints.npy"]) - expected).max() < 1e-4  # metres


def test_amass_with_humanml3d_texts_and_official_split(tmp_path):
    amass, texts = tmp_path / "amass", tmp_path / "hml" / "texts"
    for i, name in enumerate(["S1/a", "S1/b", "S2/c", "S2/d"]):
        _amass(amass / f"{name}.npz", 180, i + 1)  # 3 s at 60 fps
    texts.mkdir(parents=True)
    (texts / "S1").mkdir()
    (texts / "S1" / "a.txt").write_text(
        "a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n"
        "someone strolls forward.#someone/PRON#0.0#0.0\n"
        "a person waves.#a/DET person/NOUN wave/VERB#1.0#2.5\n"
        "a blink.#a/DET#0.0#0.05\n"
    )
    (texts / "S1" / "b.txt").write_text("b moves.#b/NOUN#nan#nan\nbroken#x#3.0#1.0\n")
    (texts / "c.txt").write_text("c moves.#c/NOUN#0.0#0.0\n")
    splits = tmp_path / "hml" / "splits"
    splits.mkdir()
    (splits / "train.txt").write_text("S1/a\n")
    (splits / "test.txt").write_text("c\n")
    out = tmp_path / "c"
    manifest = build_corpus([f"amass:{amass}:name=HumanML3D"], out, texts=texts, progress=False)
    metas = {
        m["id"]: m for m in (json.loads(x["json"]) for items in all_samples(out).values() for _, x in items)
    }
    assert set(metas) == {
        "HumanML3D/S1/a.npz#all",
        "HumanML3D/S1/a.npz#1.00-2.50",
        "HumanML3D/S1/b.npz#all",
        "HumanML3D/S2/c.npz#all",
    }
    whole = metas["HumanML3D/S1/a.npz#all"]
    assert whole["captions"] == ["a person walks.", "someone strolls forward."]
    assert [a["line"] for a in whole["annotations"]] == [1, 2] and whole["annotations"][0][
        "kind"
    ] == "humanml3d"
    part = metas["HumanML3D/S1/a.npz#1.00-2.50"]
    assert part["captions"] == ["a person waves."] and part["frames"] == 76  # 1.0 .. 2.5 s at 50 fps
    assert part["group"] == whole["group"] == "HumanML3D/S1/a"
    assert whole["split"] == part["split"] == "train" and metas["HumanML3D/S2/c.npz#all"]["split"] == "test"
    assert manifest["totals"]["pairs"] == 5 and manifest["totals"]["motions"] == 4
    assert manifest["sources"][0]["official_split_groups"] == 2
    skipped = json.loads((out / "skipped.json").read_text())
    reasons = {s["file"]: s["reason"] for s in skipped}
    assert reasons["S2/d.npz"].startswith("no caption file")
    assert "texts/S1/b.txt:2" in reasons and any(k.startswith("S1/a.npz#0.00-0.05") for k in reasons)


# --- split lists that name one window of a recording (NAME#LABEL,split) ------------------------


def _window_bvhs(tmp_path: Path, names: tuple[str, ...], frames: int = 300) -> Path:
    cmu = ASSIMP_BVH / "01_01.bvh"
    if not cmu.exists():
        pytest.skip("assimp-testmodels not installed")
    bvh = tmp_path / "bvh"
    bvh.mkdir()
    for k, name in enumerate(names):
        # 300 frames at 120 fps: 2.49 s; other frames of 01_01 for each, or dedup would merge them
        _small_bvh(cmu, bvh / f"{name}.bvh", frames, start=k * frames)
    return bvh


def test_split_list_window_entry_carves_that_window_into_its_own_group(tmp_path):
    bvh = _window_bvhs(tmp_path, ("a", "b", "c"))
    split = tmp_path / "split.csv"
    # a's middle window is validation, the rest of a trains; c names a window but not itself
    split.write_text("name,split\na,train\na#1.00-2.00,val\nb,test\nc#0.00-1.00,test\n")
    out = tmp_path / "c"
    manifest = build_corpus([f"bvh:{bvh}:cmu:window=1:name=mocap:split={split}"], out, progress=False)
    where = {
        meta["id"]: (split_name, meta["group"])
        for split_name, items in all_samples(out).items()
        for meta in (json.loads(m["json"]) for _, m in items)
    }
    # 2.49 s in 1 s windows: 0-1, 1-2 and the last second, labelled as Segment.label() writes them
    for name in "abc":
        assert {i for i in where if i.startswith(f"mocap/{name}.bvh#")} == {
            f"mocap/{name}.bvh#{label}" for label in ("0.00-1.00", "1.00-2.00", "1.49-2.49")
        }
    assert where["mocap/a.bvh#1.00-2.00"] == ("val", "mocap/a#1.00-2.00")
    assert where["mocap/a.bvh#0.00-1.00"] == where["mocap/a.bvh#1.49-2.49"] == ("train", "mocap/a")
    assert all(
        where[f"mocap/b.bvh#{w}"] == ("test", "mocap/b") for w in ("0.00-1.00", "1.00-2.00", "1.49-2.49")
    )
    assert where["mocap/c.bvh#0.00-1.00"] == ("test", "mocap/c#0.00-1.00")
    # c's other windows stay one group, in whatever split the seeded assignment gives it
    assert where["mocap/c.bvh#1.00-2.00"] == where["mocap/c.bvh#1.49-2.49"]
    assert where["mocap/c.bvh#1.00-2.00"][1] == "mocap/c"
    src = manifest["sources"][0]
    assert src["official_split_groups"] == 2 and src["official_split_windows"] == 2
    assert manifest["per_source"]["mocap"]["groups"] == 5
    assert manifest["per_split"]["val"]["motions"] == 1


def test_split_list_window_of_an_amass_recording(tmp_path):
    amass = tmp_path / "amass"
    _amass(amass / "S1" / "a.npz", 100, 1)  # 1.65 s at 60 fps: windows 0-1 and 0.65-1.65
    _amass(amass / "S2" / "b.npz", 100, 2)
    split = tmp_path / "split.txt"
    split.write_text("S1/a train\na#0.65-1.65 val\nS2/b test\n")  # a window by the file's stem
    out = tmp_path / "c"
    build_corpus([f"amass:{amass}:window=1:split={split}"], out, progress=False)
    got = {
        json.loads(m["json"])["id"]: (sp, json.loads(m["json"])["group"])
        for sp, items in all_samples(out).items()
        for _, m in items
    }
    assert got == {
        "amass:amass/S1/a.npz#0.00-1.00": ("train", "amass:amass/S1/a"),
        "amass:amass/S1/a.npz#0.65-1.65": ("val", "amass:amass/S1/a#0.65-1.65"),
        "amass:amass/S2/b.npz#0.00-1.00": ("test", "amass:amass/S2/b"),
        "amass:amass/S2/b.npz#0.65-1.65": ("test", "amass:amass/S2/b"),
    }


def test_split_list_window_that_does_not_exist_fails_the_build(tmp_path, capsys):
    bvh = _window_bvhs(tmp_path, ("a", "b"))
    (bvh / "broken.bvh").write_text((ASSIMP_BVH / "01_01.bvh").read_text()[:1500])
    # b is cut by its timeline, whose second range starts after the recording's 2.49 s
    (bvh / "b.csv").write_text("start,end,caption\n0.0,1.0,a person stands\n5.0,6.0,too late\n")
    split = tmp_path / "split.csv"
    out = tmp_path / "c"
    spec = f"bvh:{bvh}:cmu:window=1:split={split}"

    def build() -> tuple[int, list[str]]:
        code = corpus_main(["corpus", "build", "--source", spec, "--out", str(out), "--quiet"])
        return code, capsys.readouterr().err.strip().splitlines()

    # 2.49 s gives windows 0.00-1.00, 1.00-2.00, 1.49-2.49: "1.50-2.50" is not one of them
    split.write_text("a,train\na#1.50-2.50,val\n")
    code, err = build()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert str(split) in err[0] and "'a#1.50-2.50'" in err[0]
    assert "has no window '1.50-2.50'; its windows are 0.00-1.00, 1.00-2.00, 1.49-2.49" in err[0]
    # a recording that gave no clips: the reason it was dropped, not a corpus without the window
    split.write_text("broken#0.00-1.00,val\n")
    code, err = build()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert "'broken#0.00-1.00'" in err[0] and "recording broken.bvh gave no clips: " in err[0]
    # a window the cutting had to drop: why it was dropped
    split.write_text("b#5.00-6.00,val\n")
    code, err = build()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert "'b#5.00-6.00': window '5.00-6.00' of b.bvh was skipped: " in err[0]
    # a window of a recording the folder does not have fails before any import
    split.write_text("a,train\nz#0.00-1.00,val\n")
    with pytest.raises(MotionInputError, match=r"'z#0\.00-1\.00' names a window of 'z', but no recording"):
        build_mod.resolve_sources([spec], seed=1, texts=None, window_s=None, overlap_s=0.0)
    # one window in two splits under the recording's two names (path and stem)
    (bvh / "sub").mkdir()
    (bvh / "sub" / "d.bvh").write_text("")
    split.write_text("sub/d#0.00-1.00,val\nd#0.00-1.00,test\n")
    with pytest.raises(MotionInputError, match="listed as 'sub/d#0.00-1.00' in 'val' and as 'd#0.00-1.00'"):
        build_mod.resolve_sources([spec], seed=1, texts=None, window_s=None, overlap_s=0.0)


def test_cli_build_and_info(tmp_path, capsys):
    amass = tmp_path / "amass"
    for i in range(3):
        _amass(amass / f"S{i}" / "take.npz", 100, i + 1)
    out = tmp_path / "c"
    assert (
        corpus_main(
            [
                "corpus",
                "build",
                "--source",
                f"amass:{amass}:window=1.0:overlap=0.5",
                "--out",
                str(out),
                "--quiet",
                "--seed",
                "5",
            ]
        )
        == 0
    )
    assert corpus_main(["corpus", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "Composition" in text
        and "Text-motion pairs per source and partition" in text
        and "amass:amass" in text
    )
    assert "build: built in" in text and "retarget" in text  # timings.json's line
    assert corpus_main(["corpus", "info", str(out), "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    # 100 frames at 60 fps = 1.65 s: windows 0-1, 0.5-1.5, and 0.65-1.65 to reach the end
    assert manifest["totals"]["motions"] == 9 and manifest["seed"] == 5
    assert corpus_main(["corpus", "info", str(tmp_path)]) == 2


def test_synthetic_source(tmp_path):
    synth = pytest.importorskip("semoco_motion.synth")
    if not hasattr(synth, "synthesize_clip"):
        pytest.skip("semoco_motion.synth.synthesize_clip not written yet")
    out = tmp_path / "c"
    manifest = build_corpus(["synthetic:3"], out, progress=False)
    metas = [json.loads(m["json"]) for items in all_samples(out).values() for _, m in items]
    assert manifest["per_source"]["synthetic"]["motions"] + manifest["dedup"]["removed"] == 3
    assert all(m["captions"] and m["provenance"]["importer"] == "synthetic" for m in metas)
    phases = json.loads((out / "timings.json").read_text())["phase_s"]
    assert phases["synthesize"] > 0 and phases["import"] == phases["retarget"] == 0.0 and phases["umr"] > 0


def test_synthetic_source_variety_option():
    from semoco_motion.corpus.sources import parse_source

    plain, styled = (
        parse_source("synthetic:2:seed=4:variety=0", seed=1),
        parse_source("synthetic:2:seed=4", seed=1),
    )
    assert [w.args for w in plain.work] == [(4, 0, 0.0), (4, 1, 0.0)]
    assert [w.args for w in styled.work] == [(4, 0, 1.0), (4, 1, 1.0)]
    # the amount decides every clip, so it is one of the recorded inputs
    assert plain.inputs["synthetic:variety"] != styled.inputs["synthetic:variety"]
    for bad in ("synthetic:2:variety=-1", "synthetic:2:variety=lots", "synthetic:2:variety=nan"):
        with pytest.raises(MotionInputError, match="variety"):
            parse_source(bad, seed=1)


def test_a_split_file_is_named_by_its_own_folder_not_by_where_the_checkout_lies(tmp_path):
    """The input hash of a source with a split file is the same wherever the repository is cloned."""
    from semoco_motion.corpus.sources import parse_source
    from semoco_motion.io.bvh import write_bvh

    def source_inputs(checkout: Path) -> dict[str, str]:
        bvh, scripts = checkout / "data" / "bvh", checkout / "scripts"
        bvh.mkdir(parents=True)
        scripts.mkdir()
        write_bvh(random_motion(30, seed=1), bvh / "take.bvh")
        (scripts / "split.csv").write_text("take,test\n")
        return parse_source(f"bvh:{bvh}:name=mocap:split={scripts / 'split.csv'}", seed=1).inputs

    here, there = source_inputs(tmp_path / "clone-a"), source_inputs(tmp_path / "elsewhere" / "clone-b")
    assert here == there and "split:scripts/split.csv" in here, here
