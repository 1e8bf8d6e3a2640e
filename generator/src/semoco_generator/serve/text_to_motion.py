"""``semoco-generator serve``: the 3D viewer with a prompt box; motion streams to the page while it is sampled.

Each browser tab gets the viewer's playback panel (:mod:`semoco_motion.viewer`)
and a "Generate" panel: prompt, seconds (0 = until EOS), CFG scale, seed and
number of samples. A request goes into one queue served by one worker thread
(the model runs one request at a time; tabs wait their turn and see their
place in the queue). The worker samples packets with
:func:`semoco_generator.infer.sampling.sample_packets`; its ``on_packet`` callback
pushes every packet into one :class:`semoco_tokenizer.streaming.StreamingDecoder`
per sample, and the frames each push makes final are appended to the tab's
clips, which the tab's playback draws as they arrive (it waits at the last
decoded frame, so playback never outruns generation). The tab's time line
reads ``... · k of N packets sampled``; it is written by the playback
thread right after it drew the frame it names, so a page that shows a frame
with k < N received that frame before the last packet was sampled.

Cancel stops a running request at its next packet (the callback raises) or
drops a queued one. A prompt longer than the text encoder reads
(``max_tokens``, 64) and a length outside what the model can produce are
refused with a message on the page; the server keeps serving. Finished
samples download as ``.npz`` (project motion), ``.bvh`` and ``.gif``: the
same files ``semoco-generator sample`` writes, decoded offline from the
packets (the streamed frames equal that decode, see the streaming module).
"""

from __future__ import annotations

import queue
import threading
import traceback
from pathlib import Path

import torch

from semoco_generator.infer.sampling import SamplingConfig, checked_sampling, sample_packets
from semoco_generator.infer.text_to_motion import (
    check_pair,
    encode_prompts,
    packets_to_motion,
    seconds_to_packets,
    text_encoder_spec,
)
from semoco_generator.options import ServeOptions, check_seed
from semoco_generator.serve.prediction import PredictionControls
from semoco_generator.serve.session import MAX_SAMPLES, Cancelled, Panel, Request, Result, stream_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.viewer.app import MotionViewer, Session
from semoco_motion.viewer.clips import ViewClip


class GeneratorApp:
    """The model, codec and text encoder behind ``serve``, the request queue and its worker.

    Args:
        options: the model, codec (and predictor) to serve, and where (:class:`~semoco_generator.options.ServeOptions`).
    """

    def __init__(self, options: ServeOptions) -> None:
        from semoco_generator.export.format import require_task
        from semoco_generator.export.load import anchor_tensor, load_generator
        from semoco_motion.text.encoders import get_text_encoder
        from semoco_tokenizer.inference import load_codec

        model_dir, codec_dir, device, text_encoder = (
            options.model_dir,
            options.codec_dir,
            options.device,
            options.text_encoder,
        )
        self.model, self.meta = load_generator(model_dir, device, options.precision)
        require_task(self.meta, model_dir, "text-to-motion", "serve --model")
        if not Path(codec_dir).is_dir():
            raise MotionInputError(f"{codec_dir}: no such codec directory")
        self.codec, self.stats, codec_meta = load_codec(codec_dir, device)
        check_pair(self.meta, codec_meta, model_dir, codec_dir)
        want = self.meta["text_encoder"]["id"]
        self.encoder = get_text_encoder(text_encoder_spec(want, text_encoder), device)
        if self.encoder.encoder_id != want:
            raise MotionInputError(
                f"text encoder {self.encoder.encoder_id} is not the one {model_dir} trained with ({want})"
            )
        self.device = device
        self.anchor = anchor_tensor(self.meta)
        self.rate = float(self.codec.config.packet_rate)
        self.max_packets = min(int(self.meta["training"].get("max_packets") or self.model.config.max_packets),
                               self.model.config.max_packets)  # fmt: skip
        self.max_tokens = min(self.encoder.max_tokens, self.model.config.max_text_tokens)
        self.prediction = None
        if options.predictor_dir is not None:
            self.prediction = PredictionControls(
                self,
                options.predictor_dir,
                codec_dir,
                device,
                options.corpus_dir,
                options.corpus_split,
                options.precision,
            )
        self.open(options.host, options.port)

    def open(self, host: str, port: int) -> None:
        """Start the request queue, its worker thread and the page on ``host:port``."""
        self._queue: queue.Queue[Request | None] = queue.Queue()
        self._pending = 0
        self._lock = threading.Lock()
        self.viewer = MotionViewer([], host, port, extra_gui=self._add_panel, title="SeMoCo generator")
        self._worker = threading.Thread(target=self._work, name="generator-worker", daemon=True)
        self._worker.start()

    @property
    def url(self) -> str:
        return self.viewer.url

    def _add_panel(self, session: Session) -> None:
        session.panel = Panel(self, session)

    # --- requests ----------------------------------------------------------------------

    def make_request(
        self, panel: Panel, prompt: str, seconds: float, cfg: float, seed: int, samples: int
    ) -> Request:
        """A request from the panel's inputs, or a user error saying what the model cannot do."""
        prompt = str(prompt).strip()
        if not prompt:
            raise MotionInputError("the prompt is empty")
        tokens = self.encoder.count_tokens(prompt)
        if tokens > self.max_tokens:
            raise MotionInputError(
                f"the prompt has {tokens} tokens; the text encoder reads at most {self.max_tokens} (shorten it)"
            )
        packets = None
        if seconds > 0:
            packets = seconds_to_packets(seconds, self.rate, 2, self.max_packets)
        checked_sampling(cfg)  # the check of `sample`'s CFG scale
        if not 1 <= samples <= MAX_SAMPLES:
            raise MotionInputError(f"{samples} samples: 1 to {MAX_SAMPLES}")
        seed = max(0, seed)
        check_seed(seed)
        return Request(panel, prompt, packets, cfg, seed, samples, job=self.generate)

    def enqueue(self, request: Request) -> int:
        """Queue ``request``; return how many requests are ahead of it."""
        with self._lock:
            ahead = self._pending
            self._pending += 1
        self._queue.put(request)
        return ahead

    def _work(self) -> None:
        while True:
            request = self._queue.get()
            if request is None:
                return
            panel = request.panel
            try:
                if request.cancel.is_set() or not panel.session.alive:
                    panel.finished("Cancelled before it started.", None)
                    continue
                result = request.job(request)
                panel.finished(
                    f"Done: {len(result.motions)} sample(s) of {result.motions[0].seconds:.2f} s ({request.prompt}); "
                    "downloads below.",
                    result,
                )
            except Cancelled as e:
                panel.finished(f"Cancelled after {e.args[0]} packets.", None)
            except MotionInputError as e:
                panel.finished(f"**Refused:** {e}", None)
            except Exception as e:  # keep serving; the traceback goes to the terminal
                traceback.print_exc()
                panel.finished(f"**Internal error:** {type(e).__name__}: {e}", None)
            finally:
                with self._lock:
                    self._pending -= 1

    @torch.no_grad()
    def generate(self, request: Request) -> Result:
        """Sample ``request``, streaming every packet through the decoder to the tab's clips."""
        from semoco_tokenizer.streaming import StreamingDecoder

        k = request.num_samples
        text, mask = encode_prompts(self.encoder, [request.prompt], self.max_tokens)
        text, mask = text.repeat(k, 1, 1).to(self.device), mask.repeat(k, 1).to(self.device)
        streams = [StreamingDecoder(self.codec, self.stats, self.anchor) for _ in range(k)]
        expected = 4 * request.packets + 1 if request.packets else None
        clips = [
            ViewClip(streams[0].skeleton, streams[0].fps, caption=request.prompt,
                     source=f"sample {i + 1} (seed {request.seed})", finished=False, expected_frames=expected)
            for i in range(k)
        ]  # fmt: skip
        lengths = [request.packets] * k if request.packets else None
        settings = SamplingConfig(cfg_scale=request.cfg, max_packets=self.max_packets)
        generator = torch.Generator(device=self.device).manual_seed(request.seed)
        samples = stream_samples(
            request, streams, clips, clips, request.packets or self.max_packets,
            lambda on_packet: sample_packets(self.model, text, mask, settings, lengths=lengths, generator=generator,
                                             on_packet=on_packet),
        )  # fmt: skip
        motions = []
        for i, codes in enumerate(samples):
            motion = packets_to_motion(self.codec, self.stats, codes, self.anchor)
            motion.captions = [request.prompt]
            motion.source = (
                f"semoco-generator serve ({self.meta['model_id']}, seed {request.seed}, sample {i + 1})"
            )
            motions.append(motion)
        return Result(request.prompt, request.seed, motions)

    def stop(self) -> None:
        self._queue.put(None)
        self.viewer.stop()
