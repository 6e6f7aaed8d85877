"""The vehicle: an async context manager with explicit state over a :class:`MavLink`.

connect (first autopilot heartbeat; PX4 or ArduPilot from HEARTBEAT.autopilot) → ready (PX4:
SYS_STATUS health + pre-arm, position, home; ArduPilot: streams requested with
SET_MESSAGE_INTERVAL, EKF_STATUS_REPORT position flags, GPS fix ≥ 3, home) → mode → arm →
takeoff → setpoints (PX4 OFFBOARD, ArduPilot GUIDED) → end action.

Safety on the agent's side lives here:

* :class:`SetpointStreamer` sends SET_POSITION_TARGET_LOCAL_NED at ≥ 10 Hz only while the
  decision loop keeps checking in (:meth:`SetpointStreamer.kick`); after ``stall_timeout_s``
  without a kick it stops for good, so the autopilot's offboard-loss failsafe takes over
  (MAVSDK-Python #374). A non-finite setpoint is never sent.
* A heartbeat reporting a mode (or disarm) the agent did not command stops the stream at once
  and raises :class:`~uav_soil.errors.PilotOverrideError` in the decision loop (exit 4).
* Silence from the autopilot longer than ``heartbeat_timeout_s`` is a link loss; the agent
  waits ``link_loss_wait_s`` for it to come back, then raises LinkLostError (exit 3).

Commands are COMMAND_LONG with explicit retries and per-attempt timeouts (the confirmation
field counts the retries); results other than ACCEPTED raise CommandError.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from uav_soil.agent._events import EventLog
from uav_soil.agent._link import MavLink, Msg, mavlink
from uav_soil.agent._mission import SafetySpec
from uav_soil.agent._planner import Setpoint
from uav_soil.errors import (
    CommandError,
    LinkLostError,
    PilotOverrideError,
    VehicleError,
)
from uav_soil.frames import GeoPoint, LocalFrame

__all__ = ["AbortRequested", "FlightMode", "InterruptRequested", "SetpointStreamer",
           "Telemetry", "Vehicle", "VehicleState"]


class InterruptRequested(Exception):
    """Ctrl-C / SIGTERM while the decision loop waits: the agent holds, then returns."""


class AbortRequested(Exception):
    """An ``abort`` command (MQTT) while the decision loop waits: the agent returns home."""


class FlightMode(enum.Enum):
    """Flavour-independent flight modes."""

    MANUAL = "manual"
    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"
    """PX4 OFFBOARD / ArduPilot GUIDED."""
    OTHER = "other"


class VehicleState(enum.Enum):
    """Where the link is in its life."""

    DISCONNECTED = "disconnected"
    CONNECTED = "connected"
    READY = "ready"
    ARMED = "armed"
    AIRBORNE = "airborne"
    COMMANDING = "commanding"
    ENDING = "ending"
    OVERRIDDEN = "overridden"
    LINK_LOST = "link_lost"
    CLOSED = "closed"


# PX4 custom_mode = main << 16 | sub << 24.
_PX4_MAIN = {1: FlightMode.MANUAL, 2: FlightMode.MANUAL, 3: FlightMode.MANUAL,
             5: FlightMode.MANUAL, 6: FlightMode.OFFBOARD, 7: FlightMode.MANUAL}
_PX4_AUTO_SUB = {2: FlightMode.TAKEOFF, 3: FlightMode.HOLD, 5: FlightMode.RTL,
                 6: FlightMode.LAND}
_PX4_SET = {FlightMode.HOLD: (4, 3), FlightMode.RTL: (4, 5), FlightMode.LAND: (4, 6),
            FlightMode.OFFBOARD: (6, 0), FlightMode.TAKEOFF: (4, 2)}
# ArduCopter mode numbers.
_APM = {0: FlightMode.MANUAL, 2: FlightMode.MANUAL, 4: FlightMode.OFFBOARD, 5: FlightMode.HOLD,
        6: FlightMode.RTL, 9: FlightMode.LAND, 16: FlightMode.HOLD, 17: FlightMode.HOLD}
_APM_SET = {FlightMode.OFFBOARD: 4, FlightMode.HOLD: 5, FlightMode.RTL: 6, FlightMode.LAND: 9}

_TYPE_MASK_POS_YAW = 0x9F8
"""SET_POSITION_TARGET_LOCAL_NED: position + yaw (velocity, acceleration, yaw rate ignored)."""

_ARDUPILOT_STREAMS = (
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
)


def decode_mode(autopilot: str, custom_mode: int) -> FlightMode:
    if autopilot == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == 4:
            return _PX4_AUTO_SUB.get(sub, FlightMode.OTHER)
        return _PX4_MAIN.get(main, FlightMode.OTHER)
    return _APM.get(custom_mode, FlightMode.OTHER)


@dataclass
class Telemetry:
    """The latest state of the vehicle, in mission NED (relative to home)."""

    north_m: float = math.nan
    east_m: float = math.nan
    down_m: float = math.nan
    vn_m_s: float = math.nan
    ve_m_s: float = math.nan
    vd_m_s: float = math.nan
    yaw_deg: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    armed: bool = False
    mode: FlightMode = FlightMode.OTHER
    custom_mode: int = -1
    battery_pct: float = math.nan
    time_boot_ms: int = 0
    """Vehicle clock of the last position (sim time in the simulator)."""
    updated: float = 0.0
    """time.monotonic() of the last position."""

    @property
    def height_m(self) -> float:
        return -self.down_m

    def as_dict(self) -> dict[str, Any]:
        return {"north_m": self.north_m, "east_m": self.east_m, "down_m": self.down_m,
                "height_m": self.height_m, "yaw_deg": self.yaw_deg, "lat_deg": self.lat_deg,
                "lon_deg": self.lon_deg, "alt_amsl_m": self.alt_amsl_m, "armed": self.armed,
                "mode": self.mode.value, "battery_pct": self.battery_pct,
                "speed_m_s": math.hypot(self.vn_m_s, self.ve_m_s)}


class SetpointStreamer:
    """Streams the current setpoint while the decision loop is alive.

    ``send`` is called at ``rate_hz`` with the current target while ``kick()`` was called
    within ``stall_timeout_s``; a stall, :meth:`stop` or a non-finite target ends streaming
    for good (the autopilot's own failsafe decides then).
    """

    def __init__(self, send: Callable[[Setpoint], None], *, rate_hz: float,
                 stall_timeout_s: float, on_stop: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if rate_hz < 10.0:
            raise ValueError("the setpoint stream must run at >= 10 Hz")
        self._send = send
        self.period_s = 1.0 / rate_hz
        self.stall_timeout_s = stall_timeout_s
        self._clock = clock
        self._on_stop = on_stop
        self.target: Setpoint | None = None
        self.last_kick = clock()
        self.active = False
        self.stopped_reason: str | None = None
        self.sent = 0

    def start(self, target: Setpoint) -> None:
        if self.stopped_reason is not None:
            raise VehicleError(f"setpoint stream already stopped ({self.stopped_reason})")
        self.set_target(target)
        self.kick()
        self.active = True

    def set_target(self, target: Setpoint) -> None:
        if not target.is_finite():
            self.stop("non-finite setpoint refused")
            raise VehicleError(f"refusing a non-finite setpoint {target}")
        self.target = target

    def kick(self) -> None:
        """The decision loop is alive."""
        self.last_kick = self._clock()

    def stop(self, reason: str) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = reason
            self.active = False
            if self._on_stop is not None:
                self._on_stop(reason)

    @property
    def stalled(self) -> bool:
        return self.stopped_reason is not None and self.stopped_reason.startswith("stall")

    def tick(self) -> bool:
        """One streaming period: send if alive; returns whether something was sent."""
        if not self.active or self.target is None:
            return False
        if self._clock() - self.last_kick > self.stall_timeout_s:
            self.stop(f"stall: decision loop silent for > {self.stall_timeout_s:.1f} s")
            return False
        self._send(self.target)
        self.sent += 1
        return True

    async def run(self) -> None:
        next_t = self._clock()
        while True:
            try:
                self.tick()
            except VehicleError as exc:  # a send failure ends the stream, never the task
                self.stop(f"send failed: {exc}")
            next_t += self.period_s
            await asyncio.sleep(max(0.0, next_t - self._clock()))
            if self._clock() - next_t > 1.0:  # fell far behind (loop blocked): resync
                next_t = self._clock()


@dataclass
class _Readiness:
    sys_status: bool = False
    home: bool = False
    global_pos: bool = False
    local_pos: bool = False
    ekf: bool = False
    gps: bool = False
    notes: list[str] = field(default_factory=list)


class Vehicle:
    """One autopilot over a MavLink; use ``async with Vehicle(...) as v``."""

    def __init__(self, link: MavLink, safety: SafetySpec, events: EventLog, *,
                 started_by_us: bool = False, allow_arm: bool = False) -> None:
        self.link = link
        self.safety = safety
        self.events = events
        self.started_by_us = started_by_us
        self.allow_arm = allow_arm
        self.command_retries = safety.command_retries
        self.command_timeout_s = safety.command_timeout_s
        self.last_statustext = ""
        self.state = VehicleState.DISCONNECTED
        self.autopilot = ""
        self.sysid = 0
        self.tel = Telemetry()
        self.home: LocalFrame | None = None
        self._local_offset = (0.0, 0.0, 0.0)
        self._local_offset_set = False
        self._local: tuple[float, float, float] | None = None
        self._ready = _Readiness()
        self._expected: set[FlightMode] | None = None
        self._expect_armed = False
        self.override: str | None = None
        self.override_event = asyncio.Event()
        self.last_autopilot_rx = 0.0
        self.last_heartbeat = 0.0
        self.link_lost_since: float | None = None
        self.camera_seen = False
        self._confirm = 0
        self._tasks: list[asyncio.Task[None]] = []
        self._tg: asyncio.TaskGroup | None = None
        self.streamer = SetpointStreamer(self._send_setpoint, rate_hz=safety.setpoint_rate_hz,
                                         stall_timeout_s=safety.stall_timeout_s,
                                         on_stop=self._on_stream_stop)
        self.commands_sent = 0
        self.command_retries_used = 0
        self.interrupt: asyncio.Event | None = None
        """Set by the agent's signal handler; :meth:`check` raises InterruptRequested."""
        self.abort: asyncio.Event | None = None
        """Set by an MQTT ``abort``; :meth:`check` raises AbortRequested."""
        self._ending = False
        self._stalled_before_override = False
        link.add_listener(self._on_msg)

    # -- context ---------------------------------------------------------------------------

    async def __aenter__(self) -> Vehicle:
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._tasks = [
            self._tg.create_task(self._gcs_heartbeat(), name="gcs-heartbeat"),
            self._tg.create_task(self.streamer.run(), name="setpoint-streamer"),
            self._tg.create_task(self._link_monitor(), name="link-monitor"),
        ]
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.streamer.stop("agent exiting")
        for t in self._tasks:
            t.cancel()
        assert self._tg is not None
        with contextlib.suppress(asyncio.CancelledError):
            await self._tg.__aexit__(None, None, None)
        self._set_state(VehicleState.CLOSED)

    def _set_state(self, state: VehicleState) -> None:
        if state != self.state:
            self.events.emit("state", state=state.value, previous=self.state.value)
            self.state = state

    def _on_stream_stop(self, reason: str) -> None:
        self.events.emit("stream_stopped", reason=reason, sent=self.streamer.sent)

    # -- receive ---------------------------------------------------------------------------

    def _on_msg(self, m: Msg) -> None:
        t = m.get_type()
        src_c = m.get_srcComponent()
        if t == "HEARTBEAT":
            if m.type == mavlink.MAV_TYPE_CAMERA or src_c == mavlink.MAV_COMP_ID_CAMERA:
                self.camera_seen = True
                return
            if (m.type == mavlink.MAV_TYPE_GCS or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID
                    or src_c != mavlink.MAV_COMP_ID_AUTOPILOT1):
                return
            if self.sysid == 0:
                self.sysid = m.get_srcSystem()
                self.autopilot = {mavlink.MAV_AUTOPILOT_PX4: "px4",
                                  mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(
                                      m.autopilot, f"unsupported ({m.autopilot})")
            if m.get_srcSystem() != self.sysid:
                return
            self.last_heartbeat = time.monotonic()
            self._on_heartbeat(m)
        if self.sysid == 0 or m.get_srcSystem() != self.sysid:
            return
        if src_c == 1 or t == "HEARTBEAT":
            self.last_autopilot_rx = time.monotonic()
        if t == "GLOBAL_POSITION_INT":
            tel = self.tel
            tel.lat_deg, tel.lon_deg = m.lat / 1e7, m.lon / 1e7
            tel.alt_amsl_m = m.alt / 1000.0
            tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = m.vx / 100.0, m.vy / 100.0, m.vz / 100.0
            if m.hdg != 65535:
                tel.yaw_deg = m.hdg / 100.0
            self._ready.global_pos = True
            if self.home is not None and self._local is None:
                n, e, d = self.home.to_ned(GeoPoint(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m))
                tel.north_m, tel.east_m, tel.down_m = n, e, d
                tel.updated = time.monotonic()
                tel.time_boot_ms = m.time_boot_ms
        elif t == "LOCAL_POSITION_NED":
            self._ready.local_pos = True
            self._local = (m.x, m.y, m.z)
            if not self._local_offset_set and self.home is not None and self._ready.global_pos:
                n, e, d = self.home.to_ned(GeoPoint(self.tel.lat_deg, self.tel.lon_deg,
                                                    self.tel.alt_amsl_m))
                self._local_offset = (m.x - n, m.y - e, m.z - d)
                self._local_offset_set = True
            ox, oy, oz = self._local_offset
            tel = self.tel
            tel.north_m, tel.east_m, tel.down_m = m.x - ox, m.y - oy, m.z - oz
            tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = m.vx, m.vy, m.vz
            tel.updated = time.monotonic()
            tel.time_boot_ms = m.time_boot_ms
        elif t == "ATTITUDE":
            self.tel.yaw_deg = math.degrees(m.yaw) % 360.0
        elif t == "HOME_POSITION":
            if self.home is None:
                self.home = LocalFrame(GeoPoint(m.latitude / 1e7, m.longitude / 1e7,
                                                m.altitude / 1000.0))
                self.events.emit("home", lat_deg=self.home.home.lat_deg,
                                 lon_deg=self.home.home.lon_deg, alt_m=self.home.home.alt_m)
            self._ready.home = True
        elif t == "SYS_STATUS":
            need = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
            health = m.onboard_control_sensors_health
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            ok = (health & need) == need
            if self.autopilot == "px4" and m.onboard_control_sensors_present & prearm:
                ok = ok and bool(health & prearm)
            self._ready.sys_status = ok
            if m.battery_remaining >= 0:
                self.tel.battery_pct = float(m.battery_remaining)
        elif t == "EKF_STATUS_REPORT":
            f = m.flags
            self._ready.ekf = bool(f & mavlink.EKF_POS_HORIZ_ABS
                                   and f & mavlink.EKF_PRED_POS_HORIZ_ABS
                                   and not f & mavlink.EKF_CONST_POS_MODE)
        elif t == "GPS_RAW_INT":
            self._ready.gps = m.fix_type >= 3
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
            text = text.rstrip("\x00")
            if m.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.last_statustext = text
            self.events.emit("statustext", severity=int(m.severity), text=text)

    def _on_heartbeat(self, m: Msg) -> None:
        tel = self.tel
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = decode_mode(self.autopilot, m.custom_mode)
        changed = mode != tel.mode or armed != tel.armed
        tel.armed, tel.mode, tel.custom_mode = armed, mode, m.custom_mode
        if changed:
            self.events.emit("vehicle_mode", mode=mode.value, armed=armed,
                             custom_mode=m.custom_mode)
        if self.override is None and self._expected is not None:
            if mode not in self._expected:
                said = f"; vehicle said: {self.last_statustext!r}" if self.last_statustext else ""
                self._overridden(f"flight mode changed to {mode.value} (custom_mode "
                                 f"{m.custom_mode}) by someone else{said}")
            elif self._expect_armed and not armed:
                self._overridden("vehicle disarmed by someone else")

    def _overridden(self, why: str) -> None:
        self.override = why
        self._stalled_before_override = self.streamer.stalled
        self.streamer.stop(f"override: {why}")
        self._expected = None
        self._set_state(VehicleState.OVERRIDDEN)
        self.events.emit("override", reason=why)
        self.override_event.set()

    # -- background loops ------------------------------------------------------------------

    async def _gcs_heartbeat(self) -> None:
        while True:
            with contextlib.suppress(VehicleError):
                self.link.send(self.link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink.MAV_STATE_ACTIVE))
            await asyncio.sleep(1.0)

    async def _link_monitor(self) -> None:
        while True:
            await asyncio.sleep(0.1)
            if self.sysid == 0:
                continue
            silent = time.monotonic() - self.last_autopilot_rx
            if silent > self.safety.heartbeat_timeout_s:
                if self.link_lost_since is None:
                    self.link_lost_since = time.monotonic()
                    self.events.emit("link_lost", silent_s=silent)
            elif self.link_lost_since is not None:
                self.events.emit("link_restored",
                                 lost_s=time.monotonic() - self.link_lost_since)
                self.link_lost_since = None

    def _send_setpoint(self, sp: Setpoint) -> None:
        if not sp.is_finite():  # belt and braces: the streamer already refuses these
            return
        ox, oy, oz = self._local_offset
        self.link.send(self.link.mav.set_position_target_local_ned_encode(
            int(time.monotonic() * 1000) & 0xFFFFFFFF, self.sysid, 1,
            mavlink.MAV_FRAME_LOCAL_NED, _TYPE_MASK_POS_YAW,
            sp.north_m + ox, sp.east_m + oy, sp.down_m + oz, 0, 0, 0, 0, 0, 0,
            math.radians(sp.yaw_deg), 0))

    # -- guards used by the decision loop --------------------------------------------------

    def check(self) -> None:
        """Raise if someone else took over (or we were interrupted); called on every
        decision-loop iteration."""
        if self.override is not None:
            if self._stalled_before_override:
                raise VehicleError(f"the agent's decision loop stalled, its setpoint stream "
                                   f"stopped and the autopilot's failsafe took over "
                                   f"({self.override})")
            raise PilotOverrideError(self.override)
        if self.interrupt is not None and self.interrupt.is_set() and not self._ending:
            raise InterruptRequested()
        if self.abort is not None and self.abort.is_set() and not self._ending:
            raise AbortRequested()

    async def guard(self) -> None:
        """Check override and link; on a link loss wait up to ``link_loss_wait_s`` for it to
        come back (the stream keeps holding the current setpoint), else raise LinkLostError."""
        self.check()
        self.streamer.kick()
        if self.link_lost_since is None:
            return
        self._set_state(VehicleState.LINK_LOST)
        deadline = self.link_lost_since + self.safety.link_loss_wait_s
        while self.link_lost_since is not None:
            self.check()
            if time.monotonic() > deadline:
                self.streamer.stop("link lost")
                silent = (time.monotonic() - self.link_lost_since
                          + self.safety.heartbeat_timeout_s)
                raise LinkLostError(f"no message from the vehicle for {silent:.1f} s "
                                    f"(waited {self.safety.link_loss_wait_s:.1f} s)")
            self.streamer.kick()
            await asyncio.sleep(0.05)
        self._set_state(VehicleState.COMMANDING if self.streamer.active
                        else VehicleState.CONNECTED)

    async def wait_msg(self, fut: asyncio.Future[Msg], timeout_s: float) -> Msg:
        """Wait for a message future in short slices, kicking the streamer and checking the
        guards: a bounded wait of the decision loop is not a stall. TimeoutError after
        ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            self.check()
            self.streamer.kick()
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no reply within {timeout_s:.2f} s")
            done, _ = await asyncio.wait({fut}, timeout=min(0.1, left))
            if done:
                return fut.result()

    async def sleep(self, seconds: float) -> None:
        """Sleep in small slices, kicking the streamer and checking the guards."""
        end = time.monotonic() + seconds
        while True:
            await self.guard()
            left = end - time.monotonic()
            if left <= 0:
                return
            await asyncio.sleep(min(0.05, left))

    # -- commands --------------------------------------------------------------------------

    async def command(self, cmd: int, *params: float, target_comp: int = 1,
                      retries: int | None = None, timeout_s: float | None = None) -> int:
        """COMMAND_LONG with retries; returns the MAV_RESULT (ACCEPTED) or raises."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        retries = self.command_retries if retries is None else retries
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        name = mavlink.enums["MAV_CMD"][cmd].name if cmd in mavlink.enums["MAV_CMD"] else cmd

        def is_ack(m: Msg) -> bool:
            return (m.get_type() == "COMMAND_ACK" and m.command == cmd
                    and m.get_srcSystem() == self.sysid and m.get_srcComponent() == target_comp
                    and getattr(m, "target_system", 0) in (0, 255))
        for attempt in range(retries):
            self.check()
            self.commands_sent += 1
            if attempt:
                self.command_retries_used += 1
            deadline = time.monotonic() + timeout_s
            fut = self.link.expect(is_ack)
            self.link.send(self.link.mav.command_long_encode(
                self.sysid, target_comp, cmd, attempt, *p))
            try:
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    try:
                        ack = await self.wait_msg(fut, left)
                    except TimeoutError:
                        break
                    if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + timeout_s * 4
                        fut = self.link.expect(is_ack)
                        continue
                    if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                        return int(ack.result)
                    if ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                        await self.sleep(max(0.0, deadline - time.monotonic()))
                        break  # try again on the next attempt
                    rname = (mavlink.enums["MAV_RESULT"][ack.result].name
                             if ack.result in mavlink.enums["MAV_RESULT"] else str(ack.result))
                    raise CommandError(f"{name} refused by the vehicle: {rname}")
            finally:
                fut.cancel()
        raise CommandError(f"{name}: no acknowledgement after {retries} attempts of "
                           f"{timeout_s:.2f} s")

    # -- phases ----------------------------------------------------------------------------

    async def connect(self) -> None:
        """Wait for the first autopilot heartbeat."""
        deadline = time.monotonic() + self.safety.connect_timeout_s
        while self.sysid == 0:
            if time.monotonic() > deadline:
                raise LinkLostError(f"no autopilot heartbeat on {self.link.url} within "
                                    f"{self.safety.connect_timeout_s:.0f} s")
            await asyncio.sleep(0.05)
        self.last_autopilot_rx = time.monotonic()
        if self.autopilot not in ("px4", "ardupilot"):
            raise VehicleError(f"autopilot {self.autopilot} on {self.link.url}: only PX4 and "
                               "ArduPilot are supported")
        self._set_state(VehicleState.CONNECTED)
        self.events.emit("connected", autopilot=self.autopilot, sysid=self.sysid,
                         url=self.link.url)

    async def wait_ready(self) -> None:
        """Health, position estimate, GPS and home, flavour by flavour."""
        deadline = time.monotonic() + self.safety.connect_timeout_s
        if self.autopilot == "ardupilot":
            # ArduPilot sends only what is asked for; MAVSDK asks for nothing
            # (docs/mavlink-notes.md).
            for msg_id in _ARDUPILOT_STREAMS:
                with contextlib.suppress(CommandError):
                    await self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                       100_000 if msg_id != 0 else 1_000_000)
        requested_home = 0.0
        while True:
            self.check()
            r = self._ready
            if self.autopilot == "ardupilot":
                ok = r.ekf and r.gps and r.home and r.local_pos and r.global_pos
            else:
                ok = r.sys_status and r.home and r.global_pos and r.local_pos
            if ok and self._local_offset_set:
                break
            if time.monotonic() > deadline:
                missing = [k for k, v in vars(r).items() if v is False]
                raise VehicleError(f"vehicle not ready within {self.safety.connect_timeout_s:.0f}"
                                   f" s (not ok: {', '.join(missing) or 'local frame'})")
            if not r.home and time.monotonic() - requested_home > 2.0:
                requested_home = time.monotonic()
                self.link.send(self.link.mav.command_long_encode(
                    self.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.05)
        self._set_state(VehicleState.READY)
        self.events.emit("ready", autopilot=self.autopilot, local_offset=self._local_offset)

    async def set_mode(self, mode: FlightMode, *, timeout_s: float = 3.0) -> None:
        """Command a mode and confirm it over heartbeats."""
        prev = self._expected
        if prev is not None:
            self._expected = set(prev) | {mode}
        if self.autopilot == "px4":
            main, sub = _PX4_SET[mode]
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.tel.armed else 0)
            args: tuple[float, ...] = (base, main, sub)
        else:
            if mode not in _APM_SET:
                raise CommandError(f"ArduPilot has no mode for {mode.value}")
            args = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _APM_SET[mode], 0)
        # The heartbeat is the confirmation: a lost ACK must not hold us up when the
        # vehicle already reports the new mode.
        cmd = asyncio.ensure_future(self.command(mavlink.MAV_CMD_DO_SET_MODE, *args))
        acked_at: float | None = None
        try:
            while True:
                self.check()
                if self.tel.mode == mode:
                    if prev is not None:
                        self._expected = {mode}
                    self.events.emit("mode_set", mode=mode.value)
                    return
                if cmd.done() and acked_at is None:
                    cmd.result()  # a refusal or no-ACK CommandError propagates
                    acked_at = time.monotonic()
                if acked_at is not None and time.monotonic() - acked_at > timeout_s:
                    raise CommandError(f"mode {mode.value} acknowledged but not reported by "
                                       f"the vehicle within {timeout_s:.1f} s")
                self.streamer.kick()
                await asyncio.sleep(0.02)
        finally:
            cmd.cancel()
            with contextlib.suppress(BaseException):
                await cmd

    async def arm_and_takeoff(self, height_m: float, timeout_s: float) -> None:
        """Arm (refused on a vehicle we did not start unless allowed) and climb to a height
        above home. Already airborne and armed: nothing to do (taking control of it needs the
        same permission)."""
        assert self.home is not None
        airborne = self.tel.armed and self.tel.height_m > 1.0
        if not self.started_by_us and not self.allow_arm:
            from uav_soil.errors import ConfigError
            what = ("take control of an airborne vehicle" if airborne else "arm a vehicle")
            raise ConfigError(f"refusing to {what} this agent did not start: pass "
                              "--allow-arm if you are sure it is safe to fly")
        if airborne:
            self.events.emit("already_airborne", height_m=self.tel.height_m)
            self._expect_armed = True
            self._set_state(VehicleState.AIRBORNE)
            return
        if self.autopilot == "ardupilot":
            await self.set_mode(FlightMode.OFFBOARD)  # GUIDED before arming
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        end = time.monotonic() + 3.0
        while not self.tel.armed:
            if time.monotonic() > end:
                raise CommandError("arm acknowledged but the vehicle does not report armed")
            await asyncio.sleep(0.02)
        self._set_state(VehicleState.ARMED)
        self.events.emit("armed")
        self._expect_armed = True
        if self.autopilot == "px4":
            self._expected = {FlightMode.TAKEOFF, FlightMode.HOLD}
            alt = self.home.home.alt_m + height_m  # PX4: param7 is AMSL
        else:
            self._expected = {FlightMode.OFFBOARD}
            alt = height_m  # ArduPilot: relative to home
        await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                           alt)
        self.events.emit("takeoff", height_m=height_m)
        end = time.monotonic() + timeout_s
        while self.tel.height_m < height_m - 0.3:
            if time.monotonic() > end:
                raise VehicleError(f"takeoff did not reach {height_m:.1f} m within "
                                   f"{timeout_s:.0f} s (at {self.tel.height_m:.1f} m)")
            await self.guard()
            await asyncio.sleep(0.05)
        self._set_state(VehicleState.AIRBORNE)

    async def start_setpoints(self, first: Setpoint) -> None:
        """Start the stream at ``first`` and switch to OFFBOARD (PX4) / stay GUIDED."""
        self.streamer.start(first)
        if self.autopilot == "px4":
            # PX4 refuses OFFBOARD without a recent setpoint stream: prime it first.
            await self.sleep(0.3)
            await self.set_mode(FlightMode.OFFBOARD)
        self._expected = {FlightMode.OFFBOARD}
        self._set_state(VehicleState.COMMANDING)

    def set_target(self, sp: Setpoint) -> None:
        self.streamer.set_target(sp)

    async def end(self, action: str) -> None:
        """The end action: ``hover`` (hold), ``land`` or ``rtl``; the stream stops after the
        autopilot has its new mode."""
        self._ending = True
        self._set_state(VehicleState.ENDING)
        mode = {"hover": FlightMode.HOLD, "land": FlightMode.LAND, "rtl": FlightMode.RTL}[action]
        self._expected = None
        try:
            await self.set_mode(mode)
        finally:
            self.streamer.stop(f"end action {action}")
        self.events.emit("end_action", action=action)

    async def wait_landed(self, timeout_s: float) -> bool:
        """After ``land``: wait (bounded) until the vehicle is down and disarmed, so the
        report can say the sample point was reached. A mode change by someone else is still
        a pilot override."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.override is not None:
                raise PilotOverrideError(self.override)
            if not self.tel.armed or (self.tel.height_m < 0.15
                                      and abs(self.tel.vd_m_s) < 0.1):
                self.events.emit("landed", height_m=self.tel.height_m, armed=self.tel.armed)
                return True
            await asyncio.sleep(0.05)
        self.events.emit("land_timeout", height_m=self.tel.height_m)
        return False

    async def hold_then_rtl(self) -> None:
        """Ctrl-C: hold where we are, then return to launch (best effort, bounded). A vehicle
        that is not armed (interrupted before takeoff) is left alone."""
        self._ending = True
        self._set_state(VehicleState.ENDING)
        self._expected = None
        if not self.tel.armed:
            self.streamer.stop("interrupted before takeoff")
            self.events.emit("end_action", action="none (not armed)")
            return
        for mode in (FlightMode.HOLD, FlightMode.RTL):
            try:
                async with asyncio.timeout(5.0):
                    await self.set_mode(mode, timeout_s=2.0)
            except (VehicleError, TimeoutError, PilotOverrideError) as exc:
                self.events.emit("end_action_failed", mode=mode.value, error=str(exc))
            if mode is FlightMode.HOLD:
                self.streamer.stop("interrupted: hold")
        self.events.emit("end_action", action="hold_then_rtl")

    @property
    def position_fresh(self) -> bool:
        return time.monotonic() - self.tel.updated < self.safety.heartbeat_timeout_s
