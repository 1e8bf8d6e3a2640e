"""Driving the viewer's page from a headless Chromium (the browser tests, the serve benchmark).

The page draws with WebGL: without a GPU, Chromium needs its software rasteriser
(SwiftShader through ANGLE). The dead proxy keeps every request but loopback
from leaving the machine, so that a page that tried to load something from the
network would fail instead of quietly depending on it.
"""

from __future__ import annotations

import shutil
import socket
from typing import Any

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


#: URL prefixes a page may load: the local server and what the page makes itself.
LOOPBACK_PREFIXES: tuple[str, ...] = ("http://127.0.0.1:", "ws://127.0.0.1:", "data:", "blob:")


def loopback_only(context: Any, blocked: list[str] | None = None) -> None:
    """Abort every request of a Playwright browser ``context`` but :data:`LOOPBACK_PREFIXES`,
    appending each aborted URL to ``blocked`` when given (a page must load nothing from the network)."""

    def route(r: Any) -> None:
        url = r.request.url
        if url.startswith(LOOPBACK_PREFIXES):
            r.continue_()
        else:
            if blocked is not None:
                blocked.append(url)
            r.abort()

    context.route("**/*", route)


def free_port() -> int:
    """A loopback TCP port that was free a moment ago (for a server the caller starts next)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


__all__ = ["HEADLESS_CHROMIUM_ARGS", "LOOPBACK_PREFIXES", "find_chromium", "free_port", "loopback_only"]
