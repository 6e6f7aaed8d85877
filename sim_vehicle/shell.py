"""The thin asyncio shell: UDP sockets, fault injection, the tick loop, and the process.

Everything that touches the network or the wall clock's pacing lives here; the vehicles and
endpoints it drives are sans-IO. One process can run several vehicles (``--count``), each on
its own socket and system id, all stepped in lockstep by one loop:

    every iteration: physics steps due (sim clock, --speedup) for every vehicle
                     -> each vehicle's due telemetry (sensors) -> endpoint -> UDP
    on every datagram: endpoint -> vehicle.handle -> replies to that peer at once

Only 127.0.0.1 is bound unless told otherwise; peers are remembered (bounded) and answered.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import socket
import sys
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TextIO, cast

import numpy as np

from sim_vehicle.clock import WallClock
from sim_vehicle.config import LinkConfig, SimConfig
from sim_vehicle.endpoint import Endpoint, Received
from sim_vehicle.errors import LinkError
from sim_vehicle.http import ImageServer, ImageStore
from sim_vehicle.mav import Msg
from sim_vehicle.tlog import TlogWriter
from sim_vehicle.vehicle import Vehicle
from sim_vehicle.world import World

__all__ = ["Link", "SimThread", "Simulation"]

Addr = tuple[str, int]
_MAX_PEERS = 16
_MAX_STEPS_PER_ITERATION = 100
_MAX_LAG_S = 0.25
_DATAGRAM_BYTES = 1200
"""Telemetry datagrams stay under a typical MTU."""


class Link(asyncio.DatagramProtocol):
    """One vehicle's UDP socket: decode, dispatch, reply; fault injection both ways."""

    def __init__(self, *, vehicle: Vehicle | None, endpoint: Endpoint, config: LinkConfig,
                 rng: np.random.Generator, tlog: TlogWriter | None,
                 on_message: Callable[[Msg, Addr], list[tuple[int, Msg]]] | None = None) -> None:
        self.vehicle = vehicle
        self.endpoint = endpoint
        self.config = config
        self._rng = rng
        self._tlog = tlog
        self._on_message = on_message
        self.transport: asyncio.DatagramTransport | None = None
        self.peers: OrderedDict[Addr, None] = OrderedDict()
        self.outs: list[Addr] = list(config.outs)
        self.sent = 0
        self.dropped = 0
        self.send_errors = 0
        self.handler_errors = 0
        """Messages whose handling raised (a bug; the tests require 0)."""
        self.wake: asyncio.Event | None = None
        """Set after every datagram handled (the tick loop's lockstep wake-up)."""

    # asyncio protocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        a: Addr = (str(addr[0]), int(addr[1]))
        if self.config.loss and self._rng.random() < self.config.loss:
            self.dropped += 1
            return
        if self.config.latency_ms > 0:
            asyncio.get_running_loop().call_later(self.config.latency_ms / 1000.0,
                                                  self._process, data, a)
        else:
            self._process(data, a)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable for an --out nobody listens on yet: normal on loopback.
        self.send_errors += 1

    # dispatch

    def _process(self, data: bytes, addr: Addr) -> None:
        if self._tlog is not None:
            self._tlog.write(data)
        for ev in self.endpoint.receive(data, addr):
            if not isinstance(ev, Received):
                if self.vehicle is not None:
                    self.vehicle.bad_packets += 1
                continue
            self._remember(addr)
            try:
                if self._on_message is not None:
                    replies = self._on_message(ev.msg, addr)
                elif self.vehicle is not None:
                    replies = self.vehicle.handle(ev.msg)
                else:
                    replies = []
            except Exception as exc:  # a bug must not take the vehicle down mid-flight
                self.handler_errors += 1
                print(json.dumps({"event": "error", "where": "handle",
                                  "error": f"{type(exc).__name__}: {exc}"}), file=sys.stderr)
                replies = []
            for compid, msg in replies:
                self.send(compid, msg, addr)
            if self.vehicle is not None and self.vehicle.forwards(ev.msg):
                raw = bytes(ev.msg.get_msgbuf())
                for dest in self.destinations():
                    if dest != addr:
                        self._sendto(raw, dest)
        if self.wake is not None:
            self.wake.set()

    def _remember(self, addr: Addr) -> None:
        if addr in self.peers:
            self.peers.move_to_end(addr)
            return
        self.peers[addr] = None
        while len(self.peers) > _MAX_PEERS:
            self.peers.popitem(last=False)

    def destinations(self) -> list[Addr]:
        seen = dict.fromkeys(self.outs)
        for p in self.peers:
            seen.setdefault(p, None)
        return list(seen)

    def _encode(self, compid: int, msg: Msg) -> bytes | None:
        try:
            data = self.endpoint.encode(msg, compid)
        except Exception as exc:  # an unencodable value is our bug; report, keep flying
            self.handler_errors += 1
            print(json.dumps({"event": "error", "where": "encode", "msg": msg.get_type(),
                              "error": f"{type(exc).__name__}: {exc}"}), file=sys.stderr)
            return None
        if self._tlog is not None:
            self._tlog.write(data)
        return data

    def send(self, compid: int, msg: Msg, addr: Addr | None = None) -> None:
        """Encode once and send to ``addr``, or to every --out and known peer."""
        data = self._encode(compid, msg)
        if data is None:
            return
        for dest in ([addr] if addr is not None else self.destinations()):
            self._sendto(data, dest)

    def broadcast(self, items: list[tuple[int, Msg]]) -> None:
        """Send telemetry to every destination, packed several packets per datagram (as
        PX4 fills its UDP buffer): a tenth of the datagrams, so a client's socket buffer - which
        the kernel charges per datagram - does not overflow at high --speedup."""
        if not items:
            return
        batches: list[bytes] = []
        cur = bytearray()
        for compid, msg in items:
            data = self._encode(compid, msg)
            if data is None:
                continue
            if cur and len(cur) + len(data) > _DATAGRAM_BYTES:
                batches.append(bytes(cur))
                cur.clear()
            cur += data
        if cur:
            batches.append(bytes(cur))
        for dest in self.destinations():
            for b in batches:
                self._sendto(b, dest)

    def _sendto(self, data: bytes, dest: Addr) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        if self.config.loss and self._rng.random() < self.config.loss:
            self.dropped += 1
            return
        if self.config.latency_ms > 0:
            asyncio.get_running_loop().call_later(self.config.latency_ms / 1000.0,
                                                  self._raw_send, data, dest)
        else:
            self._raw_send(data, dest)

    def _raw_send(self, data: bytes, dest: Addr) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        try:
            self.transport.sendto(data, dest)
            self.sent += 1
        except OSError:
            self.send_errors += 1

    @property
    def bind(self) -> Addr:
        assert self.transport is not None
        sockname = self.transport.get_extra_info("sockname")
        return str(sockname[0]), int(sockname[1])


async def open_link(loop: asyncio.AbstractEventLoop, factory: Callable[[], Link],
                    bind: Addr) -> Link:
    try:
        _, proto = await loop.create_datagram_endpoint(factory, local_addr=bind,
                                                       family=socket.AF_INET)
    except OSError as exc:
        raise LinkError(f"cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror or exc}") from exc
    return proto


def stop_on_signals(loop: asyncio.AbstractEventLoop, stop: asyncio.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (where the loop supports signal handlers)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)


def close_all(links: list[Link], http: Any, tlog: Any) -> None:
    """Close what a process opened so far: sockets, the image server, the tlog."""
    for link in links:
        if link.transport is not None:
            link.transport.close()
    if http is not None:
        http.close()
    if tlog is not None:
        tlog.close()


class Simulation:
    """The simulator process: world, image server, vehicles, links, the tick loop."""

    def __init__(self, config: SimConfig, *, wall: WallClock | None = None,
                 out: TextIO | None = None) -> None:
        self.config = config
        self.wall = wall or WallClock()
        self._out = out if out is not None else sys.stdout
        self.world = World(config.world)
        self.store = ImageStore()
        self.http: ImageServer | None = None
        self.vehicles: list[Vehicle] = []
        self.links: list[Link] = []
        self.tlog = TlogWriter(config.log_path) if config.log_path else None
        self._stop: asyncio.Event | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.sim_time_s = 0.0
        self.wall_elapsed_s = 0.0
        self.lag_events = 0
        self.steps = 0
        self._wake = asyncio.Event()
        """Set by every datagram a link handles: a held lockstep loop wakes on a permit."""

    async def start(self) -> dict[str, object]:
        """Open the image server and sockets; returns the ready record (also printed)."""
        self.loop = asyncio.get_running_loop()
        if self._stop is None:
            self._stop = asyncio.Event()
        self.http = ImageServer(self.store, self.config.http_host, self.config.http_port)
        rng = np.random.default_rng([self.config.seed, 0x5EED])
        for i in range(self.config.count):
            vcfg = self.config.vehicle_config(i)
            lcfg = self.config.link_config(i)
            vehicle = Vehicle(config=vcfg, world=self.world, wall=self.wall, store=self.store,
                              base_url=self.http.base_url)
            endpoint = Endpoint(sysid=vcfg.sysid, signing_key=lcfg.signing_key)
            link_rng = np.random.default_rng([self.config.seed, i])

            def factory(v: Vehicle = vehicle, e: Endpoint = endpoint, c: LinkConfig = lcfg,
                        r: np.random.Generator = link_rng) -> Link:
                return Link(vehicle=v, endpoint=e, config=c, rng=r, tlog=self.tlog)
            link = await open_link(self.loop, factory, lcfg.bind)
            link.wake = self._wake
            self.vehicles.append(vehicle)
            self.links.append(link)
        del rng
        ready = self.ready_record()
        print(json.dumps(ready), file=self._out, flush=True)
        return ready

    def ready_record(self) -> dict[str, object]:
        assert self.http is not None
        return {
            "event": "ready",
            "autopilot": self.config.vehicle.autopilot,
            "speedup": self.config.speedup,
            "physics_hz": self.config.vehicle.physics_hz,
            "http": f"{self.http.host}:{self.http.port}",
            "world": {"width_px": self.world.soil.width_px,
                      "height_px": self.world.soil.height_px,
                      "resolution_m_px": self.world.res_m_px,
                      "abundance": round(self.world.soil.abundance, 5),
                      "home": list(self.world.home),
                      "h_min_m": round(self.world.h_min_m, 4),
                      "h_max_m": round(self.world.h_max_m, 4),
                      "visibility_theta": self.world.config.visibility_theta,
                      "hfov_deg": self.world.config.hfov_deg},
            "vehicles": [{
                "sysid": v.sysid,
                "bind": "{}:{}".format(*link.bind),
                "out": ["{}:{}".format(*o) for o in link.outs],
                "camera_url": (f"{self.http.base_url}{v.sysid}/" if v.camera else None),
            } for v, link in zip(self.vehicles, self.links, strict=True)],
        }

    def status(self) -> dict[str, object]:
        return {"event": "stopped", "sim_time_s": round(self.sim_time_s, 3),
                "wall_s": round(self.wall_elapsed_s, 3),
                "speed_factor": round(self.sim_time_s / self.wall_elapsed_s, 3)
                if self.wall_elapsed_s > 0 else None,
                "lag_events": self.lag_events,
                "vehicles": [{**v.status(), "packets_dropped": link.dropped}
                             for v, link in zip(self.vehicles, self.links, strict=True)]}

    def request_stop(self) -> None:
        """Thread-safe: ask the loop to finish."""
        if self.loop is not None and self._stop is not None:
            self.loop.call_soon_threadsafe(self._stop.set)

    def _permit_steps(self, wall_s: float) -> int | None:
        """Lockstep: the fewest steps any pacing vehicle allows (None: none paces)."""
        limits = [p for v in self.vehicles if (p := v.permit_steps(wall_s)) is not None]
        return min(limits) if limits else None

    async def run(self) -> None:
        """The tick loop, until :meth:`request_stop`. Sim time follows the wall clock times
        the speed-up, and in lockstep also no further than the client's permit; held there,
        the pacing restarts from the moment the permit moves on."""
        assert self._stop is not None
        hz = self.config.vehicle.physics_hz
        rate = self.config.speedup * hz  # steps per wall second
        # In lockstep every step may end on a sample a client paces on: flush each one.
        flush_every = 1 if self.config.vehicle.lockstep else 10
        wall0 = self.wall.now()
        base_wall, base_steps = wall0, 0
        try:
            while not self._stop.is_set():
                now = self.wall.now()
                target = base_steps + int((now - base_wall) * rate)
                limit = self._permit_steps(now)
                held = limit is not None and limit <= target
                if held:
                    assert limit is not None
                    target = limit
                n = min(target - self.steps, _MAX_STEPS_PER_ITERATION)
                for _ in range(max(n, 0)):
                    for v in self.vehicles:
                        v.step()
                    self.steps += 1
                    if self.steps % flush_every == 0:
                        self._flush(self.wall.now())
                if held:
                    base_wall, base_steps = now, self.steps
                elif target - self.steps > rate * _MAX_LAG_S:
                    # The host cannot keep up: slow sim time down rather than spiral.
                    self.lag_events += 1
                    base_wall, base_steps = now, self.steps
                self._flush(self.wall.now())
                self.sim_time_s = self.steps / hz
                self.wall_elapsed_s = self.wall.now() - wall0
                next_due = base_wall + (self.steps + 1 - base_steps) / rate
                delay = min(max(next_due - self.wall.now(), 0.0), 0.01)
                if held and self.steps >= target:
                    # Wait for the next permit (a datagram wakes us), flushing heartbeats.
                    self._wake.clear()
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._wake.wait(), 0.01)
                else:
                    await asyncio.sleep(delay)
        finally:
            self.sim_time_s = self.steps / hz
            self.wall_elapsed_s = self.wall.now() - wall0

    def _flush(self, wall_s: float) -> None:
        for v, link in zip(self.vehicles, self.links, strict=True):
            link.broadcast(v.due(wall_s))

    async def close(self) -> None:
        close_all(self.links, self.http, self.tlog)

    async def main(self, *, install_signals: bool = True) -> dict[str, object]:
        """Start, run until SIGINT/SIGTERM (or :meth:`request_stop`), close; returns status."""
        # Signals first: a parent may signal as soon as it has read the ready line.
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if install_signals:
            stop_on_signals(loop, self._stop)
        try:
            await self.start()
            await self.run()
        finally:
            await self.close()  # also after a failed start: sockets and server opened so far
        return self.status()


class SimThread:
    """A :class:`Simulation` on its own event loop in a background thread (tests, bench)."""

    def __init__(self, config: SimConfig, *, out: TextIO | None = None) -> None:
        import io
        self.sim = Simulation(config, out=out if out is not None else io.StringIO())
        self.ready: dict[str, Any] | None = None
        self.result: dict[str, object] | None = None
        self.error: BaseException | None = None
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-vehicle", daemon=True)

    def _run(self) -> None:
        async def go() -> None:
            self.ready = await self.sim.start()
            self._started.set()
            try:
                await self.sim.run()
            finally:
                await self.sim.close()
            self.result = self.sim.status()
        try:
            asyncio.run(go())
        except BaseException as exc:
            self.error = exc
        finally:
            self._started.set()

    def __enter__(self) -> SimThread:
        self._thread.start()
        if not self._started.wait(30.0) or self.ready is None:
            raise RuntimeError(f"simulator did not start: {self.error!r}")
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self.sim.request_stop()
        self._thread.join(timeout=10.0)

    @property
    def vehicle(self) -> Vehicle:
        return self.sim.vehicles[0]

    def port(self, i: int = 0) -> int:
        assert self.ready is not None
        vehicles: list[dict[str, Any]] = self.ready["vehicles"]
        return int(str(vehicles[i]["bind"]).rsplit(":", 1)[1])
