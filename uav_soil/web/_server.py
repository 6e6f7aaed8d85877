"""The mission view's HTTP + WebSocket server (aiohttp), run in the agent's own event loop.

The flight side never waits on a page: the ``EventLog`` subscriber only appends to one
bounded deque; a broadcaster task encodes each message once and hands it to every page's
own bounded deque (drop-oldest, counted); a sender task per page drains it. Telemetry is
sampled beside the decision loop (like the MQTT bridge's), never from inside it.

Routes: ``/`` the page, ``/static/*`` its assets, ``/ws`` the live stream, ``GET /api/state``,
``POST /api/command``, ``/api/image/{index}.png`` (``?kind=mask`` for the soil mask) and
``/api/soilmap.png`` (simulation only), ``/api/basemap.png`` (``--basemap``, once home is
known: it is placed by lat/lon in the vehicle's own frame). Commands need the per-run token.
Every error, the server's own (404, 405, 413) included, is a JSON object with ``error``.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import math
import secrets
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from aiohttp import WSMsgType, web

from uav_soil.errors import ConfigError
from uav_soil.records._events import json_safe
from uav_soil.web._http import _LOOPBACK, _assets, _error, _Page, parse_web_address
from uav_soil.web._images import CaptureImages, soilmap_extent, soilmap_png
from uav_soil.web._state import ViewState, cells_info

if TYPE_CHECKING:
    from uav_soil.field.basemap import Basemap, PlacedBasemap
    from uav_soil.flight._flight import Control
    from uav_soil.records._events import EventLog

__all__ = ["COMMANDS", "WebServer"]

COMMANDS = ("pause", "resume", "abort")
_LINGER_S = 2.0
"""After the flight, how long the view may stay up for the pages' last requests."""
_QUIET_S = 0.3
"""...and how long without a request ends that wait."""


class WebServer:
    """The mission view, an async context manager: ``async with WebServer(...) as web:``.

    Live: pass ``events`` (the flight's ``EventLog``) and ``control``; set ``flight`` (the
    agent's flight: ``v`` vehicle, ``phase``, ``stats``, ``pl`` planner), ``bridge`` (MQTT)
    and ``sim_world`` once they exist. Replay: pass ``replay`` (the timeline) instead.
    """

    def __init__(self, address: str, state: ViewState, *, events: EventLog | None = None,
                 control: Control | None = None, replay: dict[str, Any] | None = None,
                 token: str | None = None, telemetry_hz: float = 10.0, queue_size: int = 256,
                 images: Callable[[int, str], bytes | None] | None = None,
                 soilmap: Callable[[], tuple[bytes, dict[str, float]] | None] | None = None,
                 final_state: ViewState | None = None, basemap: Basemap | None = None,
                 placed_basemap: PlacedBasemap | None = None) -> None:
        self.host, self.port = parse_web_address(address)
        self.state = state
        self.events = events
        self.control = control
        self.replay = replay
        self.final_state = final_state
        """A replay's state at its end (``GET /api/state``); live: None, ``state`` is."""
        self.token = token or secrets.token_urlsafe(16)
        self.telemetry_period_s = 1.0 / telemetry_hz
        self.queue_size = queue_size
        self.flight: Any = None
        """The agent's flight, once it exists (telemetry, phase, latest capture)."""
        self.bridge: Any = None
        """The MQTT bridge, when there is one (its health is shown)."""
        self.sim_world: Any = None
        """The simulator's world (the true soil map layer)."""
        self._images_fn = images
        self._soilmap_fn = soilmap
        self.basemap = basemap
        """The operator's map, placed when the vehicle's home is known (live)."""
        self.placed_basemap = placed_basemap
        """The basemap in the local frame (a replay passes it placed)."""
        self.basemap_error: str | None = None
        """Why the basemap could not be placed (shown in the page's log)."""
        self._cells_sent = False
        self._last_request = 0.0
        self._in_flight = 0
        self._pending: deque[dict[str, Any]] = deque(maxlen=4 * queue_size)
        self._wake = asyncio.Event()
        self._pages: set[_Page] = set()
        self._captures = CaptureImages()
        self._soilmap: tuple[bytes, dict[str, float]] | None = None
        self._assets = _assets()
        self._runner: web.AppRunner | None = None
        self._tg: asyncio.TaskGroup | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._t0 = time.monotonic()
        self.dropped = 0
        """Messages dropped for slow pages (oldest first), all pages together."""
        self.sent = 0
        self.commands: list[str] = []

    # -- addresses --------------------------------------------------------------------------

    @property
    def base_url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def url(self) -> str:
        """The page with the token: whoever has it may pause, resume and abort."""
        return f"{self.base_url}?token={self.token}" if self.control is not None \
            else self.base_url

    @property
    def pages(self) -> int:
        return len(self._pages)

    # -- flight side (never blocks) ---------------------------------------------------------

    def _on_event(self, rec: dict[str, Any]) -> None:
        msg: dict[str, Any] = {"type": "ev", "rec": rec}
        kind = rec.get("event")
        if kind == "step":
            rec = dict(rec)
            self._keep_capture(rec)
            if rec.get("found"):
                rec["geo"] = self._geo(rec.get("capture") or {})
            msg["rec"] = rec
        elif kind == "sim_started" and self.sim_world is not None:
            msg["soilmap"] = soilmap_extent(self.sim_world)
        elif kind == "cell_start" and not self._cells_sent:
            # the plan the agent flies, in its own frame (not re-planned here)
            plan = getattr(getattr(self.flight, "sampling", None), "plan", None)
            if plan is not None:
                msg["cells"] = cells_info(plan)
                self._cells_sent = True
        elif kind == "home" and self.basemap is not None and self.placed_basemap is None \
                and self._tg is not None:
            self._tasks.append(self._tg.create_task(self._place_basemap(rec),
                                                    name="web-basemap"))
        self.publish(msg)

    async def _place_basemap(self, home: dict[str, Any]) -> None:
        from uav_soil.field.basemap import frame_of_home_event, place

        assert self.basemap is not None
        try:
            frame = frame_of_home_event(home)
            placed = await asyncio.to_thread(place, self.basemap, frame)
        except Exception as exc:  # a picture must never stop the view (or the flight)
            self.basemap_error = str(exc)
            print(f"uav-soil: basemap not shown: {exc}", file=sys.stderr, flush=True)
            self.publish({"type": "ev", "rec": {"event": "basemap_error", "error": str(exc),
                                                "t_rel_s": None}})
            return
        self.placed_basemap = placed
        self.publish({"type": "basemap", "basemap": placed.extent()})

    def publish(self, msg: dict[str, Any]) -> None:
        """Queue a message for the state and every page (drop-oldest, counted)."""
        if len(self._pending) == self._pending.maxlen:
            self.dropped += 1
        self._pending.append(msg)
        self._wake.set()

    def _keep_capture(self, rec: dict[str, Any]) -> None:
        fl = self.flight
        cap = getattr(getattr(fl, "stats", None), "last_capture", None)
        index = (rec.get("capture") or {}).get("index")
        if cap is None or index is None or cap.index != index:
            return
        self._captures.add(int(index), cap.image)  # a reference: encoded when a page asks

    def _geo(self, cap: dict[str, Any]) -> dict[str, float] | None:
        frame: Any = getattr(getattr(self.flight, "v", None), "frame", None)
        if frame is None:
            return None
        try:
            g = frame.to_geodetic(float(cap["north_m"]), float(cap["east_m"]), 0.0)
        except (AttributeError, KeyError, TypeError, ValueError):
            return None
        return {"lat": g.lat_deg, "lon": g.lon_deg}

    def _telemetry(self) -> dict[str, Any] | None:
        fl = self.flight
        v = getattr(fl, "v", None)
        if v is None:
            return None
        tel = v.tel
        now = time.monotonic()
        hb = v.last_heartbeat
        link: dict[str, Any] = {
            "state": v.state.value, "heartbeat_age_s": (now - hb) if hb else None,
            "lost": v.link_lost_since is not None, "received": v.link.received,
            "bad": v.link.bad}
        b = self.bridge
        mqtt = None if b is None else {"connected": b.connected, "dropped": b.dropped,
                                       "published": b.published}
        return {"type": "tel", "t": round(now - self._t0, 3), "t_wall": time.time(),
                "north_m": tel.north_m, "east_m": tel.east_m, "height_m": tel.height_m,
                "yaw_deg": tel.yaw_deg, "lat": tel.lat_deg, "lon": tel.lon_deg,
                "mode": tel.mode.value, "armed": tel.armed, "battery_pct": tel.battery_pct,
                "speed_m_s": math.hypot(tel.vn_m_s, tel.ve_m_s), "phase": fl.phase,
                "step": fl.stats.steps, "paused": bool(getattr(self.control, "paused", False)),
                "link": link, "mqtt": mqtt,
                "web": {"pages": len(self._pages), "dropped": self.dropped}}

    async def _telemetry_loop(self) -> None:
        period = self.telemetry_period_s
        next_t = time.monotonic()
        while True:
            msg = self._telemetry()
            if msg is not None:
                self.publish(msg)
            # a fixed schedule (no drift); a late loop skips samples rather than bunching
            next_t = max(next_t + period, time.monotonic() - period)
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    async def _broadcaster(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._pending:
                # the state and the pages take each message at the same moment, so a
                # snapshot (state) plus what follows it (queue) is never missing or twice
                msg = self._pending.popleft()
                self.state.apply(msg)
                if "soilmap" in msg:
                    self.state.soilmap = msg["soilmap"]
                data = json.dumps(json_safe(msg))
                for page in list(self._pages):
                    page.put(data)
            await asyncio.sleep(0)

    # -- network side -----------------------------------------------------------------------

    async def __aenter__(self) -> WebServer:
        app = web.Application(client_max_size=64 * 1024,
                              middlewares=[self._json_errors, self._loopback_only])
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/state", self._api_state)
        app.router.add_post("/api/command", self._api_command)
        app.router.add_get("/api/image/{index}.png", self._image)
        app.router.add_get("/api/soilmap.png", self._soilmap_png)
        app.router.add_get("/api/basemap.png", self._basemap_png)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            raise ConfigError(f"--web {self.host}:{self.port}: cannot listen: "
                              f"{exc.strerror or exc}") from exc
        self.port = int(self._runner.addresses[0][1])
        if self.events is not None:
            self.events.subscribe(self._on_event)
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._tasks.append(self._tg.create_task(self._broadcaster(), name="web-broadcaster"))
        if self.replay is None:
            self._tasks.append(self._tg.create_task(self._telemetry_loop(),
                                                    name="web-telemetry"))
        return self

    async def __aexit__(self, *exc: object) -> None:
        # Let the last messages (the end of the flight) reach the pages, and the pages fetch
        # what they show of it (the last capture's image), bounded: until the queues are
        # empty and no request came for _QUIET_S, at most _LINGER_S.
        self.publish_final()
        end = time.monotonic() + _LINGER_S
        while time.monotonic() < end and (
                self._pending or any(p.queue for p in self._pages) or self._in_flight or
                (self._pages and time.monotonic() - self._last_request < _QUIET_S)):
            await asyncio.sleep(0.02)
        for t in self._tasks:
            t.cancel()
        assert self._tg is not None
        with contextlib.suppress(asyncio.CancelledError):
            await self._tg.__aexit__(None, None, None)
        for page in list(self._pages):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(page.ws.close(), 0.5)
        assert self._runner is not None
        await self._runner.cleanup()

    def publish_final(self) -> None:
        msg = self._telemetry()
        if msg is not None:
            self.publish(msg)

    @web.middleware
    async def _json_errors(self, request: web.Request, handler: Any) -> web.StreamResponse:
        """aiohttp's own refusals (no such route, wrong method, a body too large) as JSON,
        like the API's."""
        counted = request.path != "/ws"  # a page's stream lasts as long as the page
        if counted:
            self._last_request = time.monotonic()
            self._in_flight += 1
        try:
            resp: web.StreamResponse = await handler(request)
        except web.HTTPException as exc:
            if exc.status < 400:
                raise
            text = exc.text if exc.text and not exc.text.startswith(f"{exc.status}:") \
                else exc.reason
            out = _error(exc.status, text or exc.reason)
            for h in ("Allow",):
                if h in exc.headers:
                    out.headers[h] = exc.headers[h]
            return out
        finally:
            if counted:
                self._in_flight -= 1
        return resp

    @web.middleware
    async def _loopback_only(self, request: web.Request, handler: Any) -> web.StreamResponse:
        """Bound to loopback, answer only requests addressed to loopback: a web page
        elsewhere cannot read the flight through a DNS name rebound to 127.0.0.1."""
        if self.host in _LOOPBACK:
            host = request.host.rsplit(":", 1)[0] if not request.host.endswith("]") \
                else request.host
            if host.strip("[]") not in _LOOPBACK:
                return _error(421, "this view answers only at its loopback address")
        resp: web.StreamResponse = await handler(request)
        return resp

    def _authorised(self, token: Any) -> bool:
        return isinstance(token, str) and hmac.compare_digest(token.encode(),
                                                              self.token.encode())

    async def _index(self, request: web.Request) -> web.Response:
        body, ctype = self._assets["index.html"]
        return web.Response(body=body, content_type=ctype, charset="utf-8",
                            headers={"Cache-Control": "no-store"})

    async def _static(self, request: web.Request) -> web.Response:
        item = self._assets.get(request.match_info["name"])
        if item is None or item[1] == "text/html":
            raise web.HTTPNotFound(text="no such asset")
        return web.Response(body=item[0], content_type=item[1], charset="utf-8")

    def _hello(self, control: bool) -> dict[str, Any]:
        snap = self.state.snapshot()
        snap.update(type="init", control=control and self.control is not None,
                    soilmap=self.state.soilmap, replay=self.replay,
                    basemap=self.placed_basemap.extent() if self.placed_basemap else None,
                    server_t=round(time.monotonic() - self._t0, 3))
        return snap

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=64 * 1024)
        await ws.prepare(request)
        page = _Page(ws, self.queue_size, self._authorised(request.query.get("token")))
        page.put(json.dumps(json_safe(self._hello(page.control))))
        self._pages.add(page)
        sender = asyncio.create_task(self._send(page), name="web-page-sender")
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT and msg.data == "ping":
                    page.put(json.dumps({"type": "pong", "t_wall": time.time()}))
        finally:
            self._pages.discard(page)
            self.dropped += page.dropped
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
        return ws

    async def _send(self, page: _Page) -> None:
        with contextlib.suppress(ConnectionError, RuntimeError):
            while not page.ws.closed:
                await page.wake.wait()
                page.wake.clear()
                while page.queue:
                    if page.resync:
                        page.resync = False
                        page.queue.clear()
                        page.queue.append(json.dumps(json_safe(self._hello(page.control))))
                    await page.ws.send_str(page.queue.popleft())
                    self.sent += 1

    async def _api_state(self, request: web.Request) -> web.Response:
        out = (self.final_state or self.state).api_state()
        out["pages"] = len(self._pages)
        out["dropped"] = self.dropped + sum(p.dropped for p in self._pages)
        out["paused"] = bool(getattr(self.control, "paused", False))
        return web.json_response(json_safe(out))

    async def _api_command(self, request: web.Request) -> web.Response:
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            return _error(400, "the body must be JSON: {\"command\": ..., \"token\": ...}")
        if not isinstance(body, dict):
            return _error(400, "the body must be a JSON object")
        c = self.control
        if c is None:
            return _error(409, "this is a replay: there is no flight to command")
        if not self._authorised(body.get("token")):
            return _error(403, "refused: this needs the per-run token from the agent's URL")
        cmd = body.get("command")
        if cmd not in COMMANDS:
            return _error(400, f"unknown command {cmd!r}; use one of {', '.join(COMMANDS)}")
        if self.state.status is not None:
            return _error(409, f"the flight has ended ({self.state.status})")
        if cmd == "abort":
            c.abort.set()
        elif cmd == "pause":
            c.paused = True
        else:
            c.paused = False
        self.commands.append(cmd)
        if self.events is not None:
            self.events.emit("web_command", command=cmd, accepted=True)
        return web.json_response({"command": cmd, "accepted": True})

    async def _image(self, request: web.Request) -> web.Response:
        try:
            index = int(request.match_info["index"])
        except ValueError:
            raise web.HTTPBadRequest(text="the image index must be an integer") from None
        kind = request.query.get("kind", "image")
        if kind not in ("image", "mask"):
            raise web.HTTPBadRequest(text="kind must be image or mask")
        data = self._captures.cached(index, kind)
        if data is None:
            data = await asyncio.to_thread(self._encode_image, index, kind)
            if data is None:
                raise web.HTTPNotFound(text=f"no image {index}")
        return web.Response(body=data, content_type="image/png",
                            headers={"Cache-Control": "max-age=3600"})

    def _encode_image(self, index: int, kind: str) -> bytes | None:
        if self._images_fn is not None:
            data = self._images_fn(index, kind)
            if data is not None:
                self._captures.remember(index, kind, data)
            return data
        pl = getattr(self.flight, "pl", None)
        return self._captures.encode(index, kind, pl.binary if pl is not None else None)

    async def _soilmap_png(self, request: web.Request) -> web.Response:
        if self._soilmap is None:
            if self._soilmap_fn is not None:
                self._soilmap = await asyncio.to_thread(self._soilmap_fn)
            elif self.sim_world is not None:
                data = await asyncio.to_thread(soilmap_png, self.sim_world.soil.mask)
                self._soilmap = (data, soilmap_extent(self.sim_world))
        if self._soilmap is None:
            raise web.HTTPNotFound(text="no soil map: this is not a simulated flight")
        return web.Response(body=self._soilmap[0], content_type="image/png",
                            headers={"Cache-Control": "max-age=3600"})


    async def _basemap_png(self, request: web.Request) -> web.Response:
        if self.placed_basemap is None:
            raise web.HTTPNotFound(text=self.basemap_error or (
                "no basemap: serve with --basemap FILE" if self.basemap is None
                else "the basemap is placed once the vehicle's home is known"))
        return web.Response(body=self.placed_basemap.png, content_type="image/png",
                            headers={"Cache-Control": "max-age=3600"})

