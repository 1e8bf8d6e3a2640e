"""The error contract, as a user meets it: every command of every package, run as a subprocess on bad input,
exits with status 2 and one line ``PROG: error: ...`` that names the file (and shard member), prints no
traceback and writes no output.

The table is :data:`BAD_INPUTS`; a row is ``Case(id, argv, names, out)``:

* ``argv``: the command line, with ``{name}`` placeholders filled from the fixture files
  (:func:`bad_files`: ``corpus``, ``codec``, ``packets_9999``, ...; ``{tmp}`` is the folder of
  the table's outputs, ``{nowhere}`` a path that does not exist);
* ``names``: text the error line must contain (the file, the member, what is wrong);
* ``out``: the output the command would have written; it must not exist afterwards.

To add a command (``semoco-generator ...``), add rows; a new bad file is one more entry in
:func:`bad_files`.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    names: tuple[str, ...]
    out: str | None = None


def _c(id: str, argv: str, names: tuple[str, ...] | str, out: str | None = "{tmp}/" + "out") -> Case:
    return Case(id, tuple(argv.split()), (names,) if isinstance(names, str) else names, out)


TINY_FIT = "--config tiny --trainer.max_steps 2 --data.batch_size 8 --trainer.default_root_dir {tmp}/run"
NO_SEM = "--model.codec {no_sem}"

#: The bad-input table: every command of semoco-motion and semoco-tokenizer; semoco-generator's so far.
BAD_INPUTS: list[Case] = [
    # --- semoco-motion
    _c("motion-import-missing", "semoco-motion import {nowhere}.bvh --out {tmp}/out.npz", "{nowhere}.bvh", "{tmp}/out.npz"),
    _c("motion-import-garbage", "semoco-motion import {garbage_bvh} --out {tmp}/out.npz", "{garbage_bvh}", "{tmp}/out.npz"),
    _c("motion-export-bvh-nan", "semoco-motion export-bvh {nan_motion} --out {tmp}/out.bvh", ("{nan_motion}", "NaN"), "{tmp}/out.bvh"),
    _c("motion-render-missing", "semoco-motion render {nowhere}.npz --out {tmp}/out.gif", "{nowhere}.npz", "{tmp}/out.gif"),
    _c("motion-info-nan", "semoco-motion info {nan_motion}", "{nan_motion}", None),
    _c("motion-umr-encode-nan", "semoco-motion umr encode {nan_motion} --out {tmp}/out.npz", "{nan_motion}", "{tmp}/out.npz"),
    _c("motion-umr-decode-not-umr", "semoco-motion umr decode {motion} --out {tmp}/out.npz", ("{motion}", "semoco-umr/1"), "{tmp}/out.npz"),
    _c("motion-view-missing", "semoco-motion view {nowhere}.npz", "{nowhere}.npz", None),
    _c("motion-corpus-build-no-dir", "semoco-motion corpus build --source bvh:{nowhere} --out {tmp}/out", "{nowhere}", "{tmp}/out"),
    _c("motion-corpus-info-no-dir", "semoco-motion corpus info {nowhere}", "{nowhere}", None),
    _c("motion-text-cache-no-corpus", "semoco-motion text cache --corpus {nowhere} --encoder hash:16 --out {tmp}/out", "{nowhere}", "{tmp}/out"),
    _c("motion-text-info-no-store", "semoco-motion text info {nowhere}", "{nowhere}", None),
    _c("motion-retrieval-fit-empty-val",
       "semoco-motion retrieval fit --config tiny --corpus {small_corpus} --text-store {small_store} --out {tmp}/out "
       "--max-steps 2 --set data.batch_size=4", ("{small_corpus}", "'val' split", "allow_empty_val"), "{tmp}/out/fit.json"),
    _c("motion-retrieval-fit-truncated", "semoco-motion retrieval fit --config tiny --corpus {truncated_train_corpus} "
       "--text-store {store} --out {tmp}/out --max-steps 2 --set data.batch_size=4", ("{truncated_train_shard}", "truncated"),
       "{tmp}/out/fit.json"),
    _c("motion-retrieval-export-missing", "semoco-motion retrieval export {nowhere}.ckpt --out {tmp}/out", "{nowhere}.ckpt", "{tmp}/out"),
    _c("motion-retrieval-evaluate-no-model", "semoco-motion retrieval evaluate --model {nowhere} --corpus {corpus} "
       "--text-store {store} --out {tmp}/out.json", "{nowhere}", "{tmp}/out.json"),
    # --- semoco-tokenizer
    _c("tok-fit-no-corpus", f"semoco-tokenizer fit {TINY_FIT} {NO_SEM} --data.corpus_dir {{nowhere}}", "{nowhere}", "{tmp}/run"),
    _c("tok-fit-empty-val", f"semoco-tokenizer fit {TINY_FIT} {NO_SEM} --data.corpus_dir {{small_corpus}}",
       ("{small_corpus}", "'val' split is empty", "allow_empty_val"), "{tmp}/run/best.ckpt"),
    _c("tok-fit-no-teacher", f"semoco-tokenizer fit {TINY_FIT} --data.corpus_dir {{corpus}} --model.teacher_dir {{nowhere}}",
       "{nowhere}", "{tmp}/run/best.ckpt"),
    _c("tok-validate-no-corpus", f"semoco-tokenizer validate --config tiny {NO_SEM} --data.corpus_dir {{nowhere}}", "{nowhere}", None),
    _c("tok-export-missing", "semoco-tokenizer export {nowhere}.ckpt --out {tmp}/out", "{nowhere}.ckpt", "{tmp}/out"),
    _c("tok-export-garbage", "semoco-tokenizer export {garbage_bvh} --out {tmp}/out", ("{garbage_bvh}", "checkpoint"), "{tmp}/out"),
    _c("tok-cache-no-codec", "semoco-tokenizer cache --codec {nowhere} --corpus {corpus} --out {tmp}/out", "{nowhere}", "{tmp}/out"),
    _c("tok-cache-truncated", "semoco-tokenizer cache --codec {codec} --corpus {truncated_corpus} --out {tmp}/out --splits test",
       ("{truncated_shard}", "truncated"), "{tmp}/out"),
    _c("tok-encode-nan", "semoco-tokenizer encode {nan_motion} --codec {codec} --out {tmp}/out.npz", ("{nan_motion}", "NaN"), "{tmp}/out.npz"),
    _c("tok-encode-no-codec", "semoco-tokenizer encode {motion} --codec {nowhere} --out {tmp}/out.npz", "{nowhere}", "{tmp}/out.npz"),
    _c("tok-decode-code-9999", "semoco-tokenizer decode {packets_9999} --codec {codec} --out {tmp}/out.npz",
       ("{packets_9999}", "packet 3, column 5 (kin5): code 9999", "outside the codebook"), "{tmp}/out.npz"),
    _c("tok-decode-other-codec", "semoco-tokenizer decode {packets_other} --codec {codec} --out {tmp}/out.npz",
       ("{packets_other}", "semoco-0000000000000000"), "{tmp}/out.npz"),
    _c("tok-decode-float-codes", "semoco-tokenizer decode {packets_float} --codec {codec} --out {tmp}/out.npz",
       ("{packets_float}", "dtype"), "{tmp}/out.npz"),
    _c("tok-decode-bad-shape", "semoco-tokenizer decode {packets_shape} --codec {codec} --out {tmp}/out.npz",
       ("{packets_shape}", "shape"), "{tmp}/out.npz"),
    _c("tok-decode-not-packets", "semoco-tokenizer decode {motion} --codec {codec} --out {tmp}/out.npz",
       ("{motion}", "packets"), "{tmp}/out.npz"),
    _c("tok-decode-unknown-key", "semoco-tokenizer decode --shard {packet_shard} --key nokey --codec {codec} --out {tmp}/out.npz",
       ("{packet_shard}", "'nokey'"), "{tmp}/out.npz"),
    _c("tok-decode-truncated-shard", "semoco-tokenizer decode --shard {truncated_packet_shard} --key {last_packet_key} "
       "--codec {codec} --out {tmp}/out.npz", ("{truncated_packet_shard}", "member"), "{tmp}/out.npz"),
    _c("tok-evaluate-truncated", "semoco-tokenizer evaluate --codec {codec} --corpus {truncated_corpus} --out {tmp}/out.json --no-gif",
       ("{truncated_shard}", "truncated"), "{tmp}/out.json"),
    _c("tok-evaluate-bad-member", "semoco-tokenizer evaluate --codec {codec} --corpus {damaged_corpus} --out {tmp}/out.json --no-gif",
       ("{damaged_shard}", "{damaged_member}", "does not decode"), "{tmp}/out.json"),
    _c("tok-plot-no-run", "semoco-tokenizer plot {nowhere} --out {tmp}/out", "{nowhere}", "{tmp}/out"),
    _c("tok-ablation-no-corpus", "semoco-tokenizer ablation --corpus {nowhere} --out {tmp}/out --max-steps 2", "{nowhere}", "{tmp}/out/ablation.md"),
    # --- semoco-generator
    _c("gen-evaluate-no-model", "semoco-generator evaluate --model {nowhere} --codec {codec} --evaluator {nowhere} "
       "--packets {nowhere} --corpus {corpus} --text-store {store} --mode once --out {tmp}/out.json",
       ("{nowhere}", "model directory"), "{tmp}/out.json"),
]  # fmt: skip


def _truncate_tar(src: Path, dst: Path) -> None:
    """Copy ``src`` cut in the middle of its last member's data (a tar cut short in transfer)."""
    with tarfile.open(src) as tar:
        last = tar.getmembers()[-1]
    dst.write_bytes(src.read_bytes()[: last.offset_data + max(1, last.size // 2)])


def _copy_corpus(corpus: Path, dst: Path, split: str = "test") -> tuple[Path, Path]:
    """A copy of ``corpus`` and the path of the first shard of ``split`` in the copy."""
    shutil.copytree(corpus, dst)
    manifest = json.loads((dst / "manifest.json").read_text())
    return dst, dst / manifest["shards"][split][0]["path"]


def _corrupt_member(shard: Path, ext: str = "records.npy") -> str:
    """Rewrite ``shard`` with the first sample's ``ext`` member replaced by bytes that do not decode."""
    with tarfile.open(shard) as tar:
        members = [(m, tar.extractfile(m).read()) for m in tar.getmembers()]
    victim = next(m.name for m, _ in members if m.name.endswith("." + ext))
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for m, data in members:
            if m.name == victim:
                data = b"\x93NUMPY garbage, not an array"
                m.size = len(data)
            tar.addfile(m, io.BytesIO(data))
    shard.write_bytes(buf.getvalue())
    return victim


def _tiny_codec(corpus: Path, out: Path) -> Path:
    """An untrained tiny codec, exported through `export` from a minimal training checkpoint."""
    from semoco_motion.stats import NormStats
    from semoco_tokenizer.export import export_checkpoint
    from semoco_tokenizer.models import SeMoCo
    from semoco_tokenizer.train.module import build_codec_config

    torch.manual_seed(0)
    config = build_codec_config("tiny", {"semantic_loss": False})
    codec = SeMoCo(config)
    stats = NormStats.load(corpus / "stats.json")
    ckpt = {
        "semoco": {"codec_config": config.to_dict(), "teacher": None, "corpus": {},
                   "stats": {"mean": torch.as_tensor(stats.mean), "std": torch.as_tensor(stats.std),
                             "count": int(stats.count)}},
        "state_dict": {f"codec.{k}": v for k, v in codec.state_dict().items()},
        "global_step": 0,
    }  # fmt: skip
    out.mkdir(parents=True)
    torch.save(ckpt, out / "codec.ckpt")
    export_checkpoint(out / "codec.ckpt", out / "codec")
    return out / "codec"


def _packets_variant(good: Path, dst: Path, **changes: np.ndarray) -> Path:
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(dst, **arrays)
    return dst


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Every file the table refers to, made once: good inputs to pair with bad ones, and the bad ones."""
    from semoco_motion.corpus import build_corpus
    from semoco_motion.io.npz import save_motion
    from semoco_motion.retrieval.corpus import corpus_captions
    from semoco_motion.text.encoders import get_text_encoder
    from semoco_motion.text.store import build_text_store
    from semoco_tokenizer.cache import CacheOptions, cache_packets
    from semoco_tokenizer.motion_files import EncodeOptions, encode_motion_file
    from semoco_tokenizer.packets import packet_shards

    from ..conftest import random_motion

    root = tmp_path_factory.mktemp("bad")
    f: dict[str, Path | str] = {"nowhere": root / "nowhere"}
    corpus = root / "corpus"
    build_corpus(["synthetic:24"], corpus, split_ratios=(0.34, 0.33, 0.33), shard_mb=0.25, progress=False)
    f["corpus"] = corpus
    # two groups: 80:5:15 leaves val and test empty (fewer than three groups get no top-up)
    f["small_corpus"] = root / "small"
    build_corpus(["synthetic:12"], f["small_corpus"], progress=False)
    for name, c in (("store", corpus), ("small_store", f["small_corpus"])):
        f[name] = root / name
        build_text_store(corpus_captions(c), get_text_encoder("hash:16"), f[name])

    f["truncated_corpus"], f["truncated_shard"] = _copy_corpus(corpus, root / "truncated")
    original = root / "original.tar"
    shutil.copy(f["truncated_shard"], original)
    _truncate_tar(original, Path(f["truncated_shard"]))
    f["truncated_train_corpus"], f["truncated_train_shard"] = _copy_corpus(
        corpus, root / "trunc-train", "train"
    )
    _truncate_tar(corpus / Path(f["truncated_train_shard"]).relative_to(root / "trunc-train"),
                  Path(f["truncated_train_shard"]))  # fmt: skip
    f["damaged_corpus"], f["damaged_shard"] = _copy_corpus(corpus, root / "damaged")
    f["damaged_member"] = _corrupt_member(Path(f["damaged_shard"]))

    f["motion"] = root / "motion.npz"
    save_motion(random_motion(120), f["motion"])
    with np.load(f["motion"], allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["root_translation"] = arrays["root_translation"].copy()
    arrays["root_translation"][5, 1] = np.nan  # a NaN in the motion itself, as a broken exporter writes
    f["nan_motion"] = root / "nan_motion.npz"
    np.savez(f["nan_motion"], **arrays)
    f["garbage_bvh"] = root / "garbage.bvh"
    Path(f["garbage_bvh"]).write_text("this is not a BVH file\n")

    f["codec"] = _tiny_codec(corpus, root / "tok")
    good = root / "packets.npz"
    encode_motion_file(EncodeOptions(f["motion"], f["codec"], good))
    with np.load(good, allow_pickle=False) as z:
        codes = z["codes"]
    bad = codes.copy()
    bad[3, 5] = 9999
    f["packets_9999"] = _packets_variant(good, root / "p9999.npz", codes=bad)
    f["packets_other"] = _packets_variant(
        good, root / "pother.npz", codec_id=np.array("semoco-0000000000000000")
    )
    f["packets_float"] = _packets_variant(good, root / "pfloat.npz", codes=codes.astype(np.float32))
    f["packets_shape"] = _packets_variant(good, root / "pshape.npz", codes=codes[:, :, None])

    cache_packets(CacheOptions(f["codec"], corpus, root / "packets", splits=("test",)))
    shard = packet_shards(root / "packets", "test")[0]
    f["packet_shard"] = shard
    with tarfile.open(shard) as tar:
        f["last_packet_key"] = tar.getmembers()[-1].name.split(".")[0]
    f["truncated_packet_shard"] = root / "truncated-packets.tar"
    _truncate_tar(shard, Path(f["truncated_packet_shard"]))
    f["no_sem"] = json.dumps({"semantic_loss": False}).replace(" ", "")
    f["tmp"] = root / "outputs"
    return {k: str(v) for k, v in f.items()}


def _fill(text: str, files: dict[str, str]) -> str:
    return text.format(**files)


def run_command(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """A console script of the venv, as a user runs it (one thread, offline)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    exe = BIN / argv[0]
    return subprocess.run(
        [str(exe), *argv[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def outcomes(bad_files: dict[str, str]) -> dict[str, tuple[dict[str, str], subprocess.CompletedProcess]]:
    """Every row run once, two at a time (each is mostly interpreter and torch start-up), each with its
    own output folder: ``{case id: (the files with that folder as tmp, the finished process)}``."""

    def run(case: Case) -> tuple[dict[str, str], subprocess.CompletedProcess]:
        files = {**bad_files, "tmp": str(Path(bad_files["tmp"]) / case.id)}
        Path(files["tmp"]).mkdir(parents=True)
        return files, run_command([_fill(a, files) for a in case.argv], cwd=Path(files["tmp"]))

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip([c.id for c in BAD_INPUTS], pool.map(run, BAD_INPUTS), strict=True))


@pytest.mark.parametrize("case", BAD_INPUTS, ids=[c.id for c in BAD_INPUTS])
def test_bad_input_exits_2_with_one_line_naming_the_file(case: Case, outcomes: dict):
    files, result = outcomes[case.id]
    err = result.stderr
    assert "Traceback" not in err, err
    assert result.returncode == 2, (result.returncode, err[-2000:])
    prog = case.argv[0]
    lines = [ln for ln in err.splitlines() if ln.startswith(f"{prog}: error: ")]
    assert len(lines) == 1, err[-2000:]
    for name in case.names:
        assert _fill(name, files) in lines[0], (name, lines[0])
    if case.out is not None:
        assert not Path(_fill(case.out, files)).exists(), f"{case.out} was written"
    # nothing half-written anywhere in the output folder either (temporary names included)
    left = [p for p in Path(files["tmp"]).rglob("*") if p.is_file() and p.name.startswith(".")]
    assert not left, left


def test_skip_damaged_evaluates_the_rest_and_counts_it(bad_files: dict[str, str], tmp_path: Path):
    out = tmp_path / "report.json"
    result = run_command(["semoco-tokenizer", "evaluate", "--codec", bad_files["codec"], "--corpus",
                          bad_files["damaged_corpus"], "--out", str(out), "--no-gif", "--max-clips", "3",
                          "--skip-damaged"], tmp_path)  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["damaged"]["count"] == 1
    assert report["damaged"]["items"][0]["member"] == bad_files["damaged_member"]
    assert report["overall"]["num_clips"] == 3
    assert json.loads(result.stdout)["damaged"] == 1
