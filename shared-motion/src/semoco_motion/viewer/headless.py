"""Driving the viewer's page from a headless Chromium (the browser tests, the serve benchmark).

The page draws with WebGL: without a GPU, Chromium needs its software rasteriser
(SwiftShader through ANGLE). The dead proxy keeps every request but loopback
from leaving the machine, so that a page that tried to load something from the
network would fail instead of quietly depending on it.
"""

from __future__ import annotations

import shutil

#: Chromium flags: software WebGL (no GPU), no sandbox (containers), nothing but loopback reachable.
HEADLESS_CHROMIUM_ARGS: tuple[str, ...] = (
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--proxy-server=http://127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>;127.0.0.1",
)


def find_chromium() -> str | None:
    """The system's Chromium (``chromium`` or ``chromium-browser`` on PATH), or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


__all__ = ["HEADLESS_CHROMIUM_ARGS", "find_chromium"]
