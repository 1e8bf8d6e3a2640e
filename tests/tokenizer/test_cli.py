"""``semoco-tokenizer`` end to end: fit (tiny config), export, cache, encode/decode round trip, evaluate,
ablation, help texts."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

from semoco_motion.corpus import iter_corpus_samples
from semoco_motion.io.npz import load_motion, save_motion
from semoco_motion.skeleton import soma77
from semoco_motion.umr import materialize_motion
from semoco_tokenizer.cli import build_parser, main
from semoco_tokenizer.inference import decode_codes, encode_records, load_codec
from semoco_tokenizer.train.cli import config_path

from .conftest import FAST, tiny_logger


@pytest.mark.parametrize("command", ["export", "cache", "encode", "decode", "evaluate", "ablation"])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "--out" in capsys.readouterr().out


def test_builtin_config_names_resolve():
    assert config_path("tiny").name == "tiny.yaml" and config_path("tiny.yaml").is_file()
    assert config_path("semoco").is_file()
    assert "fit" in build_parser().format_help()


def test_fit_tiny_config_end_to_end(tiny_corpus, tmp_path):
    root = tmp_path / "run"
    code = main(["fit", "--config", "tiny.yaml", "--data.corpus_dir", str(tiny_corpus),
                 "--model.codec", '{"semantic_loss": false}', "--trainer.max_steps", "3",
                 "--trainer.default_root_dir", str(root), "--trainer.logger", tiny_logger(root), *FAST,
                 "--trainer.log_every_n_steps", "2"])  # fmt: skip
    assert code == 0
    ckpts = sorted(p.name for p in root.rglob("*.ckpt"))
    assert "last.ckpt" in ckpts and any(n.startswith("best-") for n in ckpts)
    rows = list(csv.DictReader(next(root.rglob("metrics.csv")).open()))
    for column in ("train/loss", "val_loss", "val_mpjpe22_mm", "train/usage/c00", "train/perplexity/c15",
                   "train/dead_ratio/c01", "train/joints_m"):  # fmt: skip
        assert column in rows[0], column
    # the loss breakdown is logged only on the steps the logger writes (writes_step_logs): logged
    # every 2 of the 3 steps, step 2 has it
    written = [r for r in rows if r["train/loss"]]
    assert [int(r["step"]) for r in written] == [1] and written[0]["train/joints_m"]
    assert written[0]["train/perplexity/c15"]  # the codebook figures of that same step
    assert (next(root.rglob("config.yaml"))).is_file()  # the resolved config is saved with the run


def test_bad_fit_arguments_are_one_line_user_errors(tiny_corpus, tmp_path, capsys):
    """Parse errors, and arguments the data module, a callback, the Trainer or the optimiser refuse
    before training starts: status 2, one line, nothing written."""
    (tmp_path / "bad.yaml").write_text("trainer: [unclosed\n")
    root = tmp_path / "run"
    run = ["--config", "tiny", "--data.corpus_dir", str(tiny_corpus), "--model.codec", '{"semantic_loss": false}',
           "--trainer.default_root_dir", str(root), "--trainer.logger", tiny_logger(root)]  # fmt: skip
    cases = [
        (["--config", "tiny", "--trainer.max_steps", "abc"], ('"trainer.max_steps"', "abc")),
        (["--config", "tiny", "--model.nope", "1"], ("unrecognized arguments: --model.nope",)),
        (["--config", str(tmp_path / "nowhere.yaml")], ("nowhere.yaml", "does not exist")),
        (["--config", str(tmp_path / "bad.yaml")], ("Problems parsing config",)),
        ([*run, "--trainer.profiler", "nonsense"], ("profiler", "simple")),
        ([*run, "--trainer.accelerator", "nonsense"], ("accelerator='nonsense'",)),
        ([*run, "--trainer.max_steps", "-5"], ("max_steps", "-5")),
        ([*run, "--trainer.callbacks+=ModelCheckpoint", "--trainer.callbacks.mode", "nonsense"], ("`mode`",)),
        ([*run, "--data.window", "5"], ("window 5",)),
        ([*run, "--model.lr", "-1"], ("model.lr -1",)),
        ([*run, "--ckpt_path", str(tmp_path / "none.ckpt")], ("none.ckpt", "no such checkpoint")),
    ]
    for args, expected in cases:
        capsys.readouterr()
        assert main(["fit", *args]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("semoco-tokenizer: error: "), (args, err)
        assert all(e in err[0] for e in expected), (expected, err[0])
        assert not root.exists(), args
    # validate checks its checkpoint the same way
    assert main(["validate", *run, "--ckpt_path", str(tmp_path / "none.ckpt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.ckpt: no such checkpoint" in err[0] and not root.exists(), err


def test_a_bad_fit_argument_is_the_only_line_a_real_process_prints(tiny_corpus, tmp_path):
    # in a process of its own Lightning's log handlers write to the real stderr (capsys misses them):
    # no "Seed set to 3407" line before the error
    root = tmp_path / "run"
    args = ["fit", "--config", "tiny", "--data.corpus_dir", str(tiny_corpus), "--model.lr", "-1",
            "--trainer.default_root_dir", str(root)]  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-m", "semoco_tokenizer.cli", *args], capture_output=True, text=True
    )
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert run.returncode == 2 and len(lines) == 1 and "model.lr -1" in lines[0], run.stderr
    assert not root.exists()


def test_export_cache_evaluate_commands(tiny_run, tiny_corpus, tmp_path, capsys):
    codec = tmp_path / "codec"
    assert main(["export", str(tiny_run["best"]), "--out", str(codec)]) == 0
    assert json.loads(capsys.readouterr().out)["codec_id"].startswith("semoco-")
    assert main(["cache", "--codec", str(codec), "--corpus", str(tiny_corpus), "--out", str(tmp_path / "p"),
                 "--splits", "test"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["counts"]["test"]["clips"] == 8
    assert main(["evaluate", "--codec", str(codec), "--corpus", str(tiny_corpus), "--out", str(tmp_path / "r.json"),
                 "--max-clips", "2", "--no-gif", "--levels", "4"]) == 0  # fmt: skip
    assert json.loads((tmp_path / "r.json").read_text())["levels"] == 4


def test_encode_decode_round_trip(tiny_codec, tiny_corpus, tmp_path):
    codec, stats, meta = load_codec(tiny_codec)
    sk = soma77()
    sample = next(iter(iter_corpus_samples(tiny_corpus, "test", with_joints=False)))
    records = torch.as_tensor(sample["records"])
    motion = materialize_motion(records, torch.as_tensor(sample["anchor"]), sk)
    motion.captions = ["a test motion"]
    src = tmp_path / "motion.npz"
    save_motion(motion, src)

    packets = tmp_path / "packets.npz"
    assert main(["encode", str(src), "--codec", str(tiny_codec), "--out", str(packets)]) == 0
    with np.load(packets, allow_pickle=False) as z:
        codes = z["codes"]
        assert codes.dtype == np.int16 and codes.shape == (-(-records.shape[0] // 4), 16)
        assert str(z["codec_id"]) == meta["codec_id"] and int(z["records"]) == records.shape[0]
    # the corpus clip is canonical already, so encoding the file gives the corpus clip's packets
    direct = encode_records(codec, stats, records)
    assert (torch.from_numpy(codes.astype(np.int64)) != direct).float().mean() < 0.01

    out = tmp_path / "decoded.npz"
    assert main(["decode", str(packets), "--codec", str(tiny_codec), "--out", str(out)]) == 0
    decoded = load_motion(out)
    assert decoded.num_frames == motion.num_frames and decoded.fps == 50.0
    assert decoded.captions == ["a test motion"]
    expected = materialize_motion(decode_codes(codec, stats, codes, num_records=records.shape[0]),
                                  torch.as_tensor(np.asarray(_anchor(packets))), sk)  # fmt: skip
    assert torch.allclose(decoded.joints(), expected.joints(), atol=1e-5)

    assert main(["decode", str(packets), "--codec", str(tiny_codec), "--out", str(tmp_path / "l0.npz"),
                 "--levels", "0"]) == 0  # fmt: skip
    assert load_motion(tmp_path / "l0.npz").num_frames == motion.num_frames
    assert (
        main(
            ["decode", str(packets), "--codec", str(tiny_codec), "--out", str(tmp_path / "w.npz"), "--world"]
        )
        == 0
    )
    world = load_motion(tmp_path / "w.npz")
    assert torch.allclose(world.root_translation[0], motion.root_translation[0], atol=0.05)


def _anchor(packets):
    with np.load(packets, allow_pickle=False) as z:
        return z["anchor"]


def test_decode_a_packet_shard_sample(tiny_codec, tiny_corpus, tmp_path):
    from semoco_tokenizer.cache import CacheOptions, cache_packets
    from semoco_tokenizer.packets import iter_packet_samples

    cache_packets(CacheOptions(tiny_codec, tiny_corpus, tmp_path / "p", splits=("test",)))
    s = next(iter(iter_packet_samples(tmp_path / "p", "test")))
    out = tmp_path / "m.npz"
    assert main(["decode", "--shard", s["shard"], "--key", s["key"], "--codec", str(tiny_codec),
                 "--out", str(out), "--levels", "3"]) == 0  # fmt: skip
    m = load_motion(out)
    assert m.num_frames == s["meta"]["frames"] and m.captions == s["meta"]["captions"]


def test_ablation_writes_one_table(tiny_corpus, tiny_teacher, tmp_path):
    from semoco_tokenizer.train.ablation import AblationOptions, run_ablation

    run_ablation(AblationOptions(tiny_corpus, tmp_path / "abl", teacher=tiny_teacher, max_steps=2,
                                 variants=("single_chain", "semoco"), max_clips=2, extra_args=tuple(FAST)))  # fmt: skip
    md = (tmp_path / "abl" / "ablation.md").read_text()
    assert "| single_chain | Single-chain | no |" in md and "| semoco | Split-branch | yes |" in md
    assert "Paper, full test split" in md
    data = json.loads((tmp_path / "abl" / "ablation.json").read_text())
    rows = {r["variant"]: r for r in data["rows"]}
    assert (
        rows["single_chain"]["codec"]["quantizer"] == "single_chain" and rows["single_chain"]["cos"] is None
    )
    assert rows["semoco"]["cos"] is not None and rows["semoco"]["steps"] == 2
    assert rows["semoco"]["codec"]["semantic_dim"] == 32  # taken from the teacher


def test_one_loss_weight_on_the_command_line_keeps_the_configs_others():
    # jsonargparse alone would replace tiny.yaml's whole loss dictionary with {body_joints: 3}
    done = subprocess.run(
        [sys.executable, "-m", "semoco_tokenizer.cli", "fit", "--config", "tiny", "--model.codec.loss.body_joints", "3",
         "--print_config"], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    loss = yaml.safe_load(done.stdout)["model"]["codec"]["loss"]
    assert loss["body_joints"] == 3 and loss["body_joints_l2"] == 100.0 and loss["root_rotation"] == 1.0
