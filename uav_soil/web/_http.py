"""The view's HTTP pieces that hold no flight state: the address flag, the page's assets,
one connected page's bounded queue, and the JSON error every route answers with."""

from __future__ import annotations

import asyncio
from collections import deque
from importlib import resources

from aiohttp import web

from uav_soil.errors import ConfigError

__all__ = ["parse_web_address"]

_LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
          ".svg": "image/svg+xml"}


def parse_web_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); the host defaults to 127.0.0.1, port 0 picks one."""
    host, sep, port_text = str(text).strip().rpartition(":")
    if not sep:
        host = "127.0.0.1"
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError as exc:
        raise ConfigError(f"--web {text!r}: use [HOST:]PORT, e.g. 8080 or 0.0.0.0:0") from exc
    if not 0 <= port <= 65535:
        raise ConfigError(f"--web {text!r}: port must be in 0..65535")
    return host, port


def _assets() -> dict[str, tuple[bytes, str]]:
    root = resources.files("uav_soil.web") / "static"
    out: dict[str, tuple[bytes, str]] = {}
    for item in root.iterdir():
        suffix = "." + item.name.rpartition(".")[2]
        if item.is_file() and suffix in _TYPES:
            out[item.name] = (item.read_bytes(), _TYPES[suffix])
    return out


class _Page:
    """One connected page: its own bounded queue, drained by its sender. A page that fell
    so far behind that its queue overflowed (oldest dropped, counted) is sent a fresh
    snapshot next, so it never shows a flight with steps missing."""

    def __init__(self, ws: web.WebSocketResponse, size: int, control: bool) -> None:
        self.ws = ws
        self.control = control
        self.queue: deque[str] = deque(maxlen=size)
        self.wake = asyncio.Event()
        self.dropped = 0
        self.resync = False

    def put(self, data: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
            self.resync = True
        self.queue.append(data)
        self.wake.set()


def _error(status: int, text: str) -> web.Response:
    return web.json_response({"error": text, "accepted": False}, status=status)
