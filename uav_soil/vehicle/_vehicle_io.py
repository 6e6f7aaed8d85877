"""The vehicle's asyncio shell: receive dispatch, background loops, guards and commands over
a :class:`MavLink`, around the sans-IO parts (:mod:`._modes`, :mod:`._telemetry`,
:mod:`._authority`, :mod:`._stream`). The flight phases are :class:`._vehicle.Vehicle`.

The shell only moves bytes and time; the rules are the core's:

* Every setpoint and every command asks :class:`~._authority.Authority` first, synchronously
  before the send: once a heartbeat reported a mode the agent did not ask for, nothing more
  goes out, in any phase including the end actions (PilotOverrideError, exit 4; an autopilot
  failsafe is VehicleFailsafeError, exit 3).
* :class:`~._stream.SetpointStreamer` streams only while the decision loop checks in; a stall
  stops it for good and the decision loop is told (StallError at its next check).
* The autopilot's landed state (EXTENDED_SYS_STATE; from the position when it never sends
  one: within 1 m of home's height and still) goes to the authority, which judges a disarm
  during the agent's own landing by it.
* Silence from the autopilot longer than ``heartbeat_timeout_s`` is a link loss; the agent
  waits ``link_loss_wait_s`` for it to come back, then raises LinkLostError (exit 3).

Commands are COMMAND_LONG with explicit retries and per-attempt timeouts (the confirmation
field counts the retries); a refusal raises CommandError with the MAV_RESULT and the
autopilot's own words.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque

from uav_soil.errors import (
    CommandError,
    ConfigError,
    LinkLostError,
    PilotOverrideError,
    StallError,
    VehicleError,
    VehicleFailsafeError,
)
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._mission import SafetySpec
from uav_soil.records._events import EventLog
from uav_soil.vehicle import flavours
from uav_soil.vehicle._authority import Authority, Yield
from uav_soil.vehicle._link import MavLink, Msg, mavlink
from uav_soil.vehicle._modes import (
    FlightMode,
    StatusTextJoiner,
    Telemetry,
    VehicleState,
    command_name,
    result_name,
)
from uav_soil.vehicle._pace import Pacer
from uav_soil.vehicle._stream import SetpointStreamer
from uav_soil.vehicle._targets import Setpoint
from uav_soil.vehicle._telemetry import TelemetryDecoder
from uav_soil.vehicle.flavours import Flavour

__all__ = ["AbortRequested", "InterruptRequested", "VehicleLink", "yield_error"]


class InterruptRequested(Exception):
    """Ctrl-C / SIGTERM while the decision loop waits: the agent holds, then returns."""


class AbortRequested(Exception):
    """An ``abort`` command (MQTT) while the decision loop waits: the agent returns home."""


_TYPE_MASK_POS_YAW = 0x9F8
"""SET_POSITION_TARGET_LOCAL_NED: position + yaw (velocity, acceleration, yaw rate ignored)."""

_PACE_AFTER_WALL_S = 0.05
"""Wall seconds a paced wait for a reply waits before it lets the simulator run."""

_STREAM_FAULTS = ("stall", "send failed")
"""Stream stops that are the agent's own fault: the decision loop is told."""

_FALLBACK_GROUND_M = 1.0
_FALLBACK_STILL_M_S = 0.3
"""Without EXTENDED_SYS_STATE: on the ground within this height of home, this still."""


def yield_error(y: Yield) -> VehicleError | PilotOverrideError:
    """The exception a Yield raises in the decision loop."""
    return PilotOverrideError(y.message()) if y.by == "pilot" else VehicleFailsafeError(
        y.message())


class VehicleLink:
    """One autopilot over a MavLink: its state, its guards and its commands."""

    def __init__(self, link: MavLink, safety: SafetySpec, events: EventLog, *,
                 started_by_us: bool = False, allow_arm: bool = False, sysid: int = 0,
                 field_anchor: GeoPoint | None = None, interrupt: asyncio.Event | None = None,
                 abort: asyncio.Event | None = None) -> None:
        if not 0 <= sysid <= 255:
            raise ConfigError(f"--sysid must be in 1..255 (0: the first heard), got {sysid}")
        self.link = link
        self.safety = safety
        self.events = events
        self.started_by_us = started_by_us
        self.allow_arm = allow_arm
        self.wanted_sysid = sysid
        """The autopilot asked for (0: the first one heard)."""
        self.command_retries = safety.command_retries
        self.command_timeout_s = safety.command_timeout_s
        self.last_statustext = ""
        self.texts: deque[tuple[float, int, str]] = deque(maxlen=32)
        """Whole autopilot texts (time, severity, words), newest last."""
        self.state = VehicleState.DISCONNECTED
        self.autopilot = ""
        """The flavour's name once an autopilot is selected (``unsupported (N)`` without one)."""
        self._flavour: Flavour | None = None
        self.sysid = 0
        self.other_sysids: set[int] = set()
        """Autopilots heard that are not the selected one."""
        self.decoder = TelemetryDecoder(anchor=field_anchor)
        self.authority = Authority()
        self._joiner = StatusTextJoiner()
        self.last_autopilot_rx = 0.0
        self.last_heartbeat = 0.0
        self.link_lost_since: float | None = None
        self.camera_seen = False
        self._tasks: list[asyncio.Task[None]] = []
        self._tg: asyncio.TaskGroup | None = None
        self.streamer = SetpointStreamer(self._send_setpoint, rate_hz=safety.setpoint_rate_hz,
                                         stall_timeout_s=safety.stall_timeout_s,
                                         on_stop=self._on_stream_stop)
        self.stream_fault: str | None = None
        self.commands_sent = 0
        self.command_retries_used = 0
        self.end_failures: list[str] = []
        """End actions that failed (mode: error), for the screen and the summary."""
        self.interrupt = interrupt
        """Set by the agent's signal handler; :meth:`check` raises InterruptRequested."""
        self.abort = abort
        """Set by an MQTT ``abort``; :meth:`check` raises AbortRequested."""
        self.override_event = asyncio.Event()
        self._ending = False
        self._landed_state_heard = False
        self.pacer = Pacer()
        """The vehicle's clock; with ``pacer.lockstep`` (``fly --sim``) vehicle time runs only
        while the decision loop waits on the vehicle (:meth:`pace`), so the agent's own time -
        image fetch, decision, the asyncio loop's latency - is not vehicle time at any
        speed-up."""
        link.add_listener(self._on_msg)

    @property
    def flavour(self) -> Flavour:
        """The selected autopilot's flavour; VehicleError before one is heard, or when its
        HEARTBEAT.autopilot has none."""
        if self._flavour is None:
            raise VehicleError(f"autopilot {self.autopilot or '(none heard)'} on "
                               f"{self.link.url}: only "
                               f"{' and '.join(f.label for f in flavours.all_flavours())} "
                               "are supported")
        return self._flavour

    @property
    def tel(self) -> Telemetry:
        return self.decoder.tel

    @property
    def frame(self) -> LocalFrame | None:
        """The field frame every position of the agent is in (:mod:`._telemetry`)."""
        return self.decoder.frame

    @property
    def vehicle_home(self) -> GeoPoint | None:
        """The vehicle's own home (its take-off point), as first reported."""
        return self.decoder.vehicle_home

    @property
    def override(self) -> str | None:
        y = self.authority.yielded
        return y.message() if y is not None else None

    # -- context ---------------------------------------------------------------------------

    async def __aenter__(self) -> VehicleLink:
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
        if reason.startswith(_STREAM_FAULTS):
            self.stream_fault = reason
            self.authority.stream_stopped(reason)

    # -- receive ---------------------------------------------------------------------------

    def _on_msg(self, m: Msg) -> None:
        t = m.get_type()
        src_c = m.get_srcComponent()
        now = time.monotonic()
        if t == "HEARTBEAT":
            if m.type == mavlink.MAV_TYPE_CAMERA or src_c == mavlink.MAV_COMP_ID_CAMERA:
                self.camera_seen = True
                return
            if (m.type == mavlink.MAV_TYPE_GCS or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID
                    or src_c != mavlink.MAV_COMP_ID_AUTOPILOT1):
                return
            src = m.get_srcSystem()
            if self.sysid == 0 and self.wanted_sysid in (0, src):
                self.sysid = src
                # The flavour is chosen here, once.
                self._flavour = flavours.for_heartbeat(m.autopilot)
                self.autopilot = (self._flavour.name if self._flavour is not None
                                  else f"unsupported ({m.autopilot})")
                self.decoder.flavour = self._flavour
            if src != self.sysid:
                if src not in self.other_sysids:
                    self.other_sysids.add(src)
                    self.events.emit("other_autopilot", sysid=src, selected=self.sysid or None)
                return
            self.last_heartbeat = now
            self._on_heartbeat(m, now)
        if self.sysid == 0 or m.get_srcSystem() != self.sysid:
            return
        if src_c == 1 or t == "HEARTBEAT":
            self.last_autopilot_rx = now
        if t == "STATUSTEXT":
            self._on_statustext(m, now)
        elif self._fed(m, now) and self.frame is not None:
            h, o = self.vehicle_home, self.frame.home
            assert h is not None
            self.events.emit("home", lat_deg=h.lat_deg, lon_deg=h.lon_deg, alt_m=h.alt_m,
                             frame={"lat_deg": o.lat_deg, "lon_deg": o.lon_deg,
                                    "alt_m": o.alt_m})
        elif t == "EXTENDED_SYS_STATE" and src_c == 1:
            state = int(m.landed_state)
            if state != mavlink.MAV_LANDED_STATE_UNDEFINED:
                self._landed_state_heard = True
                self._on_ground(state == mavlink.MAV_LANDED_STATE_ON_GROUND, now)
        elif (t in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT") and not self._landed_state_heard
              and self.tel.position_known):
            tel = self.tel
            self._on_ground(abs(tel.height_m) < _FALLBACK_GROUND_M
                            and abs(tel.vd_m_s) < _FALLBACK_STILL_M_S, now)

    def _on_ground(self, on_ground: bool, now: float) -> None:
        if on_ground != self.authority.on_ground:
            self.events.emit("landed_state", on_ground=on_ground)
        y = self.authority.ground(on_ground=on_ground, now_s=now)
        if y is not None:
            self._yielded(y)

    def _fed(self, m: Msg, now: float) -> bool:
        """Feed the decoder and the vehicle's clock."""
        fixed = self.decoder.feed(m, now)
        self.pacer.heard(getattr(m, "time_boot_ms", None))
        return fixed

    def _on_statustext(self, m: Msg, now: float) -> None:
        for st in self._joiner.feed(source=(m.get_srcSystem(), m.get_srcComponent()),
                                    severity=m.severity, text=m.text,
                                    text_id=int(getattr(m, "id", 0) or 0),
                                    chunk_seq=int(getattr(m, "chunk_seq", 0) or 0)):
            if st.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.last_statustext = st.text
            self.texts.append((now, st.severity, st.text))
            self.events.emit("statustext", severity=st.severity, text=st.text)
            before = self.authority.yielded
            self.authority.statustext(st, now_s=now)
            after = self.authority.yielded
            if after is not None and after is not before:
                self.events.emit("override_reclassified", by=after.by, reason=after.reason)

    def _on_heartbeat(self, m: Msg, now: float) -> None:
        tel = self.tel
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        f = self._flavour
        mode = f.decode_mode(m.custom_mode) if f is not None else FlightMode.OTHER
        changed = mode != tel.mode or armed != tel.armed
        tel.armed, tel.mode, tel.custom_mode = armed, mode, m.custom_mode
        if changed:
            self.events.emit("vehicle_mode", mode=mode.value, armed=armed,
                             custom_mode=m.custom_mode)
        y = self.authority.heartbeat(mode=mode, armed=armed, now_s=now,
                                     system_status=int(m.system_status),
                                     custom_mode=int(m.custom_mode))
        if y is not None:
            self._yielded(y)

    def _yielded(self, y: Yield) -> None:
        # Synchronously, before anything else can send: the stream stops here.
        self.streamer.stop(f"override: {y.reason}")
        self._set_state(VehicleState.OVERRIDDEN)
        self.events.emit("override", by=y.by, reason=y.reason, pending=y.pending,
                         autopilot_said=list(y.autopilot_said))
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
        if not sp.is_finite() or not self.authority.may_stream:
            return  # belt and braces: the streamer already refuses / was stopped
        ox, oy, oz = self.decoder.local_offset
        self.link.send(self.link.mav.set_position_target_local_ned_encode(
            int(time.monotonic() * 1000) & 0xFFFFFFFF, self.sysid, 1,
            mavlink.MAV_FRAME_LOCAL_NED, _TYPE_MASK_POS_YAW,
            sp.north_m + ox, sp.east_m + oy, sp.down_m + oz, 0, 0, 0, 0, 0, 0,
            math.radians(sp.yaw_deg), 0))

    # -- guards used by the decision loop --------------------------------------------------

    def check_authority(self) -> None:
        """Raise if the vehicle is no longer the agent's to command (any phase)."""
        y = self.authority.yielded
        if y is not None:
            raise yield_error(y)

    def check(self) -> None:
        """Raise if someone else took over, the stream stalled, or we were interrupted;
        called on every decision-loop iteration."""
        self.check_authority()
        if self._ending:
            return
        if self.stream_fault is not None:
            raise StallError(f"the agent's setpoint stream stopped ({self.stream_fault})")
        if self.interrupt is not None and self.interrupt.is_set():
            raise InterruptRequested()
        if self.abort is not None and self.abort.is_set():
            raise AbortRequested()

    def alive(self) -> None:
        """The decision loop checks in: kick the watchdog, then check (so a stall the kick
        found is reported at once)."""
        self.streamer.kick()
        self.check()

    async def guard(self) -> None:
        """Check override and link; on a link loss wait up to ``link_loss_wait_s`` for it to
        come back (the stream keeps holding the current setpoint), else raise LinkLostError."""
        self.alive()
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

    # -- time: the vehicle's when the simulator is paced ---------------------------------

    @property
    def lockstep(self) -> bool:
        """Whether a lockstep simulator is paced (:class:`~._pace.Pacer`)."""
        return self.pacer.lockstep

    def pace(self) -> None:
        """Lockstep: let the simulator run one stream period past the newest sample. Only
        waits on the vehicle call this; nothing is sent to a vehicle that is not paced."""
        now = time.monotonic()
        if self.sysid and self.pacer.ask_clock(now):
            with contextlib.suppress(VehicleError):
                self.link.send(self.link.mav.command_long_encode(
                    self.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0, 0))
        until = self.pacer.permit(now)
        if until is None:
            return
        with contextlib.suppress(VehicleError):
            self.link.send(self.link.mav.named_value_int_encode(
                self.pacer.sample_ms & 0xFFFFFFFF, b"sim_until", until & 0x7FFFFFFF))

    def vehicle_s(self) -> float:
        """The vehicle's clock (its newest ``time_boot_ms``), seconds; NaN before."""
        return self.pacer.vehicle_s

    async def next_sample(self, timeout_s: float, *, pace: bool = True) -> None:
        """Wait for the vehicle's next sample, or ``timeout_s`` of wall time; with ``pace``,
        a lockstep simulator is let run to it. The waits on the vehicle use this instead of
        a fixed sleep, so they react on the sample that decides them."""
        if pace:
            self.pace()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(self.pacer.next_sample()), timeout_s)

    async def wait_msg(self, fut: asyncio.Future[Msg], timeout_s: float, *,
                       pace: bool = False) -> Msg:
        """Wait for a message future in short slices, kicking the streamer and checking the
        guards: a bounded wait of the decision loop is not a stall. TimeoutError after
        ``timeout_s``. With ``pace`` (a reply that takes vehicle time, as a capture's
        exposure does) a lockstep simulator is let run, for at most ``timeout_s`` of
        vehicle time, so a lost reply costs the same vehicle time at any speed-up."""
        end = time.monotonic() + timeout_s
        t0 = self.vehicle_s()
        # A reply that needs no vehicle time (a capture without latency) comes at once: only
        # after a short wall wait for it is the simulator let run, so that it has not run on
        # before a reply that was already on its way.
        hold_until = time.monotonic() + _PACE_AFTER_WALL_S
        while True:
            self.alive()
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no reply within {timeout_s:.2f} s")
            if time.monotonic() < hold_until:
                await asyncio.wait({fut}, timeout=min(hold_until - time.monotonic(), left))
            elif pace and not self.vehicle_s() - t0 >= timeout_s:
                self.pace()
                await asyncio.wait({fut, self.pacer.next_sample()}, timeout=min(0.1, left),
                                   return_when=asyncio.FIRST_COMPLETED)
            else:
                await asyncio.wait({fut}, timeout=min(0.1, left))
            if fut.done():
                return fut.result()

    async def sleep(self, seconds: float) -> None:
        """Sleep in small slices, kicking the streamer and checking the guards. Paced
        (lockstep), the sleep is ``seconds`` of vehicle time (bounded by ``seconds`` + 2 s
        of wall); otherwise of wall time."""
        end = time.monotonic() + seconds
        t0 = self.vehicle_s()
        if self.lockstep and math.isfinite(t0):
            end += 2.0
        while True:
            await self.guard()
            left = end - time.monotonic()
            if left <= 0:
                return
            if self.lockstep and math.isfinite(t0):
                if self.vehicle_s() - t0 >= seconds:
                    return
                await self.next_sample(min(0.05, left))
            else:
                await asyncio.sleep(min(0.05, left))

    # -- commands --------------------------------------------------------------------------

    def _words_since(self, t0: float) -> str:
        said = [txt for t, sev, txt in self.texts
                if t >= t0 and sev <= mavlink.MAV_SEVERITY_WARNING]
        return f"; vehicle said: {' / '.join(dict.fromkeys(said))!r}" if said else ""

    async def command(self, cmd: int, *params: float, target_comp: int = 1,
                      retries: int | None = None, timeout_s: float | None = None) -> int:
        """COMMAND_LONG with retries; returns the MAV_RESULT (ACCEPTED) or raises. Each
        attempt asks the authority first: nothing is sent once the vehicle is not ours."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        retries = self.command_retries if retries is None else retries
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        name = command_name(cmd)
        t0 = time.monotonic()
        last_result: int | None = None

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
                    last_result = int(ack.result)
                    if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + timeout_s * 4
                        fut = self.link.expect(is_ack)
                        continue
                    if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                        return int(ack.result)
                    if ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                        await self.sleep(max(0.0, deadline - time.monotonic()))
                        break  # try again on the next attempt
                    await asyncio.sleep(0.05)  # the reason's STATUSTEXT may trail the ACK
                    raise CommandError(f"{name} refused by the vehicle: "
                                       f"{result_name(last_result)}{self._words_since(t0)}")
            finally:
                fut.cancel()
        if last_result is not None:
            raise CommandError(f"{name} refused by the vehicle: {result_name(last_result)} "
                               f"(last of {retries} attempts){self._words_since(t0)}")
        raise CommandError(f"{name}: no acknowledgement after {retries} attempts of "
                           f"{timeout_s:.2f} s{self._words_since(t0)}")
