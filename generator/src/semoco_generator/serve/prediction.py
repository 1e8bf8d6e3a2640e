"""``serve --predictor``: pick a corpus clip or upload a BVH, watch the predictor continue it as it samples.

The protocol is the one of ``semoco-generator predict``
(:mod:`semoco_generator.prediction_protocol`): the observed frames are cut first,
canonicalised and encoded on their own; the continuation is sampled after
the prefix packets. Here every sample row streams: its
:class:`~semoco_tokenizer.streaming.StreamingDecoder` starts from the
OBSERVED anchor and is fed the prefix packets, then each sampled packet;
the frames are mapped back into the clip's world frame
(:func:`~semoco_generator.prediction_protocol.joints_to_world`) as they come. The
input's own frames (observed and, where the clip goes on, what really came
next) play beside the samples as "input". Downloads are the offline decode of
prefix + continuation (:func:`~semoco_generator.prediction_protocol.decode_continuation`),
exactly what ``predict`` writes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.options import check_seed
from semoco_generator.prediction_protocol import (
    OBSERVE_SECONDS,
    PREDICT_SECONDS,
    cut_observed,
    decode_continuation,
    encode_prefix,
    joints_to_world,
)
from semoco_generator.serve.session import MAX_SAMPLES, Panel, Request, Result, stream_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.viewer.clips import ViewClip

if TYPE_CHECKING:
    from semoco_generator.serve.text_to_motion import GeneratorApp

#: Corpus clips offered in the list (read once at start-up).
MAX_CORPUS_CLIPS = 50
JOINT_MAPS = ("cmu", "lafan1", "mixamo", "boxing", "bandai", "none")


def corpus_motions(corpus_dir: str | Path, split: str, limit: int = MAX_CORPUS_CLIPS) -> dict[str, Motion]:
    """The first ``limit`` clips of a corpus split as Motions, named ``key: caption``."""
    from semoco_motion.corpus.reader import iter_corpus_samples
    from semoco_motion.skeleton import soma77
    from semoco_motion.umr import materialize_motion

    out: dict[str, Motion] = {}
    for s in iter_corpus_samples(corpus_dir, split, with_joints=False):
        motion = materialize_motion(
            torch.from_numpy(s["records"]), torch.from_numpy(s["anchor"]), soma77(), s["fps"]
        )
        motion.captions, motion.source = list(s["captions"]), f"corpus {split} {s['key']}"
        caption = s["captions"][0] if s["captions"] else s["source"]
        out[f"{s['key']}: {caption}"[:70]] = motion
        if len(out) >= limit:
            break
    if not out:
        raise MotionInputError(f"{corpus_dir}: the {split} split holds no clip")
    return out


class PredictionControls:
    """The predictor, its codec and the clips on offer; adds a "Continue a motion" folder to every tab."""

    def __init__(
        self,
        app: GeneratorApp,
        predictor_dir: str | Path,
        codec_dir: str | Path,
        device: str,
        corpus_dir: str | Path | None,
        split: str,
        precision: str = "reference",
    ) -> None:
        from semoco_generator.infer.prediction import load_predictor

        self.app, self.device = app, device
        self.predictor = load_predictor(predictor_dir, codec_dir, device, command="serve --predictor",
                                        precision=precision)  # fmt: skip
        self.corpus = corpus_motions(corpus_dir, split) if corpus_dir is not None else {}

    def add_controls(self, panel: Panel) -> None:
        gui = panel.session.client.gui
        panel.uploaded = {}
        with gui.add_folder("Continue a motion (predictor)"):
            names = tuple(self.corpus) or ("(upload a BVH)",)
            panel.clip = gui.add_dropdown("Clip", names, initial_value=names[0])
            panel.upload = gui.add_upload_button("Upload BVH", mime_type=".bvh")
            panel.joint_map = gui.add_dropdown("BVH joint map", JOINT_MAPS, initial_value="cmu")
            panel.bvh_scale = gui.add_number("BVH units -> m", initial_value=1.0, min=1e-4, step=0.001)
            panel.start = gui.add_number("Start (s)", initial_value=0.0, min=0.0, step=0.08)
            panel.observe = gui.add_number("Observe (s)", initial_value=OBSERVE_SECONDS, min=0.0, step=0.08)
            panel.future = gui.add_number("Predict (s)", initial_value=PREDICT_SECONDS, min=0.08, step=0.08)
            panel.continue_button = gui.add_button("Continue")
        panel.upload.on_upload(lambda e: self._uploaded(panel, e.target.value))
        panel.continue_button.on_click(lambda _e: panel.submit(lambda: self.make_request(panel)))

    def _uploaded(self, panel: Panel, upload) -> None:
        """Read an uploaded BVH (retargeted with the chosen joint map) and offer it in the clip list."""
        from semoco_generator.infer.prediction import load_input_motion

        name = Path(upload.name).name
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / (name if name.lower().endswith(".bvh") else f"{name}.bvh")
            path.write_bytes(upload.content)
            try:
                if (
                    panel.joint_map.value == "none"
                ):  # a SOMA77 BVH (one this project wrote): joints matched by name
                    from semoco_motion.io.bvh import read_bvh
                    from semoco_motion.resample import resample
                    from semoco_motion.skeleton import soma77

                    motion = resample(read_bvh(path, float(panel.bvh_scale.value), skeleton=soma77()),
                                      self.predictor.fps)  # fmt: skip
                else:
                    motion = load_input_motion(path, panel.joint_map.value, float(panel.bvh_scale.value),
                                               self.predictor.fps)  # fmt: skip
            except MotionInputError as e:
                panel.say(f"**Refused:** {e}")
                return
        motion.source = f"upload {name}"
        label = f"upload: {name}"
        panel.uploaded[label] = motion
        panel.clip.options = (label, *[o for o in panel.clip.options if o != label and not o.startswith("(")])
        panel.clip.value = label
        panel.say(f"Read {name}: {motion.num_frames} frames at {motion.fps:g} fps. Press Continue.")

    def make_request(self, panel: Panel) -> Request:
        motion = panel.uploaded.get(panel.clip.value) or self.corpus.get(panel.clip.value)
        if motion is None:
            raise MotionInputError("pick a corpus clip or upload a BVH first")
        p = self.predictor
        observed, packets = p.window(float(panel.observe.value), float(panel.future.value))
        first = round(float(panel.start.value) * p.fps)
        if motion.num_frames - first < observed + p.downsample:
            raise MotionInputError(
                f"{motion.source}: {motion.num_frames} frames; from {first / p.fps:g} s it needs the {observed} "
                f"observed frames plus one packet"
            )
        samples = int(panel.samples.value)
        if not 1 <= samples <= MAX_SAMPLES:
            raise MotionInputError(f"{samples} samples: 1 to {MAX_SAMPLES}")
        options = {"motion": motion, "first": first, "observed": observed}
        seed = max(0, int(panel.seed.value))
        check_seed(seed)
        return Request(panel, f"continuation of {motion.source}", packets, 1.0, seed, samples, job=self.predict,
                       options=options)  # fmt: skip

    @torch.no_grad()
    def predict(self, request: Request) -> Result:
        from semoco_tokenizer.streaming import StreamingDecoder

        p, o, k = self.predictor, request.options, request.num_samples
        motion, first, observed = o["motion"], o["first"], o["observed"]
        prefix = encode_prefix(p.codec, p.stats, cut_observed(motion, first, observed))
        streams = [StreamingDecoder(p.codec, p.stats, prefix.anchor) for _ in range(k)]
        end = min(first + observed + p.downsample * request.packets, motion.num_frames)
        truth = ViewClip.from_motion(motion.slice(first, end), caption="observed, then what came next",
                                     source="input")  # fmt: skip
        expected = 1 + p.downsample * (prefix.packets + request.packets)
        clips = [
            ViewClip(motion.skeleton, p.fps, caption=f"{observed} frames observed, then predicted",
                     source=f"sample {i + 1} (seed {request.seed})", finished=False, expected_frames=expected)
            for i in range(k)
        ]  # fmt: skip

        def to_world(joints: torch.Tensor) -> torch.Tensor:
            return joints_to_world(joints, prefix.canonical)

        def run(on_packet):
            for i, stream in enumerate(streams):  # the observed packets first (their frames come when final)
                m = stream.push(prefix.codes)
                if m.num_frames:
                    clips[i].append(to_world(m.joints()).numpy())
            settings = SamplingConfig(cfg_scale=1.0)
            generator = torch.Generator(device=self.device).manual_seed(request.seed)
            codes = prefix.codes[None].expand(k, -1, -1).to(self.device)
            return sample_packets(p.model, None, None, settings, lengths=[request.packets] * k, batch=k,
                                  generator=generator, prefix=codes, on_packet=on_packet)  # fmt: skip

        futures = stream_samples(request, streams, clips, [truth, *clips], request.packets, run, to_world)
        motions = decode_continuation(p.codec, p.stats, prefix, futures)
        for i, m in enumerate(motions):
            m.source = (
                f"semoco-generator serve --predictor ({p.meta['model_id']}, {motion.source}, sample {i + 1})"
            )
        return Result(request.prompt, request.seed, motions)
