"""What the ``serve`` pages share: a request, its result, a tab's panel and the streaming loop.

A :class:`Request` is one press of Generate (or Continue); the app's worker runs its ``job``,
which samples through :func:`stream_samples`: every kept packet goes into the row's
:class:`~semoco_tokenizer.streaming.StreamingDecoder` and the frames it makes final are appended
to the tab's clips while sampling goes on. :class:`Panel` holds one tab's controls; the app
behind it (:class:`semoco_generator.serve.text_to_motion.GeneratorApp`) makes and queues the
requests, and adds the predictor's folder when it has one.
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.viewer.app import Session
from semoco_motion.viewer.clips import ViewClip

if TYPE_CHECKING:
    from semoco_generator.serve.text_to_motion import GeneratorApp

#: Samples one request may ask for.
MAX_SAMPLES = 4
DEFAULT_PROMPT = "a person walks forward, then waves with the right hand"


class Cancelled(Exception):
    """Raised from the sampling callback when the user cancels."""


@dataclass
class Request:
    """One Generate (or Continue) press: what to sample, for which tab; ``job(request)`` does it."""

    panel: Panel
    prompt: str  # the prompt, or what is continued (titles the GIF)
    packets: int | None  # forced length, or None = until EOS
    cfg: float
    seed: int
    num_samples: int
    job: Callable[[Request], Result] | None = None
    options: dict = field(default_factory=dict)
    cancel: threading.Event = field(default_factory=threading.Event)


@dataclass
class Result:
    """What one request produced: its motions (offline decodes, the downloads) under its prompt and seed."""

    prompt: str
    seed: int
    motions: list[Motion]


class Panel:
    """The "Generate" and "Download" controls of one tab."""

    def __init__(self, app: GeneratorApp, session: Session) -> None:
        self.app, self.session = app, session
        self.request: Request | None = None
        self.result: Result | None = None
        gui = session.client.gui
        with gui.add_folder("Generate"):
            self.prompt = gui.add_text("Prompt", initial_value=DEFAULT_PROMPT)
            self.seconds = gui.add_number("Seconds (0: until EOS)", initial_value=4.0, min=0.0, step=0.08)
            self.cfg = gui.add_number("CFG scale", initial_value=3.0, min=0.0, max=20.0, step=0.5)
            self.seed = gui.add_number("Seed", initial_value=0, min=0, step=1)
            self.samples = gui.add_number("Samples", initial_value=1, min=1, max=MAX_SAMPLES, step=1)
            self.generate = gui.add_button("Generate")
        if app.prediction is not None:
            app.prediction.add_controls(self)
        self.progress = gui.add_progress_bar(0.0)
        self.status = gui.add_markdown("Type a prompt and press Generate.")
        self.cancel = gui.add_button("Cancel", disabled=True)
        with gui.add_folder("Download"):
            self.which = gui.add_dropdown("Sample", ("1",), initial_value="1")
            self.downloads = {
                ext: gui.add_button(f"Download .{ext}", disabled=True) for ext in ("npz", "bvh", "gif")
            }
        session.close_hooks.append(self.cancel_request)
        self.generate.on_click(lambda _e: self.submit())
        self.cancel.on_click(lambda _e: self.cancel_request())
        for ext, button in self.downloads.items():
            button.on_click(lambda _e, ext=ext: self.download(ext))

    def say(self, text: str) -> None:
        self.status.content = text

    def submit(self, make: Callable[[], Request] | None = None) -> None:
        """Check the inputs (refusing with a message on the page) and queue the request."""
        if self.request is not None:
            self.say("A request of this tab is still running; cancel it first.")
            return
        try:
            request = make() if make is not None else self.app.make_request(
                self, self.prompt.value, float(self.seconds.value), float(self.cfg.value), int(self.seed.value),
                int(self.samples.value))  # fmt: skip
        except MotionInputError as e:
            self.say(f"**Refused:** {e}")
            return
        self.request = request
        self.cancel.disabled = False
        ahead = self.app.enqueue(request)
        self.say(f"Queued: {ahead} request(s) of other tabs ahead." if ahead else "Starting ...")

    def cancel_request(self) -> None:
        if self.request is not None:
            self.request.cancel.set()
            self.say("Cancelling ...")

    def finished(self, message: str, result: Result | None) -> None:
        self.request = None
        self.cancel.disabled = True
        self.say(message)
        if result is not None:
            self.result = result
            self.which.options = tuple(str(i + 1) for i in range(len(result.motions)))
            self.which.value = "1"
            for button in self.downloads.values():
                button.disabled = False

    def download(self, ext: str) -> None:
        """Send sample ``which`` as a file: ``.npz`` motion, ``.bvh`` or a ``.gif`` titled with the prompt."""
        from semoco_motion.io.bvh import write_bvh
        from semoco_motion.io.npz import save_motion
        from semoco_motion.render import render_motions

        if self.result is None:
            return
        i = int(self.which.value) - 1
        motion = self.result.motions[i]
        name = f"semoco-seed{self.result.seed}-sample{i + 1}.{ext}"
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            if ext == "npz":
                save_motion(motion, path)
            elif ext == "bvh":
                write_bvh(motion, path)
            else:
                render_motions([motion], path, title=self.result.prompt)
            data = path.read_bytes()
        self.session.client.send_file_download(name, data, save_immediately=True)


def stream_samples(
    request: Request,
    streams: list,
    clips: list[ViewClip],
    shown: list[ViewClip],
    total: int,
    run: Callable[[Callable], list[torch.Tensor]],
    to_world: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> list[torch.Tensor]:
    """Show ``shown`` in the request's tab and run the sampler ``run(on_packet)``, pushing every kept packet of
    row ``i`` into ``streams[i]`` and the frames that become final into ``clips[i]`` (``to_world`` maps joint
    positions ``[n, J, 3]`` first); flush at the end. Returns what the sampler returns.

    Raises:
        Cancelled: the user cancelled (the clips shown so far stay, finished).
    """
    panel, session = request.panel, request.panel.session
    session.set_clips(shown)
    session.set_playing(True)
    of = f"of {total}" if request.packets else f"of at most {total} (until EOS)"
    panel.say("Generating ...")
    session.set_status(f" · 0 {of} packets sampled")

    def show(i: int, motion: Motion) -> None:
        if motion.num_frames:
            joints = motion.joints()
            clips[i].append((to_world(joints) if to_world is not None else joints).numpy())

    def on_packet(t: int, packets: torch.Tensor, kept: torch.Tensor) -> None:
        if request.cancel.is_set():
            raise Cancelled(t)
        for i, stream in enumerate(streams):
            if bool(kept[i]):
                show(i, stream.push(packets[i]))
        panel.progress.value = min(100.0, 100.0 * (t + 1) / total)
        session.set_status(f" · {t + 1} {of} packets sampled")
        time.sleep(0)  # let the playback and websocket threads run between packets (the GIL)

    try:
        samples = run(on_packet)
    except BaseException:
        for clip in shown:
            clip.finish()  # a cancelled request keeps what it showed
        raise
    for i, stream in enumerate(streams):
        show(i, stream.flush())
        clips[i].finish()
    for clip in shown:
        clip.finish()
    n = max(int(c.shape[0]) for c in samples)
    session.set_status(f" · {n} of {total if request.packets else n} packets sampled")
    panel.progress.value = 100.0
    return samples
