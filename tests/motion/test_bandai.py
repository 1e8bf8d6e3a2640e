"""The Bandai-Namco-2 source: joint map, take labels, captions, the take split, unpacking, the build.

Unit tests run on a fabricated dataset (BVH takes written here with the dataset's skeleton, joint
names and file naming, and a tar.xz of them); the tests on the real archive read it from
``../shared/data/bandai-namco-2/`` and skip when it is absent (it is CC BY-NC 4.0: nothing of it
is copied into the repository).
"""

from __future__ import annotations

import io
import json
import math
import os
import tarfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion import MotionInputError
from semoco_motion.corpus import iter_corpus_samples, parse_source
from semoco_motion.corpus.bandai import (
    SPLIT_SEED,
    UNPACK_RECORD,
    locate_dataset,
    plan_bandai,
    split_takes,
    unpack_archive,
)
from semoco_motion.corpus.cli import main as corpus_main
from semoco_motion.io.bandai import CONTENTS, DATASET_FOLDER, STYLES, Take, parse_take, take_captions

# the demo's BANDAI variable, else ../shared/data/bandai-namco-2 beside the repository
_REAL_DIR = Path(
    os.environ.get("BANDAI") or Path(__file__).resolve().parents[2].parent / "shared/data/bandai-namco-2"
)
REAL = _REAL_DIR if _REAL_DIR.is_file() else _REAL_DIR / "dataset-2.tar.xz"

# the dataset's hierarchy (joint, parent, offset in cm), with offsets of our own: y up, T-pose
_SIDES = (("L", 1.0), ("R", -1.0))
JOINTS = [("joint_Root", None, (0, 0, 0)), ("Hips", "joint_Root", (0, 95, 0)), ("Spine", "Hips", (0, 10, 0)),
          ("Chest", "Spine", (0, 15, 0)), ("Neck", "Chest", (0, 22, 0)), ("Head", "Neck", (0, 10, 0))]  # fmt: skip
for s, x in _SIDES:
    JOINTS += [(f"Shoulder_{s}", "Chest", (5 * x, 18, 0)), (f"UpperArm_{s}", f"Shoulder_{s}", (12 * x, 0, 0)),
               (f"LowerArm_{s}", f"UpperArm_{s}", (27 * x, 0, 0)), (f"Hand_{s}", f"LowerArm_{s}", (24 * x, 0, 0))]  # fmt: skip
for s, x in _SIDES:
    JOINTS += [(f"UpperLeg_{s}", "Hips", (9 * x, -5, 0)), (f"LowerLeg_{s}", f"UpperLeg_{s}", (0, -42, 0)),
               (f"Foot_{s}", f"LowerLeg_{s}", (0, -42, 0)), (f"Toes_{s}", f"Foot_{s}", (0, -7, 12))]  # fmt: skip
_LEAVES = {"Head", "Hand_L", "Hand_R", "Toes_L", "Toes_R"}


def write_take(path: Path, frames: int = 36, seed: int = 0) -> None:
    """A BVH take on the dataset's skeleton: six channels on every joint (position + ZXY), 30 fps."""
    rng = np.random.default_rng(seed)
    offsets = {n: o for n, _, o in JOINTS}
    lines = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "\t" * depth
        offset = offsets[name]
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {offset[0]} {offset[1]} {offset[2]}")
        lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        for child, parent, _ in JOINTS:
            if parent == name:
                emit(child, depth + 1)
        if name in _LEAVES:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0.0 0.0 0.0", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    emit("joint_Root", 0)
    order = []

    def depth_first(name: str) -> None:
        order.append(name)
        for child, parent, _ in JOINTS:
            if parent == name:
                depth_first(child)

    depth_first("joint_Root")
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    t = np.arange(frames) / 30.0
    phase = rng.uniform(0, 2 * math.pi, (len(order), 3))
    for i in range(frames):
        row = []
        for j, name in enumerate(order):
            pos = list(offsets[name])
            if name == "Hips":
                pos = [0.0, 95.0 + 2 * math.sin(6 * t[i]), 100.0 * t[i]]
            rot = 20.0 * np.sin(2 * math.pi * t[i] + phase[j]) if name != "joint_Root" else np.zeros(3)
            row += [*pos, *rot]
        lines.append(" ".join(f"{v:.4f}" for v in row))
    path.write_text("\n".join(lines) + "\n")


# two (content, style) cells of 6 and 8 takes: the smallest cells the split accepts, and one more
CELLS = {("walk", "elderly"): 6, ("wave-right-hand", "normal"): 8}


def make_dataset(root: Path, cells: dict[tuple[str, str], int] = CELLS) -> Path:
    """A fabricated ``Bandai-Namco-Research-Motiondataset-2/`` folder under ``root``."""
    folder = root / DATASET_FOLDER
    (folder / "cfg").mkdir(parents=True)
    (folder / "data").mkdir()
    (folder / "cfg" / "content_label.txt").write_text("\n".join(f"dataset-2_{c}" for c in CONTENTS))
    (folder / "cfg" / "style_label.txt").write_text("\n".join(f"dataset-2_{s}" for s in STYLES))
    k = 0
    for (content, style), n in cells.items():
        for i in range(1, n + 1):
            stem = f"dataset-2_{content}_{style}_{i:03d}"
            write_take(folder / "data" / f"{stem}.bvh", seed=k)
            annotation = {"content": CONTENTS.index(content), "style": STYLES.index(style)}
            (folder / "data" / f"{stem}.json").write_text(json.dumps(annotation))
            k += 1
    return folder


def make_archive(folder: Path, path: Path) -> Path:
    with tarfile.open(path, "w:xz") as tar:
        tar.add(folder, arcname=DATASET_FOLDER)
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("bandai"))


# --- labels ---------------------------------------------------------------------------------------


def test_take_names_and_annotations_parse_and_must_agree():
    take = parse_take("dataset-2_walk-turn-left_exhausted_012", {"content": 1, "style": 2})
    assert (take.content, take.style, take.number, take.label) == ("walk-turn-left", "exhausted", 12,
                                                                     "walk-turn-left/exhausted")  # fmt: skip
    with pytest.raises(
        MotionInputError, match=r"x\.bvh: the annotation says walk/active, the file name run/active"
    ):
        parse_take("dataset-2_run_active_001", {"content": 0, "style": 0}, "x.bvh")
    for bad in (
        {"content": 10, "style": 0},
        {"content": "1", "style": 0},
        {"style": 0},
        {"content": -1, "style": 0},
    ):
        with pytest.raises(MotionInputError, match="is not"):
            parse_take("dataset-2_run_active_001", bad)
    for name in (
        "dataset-2_swim_active_001",
        "dataset-2_run_sleepy_001",
        "run_active_001",
        "dataset-2_run_active_1",
    ):
        with pytest.raises(MotionInputError, match="not a Bandai-Namco-2 take name"):
            parse_take(name)


def test_a_mislabelled_take_stops_parsing_with_one_line_naming_the_file(tmp_path):
    folder = make_dataset(tmp_path, {("walk", "elderly"): 6})
    bad = folder / "data" / "dataset-2_walk_elderly_004.json"
    bad.write_text(json.dumps({"content": 3, "style": 1}))
    with pytest.raises(MotionInputError) as e:
        parse_source(f"bandai:{folder}", seed=0)
    message = str(e.value)
    assert "\n" not in message and "dataset-2_walk_elderly_004" in message and "run/elderly" in message
    # the CLI: exit 2, one line, nothing written
    out = tmp_path / "c"
    assert corpus_main(["corpus", "build", "--source", f"bandai:{folder}", "--out", str(out), "--quiet"]) == 2
    assert not out.exists()


def test_a_take_without_annotation_and_a_reordered_label_file_are_errors(tmp_path):
    folder = make_dataset(tmp_path, {("walk", "elderly"): 6})
    (folder / "data" / "dataset-2_walk_elderly_002.json").unlink()
    with pytest.raises(MotionInputError, match="dataset-2_walk_elderly_002.json: missing"):
        parse_source(f"bandai:{folder}", seed=0)
    (folder / "cfg" / "style_label.txt").write_text("\n".join(f"dataset-2_{s}" for s in reversed(STYLES)))
    with pytest.raises(MotionInputError, match="style_label.txt: lists"):
        parse_source(f"bandai:{folder}", seed=0)


# --- captions --------------------------------------------------------------------------------------


def test_every_label_gets_at_least_three_distinct_natural_captions_deterministically():
    for content in CONTENTS:
        for style in STYLES:
            take = Take(f"dataset-2_{content}_{style}_007", content, style, 7)
            caps = take_captions(take, SPLIT_SEED)
            assert len(caps) == 3 and len(set(caps)) == 3, caps
            assert caps == take_captions(take, SPLIT_SEED)
            for c in caps:
                assert c[0].isupper() and c.endswith(".") and "{" not in c
                # the side of a one-handed content is named
                for side in ("left", "right"):
                    if content.endswith(f"-{side}-hand") or content.endswith(f"turn-{side}"):
                        assert side in c, c
    take = Take("dataset-2_walk_elderly_001", "walk", "elderly", 1)
    other = Take("dataset-2_walk_elderly_002", "walk", "elderly", 2)
    draws = {tuple(take_captions(t, s)) for t in (take, other) for s in range(6)}
    assert len(draws) > 3  # seeded per take and seed, not one fixed triple per label
    assert all(any(w in c.lower() for w in ("elderly", "old", "senior")) for c in take_captions(take, 0))


# --- the split -------------------------------------------------------------------------------------


def _takes(cells: dict[tuple[str, str], int]) -> list[Take]:
    return [
        Take(f"dataset-2_{c}_{s}_{i:03d}", c, s, i) for (c, s), n in cells.items() for i in range(1, n + 1)
    ]


def test_split_is_stratified_seeded_and_share_keeps_val_and_test():
    rng = np.random.default_rng(3)
    cells = {(c, s): int(rng.integers(6, 105)) for c in CONTENTS for s in STYLES}
    takes = _takes(cells)
    full = split_takes(takes, 11)
    assert full == split_takes(list(reversed(takes)), 11)  # deterministic, order-free
    assert full != split_takes(takes, 12)
    per_cell = Counter((t.content, t.style, full[t.name]) for t in takes)
    for (c, s), n in cells.items():
        assert per_cell[c, s, "test"] >= 3 and per_cell[c, s, "val"] >= 2
        assert per_cell[c, s, "train"] == n - per_cell[c, s, "test"] - per_cell[c, s, "val"] >= 1
    previous_train: set[str] | None = None
    for share in (1.0, 0.5, 0.25, 0.1, 0.01):
        part = split_takes(takes, 11, share)
        for sp in ("val", "test"):
            assert {k for k, v in part.items() if v == sp} == {k for k, v in full.items() if v == sp}
        train = {k for k, v in part.items() if v == "train"}
        assert train <= {k for k, v in full.items() if v == "train"}
        assert all(v == "unused" for k, v in part.items() if full[k] == "train" and k not in train)
        if previous_train is not None:
            assert train <= previous_train  # a smaller share's takes are a subset of a larger one's
        previous_train = train
        kept = Counter((t.content, t.style) for t in takes if part[t.name] == "train")
        assert set(kept) == set(cells)  # every cell keeps at least one training take
    with pytest.raises(MotionInputError, match="too few"):
        split_takes(_takes({("run", "active"): 5}), 0)
    with pytest.raises(MotionInputError, match="share"):
        split_takes(takes, 0, 0.0)


# --- where the data is, and unpacking --------------------------------------------------------------


def test_every_layout_of_the_dataset_is_found(tmp_path, dataset):
    assert locate_dataset(dataset) == ("folder", dataset)
    assert locate_dataset(dataset.parent) == ("folder", dataset)
    clone = tmp_path / "clone"
    (clone / "dataset").mkdir(parents=True)
    (clone / "dataset" / DATASET_FOLDER).symlink_to(dataset, target_is_directory=True)
    assert locate_dataset(clone) == ("folder", clone / "dataset" / DATASET_FOLDER)
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    archive = make_archive(dataset, shipped / "dataset-2.tar.xz")
    assert locate_dataset(shipped) == ("archive", archive) == locate_dataset(archive)
    with pytest.raises(MotionInputError, match="git clone"):
        locate_dataset(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionInputError, match="holds neither"):
        locate_dataset(tmp_path / "empty")


def test_archive_is_unpacked_once_and_reused(tmp_path, dataset, monkeypatch):
    archive = make_archive(dataset, tmp_path / "dataset-2.tar.xz")
    dest = tmp_path / "run" / "bandai-namco-2"
    folder = unpack_archive(archive, dest)
    assert folder == dest / DATASET_FOLDER and (folder / "data" / "dataset-2_walk_elderly_001.bvh").is_file()
    assert json.loads((dest / UNPACK_RECORD).read_text())["archive"] == "dataset-2.tar.xz"
    assert [p.name for p in dest.parent.iterdir()] == ["bandai-namco-2"]  # no staging folder left
    stamp = (folder / "data" / "dataset-2_walk_elderly_001.bvh").stat().st_mtime_ns

    def no_extract(*args, **kwargs):
        raise AssertionError("unpacked a second time")

    import semoco_motion.corpus.bandai as bandai_mod

    with monkeypatch.context() as m:
        m.setattr(bandai_mod, "_extract", no_extract)
        assert unpack_archive(archive, dest) == folder
    assert (folder / "data" / "dataset-2_walk_elderly_001.bvh").stat().st_mtime_ns == stamp
    # another archive (another sha256): unpacked again over the folder this function wrote
    (dataset / "data" / "extra.txt").write_text("x")
    try:
        archive2 = make_archive(dataset, tmp_path / "other.tar.xz")
    finally:
        (dataset / "data" / "extra.txt").unlink()
    unpack_archive(archive2, dest)
    assert (folder / "data" / "extra.txt").is_file()
    # a folder it did not write is left alone
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(MotionInputError, match="refusing"):
        unpack_archive(archive, foreign)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("kind", ["outside", "link", "other-folder"])
def test_unsafe_archive_members_are_refused_and_nothing_is_left(tmp_path, kind):
    archive = tmp_path / "dataset-2.tar.xz"
    with tarfile.open(archive, "w:xz") as tar:
        info = tarfile.TarInfo(f"{DATASET_FOLDER}/README.md")
        tar.addfile(info, io.BytesIO(b""))
        if kind == "outside":
            bad = tarfile.TarInfo(f"{DATASET_FOLDER}/../evil.txt")
            tar.addfile(bad, io.BytesIO(b""))
        elif kind == "link":
            bad = tarfile.TarInfo(f"{DATASET_FOLDER}/data/x.bvh")
            bad.type, bad.linkname = tarfile.SYMTYPE, "/etc/passwd"
            tar.addfile(bad)
        else:
            tar.addfile(tarfile.TarInfo("somewhere/else.txt"), io.BytesIO(b""))
    dest = tmp_path / "run" / "bandai-namco-2"
    with pytest.raises(MotionInputError, match="member"):
        unpack_archive(archive, dest)
    assert not dest.exists() and list((tmp_path / "run").iterdir()) == []
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "run" / "evil.txt").exists()


def test_a_damaged_archive_is_a_user_error(tmp_path, dataset):
    archive = make_archive(dataset, tmp_path / "dataset-2.tar.xz")
    data = archive.read_bytes()
    archive.write_bytes(data[: len(data) // 2])
    with pytest.raises(MotionInputError, match="not a readable .tar.xz"):
        unpack_archive(archive, tmp_path / "run" / "u")
    assert list((tmp_path / "run").iterdir()) == []


def test_spec_options_are_checked(dataset):
    with pytest.raises(MotionInputError, match="share must be in"):
        parse_source(f"bandai:{dataset}:share=0", seed=0)
    with pytest.raises(MotionInputError, match="takes no option 'window'"):
        parse_source(f"bandai:{dataset}:window=8", seed=0)
    with pytest.raises(MotionInputError, match="unpack option"):
        parse_source(f"bandai:{make_archive(dataset, dataset.parent / 'a.tar.xz')}", seed=0)
    src = parse_source(f"bandai:{dataset}:share=0.5:seed=4:name=bn", seed=0)
    assert src.label == "bn" and src.kind == "bandai"
    assert src.details["takes_per_split"] == {"train": 3, "val": 4, "test": 6, "unused": 1}
    assert Counter(src.split_overrides.values()) == {"train": 3, "val": 4, "test": 6}


# --- the build -------------------------------------------------------------------------------------


def test_build_from_the_archive_carries_labels_captions_and_the_split(tmp_path, dataset, capsys):
    archive = make_archive(dataset, tmp_path / "dataset-2.tar.xz")
    out = tmp_path / "runs" / "corpus"
    args = ["corpus", "build", "--source", "synthetic:3", "--source", f"bandai:{archive}:share=0.5",
            "--out", str(out), "--quiet", "--workers", "2"]  # fmt: skip
    assert corpus_main(args) == 0
    assert (tmp_path / "runs" / "bandai-namco-2" / DATASET_FOLDER).is_dir()  # beside the output
    plan = plan_bandai(dataset, share=0.5)
    expected = {t.name: sp for t, sp in plan.takes}
    seen = {}
    for split in ("train", "val", "test"):
        for s in iter_corpus_samples(out, split, with_joints=False):
            if s["source"] != "bandai":
                assert "labels" not in s["meta"] and "label" not in s["meta"] and "label" not in s
                continue
            name = s["group"].removeprefix("bandai/")
            seen[name] = split
            take = parse_take(name)
            assert s["labels"] == s["meta"]["labels"] == {"content": take.content, "style": take.style}
            assert s["label"] == s["meta"]["label"] == take.label and s["meta"]["actions"] == [take.content]
            assert s["captions"] == take_captions(take, SPLIT_SEED) and len(s["captions"]) == 3
            assert s["meta"]["provenance"]["retarget"]["joint_map"] == "bandai"
            assert s["meta"]["id"] == f"bandai/{name}"
    assert seen == expected
    manifest = json.loads((out / "manifest.json").read_text())
    entry = next(e for e in manifest["sources"] if e["label"] == "bandai")
    assert entry["details"]["takes_per_split"] == {"train": 3, "val": 4, "test": 6, "unused": 1}
    assert manifest["per_source_split"]["bandai"]["test"]["motions"] == 6
    # a rebuild reuses the unpacked folder and gives the same shards; so does the folder itself
    assert corpus_main(["corpus", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Hours per source and partition" in text and "14 takes in 2 (content, style) cells" in text
    again = tmp_path / "runs" / "again"
    assert corpus_main([*args[:5], f"bandai:{dataset}:share=0.5", "--out", str(again), "--quiet"]) == 0
    for split in ("train", "val", "test"):
        for a, b in zip(
            sorted((out / split).glob("*.tar")), sorted((again / split).glob("*.tar")), strict=True
        ):
            assert a.read_bytes() == b.read_bytes()


def test_a_take_travels_with_its_hips_position_channels(tmp_path):
    """The takes move Hips under a fixed joint_Root: the SOMA77 root follows the Hips channels,
    scaled as the bones are, and the viewer draws the file's own joints there too."""
    from semoco_motion.io.bvh import read_bvh_full
    from semoco_motion.retarget import retarget_bvh, retarget_to_soma77
    from semoco_motion.viewer.clips import load_clip

    write_take(tmp_path / "take.bvh", frames=36)
    data = read_bvh_full(tmp_path / "take.bvh", 0.01)
    motion, report = retarget_bvh(data, "bandai")
    t = np.arange(36) / 30.0
    hips = np.stack([np.zeros(36), 0.95 + 0.02 * np.sin(6 * t), 1.0 * t], axis=1)  # metres, as written
    np.testing.assert_allclose(motion.root_translation.double().numpy(), hips * report.scale, atol=1e-4)
    # the pose does not depend on the translation: the same rotations as from the fixed offsets,
    # whose root stands still
    still, _ = retarget_to_soma77(data.to_motion(), "bandai")
    torch.testing.assert_close(motion.local_rotations, still.local_rotations, atol=1e-5, rtol=0)
    assert float(np.ptp(still.root_translation[:, 2].numpy())) < 1e-6
    clip = load_clip(tmp_path / "take.bvh")
    # the viewer draws in file units (cm here)
    assert clip.frame(35)[1, 2] - clip.frame(0)[1, 2] == pytest.approx(100 * 35 / 30.0, abs=1e-3)


# --- the real dataset (skipped when absent) --------------------------------------------------------


def _real_archive() -> Path:
    if not REAL.is_file():
        pytest.skip(f"{REAL} not present (the Bandai-Namco-2 archive; docs/data.md says how to get it)")
    return REAL


def test_real_take_retargets_with_the_builtin_map(tmp_path):
    from semoco_motion.io.bvh import read_bvh_full
    from semoco_motion.retarget import retarget_bvh

    with tarfile.open(_real_archive(), "r|xz") as tar:  # stream: stop at the first walk or run
        for member in tar:
            if member.name.endswith(".bvh") and ("_walk" in member.name or "_run" in member.name):
                (tmp_path / "take.bvh").write_bytes(tar.extractfile(member).read())
                break
    motion, report = retarget_bvh(read_bvh_full(tmp_path / "take.bvh", 0.01), "bandai")
    assert len(report.mapped_joints) == 21
    assert report.mean_bone_direction_error_deg < 2.0
    # a walk or a run covers ground: the root travels with the Hips channels
    path = motion.root_translation[:, [0, 2]].double()
    assert float((path[-1] - path[0]).norm()) > 2.0


@pytest.mark.slow
def test_real_archive_names_parse_and_split_into_every_cell():
    with tarfile.open(_real_archive(), "r:xz") as tar:
        names = [Path(n).stem for n in tar.getnames() if n.endswith(".bvh")]
    takes = [parse_take(n) for n in names]
    assert len(takes) == 2902
    cells = Counter((t.content, t.style) for t in takes)
    assert len(cells) == 70 and min(cells.values()) >= 17
    split = split_takes(takes, SPLIT_SEED)
    assert Counter(split.values()) == {"train": 2473, "val": 151, "test": 278}
    per_cell = Counter((t.content, t.style, split[t.name]) for t in takes)
    assert all(per_cell[c, s, "test"] >= 3 and per_cell[c, s, "val"] >= 2 for c, s in cells)
    quarter = split_takes(takes, SPLIT_SEED, 0.25)
    assert {k for k, v in quarter.items() if v == "test"} == {k for k, v in split.items() if v == "test"}
