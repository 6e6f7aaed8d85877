"""One simulated vehicle: autopilot + camera + stream scheduler, still sans-IO.

The per-tick pipeline is explicit, as in PX4's SIH: :meth:`Vehicle.step` runs dynamics (inside
the autopilot's control loop) and the camera's interval shooting; :meth:`Vehicle.due` samples
the sensors into the telemetry streams that are due and hands them, with heartbeats and
queued events, to the endpoint side. Streams run on sim time (so a mission at 20x sees 20x
the message rate, as PX4 SITL with --speedup does) but are capped in wall time so a fast sim
cannot flood a client; heartbeats are guaranteed at >= 1 Hz of wall time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.camera import CameraComponent, Pose
from sim_vehicle.clock import SimClock, WallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import COMPID_AUTOPILOT, COMPID_CAMERA, Msg, euler_to_quaternion, mavlink
from sim_vehicle.realism import PositionError, Wind
from sim_vehicle.world import World

__all__ = ["StreamScheduler", "Vehicle"]

M = mavlink
_HEARTBEAT_WALL_S = 0.5
"""Longest wall gap between heartbeats (ground stations time out after 3 s)."""
_MIN_WALL_INTERVAL_S = 0.02
"""Heartbeats no closer than 50 Hz of wall time."""
_DEFAULT_REQUESTED_HZ = 4.0
LOCKSTEP_IDLE_WALL_S = 2.0
"""Wall seconds without a fresh ``sim_until`` permit after which a lockstep vehicle runs
free again (a client that died or stopped pacing must not freeze the physics, and with it
the failsafes; the offboard-loss failsafe is judged in wall time, 3 s by default)."""
LOCKSTEP_START_WALL_S = 5.0
"""Wall seconds a lockstep vehicle waits at boot (sim time 0, its first samples sent) for the
client's first permit, so the client paces from the first sample on; then it runs free."""
PERMIT_NAME = "sim_until"
"""NAMED_VALUE_INT name of a lockstep permit; its value is a ``time_boot_ms``."""


class StreamScheduler:
    """Which telemetry messages are due: rates in sim time, capped in wall time."""

    def __init__(self, defaults: dict[int, float], *, max_wall_hz: float = 100.0) -> None:
        self._min_wall_s = 1.0 / max_wall_hz
        self._defaults = dict(defaults)
        self.rates_hz: dict[int, float] = dict(defaults)
        self._last_sim: dict[int, float] = {}
        self._last_wall: dict[int, float] = {}

    def set_interval_us(self, msg_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, > 0 the interval."""
        if interval_us < 0:
            self.rates_hz.pop(msg_id, None)
        elif interval_us == 0:
            rate = self._defaults.get(msg_id, _DEFAULT_REQUESTED_HZ)
            self.rates_hz[msg_id] = rate
        else:
            self.rates_hz[msg_id] = min(1e6 / interval_us, 1000.0)

    def due(self, sim_s: float, wall_s: float) -> list[int]:
        out = []
        for msg_id, hz in self.rates_hz.items():
            if hz <= 0:
                continue
            ls = self._last_sim.get(msg_id, -math.inf)
            lw = self._last_wall.get(msg_id, -math.inf)
            if sim_s - ls >= 1.0 / hz - 1e-9 and wall_s - lw >= self._min_wall_s:
                self._last_sim[msg_id] = sim_s
                self._last_wall[msg_id] = wall_s
                out.append(msg_id)
        return out


class _Beat:
    """Heartbeat timing: 1 Hz of sim time, and never more than 0.5 s of wall time apart."""

    def __init__(self) -> None:
        self.last_sim = -math.inf
        self.last_wall = -math.inf

    def due(self, sim_s: float, wall_s: float) -> bool:
        if (sim_s - self.last_sim >= 1.0 and wall_s - self.last_wall >= _MIN_WALL_INTERVAL_S) \
                or wall_s - self.last_wall >= _HEARTBEAT_WALL_S:
            self.last_sim, self.last_wall = sim_s, wall_s
            return True
        return False


class Vehicle:
    """Autopilot (compid 1) + camera (compid 100) of one system."""

    def __init__(self, *, config: VehicleConfig, world: World, wall: WallClock,
                 store: ImageStore, base_url: str) -> None:
        self.config = config
        self.sysid = config.sysid
        self.world = world
        self.wall = wall
        self.clock = SimClock(rate_hz=config.physics_hz)
        self.autopilot = Autopilot(config=config, world=world, clock=self.clock, wall=wall)
        # In lockstep the client's permits pace the streams: a wall cap would drop samples
        # by speed-up and so make what the client sees depend on it.
        self.streams = StreamScheduler(self.autopilot.flavour.default_streams,
                                       max_wall_hz=1e9 if config.lockstep
                                       else config.max_stream_hz)
        r = config.realism
        self.position_error = PositionError(
            r, np.random.default_rng([config.seed, config.sysid, 200]))
        self.wind = Wind(r, np.random.default_rng([config.seed, config.sysid, 201]))
        self.camera: CameraComponent | None = None
        if config.camera:
            self.camera = CameraComponent(
                sysid=config.sysid, world=world, clock=self.clock, pose=self.pose, store=store,
                base_url=base_url, rng=np.random.default_rng([config.seed, config.sysid, 100]),
                latency_s=r.capture_latency_ms / 1000.0, reported_pose=self.reported_pose)
        self._beat_ap = _Beat()
        self._beat_cam = _Beat()
        self.bad_packets = 0
        self._duplicate_camera = "duplicate-camera" in config.quirks
        self._forward = self._duplicate_camera and self.camera is None
        self.permit_ms: int | None = 0 if config.lockstep else None
        """Lockstep: the ``time_boot_ms`` the physics may run to (held at 0 until the first
        permit); None when not in lockstep."""
        self.permit_wall_s = wall.now()
        """Wall time the last permit arrived (boot, before the first)."""
        self._permits = 0

    def forwards(self, msg: Msg) -> bool:
        """With ``duplicate-camera`` and no camera of its own (a follower camera beside it):
        PX4's link forwarding - a message not addressed to the autopilot itself is passed on
        to every other peer, so a follower that also talks to the agent directly is heard
        twice, and hears the agent twice."""
        if not self._forward:
            return False
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (self.sysid, COMPID_AUTOPILOT):
            return False
        tgt_sys = getattr(msg, "target_system", None)
        if tgt_sys is None:
            return True  # broadcast: heartbeats, captures
        return not (tgt_sys == self.sysid
                    and getattr(msg, "target_component", 0) == COMPID_AUTOPILOT)

    def _doubled(self, msgs: list[Msg]) -> list[Msg]:
        """With ``duplicate-camera``, every CAMERA_IMAGE_CAPTURED goes out twice."""
        if not self._duplicate_camera:
            return msgs
        out: list[Msg] = []
        for m in msgs:
            out.append(m)
            if m.get_msgId() == M.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
                out.append(m)
        return out

    def pose(self) -> Pose:
        """The camera pose: where the vehicle truly is (its estimate minus the estimate's
        bias) and its heading. The camera hangs in a nadir gimbal that cancels roll and
        pitch, so its orientation (the quaternion reported with each capture) is the heading
        alone - the same pose the image is rendered from."""
        bn, be = self.position_error.bias_ne_m
        return self._pose_at(-bn, -be)

    def reported_pose(self) -> Pose:
        """The pose as the autopilot reports it (its estimate, with this tick's jitter): what
        a capture message carries."""
        return self._pose_at(*self.autopilot.report_offset_ne_m)

    def _pose_at(self, dn: float, de: float) -> Pose:
        ap = self.autopilot
        n, e, d = ap.state.pos_ned_m
        n, e = n + dn, e + de
        lat, lon, alt = self.world.ned_to_geodetic(n, e, d)
        _, _, yaw = ap.attitude_rad()
        return Pose(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, height_m=-d,
                    relative_alt_m=ap.height_above_home_m(), north_m=n, east_m=e,
                    yaw_deg=ap.state.yaw_deg, q=euler_to_quaternion(0.0, 0.0, yaw))

    def handle(self, msg: Msg) -> list[tuple[int, Msg]]:
        """Replies to one message as (compid, message), for the sender's link."""
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_msgId() == M.MAVLINK_MSG_ID_NAMED_VALUE_INT and _name(msg) == PERMIT_NAME:
            if self.config.lockstep:
                self.permit_ms = int(msg.value)
                self.permit_wall_s = self.wall.now()
                self._permits += 1
            return []
        if src_sys == self.sysid and (src_comp == COMPID_AUTOPILOT or (
                src_comp == COMPID_CAMERA and self.camera is not None)):
            return []  # our own packets echoed back by a router (an external camera is not)
        out = [(COMPID_AUTOPILOT, m) for m in self.autopilot.handle(msg, src_sys, src_comp)]
        if self.camera is not None:
            cam = self.camera.handle(msg, src_sys, src_comp)
            if self._duplicate_camera and cam and _to_camera(msg):
                # PX4 SITL's link forwarding: the command reaches the camera a second time.
                cam += self.camera.handle(msg, src_sys, src_comp)
            out += [(COMPID_CAMERA, m) for m in self._doubled(cam)]
        req = self.autopilot.requested_intervals
        if req:
            for msg_id, interval in req.items():
                self.streams.set_interval_us(msg_id, interval)
            req.clear()
        return out

    def permit_steps(self, wall_s: float) -> int | None:
        """Lockstep: the physics step count the vehicle may run to, or None (free running:
        not in lockstep, no permit yet, or none for ``LOCKSTEP_IDLE_WALL_S``)."""
        idle_s = LOCKSTEP_IDLE_WALL_S if self._permits else LOCKSTEP_START_WALL_S
        if self.permit_ms is None or wall_s - self.permit_wall_s > idle_s:
            return None
        return int(self.permit_ms * self.clock.rate_hz // 1000)

    def step(self) -> None:
        """One physics tick: the autopilot (control and dynamics of its estimate), then the
        field (the wind's push, the estimate's error), then the camera."""
        self.autopilot.step()
        if self.config.realism.any:
            self._field(self.clock.dt_s)
        if self.camera is not None:
            self.camera.step()

    def _field(self, dt_s: float) -> None:
        ap = self.autopilot
        s = ap.state
        airborne = s.motors_on and not s.on_ground
        dn, de = self.wind.step(dt_s, airborne)
        if airborne and (dn or de):
            n, e, d = s.pos_ned_m
            ap.state = replace(s, pos_ned_m=(n + dn * dt_s, e + de * dt_s, d))
        ap.report_vel_ne_m_s = (dn, de)
        ap.disturbance_accel_ne_m_s2 = (self.wind.drag_accel_ne_m_s2(s.vel_ned_m_s[:2])
                                        if airborne else (0.0, 0.0))
        pe = self.position_error
        pe.step(dt_s)
        # The autopilot controls its estimate: the bias moves the truth, the jitter the report.
        ap.report_offset_ne_m = pe.noise_ne_m

    def due(self, wall_s: float) -> list[tuple[int, Msg]]:
        """Broadcast messages due now: heartbeats, events, then telemetry streams."""
        sim_s = self.clock.time_s
        out: list[tuple[int, Msg]] = []
        if self._beat_ap.due(sim_s, wall_s):
            out.append((COMPID_AUTOPILOT, self.autopilot.heartbeat()))
        if self.camera is not None and self._beat_cam.due(sim_s, wall_s):
            out.append((COMPID_CAMERA, self.camera.heartbeat()))
        ap = self.autopilot
        if ap.outbox:
            out += [(COMPID_AUTOPILOT, m) for m in ap.outbox]
            ap.outbox.clear()
        if self.camera is not None and self.camera.outbox:
            out += [(COMPID_CAMERA, m) for m in self._doubled(self.camera.outbox)]
            self.camera.outbox.clear()
        for msg_id in self.streams.due(sim_s, wall_s):
            m = ap.message(msg_id)
            if m is not None:
                out.append((COMPID_AUTOPILOT, m))
        return out

    def status(self) -> dict[str, object]:
        st = self.autopilot.status()
        st["bad_packets"] = self.bad_packets
        st["images"] = self.camera.image_count if self.camera else 0
        if self.config.lockstep:
            st["lockstep_permits"] = self._permits
        return st


def _name(msg: Msg) -> str:
    name = msg.name
    if isinstance(name, bytes):
        name = name.decode(errors="replace")
    return str(name).rstrip("\x00")


def _to_camera(msg: Msg) -> bool:
    """A command addressed to the camera component itself."""
    return (msg.get_msgId() in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT)
            and int(getattr(msg, "target_component", 0)) == COMPID_CAMERA)


PoseSource = Callable[[], Pose | None]
