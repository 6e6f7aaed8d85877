"""The camera's image server: stdlib ``http.server`` on loopback, in a daemon thread.

``GET /<sysid>/<index>.png`` returns a captured image; ``GET /`` (or ``/<sysid>/``) a JSON list
of what is stored. The store is bounded (oldest images are dropped) and thread-safe, since
the asyncio loop writes while the server thread reads.
"""

from __future__ import annotations

import json
import re
import threading
from collections import OrderedDict
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from sim_vehicle.errors import LinkError

__all__ = ["ImageServer", "ImageStore"]

_PATH = re.compile(r"^/(\d{1,3})/(\d{1,9})\.png$")
_LIST = re.compile(r"^/(?:(\d{1,3})/?)?$")


class ImageStore:
    """Captured PNGs by (sysid, image_index): at most ``capacity`` images and ``max_bytes`` in
    all; the oldest go first (their URLs then answer 404)."""

    def __init__(self, capacity: int = 20_000, max_bytes: int = 256 * 1024 * 1024) -> None:
        self._lock = threading.Lock()
        self._images: OrderedDict[tuple[int, int], bytes] = OrderedDict()
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._bytes = 0

    def put(self, sysid: int, index: int, png: bytes) -> None:
        with self._lock:
            old = self._images.pop((sysid, index), None)
            self._bytes -= len(old) if old is not None else 0
            self._images[(sysid, index)] = png
            self._bytes += len(png)
            while len(self._images) > 1 and (len(self._images) > self.capacity
                                              or self._bytes > self.max_bytes):
                _, dropped = self._images.popitem(last=False)
                self._bytes -= len(dropped)

    def get(self, sysid: int, index: int) -> bytes | None:
        with self._lock:
            return self._images.get((sysid, index))

    def keys(self, sysid: int | None = None) -> list[tuple[int, int]]:
        with self._lock:
            return [k for k in self._images if sysid is None or k[0] == sysid]


class _Handler(BaseHTTPRequestHandler):
    server: _Server

    def do_GET(self) -> None:
        store = self.server.store
        m = _PATH.match(self.path.split("?", 1)[0])
        if m:
            png = store.get(int(m.group(1)), int(m.group(2)))
            if png is None:
                self.send_error(404, "no such image")
                return
            self._reply(200, "image/png", png)
            return
        m = _LIST.match(self.path.split("?", 1)[0])
        if m:
            sysid = int(m.group(1)) if m.group(1) else None
            body = json.dumps([f"/{s}/{i}.png" for s, i in store.keys(sysid)]).encode()
            self._reply(200, "application/json", body)
            return
        self.send_error(404)

    def _reply(self, code: int, ctype: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: object) -> None:
        return  # stdout carries the ready line; keep it clean


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    store: ImageStore


class ImageServer:
    """Serves an :class:`ImageStore` on ``host:port`` (0 = a free port) until :meth:`close`."""

    def __init__(self, store: ImageStore, host: str = "127.0.0.1", port: int = 0) -> None:
        try:
            self._httpd = _Server((host, port), _Handler)
        except OSError as exc:
            raise LinkError(f"cannot serve images on {host}:{port}: {exc}") from exc
        self._httpd.store = store
        addr = self._httpd.server_address
        self.host, self.port = str(addr[0]), int(addr[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        kwargs={"poll_interval": 0.2},
                                        name="sim-vehicle-http", daemon=True)
        self._thread.start()

    @property
    def base_url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=2.0)
