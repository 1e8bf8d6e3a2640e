"""What each command takes: one frozen dataclass per command, checked when it is built.

The library functions take one of these (``sample_to_dir(SampleOptions(...))``); the command line
(:mod:`semoco_generator.cli`) maps its flags to the fields. Every range is checked in
``__post_init__``, before anything is read or written, and a value out of range is a
:class:`~semoco_motion.errors.MotionInputError` that names the field in the library's words (the
CLI turns it into one line and exit status 2). What only the model or the data can tell (a length
the model cannot produce, a clip too short for the window) is checked by the function once it has
loaded them.

The sampling fields of a command are one :class:`~semoco_generator.infer.sampling.SamplingConfig`
(``sampling``), checked by :func:`~semoco_generator.infer.sampling.check_sampling`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from semoco_generator.infer.fast import ALL_PRECISIONS, check_precision
from semoco_generator.infer.sampling import SamplingConfig, check_sampling
from semoco_generator.prediction_protocol import OBSERVE_SECONDS, PREDICT_SECONDS, START_EVERY_SECONDS
from semoco_motion.errors import MotionInputError

#: Seeds torch's generators take (``torch.Generator.manual_seed``): 0 .. 2**63 - 1.
MAX_SEED = 2**63 - 1
#: ``evaluate`` seeds each sampling batch with ``seed * 1_000_003 + batch``, which must stay a seed.
MAX_EVALUATION_SEED = 2**32 - 1
EVALUATION_MODES = ("regenerate", "once")


def check_device_precision(device: str, precision: str) -> None:
    """Refuse an unknown sampling precision, and the int8 paths off the CPU (torch's dynamic quantisation
    and the weight-only kernel's tuning are the CPU's);
    see :func:`semoco_generator.infer.fast.fast_model`."""
    check_precision(precision)
    if precision.startswith("int8") and not str(device).startswith("cpu"):
        raise MotionInputError(
            f"precision {precision} on device {device}: int8 sampling runs on the CPU only"
        )


def add_precision_option(parser: argparse.ArgumentParser) -> None:
    """``--precision`` of the commands that sample (semoco_generator.infer.fast)."""
    parser.add_argument("--precision", choices=ALL_PRECISIONS, default="fp32",
                        help="sampling path: fp32 (fused, the model's own logits), bf16, int8 (CPU only: int8 "
                        "weights, about a quarter of the bytes per packet, int16 activations; its kernel is built "
                        "on first use), int8-dynamic (CPU only: torch's dynamic int8, 7-8-bit activations, no "
                        "compiler needed), reference (the unfused model)")  # fmt: skip


def check_seed(seed: int, high: int = MAX_SEED) -> None:
    """Refuse a seed outside ``[0, high]`` (a non-integer too)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= high:
        raise MotionInputError(f"seed {seed}: must be an integer in [0, {high}]")


def check_count(name: str, value: int, low: int = 1) -> None:
    """Refuse a count (samples, repeats, ...) under ``low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise MotionInputError(f"{name} {value}: must be an integer >= {low}")


def check_positive(name: str, value: float) -> None:
    """Refuse a length or a scale that is not a finite number > 0."""
    if not (math.isfinite(value) and value > 0):
        raise MotionInputError(f"{name} {value:g}: must be a positive number")


@dataclass(frozen=True)
class SampleOptions:
    """``semoco-generator sample``: prompts -> packets and motion files.

    Attributes:
        model_dir: an exported text-to-motion model.
        codec_dir: the exported codec its packets came from.
        prompts: the prompts (at least one).
        out_dir: the folder to write (per sample packets, .npz, .bvh, .gif; index.json).
        seconds: forced length in seconds (None: every sample stops at EOS).
        sampling: CFG scale, temperature, top-p (:func:`check_sampling`).
        num_samples: samples per prompt.
        seed: seeds the one random generator of the run.
        text_encoder: encoder spec when its weights live in a local folder (``t5:/path``).
        precision: sampling path (:func:`~semoco_generator.infer.fast.fast_model`): ``fp32`` (fused, the
            reference's logits), ``bf16``, ``int8`` / ``int8-dynamic`` (CPU only), or ``reference`` (the unfused model).
    """

    model_dir: str | Path
    codec_dir: str | Path
    prompts: tuple[str, ...]
    out_dir: str | Path
    seconds: float | None = None
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    num_samples: int = 1
    seed: int = 0
    text_encoder: str | None = None
    device: str = "cpu"
    precision: str = "fp32"

    def __post_init__(self) -> None:
        check_device_precision(self.device, self.precision)
        object.__setattr__(self, "prompts", tuple(self.prompts))
        if not self.prompts:
            raise MotionInputError("no prompt given")
        check_count("number of samples", self.num_samples)
        object.__setattr__(self, "sampling", check_sampling(self.sampling))
        check_seed(self.seed)
        if self.seconds is not None:
            check_positive("seconds", self.seconds)


@dataclass(frozen=True)
class PredictOptions:
    """``semoco-generator predict``: continue an observed motion.

    Attributes:
        model_dir: an exported prediction model; ``codec_dir`` its codec.
        motion_path: a ``.npz`` motion or a ``.bvh`` file.
        out_dir: the folder to write.
        observe: observed seconds (``1 + 4k`` frames at the codec's frame rate).
        seconds: predicted seconds.
        num_samples: continuations to sample.
        start: seconds into the clip where observing starts.
        joint_map, scale: how a BVH file is retargeted (``semoco-motion import``).
        sampling: temperature and top-p; no guidance (the predictor reads no text).
        precision: sampling path (:func:`~semoco_generator.infer.fast.fast_model`): ``fp32`` (fused, the
            reference's logits), ``bf16``, ``int8`` / ``int8-dynamic`` (CPU only), or ``reference`` (the unfused model).
    """

    model_dir: str | Path
    codec_dir: str | Path
    motion_path: str | Path
    out_dir: str | Path
    observe: float = OBSERVE_SECONDS
    seconds: float = PREDICT_SECONDS
    num_samples: int = 3
    seed: int = 0
    start: float = 0.0
    joint_map: str | None = None
    scale: float = 1.0
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(cfg_scale=1.0))
    device: str = "cpu"
    precision: str = "fp32"

    def __post_init__(self) -> None:
        check_device_precision(self.device, self.precision)
        check_count("number of samples", self.num_samples)
        object.__setattr__(self, "sampling", check_sampling(self.sampling))
        check_seed(self.seed)
        check_positive("seconds", self.seconds)
        check_positive("BVH scale", self.scale)
        if not (math.isfinite(self.start) and self.start >= 0):
            raise MotionInputError(f"start {self.start:g} s: must be >= 0")


@dataclass(frozen=True)
class EvaluatePredictionOptions:
    """``semoco-generator evaluate-prediction``: ADE/FDE and the baselines on a corpus split.

    Attributes:
        model_dir, codec_dir, corpus_dir: the predictor, its codec and the corpus.
        out_path: the JSON report (the markdown table goes beside it as ``.md``).
        samples: samples per observed prefix (minADE_K, APD).
        observe, seconds: observed and predicted seconds.
        start_every: seconds between the start points inside a clip.
        max_clips: evaluate the first N clips only (None: all).
        sampling: temperature and top-p; no guidance.
    """

    model_dir: str | Path
    codec_dir: str | Path
    corpus_dir: str | Path
    out_path: str | Path
    split: str = "test"
    samples: int = 50
    observe: float = OBSERVE_SECONDS
    seconds: float = PREDICT_SECONDS
    start_every: float = START_EVERY_SECONDS
    max_clips: int | None = None
    seed: int = 0
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(cfg_scale=1.0))
    device: str = "cpu"

    def __post_init__(self) -> None:
        check_count("samples per prefix", self.samples)
        check_positive("start-point spacing (seconds)", self.start_every)
        object.__setattr__(self, "sampling", check_sampling(self.sampling))
        check_seed(self.seed)
        check_positive("seconds", self.seconds)
        if self.max_clips is not None:
            check_count("clip limit", self.max_clips, low=0)


@dataclass(frozen=True)
class EvaluateOptions:
    """``semoco-generator evaluate``: the text-to-motion report (real, codec, model, null-text rows).

    Attributes:
        model_dir, codec_dir: the exported model and its codec.
        evaluator_dir: an independent retrieval evaluator (not the codec's teacher).
        packets_dir, corpus_dir: the corpus's packet cache and the corpus.
        text_store: caption features of the model's text encoder; ``evaluator_text_store`` those
            of the evaluator's, when it is another encoder.
        out_path: the JSON report (the markdown table goes beside it as ``.md``).
        repeats: repeats of the caption draw (mean and std over them).
        mode: ``regenerate`` (sample afresh per repeat, the paper's protocol) or ``once``.
        captions_per_clip: ``once`` mode only: sample the first K captions of a clip.
        gallery_size: R-precision galleries (1 true + N-1 others, of distinct labels).
        clips_per_repeat: clips each repeat draws per block (the paper's 256: 8 galleries of 32);
            None: as many whole galleries as a block fills. A block that cannot fill the draw
            uses one whole-block gallery of its distinct labels.
        batch_size: prompts per sampling call.
        sampling: the evaluation protocol's settings (:meth:`SamplingConfig.evaluation`).
        precision: sampling path (:func:`~semoco_generator.infer.fast.fast_model`): ``fp32`` (fused, the
            reference's logits), ``bf16``, ``int8`` / ``int8-dynamic`` (CPU only), or ``reference`` (the unfused model).
    """

    model_dir: str | Path
    codec_dir: str | Path
    evaluator_dir: str | Path
    packets_dir: str | Path
    corpus_dir: str | Path
    text_store: str | Path
    split: str = "test"
    out_path: str | Path = "report.json"
    repeats: int = 30
    mode: str = "regenerate"
    max_clips: int | None = None
    captions_per_clip: int | None = None
    gallery_size: int = 32
    clips_per_repeat: int | None = 256
    batch_size: int = 32
    seed: int = 0
    evaluator_text_store: str | Path | None = None
    sampling: SamplingConfig = field(default_factory=SamplingConfig.evaluation)
    device: str = "cpu"
    precision: str = "fp32"
    show_progress: bool = True

    def __post_init__(self) -> None:
        check_device_precision(self.device, self.precision)
        if self.mode not in EVALUATION_MODES:
            raise MotionInputError(f"mode {self.mode!r}: expected one of {EVALUATION_MODES}")
        check_count("repeats", self.repeats)
        if self.captions_per_clip is not None and (self.captions_per_clip < 1 or self.mode != "once"):
            raise MotionInputError(
                f"captions per clip {self.captions_per_clip}: a positive count, in mode 'once' only"
            )
        check_count("gallery size", self.gallery_size, low=2)
        if self.clips_per_repeat is not None and (
            self.clips_per_repeat < self.gallery_size or self.clips_per_repeat % self.gallery_size
        ):
            raise MotionInputError(
                f"clips per repeat {self.clips_per_repeat}: a positive multiple of the gallery size "
                f"{self.gallery_size} (or none: as many galleries as a block fills)"
            )
        check_count("batch size", self.batch_size)
        check_seed(self.seed, MAX_EVALUATION_SEED)
        if self.max_clips is not None:
            check_count("clip limit", self.max_clips, low=0)


@dataclass(frozen=True)
class PrepareOptions:
    """``semoco-generator prepare-prediction``: the predictor's training windows.

    Attributes:
        codec_dir, corpus_dir: the exported codec and the corpus.
        out_dir: the prediction cache to write (shards + meta.json).
        splits: splits to prepare (never ``test``).
        observe_seconds: observed seconds (``1 + 4k`` frames).
        stride_seconds: seconds between window starts.
        source_strides: ``{source: seconds}``: the clips of a source start a window this often instead
            (train split only).
        max_future_seconds: cap the future at this many seconds (None: the rest of the clip).
        max_clips: at most this many clips per split.
        shard_mb: shard size.
        overwrite: replace an existing ``out_dir``.
    """

    codec_dir: str | Path
    corpus_dir: str | Path
    out_dir: str | Path
    splits: tuple[str, ...] = ("train", "val")
    observe_seconds: float = OBSERVE_SECONDS
    stride_seconds: float = 1.0
    source_strides: Mapping[str, float] = field(default_factory=dict)
    max_future_seconds: float | None = None
    max_clips: int | None = None
    shard_mb: float = 64.0
    overwrite: bool = False
    device: str = "cpu"

    def __post_init__(self) -> None:
        object.__setattr__(self, "splits", tuple(self.splits))
        object.__setattr__(self, "source_strides", dict(self.source_strides))
        if "test" in self.splits:
            raise MotionInputError(
                "prepare-prediction never reads the test split (it is for evaluation only)"
            )
        check_positive("window stride (seconds)", self.stride_seconds)
        for source, seconds in self.source_strides.items():
            check_positive(f"window stride of source {source!r} (seconds)", seconds)
        cap = self.max_future_seconds
        if cap is not None and not (math.isfinite(cap) and cap >= 0):
            raise MotionInputError(f"future cap {cap:g} s: must be >= 0")
        if self.max_clips is not None:
            check_count("clips per split", self.max_clips, low=0)
        check_positive("shard size (MB)", self.shard_mb)


@dataclass(frozen=True)
class ServeOptions:
    """``semoco-generator serve``: the page with a prompt box (and, with a predictor, "Continue").

    Attributes:
        model_dir, codec_dir: the exported text-to-motion model and its codec.
        predictor_dir: an exported motion predictor (adds the "Continue a motion" panel).
        corpus_dir, corpus_split: the corpus split whose clips the predictor panel offers.
        host, port: where the page is served (loopback by default).
        text_encoder: encoder spec when its weights live in a local folder.
        precision: sampling path (:func:`~semoco_generator.infer.fast.fast_model`): ``fp32`` (fused, the
            reference's logits), ``bf16``, ``int8`` / ``int8-dynamic`` (CPU only), or ``reference`` (the unfused model).
    """

    model_dir: str | Path
    codec_dir: str | Path
    host: str = "127.0.0.1"
    port: int = 8080
    device: str = "cpu"
    precision: str = "fp32"
    text_encoder: str | None = None
    predictor_dir: str | Path | None = None
    corpus_dir: str | Path | None = None
    corpus_split: str = "test"

    def __post_init__(self) -> None:
        check_device_precision(self.device, self.precision)
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise MotionInputError(f"port {self.port}: must be in [0, 65535]")


__all__ = ["MAX_EVALUATION_SEED", "MAX_SEED", "EvaluateOptions", "EvaluatePredictionOptions", "PredictOptions",
           "PrepareOptions", "SampleOptions", "ServeOptions", "add_precision_option", "check_count", "check_device_precision", "check_positive",
           "check_seed"]  # fmt: skip
