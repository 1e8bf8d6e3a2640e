"""Time to the first streamed frame of ``semoco-generator serve``, per sampling precision, server-side.

What a user waits for after pressing Generate: the serve worker's own
request path (:meth:`semoco_generator.serve.text_to_motion.GeneratorApp.make_request`
and ``generate``: the prompt checked and encoded, the sampler run with its
``on_packet`` callback, every packet pushed into the row's
:class:`~semoco_tokenizer.streaming.StreamingDecoder`) timed from the prompt's
submission to the moment the first frame the decoder makes final is appended
to the clip the page draws. Measured in the server process, so the websocket
hop to the browser and the page's draw are not in it (the browser test checks
that frames arrive); the queue is empty (one request at a time).

Two models with random weights, batch 1 (one sample), CFG 3, a forced 4 s:

* ``demo``: the demo generator's architecture (``configs/tiny.yaml``'s
  ``model.generator`` on the tiny preset), 384-D text (the demo's MiniLM
  width), with the tiny codec (``CodecConfig.tiny()``);
* ``lite``: ``GeneratorConfig.lite()`` with the paper codec (1,024-entry
  codebooks), 2,048-D text.

The text encoder is the hash stand-in at the model's width (``hash:W``,
microseconds), so a real encoder's time per prompt (MiniLM, Flan-T5) is not
in the figure; the first frame waits for the decoder's look-ahead
(``lookahead_packets + 1`` packets sampled), which the figure includes.
Each (model, precision) is timed ``--repeats`` times interleaved with the
others, best kept, after one warm-up request. Targets (PASS/FAIL): under
1 s for the demo model, under 3 s for Lite, with the fast path
(``--precision``, default ``int8``). Writes ``runs/bench/serve.json``.

Run: ``python -m benchmarks bench_serve`` or
``python -m benchmarks.bench_serve [--threads 2 --repeats 3 --skip-lite]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

TARGETS_S = {"demo": 1.0, "lite": 3.0}
CFG = 3.0
SECONDS = 4.0


class _Progress:
    value = 0.0


class _Session:
    """What ``stream_samples`` calls on a tab's session; notes when the first frame is on a clip."""

    alive = True

    def __init__(self) -> None:
        self.clips: list = []
        self.first_frame_at: float | None = None

    def set_clips(self, clips) -> None:
        self.clips = list(clips)

    def set_playing(self, playing: bool) -> None:
        pass

    def set_status(self, text: str) -> None:
        # called right after each packet's frames were appended to the clips
        if self.first_frame_at is None and any(c.num_frames for c in self.clips):
            self.first_frame_at = time.perf_counter()


class _Panel:
    def __init__(self) -> None:
        self.session, self.progress = _Session(), _Progress()

    def say(self, text: str) -> None:
        pass


def _demo_config():
    import yaml

    from semoco_generator.models import GeneratorConfig

    path = Path(__file__).resolve().parents[1] / "generator/src/semoco_generator/configs/tiny.yaml"
    fields = yaml.safe_load(path.read_text())["model"]["generator"]
    fields = {k: v for k, v in fields.items() if k != "null_text_prob"}
    from semoco_tokenizer.models import CodecConfig

    codec = CodecConfig.tiny()
    return GeneratorConfig.tiny(
        **fields, text_dim=384, codebook_sizes=(codec.codebook_size,) * codec.num_codes
    )


def _app(name: str, precision: str, reference):
    """A :class:`GeneratorApp` holding ``reference`` at ``precision`` with a random codec, without its
    viewer, worker or files (its request path is what is timed)."""
    import numpy as np

    from benchmarks.bench_streaming import _codec
    from semoco_generator.infer.fast import fast_model
    from semoco_generator.serve.text_to_motion import GeneratorApp
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.stats import NormStats
    from semoco_motion.text.encoders import get_text_encoder
    from semoco_motion.umr import canonical_anchor

    codec = _codec("tiny" if name == "demo" else "paper")
    dim = codec.config.input_dim
    app = GeneratorApp.__new__(GeneratorApp)
    app.model = fast_model(reference, precision)
    app.meta = {"model_id": f"random {name}"}
    app.codec, app.device = codec, "cpu"
    app.stats = NormStats(np.zeros(dim, np.float32), np.full(dim, 0.02, np.float32), 1)
    app.anchor = canonical_anchor(get_skeleton(codec.config.skeleton))
    app.encoder = get_text_encoder(f"hash:{reference.config.text_dim}")
    app.rate = float(codec.config.packet_rate)
    app.max_packets = reference.config.max_packets
    app.max_tokens = min(app.encoder.max_tokens, reference.config.max_text_tokens)
    return app


def first_frame_seconds(app, seed: int = 0) -> float:
    """Seconds from a prompt submitted to the first frame on the page's clip (server-side)."""
    from semoco_generator.serve.session import DEFAULT_PROMPT

    panel = _Panel()
    t0 = time.perf_counter()
    request = app.make_request(panel, DEFAULT_PROMPT, SECONDS, CFG, seed, 1)
    app.generate(request)
    if panel.session.first_frame_at is None:
        raise RuntimeError("no frame was streamed")
    return panel.session.first_frame_at - t0


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="bench_serve", description=__doc__.splitlines()[0])
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="intra-op threads (1: on a shared machine a second thread waits for a busy core)",
    )
    p.add_argument("--repeats", type=int, default=3, help="interleaved rounds (best of each taken)")
    p.add_argument("--precisions", default="reference,fp32,int8,int8-weight", help="comma-separated paths")
    p.add_argument("--precision", default="int8", help="the fast path the targets are checked on")
    p.add_argument("--skip-lite", action="store_true")
    p.add_argument("--json", default="runs/bench/serve.json", help="where the figures are written")
    args = p.parse_args(argv if argv is not None else [])
    import torch

    from benchmarks.bench_sampling import write_json
    from semoco_generator.models import DualAxisLM, GeneratorConfig
    from semoco_tokenizer.streaming import StreamingDecoder

    torch.set_num_threads(args.threads)
    precisions = args.precisions.split(",")
    if args.precision not in precisions:
        precisions.append(args.precision)
    configs = {"demo": _demo_config()}
    if not args.skip_lite:
        configs["lite"] = GeneratorConfig.lite(codebook_sizes=(1024,) * 16)
    results: dict = {"threads": args.threads, "cfg": CFG, "seconds": SECONDS, "measured": "server-side"}
    targets: dict[str, bool] = {}
    print(f"serve: prompt submitted -> first decoded frame on the clip (server-side), batch 1, CFG {CFG:g}, "
          f"{args.threads} threads, random weights, hash text stand-in")  # fmt: skip
    with torch.no_grad():
        for name, config in configs.items():
            torch.manual_seed(0)
            reference = DualAxisLM(config).eval()
            apps = {pr: _app(name, pr, reference) for pr in precisions}
            for app in apps.values():
                first_frame_seconds(app)  # warm-up (allocations, int8's first-call packing)
            best = dict.fromkeys(apps, float("inf"))
            for _ in range(args.repeats):
                for pr, app in apps.items():
                    best[pr] = min(best[pr], first_frame_seconds(app))
            first = apps[precisions[0]]
            lookahead = StreamingDecoder(first.codec, first.stats, first.anchor).lookahead_packets
            results[name] = {"first_frame_s": best, "lookahead_packets": lookahead}
            for pr, s in best.items():
                print(f"  [{name}] {pr:<12} {s:7.3f} s to the first frame (look-ahead {lookahead} packets)")
            ok = best[args.precision] < TARGETS_S[name]
            label = f"serve {name}: first frame < {TARGETS_S[name]:g} s ({args.precision}, server-side)"
            targets[label] = ok
            print(f"{'PASS' if ok else 'FAIL'}  {label}: {best[args.precision]:.3f} s")
    results["targets"] = targets
    write_json(results, args.json)
    return results


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
