"""The mission agent: connect, take off, search with the one policy, end, write artefacts.

The decision loop is the only writer of setpoints; everything else (heartbeat, setpoint
stream, link monitor, telemetry recorder, status line, MQTT) runs beside it in one
asyncio.TaskGroup with named tasks.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import sys
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_soil.agent._camera import ColourSegmenter, MavlinkCamera, OpenCvCamera
from uav_soil.agent._events import EventLog, ImageArchive, TrackWriter, json_safe
from uav_soil.agent._link import MavLink
from uav_soil.agent._mission import Mission
from uav_soil.agent._planner import Capture, Decision, FlightPlanner, Setpoint
from uav_soil.agent._record import FlightRecorder, Settling, asks_to_move, same_place
from uav_soil.agent._route import move_legs, split_path
from uav_soil.agent._sim import SimProcess
from uav_soil.agent._vehicle import AbortRequested, InterruptRequested, Vehicle
from uav_soil.errors import (
    EXIT_INTERNAL,
    LinkLostError,
    PilotOverrideError,
    UavSoilError,
    VehicleError,
    VehicleFailsafeError,
)

__all__ = ["Control", "FlightResult", "fly_mission"]

EXIT_FOUND, EXIT_NOT_FOUND, EXIT_INPUT, EXIT_VEHICLE, EXIT_OVERRIDE, EXIT_INTERRUPTED = (
    0, 1, 2, 3, 4, 130)

_FAILSAFE_WORDS_WAIT_S = 0.5
"""After a takeover, how long the link keeps listening for the autopilot's failsafe text."""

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


@dataclass
class FlightResult:
    """How a flight ended."""

    status: str
    exit_code: int
    summary: dict[str, Any]
    run_dir: Path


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
        """A sampling flight's record (:class:`._sampling.SampleLog`); None for one search."""
        self.upload_fence = False
        self.fence: dict[str, Any] | None = None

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
        on it (:class:`~uav_soil.agent._record.Settling`). A straight line there that would
        cross a hole or cut a concave edge is flown round it, corner by corner, at the
        setpoint's height (:mod:`uav_soil.agent._route`). Heights here and in the capture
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
        """Send ``sp`` (already clamped and routed) and wait until settled on it."""
        self.v.set_target(sp)
        streamer = self.v.streamer
        sent_before = streamer.sent
        sent_at: float | None = None
        end = time.monotonic() + self.m.safety.step_timeout_s
        tel = self.v.tel
        settle = Settling(sp, tol_m=self.m.speeds.arrive_tolerance_m)
        while True:
            await self.v.guard()
            self._check_control()
            if sent_at is None and streamer.sent > sent_before:
                sent_at = time.monotonic()
            if settle.settled(tel, sent_at):
                return True
            if time.monotonic() > end:
                self.events.emit("arrive_timeout", error_m=settle.error_m, setpoint=_sp(sp))
                return False
            await asyncio.sleep(0.02)

    def _check_control(self) -> None:
        if self.control.interrupt.is_set():
            raise _Interrupted()
        if self.control.abort.is_set():
            raise _Aborted()

    async def _paused(self) -> None:
        if not self.control.paused:
            return
        self.events.emit("paused", step=self.stats.steps)
        self.phase = "paused"
        tel = self.v.tel
        if tel.position_known:  # hold here; an unknown position keeps the current target
            self.v.set_target(self.pl.clamp(Setpoint(tel.north_m, tel.east_m, tel.down_m,
                                                     self.m.search.yaw_deg))[0])
        else:
            self.events.emit("pause_position_unknown", step=self.stats.steps)
        while self.control.paused:
            self._check_control()
            await self.v.sleep(0.05)
        self.events.emit("resumed", step=self.stats.steps)
        self.phase = "searching"

    async def take_off(self) -> None:
        """Connect, check, take off to the start height and start the setpoint stream."""
        m, v = self.m, self.v
        await v.connect()
        self.phase = "preflight"
        await v.wait_ready()
        if self.upload_fence:  # before arming: a fence that fails refuses the take-off
            from uav_soil.agent._fence import upload_mission_fence
            self.phase = "fence"
            self.fence = await upload_mission_fence(
                v, m.area.shape, m.area.geofence_margin_m, m.home,
                timeout_s=m.safety.command_timeout_s, retries=m.safety.command_retries)
            self.events.emit("fence_uploaded", **self.fence)
        await self.cam.wait_present(m.safety.connect_timeout_s)
        start = self.pl.start_setpoint()
        self.phase = "takeoff"
        await v.arm_and_takeoff(-start.down_m, m.vehicle.takeoff_timeout_s)
        tel = v.tel
        here = self.pl.clamp(Setpoint(tel.north_m, tel.east_m, start.down_m, start.yaw_deg))[0]
        await v.start_setpoints(here)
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


@contextlib.asynccontextmanager
async def _signals(control: Control) -> AsyncIterator[None]:
    loop = asyncio.get_running_loop()
    installed: list[signal.Signals] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, control.interrupt.set)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            pass
    try:
        yield
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


async def fly_mission(mission: Mission, url: str, run_dir: Path, *, started_by_us: bool,
                      allow_arm: bool = False, camera_source: str | None = None,
                      mqtt_url: str | None = None, live: bool = False,
                      control: Control | None = None, sysid: int = 0, web: str | None = None,
                      sim_factory: Callable[[int], SimProcess] | None = None,
                      upload_fence: bool = False) -> FlightResult:
    """Fly one mission over ``url``; artefacts go to ``run_dir``. With ``sim_factory`` the
    link is opened first (``udpin://127.0.0.1:0``) and the simulator is started with its
    port. ``sysid`` selects the autopilot (0: the first heard). With ``web`` ([HOST:]PORT)
    the mission view is served (uav_soil.web)."""
    sim_context: dict[str, Any] | None = {} if sim_factory is not None else None
    run_dir.mkdir(parents=True, exist_ok=True)
    control = control or Control()
    events = EventLog(run_dir / "events.jsonl")
    track = TrackWriter(run_dir / "track.csv")
    planner = FlightPlanner(mission)
    status, code, error = "error", EXIT_VEHICLE, ""
    flight: _Flight | None = None
    vehicle: Vehicle | None = None
    events.emit("start", mission=mission.name, file=mission.path, url=url,
                method=mission.search.spec.name)
    bridge: Any = None
    async with contextlib.AsyncExitStack() as outer:
        if mqtt_url:
            # Outermost, so the final status still goes out after the link has closed.
            from uav_soil.agent._mqtt import MqttBridge, parse_mqtt_url
            parse_mqtt_url(mqtt_url)
            bridge = await outer.enter_async_context(
                MqttBridge(mqtt_url, mission.vehicle.name, events, None, control))
        server: Any = None
        if web is not None:
            from uav_soil.web import serve_flight
            server = await outer.enter_async_context(
                serve_flight(web, mission, events, control))
            server.bridge = bridge
            print(f"web view     {server.url}", file=sys.stderr, flush=True)
        try:
            async with contextlib.AsyncExitStack() as stack:
                await stack.enter_async_context(_signals(control))
                link = await stack.enter_async_context(MavLink(url, tlog=run_dir / "flight.tlog"))
                if sim_factory is not None and sim_context is not None:
                    sim = await stack.enter_async_context(sim_factory(link.local_port))
                    url = f"udpin://127.0.0.1:{link.local_port}"
                    sim_context.update(pid=sim.pid, seed=sim.seed, speedup=sim.speedup,
                                       autopilot=sim.autopilot, loss=sim.loss,
                                       ready=sim.ready, world=sim.world(), process=sim)
                    w = sim_context["world"]
                    sim_context["world_matches"] = bool(
                        abs(w.soil.abundance - float(sim.ready.get("world", {}).get(
                            "abundance", -1))) < 1e-4)
                    if server is not None:
                        server.sim_world = w
                    events.emit("sim_started", pid=sim.pid, ready=sim.ready)
                vehicle = await stack.enter_async_context(
                    Vehicle(link, mission.safety, events, started_by_us=started_by_us,
                            allow_arm=allow_arm, sysid=sysid))
                vehicle.interrupt = control.interrupt
                vehicle.abort = control.abort
                camera: MavlinkCamera | OpenCvCamera
                if camera_source:
                    camera = OpenCvCamera(vehicle, camera_source, segmenter=ColourSegmenter())
                    stack.callback(camera.close)
                else:
                    camera = MavlinkCamera(vehicle)
                flight = _Flight(mission, vehicle, camera, planner, events, track, control, live,
                                 images=ImageArchive(run_dir / "images"))
                flight.upload_fence = upload_fence
                if bridge is not None:
                    bridge.vehicle = vehicle
                    flight.mqtt = bridge
                if server is not None:
                    server.flight = flight
                async with asyncio.TaskGroup() as tg:
                    side = [tg.create_task(flight.recorder(), name="telemetry-recorder")]
                    if live:
                        side.append(tg.create_task(flight.status_line(), name="status-line"))
                    if bridge is not None:
                        side.append(tg.create_task(bridge.telemetry_loop(), name="mqtt-telemetry"))
                    try:
                        if mission.sampling.scheme == "single":
                            status = await flight.run()
                        else:
                            from uav_soil.agent._sampling import fly_sampling
                            from uav_soil.plan import sampling_plan
                            status = await fly_sampling(flight, sampling_plan(mission), run_dir,
                                                        (sim_context or {}).get("world"))
                        flight.phase = "ending"
                        if status == "found":
                            code = EXIT_FOUND
                            await vehicle.end(mission.on_found)
                            if mission.on_found == "land":
                                flight.phase = "landing"
                                flight.landed = await vehicle.wait_landed(
                                    mission.vehicle.takeoff_timeout_s)
                        else:  # not found, or a sampling flight's last cell done
                            code = EXIT_FOUND if status == "sampled" else EXIT_NOT_FOUND
                            await vehicle.end("rtl")
                        vehicle.finished()
                    except _Aborted:
                        status, code = "aborted", EXIT_NOT_FOUND
                        flight.phase = "ending"
                        events.emit("abort_requested")
                        if vehicle.tel.armed:
                            await vehicle.end("rtl")
                        else:
                            vehicle.streamer.stop("aborted before takeoff")
                        vehicle.finished()
                    except _Interrupted:
                        status, code = "interrupted", EXIT_INTERRUPTED
                        flight.phase = "ending"
                        events.emit("interrupted")
                        await vehicle.hold_then_rtl()
                        vehicle.finished()
                    except PilotOverrideError:
                        # The autopilot's words may trail its mode change: a failsafe text
                        # arriving now still makes it the autopilot's (bounded wait).
                        await asyncio.sleep(_FAILSAFE_WORDS_WAIT_S)
                        raise
                    except (LinkLostError, VehicleFailsafeError):
                        raise  # nobody to command / not ours to command
                    except VehicleError as exc:
                        # The link still answers: return home rather than leave it to the
                        # offboard-loss failsafe (bounded). Nothing is sent once the vehicle
                        # reported a mode the agent did not ask for.
                        events.emit("vehicle_error", error=str(exc))
                        if flight.phase in ("ending", "landing"):
                            vehicle.fail_end(flight.phase, exc)
                        flight.phase = "ending"
                        if vehicle.tel.armed and vehicle.authority.may_command:
                            try:
                                async with asyncio.timeout(8.0):
                                    await vehicle.end("rtl")
                                vehicle.finished()
                            except Exception as end_exc:
                                if vehicle.authority.may_command:
                                    vehicle.fail_end("rtl", end_exc)
                        raise
                    finally:
                        for t in side:
                            t.cancel()
        except BaseException as exc:
            leaf = _leaf(exc)
            if isinstance(leaf, PilotOverrideError):
                status, code, error = "pilot_override", EXIT_OVERRIDE, str(leaf)
            elif isinstance(leaf, LinkLostError):
                status, code, error = "link_lost", EXIT_VEHICLE, str(leaf)
            elif isinstance(leaf, VehicleError):
                status, code, error = "vehicle_error", EXIT_VEHICLE, str(leaf)
            else:
                status, error = "error", f"{type(leaf).__name__}: {leaf}"
                _finish(run_dir, mission, status,
                        2 if isinstance(leaf, UavSoilError) else EXIT_INTERNAL, error, flight,
                        vehicle, url, sim_context, events, track, live)
                raise leaf from None
        y = vehicle.authority.yielded if vehicle is not None else None
        if y is not None:  # a foreign mode decides, whatever the agent was doing
            status, code, error = y.status, y.exit_code, y.message()
        result = _finish(run_dir, mission, status, code, error, flight, vehicle, url, sim_context,
                         events, track, live)
    if bridge is not None:  # closed now: what reached the broker, what did not
        result.summary["mqtt"] = bridge.report()
        (run_dir / "summary.json").write_text(json.dumps(result.summary, indent=2,
                                                         default=_json_default) + "\n")
    return result


def _leaf(exc: BaseException) -> BaseException:
    while isinstance(exc, BaseExceptionGroup) and exc.exceptions:
        exc = exc.exceptions[0]
    return exc


def _finish(run_dir: Path, mission: Mission, status: str, code: int, error: str,
            flight: _Flight | None, vehicle: Vehicle | None, url: str,
            sim_context: dict[str, Any] | None, events: EventLog, track: TrackWriter,
            live: bool) -> FlightResult:
    track.close()
    if flight is not None and flight.images is not None:
        flight.images.close()
    summary = _summary(mission, status, code, error, flight, vehicle, url, sim_context)
    if live:
        sys.stderr.write("\n")
    for failed in summary.get("end_action_failed") or ():
        sys.stderr.write(f"uav-soil fly: end action failed: {failed}\n")
    events.emit("end", status=status, exit_code=code, error=error,
                reason=(summary.get("not_found_reason") or {}).get("text"))
    events.close()
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default)
                                          + "\n")
    try:
        from uav_soil.agent._plot import plot_trajectory
        plot_trajectory(run_dir / "trajectory.png", mission, track, flight.stats.captures
                        if flight else [], summary, sim_context)
    except Exception as exc:  # a plot must never turn a flight result into a crash
        summary["plot_error"] = str(exc)
    return FlightResult(status, code, summary, run_dir)


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


def _summary(mission: Mission, status: str, code: int, error: str, flight: _Flight | None,
             vehicle: Vehicle | None, url: str, sim_context: dict[str, Any] | None
             ) -> dict[str, Any]:
    st = flight.stats if flight else _Stats()
    out: dict[str, Any] = {
        "status": status, "exit_code": code, "error": error or None,
        "mission": mission.name, "mission_file": mission.path, "method":
            mission.search.spec.name, "url": url,
        "autopilot": vehicle.autopilot if vehicle else None,
        "sysid": vehicle.sysid or None if vehicle else None,
        "steps": st.steps, "clamped_setpoints": st.clamped, "detours": st.detours,
        "no_progress_steps": st.no_progress,
        "distance_m": st.distance_m,
        "distance_source": "every position message while armed (track.csv)",
        "track_rows": st.track_rows,
        "duration_wall_s": time.monotonic() - st.t0_wall,
        "duration_vehicle_s": ((st.t_boot_ms - st.t0_boot_ms) / 1000.0
                               if st.t0_boot_ms is not None else None),
    }
    if flight is not None and flight.sampling is not None:
        out["sampling"] = flight.sampling.counts()
    if flight is not None and flight.landed is not None:
        out["landed"] = flight.landed
    if flight is not None and flight.not_found_reason is not None and status == "not_found":
        out["not_found_reason"] = flight.not_found_reason
    if flight is not None and flight.fence is not None:
        out["fence"] = flight.fence
    d, cap = st.last_decision, st.last_capture
    if cap is not None and d is not None:
        out["soil_fraction_end"] = d.soil_fraction
        out["level_end"] = d.level
        pos = {"north_m": cap.north_m, "east_m": cap.east_m, "height_m": cap.height_m}
        if vehicle is not None and vehicle.home is not None:
            g = vehicle.home.to_geodetic(cap.north_m, cap.east_m, 0.0)
            pos.update(lat_deg=g.lat_deg, lon_deg=g.lon_deg)
        out["found" if status == "found" else "last_capture"] = pos
    if vehicle is not None:
        y = vehicle.authority.yielded
        if y is not None:
            out["yielded"] = {"to": y.by, "reason": y.reason, "pending": y.pending,
                              "autopilot_said": list(y.autopilot_said)}
        out["end_action_failed"] = list(vehicle.end_failures) or None
        out["link"] = {"received": vehicle.link.received, "sent": vehicle.link.sent,
                       "bad": vehicle.link.bad, "unknown": vehicle.link.unknown,
                       "unknown_ids": {str(k): n for k, n in vehicle.link.unknown_ids.items()},
                       "commands": vehicle.commands_sent,
                       "command_retries": vehicle.command_retries_used,
                       "setpoints_streamed": vehicle.streamer.sent,
                       "stream_stopped": vehicle.streamer.stopped_reason}
        if vehicle.home is not None:
            h = vehicle.home.home
            out["home"] = {"lat_deg": h.lat_deg, "lon_deg": h.lon_deg, "alt_m": h.alt_m}
    if flight is not None and isinstance(flight.cam, MavlinkCamera):
        out["camera"] = {"captures": flight.cam.captures, "retries": flight.cam.retries,
                         "duplicates_ignored": flight.cam.duplicates}
    if flight is not None and flight.images is not None:
        out["images"] = {"saved": flight.images.saved, "bytes": flight.images.bytes,
                         "not_saved": flight.images.skipped}
    if sim_context is not None:
        out["sim"] = {k: v for k, v in sim_context.items() if k not in ("world", "process")}
        proc = sim_context.get("process")
        final = getattr(proc, "final", None)
        if isinstance(final, dict) and final.get("vehicles"):
            v0 = final["vehicles"][0]
            out["sim"]["final"] = {"mode": v0.get("mode"), "armed": v0.get("armed"),
                                   "counters": v0.get("counters"),
                                   "packets_dropped": v0.get("packets_dropped")}
        world = sim_context.get("world")
        if world is not None and status == "found" and cap is not None:
            out["sim"]["found_in_soil"] = world.is_soil_ne(cap.north_m, cap.east_m)
            out["sim"]["soil_fraction_true"] = world.soil_fraction_ne(
                cap.north_m, cap.east_m, mission.camera.model.footprint_m(cap.height_m))
    return json_safe(out)
