"""The 3D viewer and the generator's page in a real browser (headless Chromium, software WebGL).

Each test starts the command (``semoco-motion view`` / ``semoco-generator serve``)
as a subprocess on a free loopback port, drives the page with Playwright
against the system's Chromium, and stops the server with SIGTERM; a final
check finds no process left behind. The browser can reach nothing but the
loopback server: every other request is aborted (and recorded: none may be
made) and a dead proxy catches anything the router does not see.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from semoco_motion.io.bvh import read_bvh, write_bvh
from semoco_motion.io.npz import save_motion
from semoco_motion.motion import Motion
from semoco_motion.viewer.headless import HEADLESS_CHROMIUM_ARGS, find_chromium, free_port, loopback_only
from tests.conftest import ASSIMP_BVH, random_motion

pytestmark = pytest.mark.slow

CHROMIUM = find_chromium()
if CHROMIUM is None:
    pytest.skip(
        "no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)", allow_module_level=True
    )
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not installed (requirements-dev.txt)"
)
pytest.importorskip("viser", reason="viser is not installed (pip install './shared-motion[viewer]')")

#: Software WebGL (no GPU on CI); the dead proxy: nothing but loopback is reachable.
BROWSER_ARGS = list(HEADLESS_CHROMIUM_ARGS)
VIEWPORT = {"width": 960, "height": 600}
CMU_SCALE = 0.056444  # CMU BVH units -> metres (as scripts/demo.sh imports 01_01)
#: Records the time line's text each time the page changes: the order in which the page saw things.
STATUS_OBSERVER = r"""
window.__status = [];
new MutationObserver(() => {
  const t = document.body ? document.body.innerText : "";
  const m = t.match(/frame (\d+) of (\d+)\) · (\d+) of (\d+) packets sampled/);
  if (m && window.__status[window.__status.length - 1] !== m[0]) window.__status.push(m[0]);
}).observe(document, {subtree: true, childList: true, characterData: true});
"""


class Server:
    """A command serving a page: started, its URL read from stdout, stopped with SIGTERM."""

    def __init__(self, argv: list[str], timeout: float = 90.0) -> None:
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", *argv], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + timeout
        self.url = None
        while self.url is None:
            try:
                line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                self.stop()
                pytest.fail(f"no URL within {timeout} s:\n{''.join(self.output)}")
            if self.proc.poll() is not None and line == "":
                pytest.fail(f"server exited with {self.proc.returncode}:\n{''.join(self.output)}")
            m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
            if m and ("view:" in line or "serve:" in line):
                self.url = m.group(1)
        self.port = int(self.url.rsplit(":", 1)[1].strip("/"))

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)
        self.lines.put("")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                pytest.fail("the server ignored SIGTERM")


def descendants() -> list[int]:
    """Processes whose parent chain reaches this test process."""
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    me, out = os.getpid(), []
    for pid in parent:
        p, seen = parent.get(pid), 0
        while p and p != me and seen < 64:
            p, seen = parent.get(p), seen + 1
        if p == me and (Path(f"/proc/{pid}/stat").exists()):
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if state != "Z":
                out.append(pid)
    return out


@pytest.fixture(scope="module")
def browser() -> Iterator[tuple]:
    """A headless Chromium whose pages reach only 127.0.0.1; yields ``(browser, blocked URLs)``."""
    blocked: list[str] = []
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        yield b, blocked
        b.close()
    for pid in descendants():  # the browser and Playwright's driver are gone
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        assert "chromium" not in cmd and "playwright" not in cmd and "semoco" not in cmd, cmd


def new_page(browser_and_blocked, *, observe: bool = False):
    b, blocked = browser_and_blocked
    context = b.new_context(viewport=VIEWPORT, accept_downloads=True)
    loopback_only(context, blocked)
    if observe:
        context.add_init_script(STATUS_OBSERVER)
    return context, context.new_page()


def text_input(page, label: str):
    """viser's text inputs are not tied to their label element: the input beside the label."""
    return page.locator(
        f"xpath=//label[text()='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    )


def figure_pixels(png: bytes, panel_left: float) -> dict[str, np.ndarray]:
    """``{"left": [n, 2], "right": [n, 2]}`` (x, y) of pixels in the skeleton's left (red) and right (blue)
    colours, in the 3D view left of the control panel and away from the axes gizmo in the corner."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h, w, _ = img.shape
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    keep = np.zeros((h, w), bool)
    keep[:, : int(panel_left) - 10] = True
    keep[h - 100 :, :100] = False  # axes gizmo
    keep[:160, :330] = False  # notifications
    red = (r > 170) & (r - g > 60) & (r - b > 60) & keep
    blue = (b > 150) & (b - r > 60) & (b - g > 20) & keep
    return {"left": np.argwhere(red)[:, ::-1], "right": np.argwhere(blue)[:, ::-1]}


def settled_figures(page, tries: int = 10) -> dict[str, np.ndarray]:
    """The :func:`figure_pixels` of a screenshot once two screenshots 300 ms apart agree (the
    camera's framing of a new scene can still be moving; on a loaded machine it was caught mid-way)."""
    px = figure_pixels(page.screenshot(), panel_left(page))
    for _ in range(tries):
        page.wait_for_timeout(300)
        again = figure_pixels(page.screenshot(), panel_left(page))
        both, both_again = (np.concatenate([p["left"], p["right"]]) for p in (px, again))
        if len(both) and len(both_again) and np.abs(both.mean(0) - both_again.mean(0)).max() < 2:
            return again
        px = again
    return px


def panel_left(page) -> float:
    return page.get_by_text("Playback", exact=True).bounding_box()["x"] - 12


def time_text(page) -> str:
    return page.get_by_text(re.compile(r"\(frame \d+ of \d+\)")).inner_text()


# --- semoco-motion view ------------------------------------------------------------------


def view_clips(tmp_path: Path) -> tuple[Path, Path]:
    """A SOMA77 ``.npz`` and a ``.bvh`` (in the recording's own skeleton when CMU 01_01 is installed)."""
    cmu = ASSIMP_BVH / "01_01.bvh"
    if cmu.exists():  # the real CMU 01_01 walk: retargeted to SOMA77, and in its own skeleton, in metres
        from semoco_motion.canonical import standardize
        from semoco_motion.retarget import get_joint_map, retarget_to_soma77

        source = read_bvh(cmu, scale=CMU_SCALE).slice(0, 240)
        walk, _ = standardize(retarget_to_soma77(source, get_joint_map("cmu"))[0])
        root = source.root_translation.clone()
        root[:, [0, 2]] -= root[0, [0, 2]].clone()  # start at the origin, like the canonical clip
        other = Motion(source.skeleton, source.fps, root, source.local_rotations, source=source.source)
        walk.captions, walk.source = (
            ["retargeted to SOMA77 (beside it: the recording's own skeleton)"],
            "CMU 01_01",
        )
        names = ("cmu_01_01_soma77.npz", "cmu_01_01.bvh")
    else:
        walk, other = random_motion(150, seed=1), random_motion(100, seed=2)
        walk.captions, walk.source = ["a random smooth motion"], "random motion"
        names = ("random.npz", "random.bvh")
    save_motion(walk, tmp_path / names[0])
    write_bvh(other, tmp_path / names[1])
    return tmp_path / names[0], tmp_path / names[1]


def test_view_plays_clips_side_by_side_and_scrubs(tmp_path, browser) -> None:
    npz, bvh = view_clips(tmp_path)
    server = Server(["semoco_motion.cli", "view", str(npz), str(bvh), "--port", str(free_port())])
    try:
        context, page = new_page(browser)
        page.goto(server.url)
        page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
        page.get_by_text(
            re.compile("retargeted to SOMA77|a random smooth motion")
        ).wait_for()  # caption, source
        close = page.locator(
            ".mantine-Notification-closeButton"
        )  # "software WebGL" notice: not part of the view
        if close.count():
            close.first.click()
        page.get_by_text(bvh.name).first.wait_for()
        page.get_by_role("button", name="Pause").click()
        page.get_by_role("button", name="Play").wait_for()
        slider = page.get_by_role("slider")  # the frame slider: back to the start
        slider.focus()
        slider.press("Home")
        page.get_by_text(re.compile(r"\(frame 0 of 240\)|\(frame 0 of 150\)")).wait_for()
        page.wait_for_timeout(700)
        before_text = time_text(page)
        px = settled_figures(page)
        assert len(px["left"]) > 30 and len(px["right"]) > 30, {k: len(v) for k, v in px.items()}
        # the figures stand in the middle of the view, the two clips side by side
        both = np.concatenate([px["left"], px["right"]])
        assert VIEWPORT["width"] * 0.15 < both[:, 0].mean() < panel_left(page) - 80
        assert VIEWPORT["height"] * 0.2 < both[:, 1].mean() < VIEWPORT["height"] * 0.8
        assert both[:, 0].max() - both[:, 0].min() > 80
        # scrub: the time line moves 40 frames on, the pose changes
        for _ in range(40):
            slider.press("ArrowRight")
        page.get_by_text(re.compile(r"\(frame 40 of \d+\)")).wait_for()
        page.wait_for_timeout(700)
        after = page.screenshot()
        moved = figure_pixels(after, panel_left(page))
        a = {tuple(p) for p in np.concatenate([px["left"], px["right"]])}
        b = {tuple(p) for p in np.concatenate([moved["left"], moved["right"]])}
        assert len(a ^ b) > 0.3 * min(len(a), len(b)), (len(a), len(b), len(a ^ b))
        assert time_text(page) != before_text
        if os.environ.get("SEMOCO_VIEWER_SCREENSHOT"):
            Path(os.environ["SEMOCO_VIEWER_SCREENSHOT"]).write_bytes(after)
        context.close()
    finally:
        server.stop()
    assert server.proc.returncode is not None
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", server.port), timeout=1).close()
    assert browser[1] == [], browser[1]


def test_view_refuses_a_missing_file(tmp_path, capsys) -> None:
    from semoco_motion.cli import main

    assert main(["view", str(tmp_path / "nope.npz")]) == 2
    err = capsys.readouterr().err
    assert "nope.npz: no such file" in err and "Traceback" not in err


# --- semoco-generator serve ----------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_generator(tmp_path_factory) -> dict[str, Path]:
    from tests.e2e.viewer_fixtures import build_tiny_generator

    return build_tiny_generator(tmp_path_factory.mktemp("viewer"))


def test_serve_streams_generation_to_the_page(tmp_path, browser, tiny_generator) -> None:
    server = Server(["semoco_generator.cli", "serve", "--model", str(tiny_generator["model"]), "--codec",
                     str(tiny_generator["codec"]), "--predictor", str(tiny_generator["predictor"]),
                     "--corpus", str(tiny_generator["corpus"]), "--port", str(free_port())])  # fmt: skip
    try:
        context, page = new_page(browser, observe=True)
        page.goto(server.url)
        generate = page.get_by_role("button", name="Generate")
        generate.wait_for(timeout=60_000)
        seconds = page.get_by_label("Seconds (0: until EOS)")
        prompt = text_input(page, "Prompt")
        page.wait_for_timeout(300)
        empty = figure_pixels(page.screenshot(), panel_left(page))
        assert len(empty["left"]) + len(empty["right"]) < 10  # no figure yet: the colours are the figure's

        # refusals: a message on the page, and the server keeps serving
        prompt.fill(" ".join(["walk"] * 70))
        generate.click()
        page.get_by_text(
            re.compile(r"Refused: the prompt has 70 tokens; the text encoder reads at most 64")
        ).wait_for()
        prompt.fill("a person jumps in place")
        seconds.fill("100")
        generate.click()
        page.get_by_text(
            re.compile(r"Refused: seconds 100 is 1250 packets; the model produces 2 to \d+")
        ).wait_for()

        # 60 packets (4.8 s): frames reach the page while sampling goes on
        seconds.fill("4.8")
        generate.click()
        page.get_by_text("Done:").wait_for(timeout=120_000)
        seen = [tuple(int(x) for x in re.findall(r"\d+", s)) for s in page.evaluate("window.__status")]
        assert seen, "the time line never showed sampling progress"
        assert any(frame > 0 and k < n for frame, _, k, n in seen), seen
        assert seen[-1][2] == seen[-1][3] == 60
        # playback never ran ahead of what was decoded: after k packets frames 0 .. 4 (k - 15) + 1 are final
        # (one packet of slack: the text may be written just before the next packet's frames are drawn)
        for frame, _, k, n in seen:
            assert k == n or frame <= 4 * (k + 1 - 15) + 1, (frame, k)
        shot = page.screenshot()
        px = figure_pixels(shot, panel_left(page))
        assert len(px["left"]) > 20 and len(px["right"]) > 20, {k: len(v) for k, v in px.items()}

        # the download is a BVH our reader parses: 60 packets = 240 records = 241 frames
        with page.expect_download() as info:
            page.get_by_role("button", name="Download .bvh").click()
        path = tmp_path / info.value.suggested_filename
        info.value.save_as(path)
        assert path.suffix == ".bvh" and read_bvh(path).num_frames == 241

        # a second tab queues behind the first; cancel stops a running request
        context2, page2 = new_page(browser)
        page2.goto(server.url)
        page2.get_by_role("button", name="Generate").wait_for(timeout=60_000)
        seconds.fill("20")
        generate.click()
        page.get_by_text(re.compile(r"Generating|Starting")).wait_for()
        page2.get_by_label("Seconds (0: until EOS)").fill("2")
        page2.get_by_role("button", name="Generate").click()
        page2.get_by_text("Queued: 1 request(s) of other tabs ahead.").wait_for()
        page.get_by_role("button", name="Cancel").click()
        page.get_by_text(re.compile(r"Cancelled after \d+ packets")).wait_for(timeout=60_000)
        page2.get_by_text("Done:").wait_for(timeout=60_000)
        context2.close()

        # the predictor continues a corpus clip, then an uploaded BVH (observed 0.5 s, predicted 2 s)
        page.get_by_role("button", name="Continue").click()
        page.get_by_text(
            re.compile(r"Done: 1 sample\(s\) of 2\.50 s \(continuation of corpus test")
        ).wait_for(timeout=60_000)
        write_bvh(random_motion(150, seed=4), tmp_path / "upload.bvh")
        page.get_by_label("BVH joint map").click()
        page.get_by_role("option", name="none", exact=True).click()
        page.locator("input[type=file]").set_input_files(tmp_path / "upload.bvh")
        page.get_by_text("Read upload.bvh: 150 frames at 50 fps").wait_for(timeout=30_000)
        page.get_by_role("button", name="Continue").click()
        page.get_by_text(re.compile(r"continuation of upload upload\.bvh\); downloads below")).wait_for(
            timeout=60_000
        )
        page.get_by_text("1. input — observed, then what came next").wait_for()
        with page.expect_download() as info:
            page.get_by_role("button", name="Download .bvh").click()
        path = tmp_path / ("continuation-" + info.value.suggested_filename)
        info.value.save_as(path)
        assert read_bvh(path).num_frames == 1 + 4 * (6 + 25)  # observed prefix + continuation
        context.close()
    finally:
        server.stop()
    assert server.proc.returncode is not None
    assert browser[1] == [], browser[1]
