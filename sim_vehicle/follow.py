"""Camera beside a real SITL: only the camera component, posed by another autopilot.

``sim-vehicle camera --follow udpin:127.0.0.1:14560`` listens where a PX4/ArduPilot SITL sends
its telemetry (``udpout:HOST:PORT`` sends to an autopilot that waits for us instead), reads
GLOBAL_POSITION_INT (position, height above home) and ATTITUDE (attitude, yaw) of
``--sysid`` component 1, requests those streams with SET_MESSAGE_INTERVAL (ArduPilot sends
nothing unasked), and serves the camera protocol as component 100 of that system both on the
followed link and on every ``--out``. The map is centred on the autopilot's home: the first
HOME_POSITION it sends (requested until it arrives), kept for the whole session as the agent
keeps it, or fixed with ``--home``. PX4 re-sets home at arming and re-estimates its altitude
in flight; following those would put the camera's ground where the agent's is not. Until the pose
and home are known a capture is TEMPORARILY_REJECTED.
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
from typing import TextIO

import numpy as np

from sim_vehicle.camera import CameraComponent, Pose
from sim_vehicle.clock import SimClock, WallClock
from sim_vehicle.config import LinkConfig, parse_host_port
from sim_vehicle.endpoint import Endpoint
from sim_vehicle.errors import ConfigError
from sim_vehicle.http import ImageServer, ImageStore
from sim_vehicle.mav import COMPID_AUTOPILOT, COMPID_CAMERA, Msg, euler_to_quaternion, mavlink
from sim_vehicle.shell import Addr, Link, close_all, open_link, stop_on_signals
from sim_vehicle.tlog import TlogWriter
from sim_vehicle.world import World, WorldConfig

__all__ = ["FollowCamera", "parse_follow_url"]

M = mavlink
_STREAM_REQUEST_S = 2.0


def parse_follow_url(url: str) -> tuple[str, Addr]:
    """``udpin:HOST:PORT`` (listen there) or ``udpout:HOST:PORT`` / ``udp:HOST:PORT`` (send)."""
    u = url.strip()
    if u.startswith(("udpin:", "udpin://")):
        return "in", parse_host_port(u)
    if u.startswith(("udpout:", "udpout://", "udp:", "udp://")):
        return "out", parse_host_port(u)
    raise ConfigError(f"--follow must be udpin:HOST:PORT or udpout:HOST:PORT, got {url!r}")


class FollowCamera:
    """The camera component of a system simulated elsewhere."""

    def __init__(self, *, world_config: WorldConfig, follow: str, sysid: int,
                 link: LinkConfig, http_host: str = "127.0.0.1", http_port: int = 0,
                 seed: int = 0, log_path: str | None = None, out: TextIO | None = None,
                 wall: WallClock | None = None, home_from_autopilot: bool = False) -> None:
        self.world = World(world_config)
        self.home_from_autopilot = home_from_autopilot
        """Anchor the map at the autopilot's first HOME_POSITION (the default of ``camera``;
        ``--home`` turns it off) and keep it: the agent measures every height from the first
        home it hears, so the camera's ground is the agent's; the soil does not move when
        PX4 re-sets or re-estimates home."""
        self.home_known = not home_from_autopilot
        self.home_updates = 0
        """HOME_POSITIONs heard after the first that moved home (ignored; PX4's re-sets)."""
        self.mode, self.follow_addr = parse_follow_url(follow)
        self.sysid = sysid
        self.link_config = link
        self.http_host, self.http_port = http_host, http_port
        self.seed = seed
        self.wall = wall or WallClock()
        self.clock = SimClock(rate_hz=50.0)
        self.store = ImageStore()
        self.tlog = TlogWriter(log_path) if log_path else None
        self._out = out if out is not None else sys.stdout
        self._gpi: Msg | None = None
        self._att: Msg | None = None
        self.autopilot_addr: Addr | None = None
        self.links: list[Link] = []
        self.camera: CameraComponent | None = None
        self.http: ImageServer | None = None
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def pose(self) -> Pose | None:
        g = self._gpi
        if g is None or not self.home_known:
            return None
        lat, lon = g.lat / 1e7, g.lon / 1e7
        alt_amsl = g.alt / 1000.0
        n, e, _ = self.world.geodetic_to_ned(lat, lon, alt_amsl)
        a = self._att
        # The nadir gimbal cancels roll and pitch (as in sim_vehicle.vehicle): heading only.
        if a is not None and math.isfinite(a.yaw):
            yaw = float(a.yaw)
        else:
            yaw = math.radians(g.hdg / 100.0) if g.hdg != 65535 else 0.0
        q = euler_to_quaternion(0.0, 0.0, yaw)
        # With home from the autopilot the ground is its first home, as the agent's, so the
        # footprint does not follow PX4's home re-sets; relative_alt is passed on.
        height = alt_amsl - self.world.home[2] if self.home_from_autopilot else \
            g.relative_alt / 1000
        return Pose(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt_amsl, height_m=height,
                    relative_alt_m=g.relative_alt / 1000, north_m=n, east_m=e,
                    yaw_deg=math.degrees(yaw) % 360.0, q=q)

    def _on_message(self, msg: Msg, addr: Addr) -> list[tuple[int, Msg]]:
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        t = msg.get_type()
        if src_sys == self.sysid and src_comp == COMPID_AUTOPILOT:
            if t == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.autopilot_addr = self.autopilot_addr or addr
            elif t == "GLOBAL_POSITION_INT":
                vals = (msg.lat, msg.lon, msg.alt, msg.relative_alt)
                if abs(msg.lat) <= 900_000_000 and abs(msg.lon) <= 1_800_000_000 and all(
                        isinstance(v, int) for v in vals):
                    self._gpi = msg
            elif t == "HOME_POSITION" and self.home_from_autopilot:
                self._on_home(msg)
            elif t == "ATTITUDE" and all(math.isfinite(v) for v in (msg.roll, msg.pitch,
                                                                    msg.yaw)):
                self._att = msg
            return []
        if src_sys == self.sysid and src_comp == COMPID_CAMERA:
            return []
        assert self.camera is not None
        return [(COMPID_CAMERA, m) for m in self.camera.handle(msg, src_sys, src_comp)]

    def _on_home(self, msg: Msg) -> None:
        lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        if self.home_known:
            if (lat, lon, alt) != tuple(self.world.home):
                self.home_updates += 1  # re-set or re-estimated: the first one stays
            return
        try:
            self.world.rehome(lat, lon, alt)
        except ValueError:
            return
        self.home_known = True

    async def start(self) -> dict[str, object]:
        loop = asyncio.get_running_loop()
        self._loop = loop
        if self._stop is None:
            self._stop = asyncio.Event()
        self.http = ImageServer(self.store, self.http_host, self.http_port)
        self.camera = CameraComponent(sysid=self.sysid, world=self.world, clock=self.clock,
                                      pose=self.pose, store=self.store,
                                      base_url=self.http.base_url,
                                      rng=np.random.default_rng([self.seed, self.sysid, 100]))
        endpoint = Endpoint(sysid=self.sysid, compids=(COMPID_CAMERA,),
                            signing_key=self.link_config.signing_key)
        rng = np.random.default_rng([self.seed, 7])
        if self.mode == "in":
            follow_cfg = LinkConfig(bind=self.follow_addr, outs=(),
                                    signing_key=self.link_config.signing_key)
        else:
            follow_cfg = LinkConfig(bind=("127.0.0.1", 0), outs=(self.follow_addr,),
                                    signing_key=self.link_config.signing_key)
            self.autopilot_addr = self.follow_addr

        def follow_factory() -> Link:
            return Link(vehicle=None, endpoint=endpoint, config=follow_cfg, rng=rng,
                        tlog=self.tlog, on_message=self._on_message)
        self.links.append(await open_link(loop, follow_factory, follow_cfg.bind))
        outs = tuple(dict.fromkeys(self.link_config.outs + self.link_config.gcs))
        if outs:
            gcs_cfg = LinkConfig(bind=self.link_config.bind, outs=outs,
                                 loss=self.link_config.loss,
                                 latency_ms=self.link_config.latency_ms,
                                 signing_key=self.link_config.signing_key)

            def gcs_factory() -> Link:
                return Link(vehicle=None, endpoint=endpoint, config=gcs_cfg, rng=rng,
                            tlog=self.tlog, on_message=self._on_message)
            self.links.append(await open_link(loop, gcs_factory, gcs_cfg.bind))
        ready = {"event": "ready", "mode": "camera-follow", "follow": "{}:{}".format(
            *self.follow_addr), "sysid": self.sysid,
            "home": "autopilot" if self.home_from_autopilot else list(self.world.home),
            "bind": ["{}:{}".format(*link.bind) for link in self.links],
            "out": ["{}:{}".format(*o) for o in self.link_config.outs],
            "camera_url": f"{self.http.base_url}{self.sysid}/"}
        print(json.dumps(ready), file=self._out, flush=True)
        return ready

    async def run(self) -> None:
        assert self._stop is not None and self.camera is not None
        wall0 = self.wall.now()
        last_beat = last_req = -math.inf
        while not self._stop.is_set():
            now = self.wall.now()
            target = int((now - wall0) * self.clock.rate_hz)
            while self.clock.steps < target:
                self.clock.tick()
                self.camera.step()
            if now - last_beat >= 1.0:
                last_beat = now
                for link in self.links:
                    link.send(COMPID_CAMERA, self.camera.heartbeat())
            if (self._gpi is None or not self.home_known) and self.autopilot_addr is not None \
                    and now - last_req >= _STREAM_REQUEST_S:
                last_req = now
                for msg_id in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE):
                    req = M.MAVLink_command_long_message(
                        self.sysid, COMPID_AUTOPILOT, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        float(msg_id), 100_000.0, 0, 0, 0, 0, 0)
                    self.links[0].send(COMPID_CAMERA, req, self.autopilot_addr)
                if not self.home_known:
                    req = M.MAVLink_command_long_message(
                        self.sysid, COMPID_AUTOPILOT, M.MAV_CMD_REQUEST_MESSAGE, 0,
                        float(M.MAVLINK_MSG_ID_HOME_POSITION), 0, 0, 0, 0, 0, 0)
                    self.links[0].send(COMPID_CAMERA, req, self.autopilot_addr)
            for m in self.camera.outbox:
                for link in self.links:
                    link.send(COMPID_CAMERA, m)
            self.camera.outbox.clear()
            await asyncio.sleep(0.02)

    def request_stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)

    async def close(self) -> None:
        close_all(self.links, self.http, self.tlog)

    async def main(self) -> dict[str, object]:
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        stop_on_signals(loop, self._stop)
        try:
            await self.start()
            await self.run()
        finally:
            await self.close()
        return {"event": "stopped", "images": self.camera.image_count if self.camera else 0,
                "has_pose": self._gpi is not None, "home": list(self.world.home),
                "home_from_autopilot": self.home_from_autopilot,
                "home_updates": self.home_updates}
