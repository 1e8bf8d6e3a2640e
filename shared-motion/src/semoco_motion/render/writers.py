"""The renderer's animation writers: a GIF through pillow, an MP4 through imageio-ffmpeg's ffmpeg binary.

Each writes the frames a :class:`~semoco_motion.render.scene.Scene` draws to a path it is given
(the caller makes the write atomic).
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from semoco_motion.render.scene import Scene

__all__ = ["ffmpeg_exe", "write_gif", "write_mp4"]


def write_gif(scene: Scene, indices: list[int], path: Path, fps: float) -> None:
    """Quantise every frame to one palette drawn from a sample of frames, so colours
    do not flicker from frame to frame, and let pillow store only what changes.

    The sample frames are drawn twice rather than keeping every RGB frame in memory.
    Frame durations are whole centiseconds (the GIF unit), chosen so the running
    total stays on the clip's clock; above 50 fps some would be 10 ms, which many
    viewers slow down.
    """
    sample = [scene.frame(k) for k in indices[:: max(1, len(indices) // 6)][:6]]
    w, h = sample[0].size
    montage = Image.new("RGB", (w, h * len(sample)))
    for i, im in enumerate(sample):
        montage.paste(im, (0, i * h))
    del sample
    palette = montage.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    ticks = np.round(100.0 * np.arange(len(indices) + 1) / fps).astype(np.int64)
    durations = (10 * np.maximum(np.diff(ticks), 1)).tolist()
    indexed = (scene.frame(k).quantize(palette=palette, dither=Image.Dither.NONE) for k in indices)
    first = next(indexed)
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=indexed,
        duration=durations,
        loop=0,
        optimize=True,
    )


def ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RuntimeError(
            "writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg, "
            "or the semoco-motion[video] extra); or render to .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def write_mp4(
    frames: Iterator[Image.Image], path: Path, fps: float, size: tuple[int, int], ffmpeg: str
) -> None:
    w, h = size
    cmd = [
        ffmpeg, "-hide_banner", "-nostdin", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:.6g}", "-i", "pipe:0",
        "-an", "-c:v", "libx264", "-preset", "medium", "-crf", "20", "-pix_fmt", "yuv420p",
        "-movflags", "+faststart", "-f", "mp4", str(path),
    ]  # fmt: skip
    # stderr goes to a file, not a pipe: a pipe nobody reads while we write could fill and stall ffmpeg
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        assert proc.stdin is not None
        try:
            try:
                for frame in frames:
                    proc.stdin.write(frame.tobytes())
            finally:
                proc.stdin.close()
        except BrokenPipeError:
            pass  # ffmpeg quit early; its exit status and message say why
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        rc = proc.wait()
        if rc != 0:
            err.seek(0)
            message = err.read().decode("utf-8", "replace").strip()[-2000:]
            raise RuntimeError(f"ffmpeg failed writing {path} (exit status {rc}): {message}")
