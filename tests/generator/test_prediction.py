"""The motion predictor: prefix encoded alone, observed anchor kept, baselines, best-of-K, sampling with a
prefix, the prediction cache, fit/export/predict/evaluate-prediction and their refusals."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from semoco_generator.cli import main
from semoco_generator.eval.prediction import window_metrics
from semoco_generator.export.load import load_generator
from semoco_generator.infer.prediction import sample_continuations_of
from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.models import DualAxisLM, GeneratorConfig
from semoco_generator.prediction_protocol import (
    JOINT_SETS,
    consensus_sample,
    constant_velocity,
    cut_observed,
    decode_continuation,
    encode_prefix,
    future_codes,
    observe_frames,
    records_to_world,
    to_prefix_frame,
    zero_velocity,
)
from semoco_generator.train.module import GeneratorModule
from semoco_generator.train.prediction_data import PredictionDataModule, iter_prediction_shard
from semoco_motion import Motion, soma77
from semoco_motion.canonical import canonicalize
from semoco_motion.errors import MotionInputError
from semoco_motion.io.npz import load_motion, save_motion
from semoco_motion.umr import encode_umr
from semoco_tokenizer.inference import encode_records

from ..conftest import random_motion
from .conftest import TINY_MODEL, tiny_logger

OBS = 25  # 0.5 s at 50 fps


def _tiny_codec(out: Path) -> Path:
    """An untrained tiny codec with identity statistics, exported through `semoco-tokenizer export`."""
    from semoco_tokenizer.export import export_checkpoint
    from semoco_tokenizer.models import SeMoCo
    from semoco_tokenizer.train.module import build_codec_config

    torch.manual_seed(0)
    config = build_codec_config("tiny", {"semantic_loss": False})
    codec = SeMoCo(config)
    # untrained EMA codebooks are all zeros (every code 0): give them random entries at the scale of
    # the encoder's output, so that codes follow the input and the leak tests can fail
    with torch.no_grad():
        scale = float(codec.encoder(torch.randn(1, 64, 499)).std())
        for name, buf in codec.named_buffers():
            if name.startswith("quantizer") and name.endswith(".embedding"):
                buf.copy_(torch.randn_like(buf) * scale)
            elif name.startswith("quantizer") and name.endswith(".initialised"):
                buf.fill_(True)
    stats = {"mean": torch.zeros(499), "std": torch.ones(499), "count": 1}
    ckpt = {"semoco": {"codec_config": config.to_dict(), "teacher": None, "corpus": {}, "stats": stats},
            "state_dict": {f"codec.{k}": v for k, v in codec.state_dict().items()}, "global_step": 0}  # fmt: skip
    out.mkdir(parents=True)
    torch.save(ckpt, out / "codec.ckpt")
    export_checkpoint(out / "codec.ckpt", out / "codec")
    return out / "codec"


@pytest.fixture(scope="module")
def codec_dir(tmp_path_factory) -> Path:
    return _tiny_codec(tmp_path_factory.mktemp("pred") / "c")


@pytest.fixture(scope="module")
def codec(codec_dir):
    from semoco_tokenizer.inference import load_codec

    return load_codec(codec_dir)


# --- the protocol -------------------------------------------------------------------------------


def test_observe_must_be_whole_packets():
    assert observe_frames(0.5, 50.0) == 25
    for bad in (0.3, 0.12, 0.1):  # 15 frames, 6 frames, 5 frames (one packet)
        with pytest.raises(MotionInputError):
            observe_frames(bad, 50.0)


def test_prefix_is_encoded_from_the_observed_frames_alone(codec):
    model, stats, _ = codec
    clip = random_motion(200, seed=3)
    prefix = encode_prefix(model, stats, cut_observed(clip, 0, OBS))
    # change every frame after 0.5 s: a different future, and a foot far below the old floor
    changed = Motion(clip.skeleton, clip.fps, clip.root_translation.clone(), clip.local_rotations.clone())
    changed.root_translation[OBS:] += torch.tensor([0.7, -0.5, -1.2])
    changed.local_rotations[OBS:] = changed.local_rotations[OBS:].flip(0)
    again = encode_prefix(model, stats, cut_observed(changed, 0, OBS))
    assert prefix.packets == 6 and torch.equal(prefix.codes, again.codes)
    assert prefix.canonical == again.canonical and torch.equal(prefix.anchor, again.anchor)
    # what the rule guards against: the whole clip's canonicalisation and encoding do see the future
    whole = [canonicalize(m) for m in (clip, changed)]
    assert whole[0][1].floor_height_m != whole[1][1].floor_height_m
    heads = [encode_records(model, stats, encode_umr(m).records)[:6] for m, _ in whole]
    assert not torch.equal(heads[0], heads[1])
    # the training target of the future does change
    window = (clip.slice(0, OBS + 100), changed.slice(0, OBS + 100))
    targets = [future_codes(model, stats, p, w) for p, w in zip((prefix, again), window, strict=True)]
    assert targets[0].shape == (25, 16) and not torch.equal(targets[0], targets[1])


def test_the_observed_anchor_is_kept_in_the_world_frame(codec):
    model, stats, _ = codec
    clip = random_motion(200, seed=4)
    start = 40
    prefix = encode_prefix(model, stats, cut_observed(clip, start, OBS))
    window = clip.slice(start, start + OBS + 100)
    # a codec without reconstruction error (the exact records): the continuation is the ground truth,
    # frame 25 continues frame 24, in the clip's world frame
    exact = encode_umr(to_prefix_frame(window, prefix.canonical)).records
    decoded = records_to_world(exact, prefix).joints()
    assert (decoded - window.joints()).abs().max() < 1e-4
    # the real (untrained) codec: decoding starts exactly at the observed first frame
    codes = future_codes(model, stats, prefix, window)
    motion = decode_continuation(model, stats, prefix, codes)[0]
    assert motion.num_frames == OBS + 100
    assert torch.allclose(motion.root_translation[0], clip.root_translation[start], atol=1e-4)
    assert (motion.joints()[0] - clip.joints()[start]).abs().max() < 1e-4


def _rigid_walk(frames: int, velocity: tuple[float, float, float]) -> Motion:
    """A fixed, non-rest pose whose root moves uniformly."""
    pose = random_motion(1, seed=5).local_rotations.expand(frames, -1, -1, -1).clone()
    t = torch.arange(frames, dtype=torch.float32)[:, None]
    root = torch.tensor([0.3, 0.9, -0.2]) + t * torch.tensor(velocity)
    return Motion(soma77(), 50.0, root, pose)


def test_baselines_are_exact_on_hand_made_motions():
    joints = _rigid_walk(125, (0.02, 0.0, 0.015)).joints()
    obs, future = joints[:OBS], joints[OBS:]
    assert (constant_velocity(obs, 100) - future).abs().max() < 1e-4
    assert (zero_velocity(obs, 100) - future).abs().max() > 0.5  # it cannot follow a walk
    still = _rigid_walk(125, (0.0, 0.0, 0.0)).joints()
    assert (zero_velocity(still[:OBS], 100) - still[OBS:]).abs().max() < 1e-6
    assert (constant_velocity(still[:OBS], 100) - still[OBS:]).abs().max() < 1e-5


def test_min_over_k_never_exceeds_the_mean_and_apd_measures_spread():
    g = torch.Generator().manual_seed(0)
    truth = torch.randn(100, 77, 3, generator=g)
    observed = torch.randn(OBS, 77, 3, generator=g)
    samples = truth + 0.3 * torch.randn(7, 100, 77, 3, generator=g)
    rows = window_metrics(samples, truth, observed, truth.clone())
    for js in ("smpl22", "all77"):
        m = rows["model"]
        assert m[f"minADE_K_{js}"] <= m[f"ADE_{js}"] and m[f"minFDE_K_{js}"] <= m[f"FDE_{js}"]
        assert m[f"minADE_K_{js}"] < m[f"ADE_{js}"] and m[f"APD_{js}"] > 0
        assert rows["codec_ceiling"][f"ADE_{js}"] == 0.0
    same = window_metrics(truth.expand(4, -1, -1, -1), truth, observed, truth)
    assert same["model"]["APD_all77"] == 0.0 and same["model"]["ADE_all77"] == 0.0


def test_the_consensus_is_the_medoid_and_needs_no_ground_truth():
    g = torch.Generator().manual_seed(1)
    truth = torch.randn(100, 77, 3, generator=g)
    # four samples near one future and one far off: the consensus is one of the four, the one nearest the others
    near = truth + 0.05 * torch.randn(4, 100, 77, 3, generator=g)
    near[2] = truth  # at the centre of the others
    samples = torch.cat([truth[None] + 3.0, near])
    assert consensus_sample(samples) == 3
    assert consensus_sample(samples[:1]) == 0
    # on the body joints only: moving the fingers of one sample far away does not change the choice
    fingers = [j for j in range(77) if j not in JOINT_SETS["smpl22"]]
    moved = samples.clone()
    moved[3][:, fingers] += 10.0
    assert consensus_sample(moved) == 3
    rows = window_metrics(samples, truth, truth[:OBS], truth)
    m, c = rows["model"], rows["model_consensus"]
    assert c["ADE_smpl22"] == pytest.approx(0.0, abs=1e-6)
    # a single sample's figure, never below the best of the K
    assert m["minADE_K_smpl22"] <= c["ADE_smpl22"] < m["ADE_smpl22"]
    # the ground truth plays no part: another truth, the same sample chosen
    other = window_metrics(samples, truth + 1.0, truth[:OBS], truth)
    assert other["model_consensus"]["ADE_smpl22"] == pytest.approx(
        float((samples[3] - truth - 1.0)[:, list(JOINT_SETS["smpl22"])].norm(dim=-1).mean()), rel=1e-5
    )


# --- sampling with a prefix ----------------------------------------------------------------------


def _predictor_model() -> DualAxisLM:
    torch.manual_seed(0)
    return DualAxisLM(GeneratorConfig.tiny(codebook_sizes=(8,) * 16, text_conditioned=False)).eval()


def test_sampling_with_a_prefix_is_reproducible_and_cached_equals_uncached():
    model = _predictor_model()
    prefix = torch.randint(8, (3, 6, 16), generator=torch.Generator().manual_seed(1))

    def run(seed: int, cache: bool = True) -> list[torch.Tensor]:
        s = SamplingConfig(cfg_scale=1.0, temperature=1.0, top_p=1.0, use_cache=cache)
        return sample_packets(model, None, None, s, lengths=[5, 5, 5], batch=3,
                              generator=torch.Generator().manual_seed(seed), prefix=prefix)  # fmt: skip

    a, b, c = run(7), run(7), run(8)
    assert all(x.shape == (5, 16) for x in a)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))
    assert all(torch.equal(x, y) for x, y in zip(a, run(7, cache=False), strict=True))
    # the state after the prefix: cache (BOS, then the prefix) = the full forward at position P
    cache = model.temporal.new_cache(3, 1 + 6 + 1)
    h = model.temporal.prefill(cache, 3)
    for i in range(6):
        h = model.temporal.step(cache, prefix[:, i])
    full = model.temporal(prefix, torch.ones(3, 6, dtype=torch.bool))[:, 6]
    assert torch.allclose(h, full, atol=1e-5)
    # the prefix matters
    other = sample_packets(model, None, None, SamplingConfig(cfg_scale=1.0, temperature=1.0, top_p=1.0),
                           lengths=[5] * 3, batch=3, generator=torch.Generator().manual_seed(7),
                           prefix=(prefix + 1) % 8)  # fmt: skip
    assert not all(torch.equal(x, y) for x, y in zip(a, other, strict=True))


def test_windows_sampled_in_one_batch_continue_their_own_prefixes():
    """evaluate-prediction samples several windows in one batch: no row may see another's prefix."""
    predictor = SimpleNamespace(model=_predictor_model())
    g = torch.Generator().manual_seed(3)
    prefixes = [SimpleNamespace(codes=torch.randint(8, (6, 16), generator=g)) for _ in range(3)]
    greedy = SamplingConfig(cfg_scale=1.0, temperature=1.0, top_p=1e-6)  # the top token only: no randomness

    def run(ps: list) -> list[list[torch.Tensor]]:
        return sample_continuations_of(predictor, ps, 4, 2, torch.Generator().manual_seed(0), greedy)

    batched = run(prefixes)
    assert len(batched) == 3 and all(len(w) == 2 and w[0].shape == (4, 16) for w in batched)
    for prefix, window in zip(prefixes, batched, strict=True):
        assert all(torch.equal(a, b) for a, b in zip(window, run([prefix])[0], strict=True))
    assert not torch.equal(batched[0][0], batched[1][0])  # the prefixes differ, so do their continuations
    with pytest.raises(ValueError, match="same number of packets"):
        run([prefixes[0], SimpleNamespace(codes=prefixes[1].codes[:5])])


# --- the cache, training, export and the commands -----------------------------------------------------


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    from semoco_motion.corpus import build_corpus

    out = tmp_path_factory.mktemp("pred") / "corpus"
    build_corpus(["synthetic:24"], out, split_ratios=(0.34, 0.33, 0.33), shard_mb=0.25, progress=False)
    return out


@pytest.fixture(scope="module")
def predpackets(corpus, codec_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pred") / "predpackets"
    assert main(["prepare-prediction", "--codec", str(codec_dir), "--corpus", str(corpus), "--out", str(out),
                 "--stride", "2", "--max-future", "3"]) == 0  # fmt: skip
    return out


@pytest.mark.slow
def test_prepare_prediction_reads_train_and_val_only(predpackets, codec):
    meta = json.loads((predpackets / "meta.json").read_text())
    assert set(meta["shards"]) == {"train", "val"} and meta["observe"] == {
        "seconds": 0.5,
        "frames": 25,
        "packets": 6,
    }
    assert meta["counts"]["train"]["windows"] >= meta["counts"]["train"]["clips"] >= 1
    assert (
        main(["prepare-prediction", "--codec", "x", "--corpus", "y", "--out", "z", "--splits", "test"]) == 2
    )
    dm = PredictionDataModule(str(predpackets), batch_size=2, shuffle_buffer=4)
    batch = next(iter(dm.val_dataloader()))
    p = int(batch["prefix_packets"][0])
    assert p == 6 and not batch["loss_mask"][:, :p].any() and batch["loss_mask"][0, p]
    assert not batch["eos_mask"][:, :p].any() and batch["eos_mask"][:, p].all()
    assert torch.equal(batch["loss_mask"], batch["code_mask"] & (torch.arange(batch["codes"].shape[1]) >= p))


@pytest.mark.slow
def test_too_few_window_shards_name_the_command_that_writes_them(predpackets):
    shards = len(list((predpackets / "train").glob("*.tar")))
    dm = PredictionDataModule(str(predpackets), num_workers=shards + 1)
    with pytest.raises(
        MotionInputError, match=f"{shards} 'train' packet shards .*prepare-prediction --shard-mb"
    ):
        dm.setup("fit")


def test_source_stride_densifies_the_train_split_only(predpackets, corpus, codec_dir, tmp_path):
    out = tmp_path / "dense"
    base = ["prepare-prediction", "--codec", str(codec_dir), "--corpus", str(corpus), "--stride", "2",
            "--max-future", "3"]  # fmt: skip
    assert main([*base, "--out", str(out), "--source-stride", "synthetic=0.5"]) == 0
    plain, dense = (json.loads((d / "meta.json").read_text()) for d in (predpackets, out))
    assert dense["source_stride_seconds"] == {"synthetic": 0.5}
    # the train clips start a window every 0.5 s instead of 2 s; validation keeps the plain stride
    assert dense["counts"]["train"]["windows"] > 2 * plain["counts"]["train"]["windows"]
    assert dense["counts"]["val"] == plain["counts"]["val"]
    starts = sorted(int(info["start_frame"]) for _, _, _, info in iter_prediction_shard(
        str(out / dense["shards"]["train"][0]["path"])))  # fmt: skip
    assert 25 in starts and 50 in starts  # 0.5 s and 1 s: never starts of the 2 s stride
    for bad in ("synthetic=0", "synthetic=-1"):
        assert main([*base, "--out", str(tmp_path / "bad"), "--source-stride", bad]) == 2
    with pytest.raises(SystemExit) as exit_info:  # argparse: not SOURCE=SECONDS
        main([*base, "--out", str(tmp_path / "bad"), "--source-stride", "mocap"])
    assert exit_info.value.code == 2 and not (tmp_path / "bad").exists()


@pytest.fixture(scope="module")
def predictor_export(predpackets, tmp_path_factory) -> dict:
    from semoco_generator.train.lightning_cli import run_lightning

    root = tmp_path_factory.mktemp("pred") / "run"
    model = json.dumps({**TINY_MODEL, "text_conditioned": False, "max_seq_len": 2049})
    cli = run_lightning("fit", ["--config", "predictor_tiny", "--data.prediction_dir", str(predpackets),
                                "--model.generator", model, "--data.batch_size", "4", "--data.shuffle_buffer", "8",
                                "--trainer.max_steps", "4", "--trainer.val_check_interval", "2",
                                "--trainer.default_root_dir", str(root), "--trainer.logger", tiny_logger(root)])  # fmt: skip
    best = Path(cli.trainer.checkpoint_callback.best_model_path)
    out = root / "model"
    assert main(["export", str(best), "--out", str(out)]) == 0
    return {"best": best, "model": out}


@pytest.mark.slow
def test_export_then_load_gives_identical_logits(predictor_export):
    module = GeneratorModule.load_from_checkpoint(predictor_export["best"], map_location="cpu").eval()
    model, meta = load_generator(predictor_export["model"])
    assert meta["task"] == "prediction" and meta["canonical_anchor"] is None
    assert meta["codec"]["packets"]["observe"]["frames"] == 25
    codes = torch.randint(64, (2, 9, 16), generator=torch.Generator().manual_seed(2))
    mask = torch.tensor([[True] * 9, [True] * 7 + [False] * 2])
    with torch.no_grad():
        for a, b in zip(module.model(codes, mask), model(codes, mask), strict=True):
            assert torch.equal(a, b)


@pytest.mark.slow
def test_predict_and_evaluate_prediction(predictor_export, codec_dir, corpus, tmp_path):
    clip = tmp_path / "clip.npz"
    save_motion(random_motion(180, seed=6), clip)
    out = tmp_path / "out"
    args = ["predict", "--model", str(predictor_export["model"]), "--codec", str(codec_dir), "--motion", str(clip),
            "--num-samples", "2", "--seconds", "1", "--start", "0.5", "--out", str(out)]  # fmt: skip
    assert main([*args, "--temperature", "0.7", "--top-p", "0.95"]) == 0
    index = json.loads((out / "index.json").read_text())
    assert index["observed_frames"] == 25 and index["predicted_packets"] == 12 and index["start_frame"] == 25
    assert (index["sampling"]["temperature"], index["sampling"]["top_p"]) == (0.7, 0.95)
    assert index["sampling"]["precision"] == "fp32"
    assert index["consensus"] in (0, 1)
    for stem in ("sample-00", "sample-01"):
        assert all((out / f"{stem}{ext}").is_file() for ext in (".npz", ".bvh", ".gif"))
    assert (out / "samples.gif").is_file()
    report_path = tmp_path / "report.json"
    assert main(["evaluate-prediction", "--model", str(predictor_export["model"]), "--codec", str(codec_dir),
                 "--corpus", str(corpus), "--samples", "3", "--max-clips", "2", "--out", str(report_path)]) == 0  # fmt: skip
    report = json.loads(report_path.read_text())
    assert (
        report["split"] == "test" and report["sampling"]["temperature"] == report["sampling"]["top_p"] == 0.9
    )
    block = report["results"]["clip_start"]["overall"]
    for row in ("model", "model_consensus", "zero_velocity", "constant_velocity", "codec_ceiling"):
        assert math.isfinite(block[row]["ADE_smpl22"]) and math.isfinite(block[row]["FDE_all77"])
    assert block["model"]["minADE_K_all77"] <= block["model"]["ADE_all77"]
    assert "zero velocity" in report_path.with_suffix(".md").read_text()
    # the validation split, where the sampling settings are chosen; the settings land in the report
    val_path = tmp_path / "val.json"
    assert main(["evaluate-prediction", "--model", str(predictor_export["model"]), "--codec", str(codec_dir),
                 "--corpus", str(corpus), "--split", "val", "--samples", "2", "--max-clips", "1",
                 "--temperature", "1.2", "--top-p", "0.8", "--out", str(val_path)]) == 0  # fmt: skip
    val = json.loads(val_path.read_text())
    assert val["split"] == "val" and val["clips"] == 1
    assert (val["sampling"]["temperature"], val["sampling"]["top_p"]) == (1.2, 0.8)
    assert "temperature 1.2, top-p 0.8" in val_path.with_suffix(".md").read_text()


@pytest.mark.slow
def test_predict_reads_our_own_soma77_bvh_without_a_map(predictor_export, codec_dir, tmp_path):
    from semoco_motion.io.bvh import write_bvh

    clip = random_motion(150, seed=7)
    bvh = tmp_path / "ours.bvh"
    write_bvh(clip, bvh)  # what `sample` and `predict` write
    out = tmp_path / "out"
    assert main(["predict", "--model", str(predictor_export["model"]), "--codec", str(codec_dir), "--motion",
                 str(bvh), "--num-samples", "1", "--seconds", "0.5", "--start", "0.4", "--out", str(out)]) == 0  # fmt: skip
    # read as the same SOMA77 motion (no retargeting): the prediction starts at its observed frame 20
    first = load_motion(out / "sample-00.npz").joints()[0]
    assert (first - clip.joints()[20]).abs().max() < 1e-3


@pytest.mark.slow
def test_bad_prediction_input_is_a_user_error_and_writes_nothing(predictor_export, codec_dir, tiny_run, tmp_path,
                                                                 capsys):  # fmt: skip
    model = str(predictor_export["model"])
    short = tmp_path / "short.npz"
    save_motion(random_motion(28, seed=1), short)  # 25 observed frames + 3: under one packet
    clip = tmp_path / "clip.npz"
    save_motion(random_motion(150, seed=1), clip)
    text_model = tmp_path / "t2m"
    assert main(["export", str(tiny_run["best"]), "--out", str(text_model)]) == 0
    base = ["predict", "--codec", str(codec_dir), "--out", str(tmp_path / "out")]
    cases = [
        [*base, "--model", model, "--motion", str(short)],
        [*base, "--model", model, "--motion", str(clip), "--observe", "0.3"],
        [*base, "--model", model, "--motion", str(clip), "--observe", "50"],
        [*base, "--model", model, "--motion", str(clip), "--seconds", "500"],
        [*base, "--model", str(text_model), "--motion", str(clip)],
        [
            "sample",
            "--model",
            model,
            "--codec",
            str(codec_dir),
            "--text",
            "a person walks",
            "--out",
            str(tmp_path / "out"),
        ],
    ]
    report = str(tmp_path / "out" / "report.json")
    # each task's evaluation refuses the other task's model, before it reads anything else; no greedy sampling
    worded = [
        *(([*base, "--model", model, "--motion", str(clip), opt, v], (opt.lstrip("-"), v)) for opt, v in
          (("--temperature", "0"), ("--temperature", "-1"), ("--top-p", "1.5"), ("--top-p", "0"))),
        (["evaluate-prediction", "--model", model, "--codec", str(codec_dir), "--corpus", "nowhere",
          "--temperature", "0", "--out", report], ("temperature 0",)),
        (["evaluate", "--model", model, "--codec", str(codec_dir), "--evaluator", "nowhere", "--packets",
          "nowhere", "--corpus", "nowhere", "--text-store", "nowhere", "--out", report],
         (model, "a motion-prediction model", "use `semoco-generator evaluate-prediction`")),
        (["evaluate-prediction", "--model", str(text_model), "--codec", str(codec_dir), "--corpus", "nowhere",
          "--out", report], (str(text_model), "a text-to-motion model", "use `semoco-generator evaluate`")),
    ]  # fmt: skip
    for argv, expected in [*((a, ()) for a in cases), *worded]:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], err
        assert all(e in err[0] for e in expected), (expected, err[0])
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("name", "count"), [("predictor_lite", 186_420_736), ("predictor_base", 389_043_456)]
)
def test_predictor_configs_follow_the_paper(name, count):
    import yaml

    from semoco_generator.train.lightning_cli import config_path
    from semoco_generator.train.module import build_generator_config

    cfg = yaml.safe_load(config_path(name).read_text())
    m, t = cfg["model"], cfg["trainer"]
    assert (m["lr"], m["weight_decay"], m["warmup_steps"], cfg["seed_everything"]) == (
        2.5e-4,
        0.1,
        1000,
        3407,
    )
    assert (t["precision"], t["max_steps"], t["gradient_clip_val"]) == ("bf16-mixed", 100_000, 1.0)
    assert cfg["data"]["max_packets"] == 2048 and "prediction_dir" in cfg["data"]
    config = build_generator_config(m["preset"], m["generator"], [1024] * 16)
    assert not config.text_conditioned and config.max_packets == 2048
    with torch.device("meta"):
        assert DualAxisLM(config).count_parameters() == count
