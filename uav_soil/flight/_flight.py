"""The decision loop of one flight: take off, search with the one policy, move.

:class:`_Flight` owns one vehicle's search: it is the only writer of setpoints, checks every
move against the field (:mod:`uav_soil.flight._route`), waits for the vehicle to settle
before each capture and keeps the flight's statistics. :mod:`uav_soil.agent._agent` runs it
beside the link, the streamer and the recorders and writes the artefacts.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from uav_soil.errors import VehicleError
from uav_soil.flight._planner import Decision, FlightPlanner
from uav_soil.flight._record import (
    FlightRecorder,
    Settling,
    asks_to_move,
    pixel_tolerance_m,
    same_place,
)
from uav_soil.flight._route import move_legs, split_path
from uav_soil.flight._takeoff import TakeoffPoint, check_takeoff_point
from uav_soil.mission._mission import Mission
from uav_soil.records._events import EventLog, ImageArchive, TrackWriter
from uav_soil.vehicle._camera import MavlinkCamera, OpenCvCamera
from uav_soil.vehicle._targets import Capture, Setpoint
from uav_soil.vehicle._vehicle import AbortRequested, InterruptRequested, Vehicle

__all__ = ["MAX_NO_PROGRESS", "Control"]

MAX_NO_PROGRESS = 5
"""Consecutive steps whose image is taken from the same place (and so of the same view) as
the one before, although the policy asked for a move, before the search is ended as a
fault (the improved heuristic needs up to ``stall_steps`` = 4 such steps at a blob beyond
the area's edge to give it up)."""


@dataclass
class Control:
    """Requests from outside the decision loop (MQTT, signals)."""

    abort: asyncio.Event = field(default_factory=asyncio.Event)
    """Abort the search: return to launch."""
    interrupt: asyncio.Event = field(default_factory=asyncio.Event)
    """Ctrl-C / SIGTERM: hold, then return to launch."""
    paused: bool = False
    """Hold position between steps until resumed."""
    proceed: asyncio.Event = field(default_factory=asyncio.Event)
    """The operator's go-ahead for the next sortie (MQTT ``continue``, Enter at the
    terminal), cleared when a sortie starts."""
    sample_done: asyncio.Event = field(default_factory=asyncio.Event)
    """MQTT ``sample_done``: the sampler or operator says the sample is taken."""


@dataclass
class _Stats:
    steps: int = 0
    clamped: int = 0
    detours: int = 0
    distance_m: float = 0.0
    last_pos: tuple[float, float, float] | None = None
    t0_wall: float = field(default_factory=time.monotonic)
    t0_boot_ms: int | None = None
    t_boot_ms: int = 0
    last_decision: Decision | None = None
    last_capture: Capture | None = None
    captures: list[dict[str, float]] = field(default_factory=list)
    track_rows: int = 0
    no_progress: int = 0


class _Flight:
    def __init__(self, mission: Mission, vehicle: Vehicle, camera: MavlinkCamera | OpenCvCamera,
                 planner: FlightPlanner, events: EventLog, track: TrackWriter,
                 control: Control, live: bool, images: ImageArchive | None = None) -> None:
        self.m = mission
        self.images = images
        self.v = vehicle
        self.cam = camera
        self.pl = planner
        self.events = events
        self.track = track
        self.control = control
        self.live = live
        self.stats = _Stats()
        self.record = FlightRecorder(vehicle, events, track, self.stats)
        self.phase = "connecting"
        self.landed: bool | None = None
        self.not_found_reason: dict[str, Any] | None = None
        """Why the search ended without soil (summary ``not_found_reason``)."""
        self.mqtt: Any = None
        """The MQTT bridge, for the status line (None without --mqtt)."""
        self.sampling: Any = None
        """A sampling flight's record (:class:`uav_soil.records._samples.SampleLog`); None
        for one search."""
        self.upload_fence = False
        self.fence: dict[str, Any] | None = None
        self.takeoff_point: TakeoffPoint | None = None
        """Where the vehicle stood before arming, checked against the field."""
        self.between_steps: Any = None
        """Called before each search step (a sampling flight's battery check); it may raise
        to end the search."""

    # -- beside the decision loop ----------------------------------------------------------

    async def recorder(self) -> None:
        """Every position message of the vehicle → track.csv and the path length, timed by
        the vehicle's clock; PX4 EVENTs → events.jsonl. A link listener, so the record runs
        from the first message to the link's close (take-off and end actions included), at
        the autopilot's rate whatever the simulator's speed-up."""
        self.v.link.add_listener(self.record.on_message)
        await asyncio.Event().wait()

    async def status_line(self) -> None:
        while True:
            await asyncio.sleep(0.5)
            tel = self.v.tel
            d = self.stats.last_decision
            soil = f"{100 * d.soil_fraction:4.0f}%" if d else "   -"
            line = (f"\r[{self.phase:>9}] step {self.stats.steps:3d}/{self.m.search.max_steps} "
                    f"{tel.mode.value:>8} N{tel.north_m:+7.1f} E{tel.east_m:+7.1f} "
                    f"h{tel.height_m:5.1f} soil {soil} dist {self.stats.distance_m:6.1f} m "
                    + (f"{self.mqtt.status_text()} " if self.mqtt is not None else ""))
            sys.stderr.write(line)
            sys.stderr.flush()

    # -- the decision loop -----------------------------------------------------------------

    @property
    def piece_m(self) -> float:
        """The longest horizontal piece one settle may fly: half the step timeout at cruise
        speed (so it fits even in real time), at least 5 m."""
        return max(5.0, 0.5 * self.m.safety.step_timeout_s * self.m.speeds.horizontal_m_s)

    async def move_to(self, sp: Setpoint) -> bool:
        """Command a setpoint and wait (kicking the streamer) until the vehicle has settled
        on it (:class:`~uav_soil.flight._record.Settling`). A straight line there that would
        cross a hole or cut a concave edge is flown round it, corner by corner, at the
        setpoint's height (:mod:`uav_soil.flight._route`). Heights here and in the capture
        are one reference: metres above the agent's home (docs/flying.md)."""
        sp, clamped = self.pl.clamp(sp)
        if clamped:
            self.stats.clamped += 1
            self.events.emit("clamped", setpoint=_sp(sp))
        tel = self.v.tel
        if tel.position_known:
            here = (tel.north_m, tel.east_m)
            legs = move_legs(self.m.area, here, (sp.north_m, sp.east_m), self.events.emit)
            if len(legs) > 1:
                self.stats.detours += 1
                self.events.emit("step_detour", start=here, corners=legs[:-1],
                                 setpoint=_sp(sp))
                for n, e in split_path([here, *legs[:-1]], self.piece_m):
                    if not await self._settle(Setpoint(n, e, sp.down_m, sp.yaw_deg)):
                        return False
        return await self._settle(sp)

    async def _settle(self, sp: Setpoint) -> bool:
        """Send ``sp`` (already clamped and routed) and wait until settled on it, judging
        each position sample as it comes. The step timeout is vehicle time when the
        simulator is paced (lockstep), wall time otherwise."""
        v = self.v
        v.set_target(sp)
        streamer = v.streamer
        sent_before = streamer.sent
        sent_at: float | None = None
        timeout_s = self.m.safety.step_timeout_s
        end = time.monotonic() + timeout_s
        t0 = v.vehicle_s()
        tel = v.tel
        settle = self._settling(sp)
        while True:
            await v.guard()
            self._check_control()
            if self.control.paused:  # hold where it is now (mid-move, in a transit too)
                await self._paused()
                v.set_target(sp)  # resumed: on to the same setpoint, a fresh wait
                sent_before, sent_at = streamer.sent, None
                end, t0 = time.monotonic() + timeout_s, v.vehicle_s()
                settle = self._settling(sp)
                continue
            if sent_at is None and streamer.sent > sent_before:
                sent_at = time.monotonic()
            if settle.settled(tel, sent_at):
                return True
            if (v.vehicle_s() - t0 > timeout_s if v.lockstep and math.isfinite(t0)
                    else time.monotonic() > end):
                self.events.emit("arrive_timeout", error_m=settle.error_m, setpoint=_sp(sp))
                return False
            # Vehicle time runs only once the setpoint is out (paced simulator).
            await v.next_sample(0.02, pace=sent_at is not None)

    def _settling(self, sp: Setpoint) -> Settling:
        """The arrival rule for ``sp``: within a pixel of the camera's footprint there."""
        cam = self.m.camera
        return Settling(sp, tol_m=pixel_tolerance_m(-sp.down_m, cam.hfov_deg, cam.image_px))

    def _check_control(self) -> None:
        if self.control.interrupt.is_set():
            raise _Interrupted()
        if self.control.abort.is_set():
            raise _Aborted()

    async def _paused(self) -> None:
        if not self.control.paused:
            return
        phase, self.phase = self.phase, "paused"
        tel = self.v.tel
        if tel.position_known:  # hold here; an unknown position keeps the current target
            hold = self.pl.clamp(Setpoint(tel.north_m, tel.east_m, tel.down_m,
                                          self.m.search.yaw_deg))[0]
            self.v.set_target(hold)
            self.events.emit("paused", step=self.stats.steps, phase=phase, hold=_sp(hold))
        else:
            self.events.emit("paused", step=self.stats.steps, phase=phase, hold=None)
            self.events.emit("pause_position_unknown", step=self.stats.steps)
        while self.control.paused:
            self._check_control()
            await self.v.sleep(0.05)
        self.events.emit("resumed", step=self.stats.steps)
        self.phase = phase

    async def take_off(self) -> None:
        """Connect, check, take off to the start height and start the setpoint stream."""
        m, v = self.m, self.v
        await v.connect()
        self.phase = "preflight"
        await v.wait_ready()
        self.takeoff_point = check_takeoff_point(m, v, self.events)
        if self.upload_fence:  # before arming: a fence that fails refuses the take-off
            from uav_soil.vehicle._fence import upload_mission_fence
            self.phase = "fence"
            self.fence = await upload_mission_fence(
                v, m.area.shape, m.area.geofence_margin_m,
                takeoff_ne=self.takeoff_point.leg_ne,
                timeout_s=m.safety.command_timeout_s, retries=m.safety.command_retries)
            self.events.emit("fence_uploaded", **self.fence)
        await self.cam.wait_present(m.safety.connect_timeout_s)
        start = self.pl.start_setpoint()
        self.phase = "takeoff"
        await v.arm_and_takeoff(-start.down_m, m.vehicle.takeoff_timeout_s)
        tel = v.tel
        here = self.pl.clamp(Setpoint(tel.north_m, tel.east_m, start.down_m, start.yaw_deg))[0]
        await v.start_setpoints(here)
        if self.takeoff_point is not None and self.takeoff_point.leg_ne is not None:
            # Taken off outside the field: one straight leg in, the only flight outside it.
            self.phase = "to field"
            self.events.emit("leg_to_field", start=self.takeoff_point.leg_ne[0],
                             end=(here.north_m, here.east_m))
            await self._settle(here)
        self.phase = "searching"

    async def run(self) -> str:
        await self.take_off()
        await self.move_to(self.pl.start_setpoint())
        if await self.search(self.m.search.max_steps):
            return "found"
        self.not_found_reason = self._why_not_found()
        self.events.emit("not_found", **self.not_found_reason)
        return "not_found"

    async def search(self, max_steps: int) -> bool:
        """Search with :attr:`pl` from where the vehicle is, at most ``max_steps`` images;
        True when found (the vehicle is over the found point)."""
        m = self.m
        prev: tuple[Capture, bool] | None = None  # last capture, and whether a move followed
        streak = 0
        for _ in range(max_steps):
            await self._paused()
            self._check_control()
            if self.between_steps is not None:
                self.between_steps()
            cap = await self.cam.capture()
            t0 = time.perf_counter()
            d = self.pl.decide(cap)
            decide_ms = (time.perf_counter() - t0) * 1e3
            self.stats.steps += 1
            self.stats.last_decision, self.stats.last_capture = d, cap
            self.stats.captures.append({"north_m": cap.north_m, "east_m": cap.east_m,
                                        "height_m": cap.height_m, "yaw_deg": cap.yaw_deg,
                                        "level": d.level, "soil_fraction": d.soil_fraction})
            self._archive(cap, d)
            stuck = prev is not None and prev[1] and same_place(prev[0], cap, tol_m=(
                m.speeds.arrive_tolerance_m))
            self.events.emit(
                "step", step=self.stats.steps, found=d.found, soil_fraction=d.soil_fraction,
                level=d.level, reason=d.action.reason if d.action else "found",
                capture={"north_m": cap.north_m, "east_m": cap.east_m,
                         "height_m": cap.height_m, "yaw_deg": cap.yaw_deg, "index": cap.index,
                         "time_s": cap.time_s},
                action=({"dx_px": d.action.dx, "dy_px": d.action.dy,
                         "dlevel": d.action.dlevel} if d.action else None),
                setpoint=_sp(d.setpoint), clamped=d.clamped, decide_ms=decide_ms,
                no_progress=stuck)
            if d.found:
                return True
            if stuck:
                self.stats.no_progress += 1
                streak += 1
                if streak >= MAX_NO_PROGRESS:
                    raise VehicleError(
                        f"the search made no progress: {streak} steps in a row asked for a "
                        f"move, yet the vehicle captured from the same place (N "
                        f"{cap.north_m:+.2f} E {cap.east_m:+.2f} h {cap.height_m:.2f} m)")
            else:
                streak = 0
            prev = (cap, asks_to_move(m, self.pl.res_m, cap, d))
            await self.move_to(d.setpoint)
        return False

    def _why_not_found(self) -> dict[str, Any]:
        """The step budget ran out (setpoints are clamped, so the agent never leaves the area
        as a campaign episode can): what the search covered and the best image it saw."""
        m, st, pl = self.m, self.stats, self.pl
        best = max(st.captures, key=lambda c: c["soil_fraction"], default=None)
        n_wp = len(pl.waypoints)
        laps = pl.policy.waypoint_index / n_wp if n_wp else 0.0
        text = (f"truncated: no image with > {100 * m.found.soil_fraction:.0f} % soil at level "
                f"<= {m.found.max_level} in {st.steps} steps (search.max_steps)")
        if best is not None:
            text += (f"; best {100 * best['soil_fraction']:.0f} % soil at level "
                     f"{best['level']} (N {best['north_m']:+.1f} E {best['east_m']:+.1f} m)")
        text += (f"; {m.search.spec.pattern} pattern at waypoint {pl.policy.waypoint_index} "
                 f"of {n_wp} ({laps:.2f} laps); {st.clamped} setpoints clamped to the area")
        return {"reason": "truncated", "text": text, "steps": st.steps,
                "max_steps": m.search.max_steps, "pattern_laps": round(laps, 3),
                "clamped_setpoints": st.clamped,
                "best_soil_fraction": best["soil_fraction"] if best else None,
                "best_level": best["level"] if best else None}

    def _archive(self, cap: Capture, d: Decision) -> None:
        if self.images is None:
            return
        self.images.save(step=self.stats.steps, index=cap.index,
                         data=getattr(self.cam, "last_encoded", None), time_s=cap.time_s,
                         north_m=cap.north_m, east_m=cap.east_m, height_m=cap.height_m,
                         yaw_deg=cap.yaw_deg, level=d.level, soil_fraction=d.soil_fraction)


_Interrupted = InterruptRequested


_Aborted = AbortRequested


def _sp(sp: Setpoint) -> dict[str, float]:
    return {"north_m": sp.north_m, "east_m": sp.east_m, "down_m": sp.down_m,
            "yaw_deg": sp.yaw_deg}


