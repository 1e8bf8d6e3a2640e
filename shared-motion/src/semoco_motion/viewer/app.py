"""The viewer's server: one :class:`Session` per browser tab, each with its own clips, controls and playback.

Scene (viser's default axes are z up; the project's motion is y up with the
character facing +Z): a point ``(x, y, z)`` is drawn at ``(x, -z, y)``, a
rotation about +x that keeps the handedness, so the floor is viser's xy plane.
Clips stand side by side 1.2 m apart along x, each with a label (its source)
above its root; the controls panel lists each clip's caption and source.

Playback runs on the server, 30 updates a second per tab: a clock advanced
by the speed picks the frame; a clip shorter than the timeline holds its last
pose; a clip that is still growing (``ViewClip.finished`` false) holds the
clock at its last decoded frame, so playback never outruns generation. The
timeline slider follows the clock and moves it when dragged. The camera
follows the clips' mean root (keeping the user's orbit) or stays put.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from semoco_motion.errors import MotionInputError
from semoco_motion.viewer.clips import ViewClip

SPACING = 1.2  # metres between clips standing side by side
VIEW_SHIFT = 0.7  # metres the camera looks to the clips' left on screen, away from the control panel
TICK_S = 1.0 / 30.0
#: For this long after the camera is placed, a camera state the browser reports that differs from the
#: one set (a report it sent before it applied the placement) is overwritten again: otherwise the stale
#: report wins and the clips stand under the control panel (seen on a loaded machine).
CAMERA_SETTLE_S = 2.0
SPEEDS = ("0.25", "0.5", "1", "1.5", "2")


def import_viser():
    """viser, or a user error saying how to install the optional extra."""
    try:
        import viser
    except ImportError:
        raise MotionInputError(
            "the 3D viewer needs viser: pip install './shared-motion[viewer]' (or pip install viser)"
        ) from None
    return viser


def to_scene(points: np.ndarray) -> np.ndarray:
    """Project coordinates ``[..., 3]`` (y up) -> viser's (z up): ``(x, y, z) -> (x, -z, y)``."""
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


def _short(source: str) -> str:
    """A file's name for the label above a figure (the panel shows the full source)."""
    return source.rsplit("/", 1)[-1]


class Session:
    """One browser tab: its clips, playback controls, scene nodes and playback thread.

    ``extra_gui(session)`` (from :class:`MotionViewer`) adds controls above
    the playback panel (the generator's prompt box).
    """

    def __init__(self, viewer: MotionViewer, client, clips: Sequence[ViewClip]) -> None:
        self.viewer, self.client = viewer, client
        self.clips: list[ViewClip] = []
        self._nodes: list[tuple] = []
        self._lock = threading.RLock()
        self.playing = True
        self.clock = 0.0  # position in the timeline, in frames (a float: speeds below 1)
        self.shown_frame = -1
        self.status_suffix = ""
        self.close_hooks: list[Callable[[], None]] = []
        self.panel = None  # what ``extra_gui`` attaches (the generator's panel)
        self._alive = True
        self._dirty = True
        self._camera_pose: tuple[np.ndarray, np.ndarray] | None = None  # (position, look_at) last set
        self._camera_settle_until = 0.0
        gui = client.gui
        if viewer.extra_gui is not None:
            viewer.extra_gui(self)
        with gui.add_folder("Playback"):
            self.play_button = gui.add_button("Pause")
            self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1")
            self.timeline = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
            self.follow = gui.add_checkbox("Camera follows root", initial_value=True)
            self.time_text = gui.add_markdown("")
        self.clip_text = gui.add_markdown("")
        self.play_button.on_click(lambda _e: self.set_playing(not self.playing))
        self.timeline.on_update(self._scrubbed)
        client.scene.add_grid("/floor", width=40.0, height=40.0, cell_size=0.5, section_size=1.0)
        self.set_clips(clips)
        self._thread = threading.Thread(
            target=self._run, name=f"viewer-client-{client.client_id}", daemon=True
        )
        self._thread.start()

    # --- clips -------------------------------------------------------------------------

    def set_clips(self, clips: Sequence[ViewClip]) -> None:
        """Show these clips (replacing the current ones) from the start of the timeline."""
        with self._lock:
            for handles in self._nodes:
                for h in handles:
                    if h is not None:
                        h.remove()
            self.clips, self._nodes = list(clips), [(None, None)] * len(clips)
            self.clock, self.shown_frame, self._dirty = 0.0, -1, True
            self._update_clip_text()

    def _update_clip_text(self) -> None:
        lines = [
            f"**{i + 1}. {c.source or 'clip'}**" + (f" — {c.caption}" if c.caption else "")
            for i, c in enumerate(self.clips)
        ]
        self.clip_text.content = "  \n".join(lines) or "_no clips_"

    def offset(self, index: int) -> np.ndarray:
        """Scene offset of clip ``index`` (side by side along x, centred)."""
        return np.array([(index - (len(self.clips) - 1) / 2) * SPACING, 0.0, 0.0], np.float32)

    # --- controls ----------------------------------------------------------------------

    def set_playing(self, playing: bool) -> None:
        self.playing = bool(playing)
        self.play_button.label = "Pause" if self.playing else "Play"

    def _scrubbed(self, event) -> None:
        if event.client is None:  # our own update of the slider
            return
        with self._lock:
            self.clock = float(self.timeline.value)
            self._dirty = True

    @property
    def fps(self) -> float:
        return self.clips[0].fps if self.clips else 30.0

    def timeline_frames(self) -> int:
        """Frames of the timeline: the longest clip (the frames decoded so far, or expected)."""
        return max([max(c.num_frames, c.expected_frames or 0) for c in self.clips] or [1])

    def playable_frames(self) -> int:
        """Frames the clock may reach: up to the last decoded frame of any clip still growing."""
        growing = [c.num_frames for c in self.clips if not c.finished]
        longest = max([c.num_frames for c in self.clips] or [0])
        return min(growing) if growing else longest

    # --- playback ----------------------------------------------------------------------

    def _run(self) -> None:
        last = time.perf_counter()
        while self._alive:
            now = time.perf_counter()
            dt, last = now - last, now
            try:
                self.tick(dt)
            except Exception as e:  # a closed connection ends the thread; anything else is a bug to show
                if self._alive:
                    print(f"viewer: playback of client {self.client.client_id} stopped: {e!r}", flush=True)
                return
            time.sleep(max(0.0, TICK_S - (time.perf_counter() - now)))

    def tick(self, dt: float) -> None:
        """Advance the clock by ``dt`` seconds (when playing) and draw the frame it points at."""
        with self._lock:
            if not self.clips:
                return
            playable = self.playable_frames()
            if playable == 0:
                return
            if self.playing:
                self.clock += dt * float(self.speed.value) * self.fps
            frame = int(self.clock)
            if frame >= playable:
                if all(c.finished for c in self.clips):
                    self.clock, frame = 0.0, 0  # loop
                else:
                    frame = playable - 1  # wait for generation
                    self.clock = float(frame)
            if self._camera_placed and time.perf_counter() < self._camera_settle_until:
                self._keep_camera()
            if frame == self.shown_frame and not self._dirty and self._camera_placed:
                return  # (until the camera is placed, every tick tries again)
            self._draw(frame)

    def _draw(self, frame: int) -> None:
        scene = self.client.scene
        roots = []
        with self.client.atomic():
            for i, clip in enumerate(self.clips):
                if clip.num_frames == 0:
                    continue
                f = min(frame, clip.num_frames - 1)
                points = to_scene(clip.segments(f)) + self.offset(i)
                root = to_scene(clip.frame(f)[0]) + self.offset(i)
                roots.append(root)
                lines, label = self._nodes[i]
                if lines is None:
                    lines = scene.add_line_segments(f"/clip{i}/bones", points, clip.colors, thickness=0.03)
                    label = scene.add_label(
                        f"/clip{i}/label", _short(clip.source) or f"clip {i + 1}", position=root
                    )
                    self._nodes[i] = (lines, label)
                else:
                    lines.points = points
                label.position = root + np.array([0.0, 0.0, 1.25], np.float32)
            frames = self.timeline_frames()
            if self.timeline.max != frames - 1:
                self.timeline.max = max(1, frames - 1)
            self.timeline.value = min(frame, self.timeline.max)
            self.time_text.content = f"{frame / self.fps:.2f} s / {frames / self.fps:.2f} s (frame {frame} of {frames}){self.status_suffix}"
            if roots and not self._camera_placed:
                self._place_camera(np.mean(roots, axis=0))
            elif roots and self.follow.value:
                self._follow(np.mean(roots, axis=0))
        self.shown_frame, self._dirty = frame, False
        self.viewer.notify_drawn(self, frame)

    def _place_camera(self, root: np.ndarray) -> None:
        """Start 4.2 m in front of the clips (which start facing the camera), eyes at 1.5 m; looking 0.7 m to
        their left on screen so that the control panel (top right) does not cover them."""
        position = np.array([root[0] + VIEW_SHIFT, root[1] - 4.2, 1.5])
        look_at = np.array([root[0] + VIEW_SHIFT, root[1], 0.9])
        try:
            self._set_camera(position, look_at)
        except AssertionError:  # the browser has not reported its camera yet: next frame
            return
        self._camera_settle_until = time.perf_counter() + CAMERA_SETTLE_S

    @property
    def _camera_placed(self) -> bool:
        return self._camera_pose is not None

    def _set_camera(self, position: np.ndarray, look_at: np.ndarray) -> None:
        camera = self.client.camera
        camera.position = position  # viser moves look_at with it: set look_at after
        camera.look_at = look_at
        self._camera_pose = (position, look_at)

    def _keep_camera(self) -> None:
        """Set the last camera pose again if the browser reported another one since (see CAMERA_SETTLE_S)."""
        camera = self.client.camera
        position, look_at = self._camera_pose
        if np.abs(np.asarray(camera.position) - position).max() > 0.05 or (
            np.abs(np.asarray(camera.look_at) - look_at).max() > 0.05
        ):
            self._set_camera(position, look_at)

    def _follow(self, root: np.ndarray) -> None:
        camera = self.client.camera
        try:
            look_at = np.asarray(camera.look_at)
        except AssertionError:  # the browser has not reported its camera yet
            return
        target = np.array([root[0] + VIEW_SHIFT, root[1], 0.9])
        if np.abs(target - look_at).max() > 1e-3:
            camera.position = np.asarray(camera.position) + (target - look_at)
            self._camera_pose = (np.asarray(camera.position), target)

    def set_status(self, suffix: str) -> None:
        """Text appended to the time line; written by the playback thread after the next frame it draws."""
        with self._lock:
            self.status_suffix, self._dirty = suffix, True

    @property
    def alive(self) -> bool:
        return self._alive

    def close(self) -> None:
        self._alive = False
        for hook in self.close_hooks:
            hook()


class MotionViewer:
    """A viser server showing ``clips`` to every tab that connects (``url`` is printed by the CLIs).

    Args:
        clips: what every new tab shows first.
        host, port: where to listen (loopback by default; port 0 picks a free one).
        extra_gui: ``extra_gui(session)`` adds controls to each tab's panel.
        title: the page's title in the panel.
    """

    def __init__(
        self,
        clips: Sequence[ViewClip],
        host: str = "127.0.0.1",
        port: int = 8080,
        *,
        extra_gui: Callable[[Session], None] | None = None,
        title: str = "SeMoCo viewer",
    ) -> None:
        viser = import_viser()
        self.clips = list(clips)
        self.extra_gui = extra_gui
        self.sessions: dict[int, Session] = {}
        self.drawn_hooks: list[Callable[[Session, int], None]] = []
        try:
            self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        except OSError as e:
            raise MotionInputError(f"cannot listen on {host}:{port} ({e.strerror or e})") from None
        self.server.gui.configure_theme(
            control_width="large", dark_mode=False, show_logo=False, show_share_button=False
        )
        self.server.initial_camera.position = (0.0, -2.8, 1.4)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.9)
        self.server.initial_camera.fov = np.radians(45.0)  # viser's 75 degrees makes a figure small
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.server.get_port()}/"

    def _connect(self, client) -> None:
        self.sessions[client.client_id] = Session(self, client, self.clips)

    def _disconnect(self, client) -> None:
        session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    def notify_drawn(self, session: Session, frame: int) -> None:
        for hook in self.drawn_hooks:
            hook(session, frame)

    def stop(self) -> None:
        for s in list(self.sessions.values()):
            s.close()
        self.server.stop()


def serve_forever(viewer: MotionViewer) -> None:
    """Block until Ctrl-C or SIGTERM, then stop the server."""
    import signal

    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        viewer.stop()
