"""Time to the first streamed frame of ``semoco-generator serve``, per sampling precision: on the page and
server-side.

What a user waits for after pressing Generate, measured two ways:

* ``page``: the serve page itself (the real :class:`~semoco_generator.serve.text_to_motion.GeneratorApp`
  with its request queue, worker and viser server on a loopback port) in a
  headless Chromium driven by Playwright: a fresh tab presses Generate (the
  panel's defaults: the default prompt, 4 s, CFG 3, seed 0, one sample) and the
  figure is the page's own clock (``performance.now()``) from the click to the
  first time line that shows a drawn frame (the viewer writes it in the same
  update as the bones it draws). Then the tab cancels, waits for the
  cancellation and closes. Needs Chromium on PATH and ``playwright``
  (requirements-dev.txt); without them only the server-side figure is taken
  and the page targets are not judged.
* ``server``: the serve worker's request path alone
  (:meth:`~semoco_generator.serve.text_to_motion.GeneratorApp.make_request`
  and ``generate``: the prompt checked and encoded, the sampler run with its
  ``on_packet`` callback, every packet pushed into the row's
  :class:`~semoco_tokenizer.streaming.StreamingDecoder`) from the prompt's
  submission to the first final frame appended to the clip the page draws:
  what the page figure adds on top of it is the websocket hop and the page's
  draw.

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
others, best kept, after one warm-up request. Targets (PASS/FAIL), on the
page: under 1 s for the demo model, under 3 s for Lite, each on its fast path
(``--precision``: the demo model on ``fp32``, serve's default, whose fused
path is its fastest (its matrices are too small for int8's per-call
quantisation to pay); Lite on ``int8``); every precision's figure is printed
and written. Two threads by default (the sampling benchmark's). Writes ``runs/bench/serve.json``.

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
#: Set in every tab before the page loads: the page's clock at the first click, and at the first time
#: line that shows a frame (``... (frame F of N) · k of n packets sampled``, written with the bones).
FIRST_FRAME_OBSERVER = r"""
window.__clickAt = null; window.__frameAt = null;
document.addEventListener("click", () => { if (window.__clickAt === null) window.__clickAt = performance.now(); },
                          true);
new MutationObserver(() => {
  if (window.__clickAt === null || window.__frameAt !== null) return;
  const t = document.body ? document.body.innerText : "";
  if (/\(frame \d+ of \d+\) · \d+ of \d+ packets sampled/.test(t)) window.__frameAt = performance.now();
}).observe(document, {subtree: true, childList: true, characterData: true});
"""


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
    """A :class:`GeneratorApp` holding ``reference`` at ``precision`` with a random codec and the hash text
    encoder, without files, and without its page until :meth:`GeneratorApp.open` is called."""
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
    app.prediction = None
    return app


def page_first_frame_seconds(browser, app, timeout_s: float = 120.0) -> float:
    """Seconds on the page's clock from pressing Generate to the first drawn frame, in a fresh tab of
    ``browser`` on ``app``'s page; the request is then cancelled and the tab closed."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    from semoco_motion.viewer.headless import loopback_only

    context = browser.new_context(viewport={"width": 960, "height": 600})
    loopback_only(context)  # the page loads nothing from the network
    context.add_init_script(FIRST_FRAME_OBSERVER)
    try:
        page = context.new_page()
        page.goto(app.url)
        generate = page.get_by_role("button", name="Generate")
        generate.wait_for(timeout=60_000)
        page.wait_for_timeout(200)  # the panel's initial values have reached the server
        generate.click()
        page.wait_for_function("window.__frameAt !== null", timeout=timeout_s * 1000, polling=5)
        seconds = page.evaluate("(window.__frameAt - window.__clickAt) / 1000")
        try:  # a fast model may be done before the click lands (the button is then disabled)
            page.get_by_role("button", name="Cancel").click(timeout=3000)
        except PlaywrightTimeout:
            pass
        ended = page.get_by_text("Cancelled after").or_(page.get_by_text("Done:"))
        ended.first.wait_for(timeout=timeout_s * 1000)
        return float(seconds)
    finally:
        context.close()


def _page_driver():
    """``(playwright, browser)`` of a headless Chromium, or ``(None, why)`` when the page cannot be driven."""
    from semoco_motion.viewer.headless import HEADLESS_CHROMIUM_ARGS, find_chromium

    chromium = find_chromium()
    if chromium is None:
        return None, "no chromium on PATH"
    try:
        import viser  # noqa: F401
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        return None, f"{e.name} is not installed"
    p = sync_playwright().start()
    return p, p.chromium.launch(executable_path=chromium, args=list(HEADLESS_CHROMIUM_ARGS))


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
    p.add_argument("--threads", type=int, default=2,
                   help="intra-op threads (the sampling benchmark's two; 1 where something else holds a core)")  # fmt: skip
    p.add_argument("--repeats", type=int, default=3, help="interleaved rounds (best of each taken)")
    p.add_argument("--precisions", default="reference,fp32,int8,int8-dynamic", help="comma-separated paths")
    p.add_argument("--precision", default="demo=fp32,lite=int8",
                   help="the fast path each model's target is checked on (MODEL=PRECISION,...): the demo model "
                        "on serve's default fp32 (its matrices are too small for int8 to pay), Lite on int8")  # fmt: skip
    p.add_argument("--skip-lite", action="store_true")
    p.add_argument("--no-page", action="store_true", help="the server-side figure only (no browser)")
    p.add_argument("--json", default="runs/bench/serve.json", help="where the figures are written")
    args = p.parse_args(argv if argv is not None else [])
    import torch

    from benchmarks.bench_sampling import write_json
    from semoco_generator.models import DualAxisLM, GeneratorConfig
    from semoco_motion.viewer.headless import free_port
    from semoco_tokenizer.streaming import StreamingDecoder

    torch.set_num_threads(args.threads)
    precisions = args.precisions.split(",")
    judged = dict(item.split("=", 1) for item in args.precision.split(","))
    precisions += [pr for pr in judged.values() if pr not in precisions]
    configs = {"demo": _demo_config()}
    if not args.skip_lite:
        configs["lite"] = GeneratorConfig.lite(codebook_sizes=(1024,) * 16)
    playwright, browser = (None, "--no-page") if args.no_page else _page_driver()
    page = playwright is not None
    measured = ["page", "server"] if page else ["server"]
    results: dict = {"threads": args.threads, "cfg": CFG, "seconds": SECONDS, "measured": measured}
    if not page:
        results["page_skipped"] = browser
    targets: dict[str, bool] = {}
    print(f"serve: Generate pressed -> first decoded frame ({' and '.join(measured)}), batch 1, CFG {CFG:g}, "
          f"{args.threads} threads, random weights, hash text stand-in"
          + ("" if page else f"; the page is not driven: {browser}"))  # fmt: skip
    try:
        with torch.no_grad():
            for name, config in configs.items():
                torch.manual_seed(0)
                reference = DualAxisLM(config).eval()
                apps = {pr: _app(name, pr, reference) for pr in precisions}
                for app in apps.values():
                    if page:
                        app.open("127.0.0.1", free_port())
                    first_frame_seconds(app)  # warm-up (allocations, int8's first-call packing)
                    if page:
                        page_first_frame_seconds(browser, app)
                best = {kind: dict.fromkeys(apps, float("inf")) for kind in measured}
                for _ in range(args.repeats):
                    for pr, app in apps.items():
                        best["server"][pr] = min(best["server"][pr], first_frame_seconds(app))
                        if page:
                            best["page"][pr] = min(best["page"][pr], page_first_frame_seconds(browser, app))
                for app in apps.values():
                    if page:
                        app.stop()
                first = apps[precisions[0]]
                lookahead = StreamingDecoder(first.codec, first.stats, first.anchor).lookahead_packets
                results[name] = {"lookahead_packets": lookahead, "first_frame_s": best["server"]}
                if page:
                    results[name]["first_frame_page_s"] = best["page"]
                for pr in precisions:
                    on_page = f"{best['page'][pr]:7.3f} s on the page, " if page else ""
                    print(f"  [{name}] {pr:<12} {on_page}{best['server'][pr]:7.3f} s server-side to the first "
                          f"frame (look-ahead {lookahead} packets)")  # fmt: skip
                if page:
                    pr = judged[name]
                    ok = best["page"][pr] < TARGETS_S[name]
                    label = f"serve {name}: first frame on the page < {TARGETS_S[name]:g} s ({pr})"
                    targets[label] = ok
                    print(f"{'PASS' if ok else 'FAIL'}  {label}: {best['page'][pr]:.3f} s")
    finally:
        if page:
            browser.close()
            playwright.stop()
    results["targets"] = targets
    write_json(results, args.json)
    return results


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
