"""``semoco-generator predict``: continue an observed motion with the motion predictor.

    file (.npz motion or .bvh) -> SOMA77 at 50 fps (retargeted as `semoco-motion import` does, but
    NOT canonicalised as a whole) -> frames S .. S + 4P observed -> prefix encoded on its own ->
    K continuations sampled after it -> prefix + continuation decoded together from the observed
    anchor -> world frame of the file

Everything is checked before anything is sampled (a user error, nothing
written): the model is a prediction model, the codec is the one its packets
came from, the observed length is ``1 + 4k`` frames that the model can
take, the predicted length fits the model's context after the prefix, and
the clip holds the observed window plus at least one packet from the start.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from semoco_generator.export.format import require_task
from semoco_generator.infer.fast import precision_of
from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.infer.text_to_motion import check_pair, seconds_to_packets
from semoco_generator.models import DualAxisLM
from semoco_generator.options import PredictOptions
from semoco_generator.prediction_protocol import (
    ObservedPrefix,
    consensus_sample,
    cut_observed,
    decode_continuation,
    encode_prefix,
    observe_frames,
)
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.stats import NormStats
from semoco_tokenizer.models import SeMoCo

#: Colours of the GIF panels (the observed frames are grey in every panel).
GROUND_TRUTH_COLOR = (40, 140, 60)
SAMPLE_COLOR = (170, 60, 150)


@dataclass
class Predictor:
    """An exported prediction model with its codec, checked to belong together."""

    model: DualAxisLM
    meta: dict[str, Any]
    codec: SeMoCo
    stats: NormStats
    codec_meta: dict[str, Any]

    @property
    def fps(self) -> float:
        return float(self.codec.config.fps)

    @property
    def downsample(self) -> int:
        return int(self.codec.config.downsample)

    @property
    def max_packets(self) -> int:
        """Prefix + continuation the model takes (its context, and the longest window it trained on)."""
        trained = self.meta.get("training", {}).get("max_packets")
        return min(int(trained or self.model.config.max_packets), self.model.config.max_packets)

    def window(self, observe_s: float, seconds: float) -> tuple[int, int]:
        """``(observed frames, continuation packets)`` for ``observe_s`` observed and ``seconds`` predicted
        seconds, checked against the model's context."""
        frames = observe_frames(observe_s, self.fps, self.downsample)
        prefix = (frames - 1) // self.downsample
        if prefix > self.max_packets - 1:
            raise MotionInputError(
                f"observe {observe_s:g} s is {prefix} packets; the model takes at most "
                f"{self.max_packets - 1} observed packets (context {self.max_packets})"
            )
        rate = float(self.codec.config.packet_rate)
        return frames, seconds_to_packets(seconds, rate, 1, self.max_packets - prefix)


def load_predictor(
    model_dir: str | Path,
    codec_dir: str | Path,
    device: str = "cpu",
    command: str = "predict",
    precision: str = "reference",
) -> Predictor:
    """Load and pair a prediction model and its codec (``command`` names the caller in a refusal).

    Raises:
        MotionInputError: not an export, a text-to-motion model, a codec that is not the model's.
    """
    from semoco_generator.export.load import load_generator
    from semoco_tokenizer.inference import load_codec

    model, meta = load_generator(model_dir, device, precision)
    require_task(meta, model_dir, "prediction", command)
    if not Path(codec_dir).is_dir():
        raise MotionInputError(f"{codec_dir}: no such codec directory")
    codec, stats, codec_meta = load_codec(codec_dir, device)
    check_pair(meta, codec_meta, model_dir, codec_dir)
    return Predictor(model, meta, codec, stats, codec_meta)


@torch.no_grad()
def sample_continuations(
    predictor: Predictor,
    prefix: ObservedPrefix,
    packets: int,
    num_samples: int,
    generator: torch.Generator,
    settings: SamplingConfig | None = None,
) -> list[Tensor]:
    """``num_samples`` continuations ``[packets, 16]`` of one prefix (forced length, one batch)."""
    return sample_continuations_of(predictor, [prefix], packets, num_samples, generator, settings)[0]


@torch.no_grad()
def sample_continuations_of(
    predictor: Predictor,
    prefixes: list[ObservedPrefix],
    packets: int,
    num_samples: int,
    generator: torch.Generator,
    settings: SamplingConfig | None = None,
) -> list[list[Tensor]]:
    """``num_samples`` continuations ``[packets, 16]`` of each of several prefixes of one length,
    sampled as one batch of ``len(prefixes) * num_samples`` rows: the sampler's cost is mostly
    per step, not per row, so an evaluation that batches its windows runs several times faster."""
    s = settings or SamplingConfig(cfg_scale=1.0)
    if len({int(p.codes.shape[0]) for p in prefixes}) != 1:
        raise ValueError("prefixes of one batch must hold the same number of packets")
    codes = torch.cat([p.codes[None].expand(num_samples, -1, -1) for p in prefixes])
    rows = codes.shape[0]
    futures = sample_packets(predictor.model, None, None, s, lengths=[packets] * rows, batch=rows,
                             generator=generator, prefix=codes)  # fmt: skip
    return [futures[i * num_samples : (i + 1) * num_samples] for i in range(len(prefixes))]


def load_input_motion(
    path: str | Path, joint_map: str | None = None, scale: float = 1.0, fps: float = CORPUS_FPS
) -> Motion:
    """A ``.npz`` motion or a ``.bvh`` file on SOMA77 at ``fps``, in its own world placement (not canonicalised).

    BVH files are read as ``semoco-motion import`` reads them
    (:func:`semoco_motion.retarget.import_bvh`): without ``joint_map`` a file
    with SOMA77's joints (our own ``.bvh`` outputs) is taken as it is and any
    other is retargeted with the default map, after scaling by ``scale``; the
    whole file is resampled to ``fps`` (an interpolation between neighbouring
    source frames), then the observed frames are cut from it.
    """
    from semoco_motion.io.npz import load_motion
    from semoco_motion.resample import resample
    from semoco_motion.skeleton import soma77

    path = Path(path)
    if not path.is_file():
        raise MotionInputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        from semoco_motion.retarget import import_bvh

        motion, _ = import_bvh(path, joint_map, scale)
    elif suffix == ".npz":
        motion = load_motion(path)
    else:
        raise MotionInputError(f"{path}: predict reads a .npz motion (semoco-motion/1) or a .bvh file")
    if not motion.skeleton.same_topology(soma77()):
        raise MotionInputError(
            f"{path}: skeleton {motion.skeleton.name!r} ({motion.skeleton.num_joints} joints); the codec reads "
            "SOMA77: retarget it first (`semoco-motion import FILE.bvh --map ...`)"
        )
    motion = resample(motion, fps)
    motion.source = motion.source or path.name
    return motion


def render_prediction(
    motions: list[Motion],
    observed_frames: int,
    out_path: Path,
    truth: Motion | None = None,
    title: str = "",
    labels: list[str] | None = None,
) -> None:
    """Samples side by side (observed frames grey, prediction coloured), ground truth first when given."""
    from semoco_motion.render import RenderClip, render_motions

    clips = []
    if truth is not None:
        clips.append(RenderClip.from_motion(truth, caption="", label="ground truth", color=GROUND_TRUTH_COLOR,
                                            observed_frames=observed_frames))  # fmt: skip
    for i, m in enumerate(motions):
        label = labels[i] if labels is not None else f"sample {i}"
        clips.append(RenderClip.from_motion(m, caption="", label=label, color=SAMPLE_COLOR,
                                            observed_frames=observed_frames))  # fmt: skip
    render_motions(clips, out_path, title=title, size=(240, 240))


def predict_to_dir(options: PredictOptions) -> dict[str, Any]:
    """``semoco-generator predict``: write ``sample-KK.npz``, ``.bvh``, ``.gif``, ``samples.gif`` and
    ``index.json`` into ``options.out_dir`` (ranges checked by :class:`~semoco_generator.options.PredictOptions`)."""
    from semoco_motion.atomic import atomic_write_text, staged_dir
    from semoco_motion.io.bvh import write_bvh
    from semoco_motion.io.npz import save_motion

    motion_path, out_dir, start, seed = options.motion_path, options.out_dir, options.start, options.seed
    observe, settings, device = options.observe, options.sampling, options.device
    predictor = load_predictor(options.model_dir, options.codec_dir, device, precision=options.precision)
    observed, packets = predictor.window(observe, options.seconds)
    motion = load_input_motion(motion_path, options.joint_map, options.scale, predictor.fps)
    first = round(start * predictor.fps)
    need = observed + predictor.downsample
    if motion.num_frames - first < need:
        raise MotionInputError(
            f"{motion_path}: {motion.num_frames} frames at {predictor.fps:g} fps; from {start:g} s it needs "
            f"the {observed} observed frames plus one packet ({need} frames)"
        )
    prefix = encode_prefix(predictor.codec, predictor.stats, cut_observed(motion, first, observed))
    generator = torch.Generator(device=device).manual_seed(int(seed))
    futures = sample_continuations(predictor, prefix, packets, options.num_samples, generator, settings)
    motions = decode_continuation(predictor.codec, predictor.stats, prefix, futures)
    end = first + observed + predictor.downsample * packets
    truth = motion.slice(first, min(end, motion.num_frames)) if motion.num_frames > first + observed else None
    # the medoid of the samples (as evaluate-prediction's consensus row): shown first in samples.gif
    consensus = consensus_sample(torch.stack([m.joints()[observed:].float() for m in motions]))
    shown = [consensus, *(i for i in range(len(motions)) if i != consensus)][:4]

    entries = []
    with staged_dir(out_dir) as staging:
        for i, m in enumerate(motions):
            stem = f"sample-{i:02d}"
            m.source = f"semoco-generator predict ({predictor.meta['model_id']}, {Path(motion_path).name}, seed {seed}, row {i})"
            save_motion(m, staging / f"{stem}.npz")
            write_bvh(m, staging / f"{stem}.bvh")
            render_prediction(
                [m], observed, staging / f"{stem}.gif", title=f"{Path(motion_path).name}: sample {i}"
            )
            entries.append({"sample": i, "frames": m.num_frames, "observed_frames": observed,
                            "predicted_frames": m.num_frames - observed,
                            "files": {k: f"{stem}{ext}" for k, ext in (("motion", ".npz"), ("bvh", ".bvh"), ("gif", ".gif"))}})  # fmt: skip
        render_prediction([motions[i] for i in shown], observed, staging / "samples.gif", truth=truth,
                          title=f"{Path(motion_path).name} from {start:g} s: observed (grey) and predicted",
                          labels=[f"sample {i}" + (" (consensus)" if i == consensus else "") for i in shown])  # fmt: skip
        index = {"format": "semoco-prediction-samples/1", "model_id": predictor.meta["model_id"],
                 "codec_id": predictor.codec_meta["codec_id"], "motion": str(motion_path), "start_s": float(start),
                 "start_frame": first, "observe_s": float(observe), "observed_frames": observed,
                 "predicted_packets": packets, "seed": int(seed),
                 "sampling": {**settings.to_dict(), "precision": precision_of(predictor.model)},
                 "frames_note": "frames 0 .. observed-1 are the codec's decoding of the observed prefix, the rest "
                                "the prediction; world frame of the input file", "samples": entries,
                 "consensus": consensus, "consensus_note": "the medoid of the samples (SMPL-22 joints, predicted "
                 "frames): the one to take when a single prediction is wanted", "gif": "samples.gif"}  # fmt: skip
        atomic_write_text(staging / "index.json", json.dumps(index, indent=1) + "\n")
    return index


__all__ = ["Predictor", "load_input_motion", "load_predictor", "predict_to_dir",
           "render_prediction", "sample_continuations", "sample_continuations_of"]  # fmt: skip
