"""The vehicle's flight phases: an async context manager with explicit state.

connect (the first autopilot heartbeat, or the ``sysid`` asked for; PX4 or ArduPilot from
HEARTBEAT.autopilot) → ready (PX4: SYS_STATUS health and pre-arm, position, home; ArduPilot:
streams requested with SET_MESSAGE_INTERVAL, EKF_STATUS_REPORT position flags, GPS fix ≥ 3,
home) → mode before arming (PX4 Hold, ArduPilot GUIDED) → arm → takeoff → setpoints (PX4
OFFBOARD, ArduPilot GUIDED) → end action.

Every phase tells the authority core (:mod:`._authority`) what it is doing and which modes it
commands; a mode the agent did not ask for ends every phase, the end actions included, with
nothing more sent (see :mod:`._vehicle_io` for the receive side and the guards).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time

from uav_soil.errors import (
    CommandError,
    ConfigError,
    LinkLostError,
    PilotOverrideError,
    VehicleError,
)
from uav_soil.vehicle._link import mavlink
from uav_soil.vehicle._modes import FlightMode, Telemetry, VehicleState
from uav_soil.vehicle._stream import SetpointStreamer
from uav_soil.vehicle._targets import Setpoint
from uav_soil.vehicle._vehicle_io import AbortRequested, InterruptRequested, VehicleLink

__all__ = ["AbortRequested", "FlightMode", "InterruptRequested", "SetpointStreamer",
           "Telemetry", "Vehicle", "VehicleState"]

_END_MODES = {"hover": FlightMode.HOLD, "land": FlightMode.LAND, "rtl": FlightMode.RTL}


class Vehicle(VehicleLink):
    """One autopilot over a MavLink; use ``async with Vehicle(...) as v``."""

    async def __aenter__(self) -> Vehicle:
        await super().__aenter__()
        return self

    # -- phases ----------------------------------------------------------------------------

    async def connect(self) -> None:
        """Wait for the first autopilot heartbeat (of ``sysid`` when one was asked for)."""
        deadline = time.monotonic() + self.safety.connect_timeout_s
        while self.sysid == 0:
            if time.monotonic() > deadline:
                which = (f"sysid {self.wanted_sysid}" if self.wanted_sysid else "autopilot")
                heard = (f" (heard sysid {', '.join(map(str, sorted(self.other_sysids)))})"
                         if self.other_sysids else "")
                raise LinkLostError(f"no {which} heartbeat on {self.link.url} within "
                                    f"{self.safety.connect_timeout_s:.0f} s{heard}")
            await self.next_sample(0.05)
        self.last_autopilot_rx = time.monotonic()
        _ = self.flavour  # VehicleError for an autopilot without a flavour
        self._set_state(VehicleState.CONNECTED)
        self.authority.doing("preflight")
        self.events.emit("connected", autopilot=self.autopilot, sysid=self.sysid,
                         selected="asked" if self.wanted_sysid else "first heard",
                         url=self.link.url)

    async def wait_ready(self) -> None:
        """Health, position estimate, GPS and home, flavour by flavour."""
        deadline = time.monotonic() + self.safety.connect_timeout_s
        fl = self.flavour
        for msg_id, interval_us in fl.streams:
            with contextlib.suppress(CommandError):
                await self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        requested_home = 0.0
        r = self.decoder.ready
        while True:
            self.check()
            if fl.ready(r) and self.decoder.local_offset_set:
                break
            if time.monotonic() > deadline:
                missing = fl.missing(r)
                raise VehicleError(f"vehicle not ready within {self.safety.connect_timeout_s:.0f}"
                                   f" s (not ok: {', '.join(missing) or 'local frame'})"
                                   f"{self._words_since(0.0)}")
            if not r.home and time.monotonic() - requested_home > 2.0:
                requested_home = time.monotonic()
                self.link.send(self.link.mav.command_long_encode(
                    self.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
            await self.next_sample(0.05)
        self._set_state(VehicleState.READY)
        self.events.emit("ready", autopilot=self.autopilot,
                         local_offset=self.decoder.local_offset)

    async def set_mode(self, mode: FlightMode, *, timeout_s: float = 3.0) -> None:
        """Command a mode and confirm it over heartbeats; nothing is sent once the vehicle
        is not the agent's."""
        if not self.authority.request_mode(mode):
            self.check_authority()
        args = self.flavour.set_mode_args(mode, armed=self.tel.armed)
        # The heartbeat is the confirmation: a lost ACK must not hold us up when the
        # vehicle already reports the new mode.
        cmd = asyncio.ensure_future(self.command(mavlink.MAV_CMD_DO_SET_MODE, *args))
        acked_at: float | None = None
        try:
            while True:
                self.check()
                if self.tel.mode == mode:
                    self.authority.mode_confirmed(mode)
                    self.events.emit("mode_set", mode=mode.value)
                    return
                if cmd.done() and acked_at is None:
                    cmd.result()  # a refusal or no-ACK CommandError propagates
                    acked_at = time.monotonic()
                if acked_at is not None and time.monotonic() - acked_at > timeout_s:
                    raise CommandError(f"mode {mode.value} acknowledged but not reported by "
                                       f"the vehicle within {timeout_s:.1f} s")
                self.streamer.kick()
                # paced only once the command is through: the change is the vehicle's from
                # the moment it has it, at any speed-up
                await self.next_sample(0.02, pace=cmd.done())
        finally:
            cmd.cancel()
            with contextlib.suppress(BaseException):
                await cmd

    async def arm_and_takeoff(self, height_m: float, timeout_s: float) -> None:
        """Arm (refused on a vehicle we did not start unless allowed) and climb to a height
        above home. Already airborne and armed: nothing to do (taking control of it needs the
        same permission). A height that is not known never counts as reached."""
        assert self.vehicle_home is not None
        h = self.tel.height_m
        airborne = self.tel.armed and math.isfinite(h) and h > 1.0
        if not self.started_by_us and not self.allow_arm:
            what = ("take control of an airborne vehicle" if airborne else "arm a vehicle")
            raise ConfigError(f"refusing to {what} this agent did not start: pass "
                              "--allow-arm if you are sure it is safe to fly")
        if airborne:
            self.events.emit("already_airborne", height_m=h)
            self.authority.doing("taking over an airborne vehicle")
            self.authority.armed_by_agent()
            self._set_state(VehicleState.AIRBORNE)
            return
        self.authority.doing("arming")
        # A mode that arms without RC first (PX4 Hold, ArduPilot GUIDED).
        fl = self.flavour
        await self.set_mode(fl.pre_arm_mode)
        # No target streams during the take-off (a take-off after a landing to sample finds
        # the stream running): ArduCopter replaces a GUIDED take-off by a position target
        # that arrives before it leaves the ground, and then never lifts (issue 19).
        # :meth:`start_setpoints` streams again once airborne.
        if self.streamer.pause():
            self.events.emit("stream_paused", reason="take-off")
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        end = time.monotonic() + 3.0
        while not self.tel.armed:
            self.check()
            if time.monotonic() > end:
                raise CommandError("arm acknowledged but the vehicle does not report armed")
            await self.next_sample(0.02)
        self._set_state(VehicleState.ARMED)
        self.events.emit("armed")
        self.authority.armed_by_agent()
        self.authority.doing("taking off")
        self.authority.expect(fl.takeoff_modes)
        alt = fl.takeoff_alt_m(home_alt_m=self.vehicle_home.alt_m, height_m=height_m)
        await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                           alt)
        self.events.emit("takeoff", height_m=height_m)
        end = time.monotonic() + timeout_s
        while True:
            h = self.tel.height_m
            if math.isfinite(h) and h >= height_m - 0.3:
                break
            if time.monotonic() > end:
                raise VehicleError(f"takeoff did not reach {height_m:.1f} m within "
                                   f"{timeout_s:.0f} s (at "
                                   + (f"{h:.1f} m)" if math.isfinite(h) else "an unknown height)"))
            await self.guard()
            await self.next_sample(0.05)
        self._set_state(VehicleState.AIRBORNE)

    async def start_setpoints(self, first: Setpoint) -> None:
        """Start the stream at ``first`` and switch to OFFBOARD (PX4) / GUIDED (ArduPilot,
        when it is not in GUIDED already)."""
        self.authority.doing("starting the setpoint stream")
        self.streamer.start(first)
        fl = self.flavour
        if fl.offboard_prime_s > 0:
            # It refuses OFFBOARD without a recent setpoint stream: prime it first (paced,
            # the simulator holds until two setpoints are out, then the flavour's prime time).
            sent, end = self.streamer.sent, time.monotonic() + 1.0
            while self.streamer.sent < sent + 2 and time.monotonic() < end:
                await self.next_sample(0.02, pace=False)
                self.alive()
            await self.sleep(fl.offboard_prime_s)
        if fl.offboard_reset or self.tel.mode is not FlightMode.OFFBOARD:
            await self.set_mode(FlightMode.OFFBOARD)
        self.authority.expect(frozenset({FlightMode.OFFBOARD}))
        self.authority.doing("searching")
        self._set_state(VehicleState.COMMANDING)

    def set_target(self, sp: Setpoint) -> None:
        """The stream's new target, sent at once (not at the stream's next period)."""
        self.check_authority()
        self.streamer.set_target(sp)
        if self.streamer.active:
            try:
                self.streamer.tick()
            except VehicleError as exc:  # as the stream's own loop: the stream ends
                self.streamer.stop(f"send failed: {exc}")

    def _begin_ending(self, step: str, plan: tuple[FlightMode, ...]) -> None:
        self._ending = True
        self._set_state(VehicleState.ENDING)
        self.authority.doing(step, plan)

    def finished(self) -> None:
        """The agent has nothing more to command: later mode changes are not its business."""
        self.authority.finish()

    async def end(self, action: str) -> None:
        """The end action: ``hover`` (hold), ``land`` or ``rtl``; the stream stops after the
        autopilot has its new mode. A foreign mode before that: nothing is sent, the Yield's
        error is raised."""
        mode = _END_MODES[action]
        self._begin_ending(f"end action {action}", (mode,))
        if mode is not FlightMode.HOLD:
            self.authority.landing_planned()
        try:
            await self.set_mode(mode)
        finally:
            self.streamer.stop(f"end action {action}")
        self.events.emit("end_action", action=action)

    async def wait_landed(self, timeout_s: float) -> bool:
        """After ``land``: wait (bounded) until the vehicle is down and disarmed, so the
        report can say the sample point was reached. A mode change by someone else is still
        the end of the agent's authority."""
        self.authority.doing("landing at the found point")
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.check_authority()
            h = self.tel.height_m
            if self.authority.disarm_unconfirmed:
                pass  # down, or killed in the air: the autopilot's ground report decides
            elif not self.tel.armed or (math.isfinite(h) and h < 0.15
                                        and abs(self.tel.vd_m_s) < 0.1):
                self.events.emit("landed", height_m=h, armed=self.tel.armed)
                return True
            await self.next_sample(0.05)
        self.events.emit("land_timeout", height_m=self.tel.height_m)
        return False

    async def land_to_sample(self, timeout_s: float) -> None:
        """A sampling flight's ``on_found = "land"``: land here and wait (bounded) until the
        autopilot has disarmed on the ground, by its own report; :meth:`arm_and_takeoff` and
        :meth:`start_setpoints` take off again. Unlike :meth:`end` nothing ends: the stream
        keeps holding its target (LAND does not fly it) and the watchdog is kicked, the
        disarm on the ground (and PX4's return to the agent's last mode) is expected, and
        any other mode, or a disarm in the air, still ends everything."""
        self.authority.doing("landing to sample", (FlightMode.LAND,))
        await self.set_mode(FlightMode.LAND)
        self.authority.touchdown_planned()
        end = time.monotonic() + timeout_s
        # Until the authority has seen the disarm on the ground (and PX4's return to the
        # agent's last mode): a disarm in the air, or any other mode, raises in the guard.
        while self.tel.armed or self.authority.settling:
            if time.monotonic() > end:
                h = self.tel.height_m
                raise VehicleError(f"landing to sample: not down and disarmed within "
                                   f"{timeout_s:.0f} s (at "
                                   + (f"{h:.1f} m)" if math.isfinite(h) else "an unknown "
                                      "height)"))
            await self.guard()
            await self.next_sample(0.05)
        self._set_state(VehicleState.READY)
        self.events.emit("landed_to_sample", height_m=self.tel.height_m)

    async def hold_then_rtl(self) -> None:
        """Ctrl-C: hold where we are, then return to launch (best effort, bounded; a failed
        step is recorded in :attr:`end_failures`). A vehicle that is not armed (interrupted
        before takeoff) is left alone; a foreign mode at any point ends it, nothing more
        sent, and raises the Yield's error."""
        self._begin_ending("interrupted: hold, then return to launch",
                           (FlightMode.HOLD, FlightMode.RTL))
        if not self.tel.armed:
            self.streamer.stop("interrupted before takeoff")
            self.events.emit("end_action", action="none (not armed)")
            return
        try:
            for mode in (FlightMode.HOLD, FlightMode.RTL):
                if mode is FlightMode.RTL:
                    self.authority.landing_planned()
                try:
                    async with asyncio.timeout(5.0):
                        await self.set_mode(mode, timeout_s=2.0)
                except (PilotOverrideError, VehicleError, TimeoutError) as exc:
                    self.check_authority()  # a Yield ends the sequence
                    self.fail_end(mode.value, exc)
                if mode is FlightMode.HOLD:
                    self.streamer.stop("interrupted: hold")
        finally:
            self.streamer.stop("interrupted")
        self.events.emit("end_action", action="hold_then_rtl")

    def fail_end(self, what: str, exc: BaseException) -> None:
        """Record an end action that failed (for the screen and the summary)."""
        msg = f"{what}: {exc or type(exc).__name__}"
        self.end_failures.append(msg)
        self.events.emit("end_action_failed", mode=what, error=str(exc))

    @property
    def position_fresh(self) -> bool:
        return time.monotonic() - self.tel.updated < self.safety.heartbeat_timeout_s
