"""The mission agent: connect, fly one search (:mod:`uav_soil.flight._flight`), end, write
artefacts.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_soil.agent._sim import SimProcess
from uav_soil.errors import (
    EXIT_INTERNAL,
    LinkLostError,
    PilotOverrideError,
    UavSoilError,
    VehicleError,
    VehicleFailsafeError,
)
from uav_soil.flight._flight import Control, _Aborted, _Flight, _Interrupted, _Stats
from uav_soil.flight._planner import FlightPlanner
from uav_soil.mission._mission import Mission
from uav_soil.records._events import EventLog, ImageArchive, TrackWriter, json_safe, keep_mission
from uav_soil.vehicle._camera import ColourSegmenter, MavlinkCamera, OpenCvCamera
from uav_soil.vehicle._link import MavLink
from uav_soil.vehicle._vehicle import Vehicle

__all__ = ["Control", "FlightResult", "fly_mission"]

EXIT_FOUND, EXIT_NOT_FOUND, EXIT_INPUT, EXIT_VEHICLE, EXIT_OVERRIDE, EXIT_INTERRUPTED = (
    0, 1, 2, 3, 4, 130)

_FAILSAFE_WORDS_WAIT_S = 0.5
"""After a takeover, how long the link keeps listening for the autopilot's failsafe text."""

@dataclass
class FlightResult:
    """How a flight ended."""

    status: str
    exit_code: int
    summary: dict[str, Any]
    run_dir: Path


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
                      upload_fence: bool = False, basemap: Any = None,
                      resume: Any = None, confirm_swap: bool | None = None) -> FlightResult:
    """Fly one mission over ``url``; artefacts go to ``run_dir``. With ``sim_factory`` the
    link is opened first (``udpin://127.0.0.1:0``) and the simulator is started with its
    port. ``sysid`` selects the autopilot (0: the first heard). With ``web`` ([HOST:]PORT)
    the mission view is served (uav_soil.web), over ``basemap`` (a
    :class:`uav_soil.field.basemap.Basemap`) when given. With ``resume`` (a
    :class:`._sortie.ResumeState` of ``run_dir``) a sampling job goes on from its records:
    the files are appended to, the mission is the run's own copy. ``confirm_swap``: wait for
    the operator between sorties (default: on a vehicle, not with the simulator)."""
    sim_context: dict[str, Any] | None = {} if sim_factory is not None else None
    run_dir.mkdir(parents=True, exist_ok=True)
    control = control or Control()
    events = EventLog(run_dir / "events.jsonl")
    track = TrackWriter(run_dir / "track.csv", append=resume is not None)
    planner = FlightPlanner(mission)
    status, code, error = "error", EXIT_VEHICLE, ""
    flight: _Flight | None = None
    vehicle: Vehicle | None = None
    tlog = run_dir / "flight.tlog"
    if resume is not None:  # the run's own copy is flown; each resume its own tlog
        kept = {"mission_file": resume.mission_file.relative_to(run_dir).as_posix(),
                "mission_source": mission.path}
        tlog = run_dir / f"flight-resume{resume.resumes + 1}.tlog"
    else:
        kept = keep_mission(mission, run_dir)  # the run folder replays from anywhere
    events.emit("start", mission=mission.name, file=mission.path, url=url,
                method=mission.search.spec.name, copy=kept["mission_file"])
    if resume is not None:
        events.emit("resumed_run", done=sorted(resume.done), records=len(resume.records),
                    last_sortie=resume.last_sortie, steps=resume.steps)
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
                serve_flight(web, mission, events, control, basemap=basemap))
            server.bridge = bridge
            print(f"web view     {server.url}", file=sys.stderr, flush=True)
        try:
            async with contextlib.AsyncExitStack() as stack:
                await stack.enter_async_context(_signals(control))
                link = await stack.enter_async_context(MavLink(url, tlog=tlog))
                if sim_factory is not None and sim_context is not None:
                    sim = await stack.enter_async_context(sim_factory(link.local_port))
                    url = f"udpin://127.0.0.1:{link.local_port}"
                    sim_context.update(pid=sim.pid, seed=sim.seed, speedup=sim.speedup,
                                       lockstep=sim.lockstep,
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
                            allow_arm=allow_arm, sysid=sysid, field_anchor=mission.home,
                            interrupt=control.interrupt, abort=control.abort))
                if sim_context is not None and sim_context.get("lockstep"):
                    vehicle.pacer.lockstep = True
                    vehicle.pacer.speedup = float(sim_context["speedup"])
                camera: MavlinkCamera | OpenCvCamera
                if camera_source:
                    camera = OpenCvCamera(vehicle, camera_source, segmenter=ColourSegmenter())
                    stack.callback(camera.close)
                else:
                    camera = MavlinkCamera(vehicle)
                flight = _Flight(mission, vehicle, camera, planner, events, track, control, live,
                                 images=ImageArchive(run_dir / "images",
                                                     append=resume is not None))
                if resume is not None:  # the images' numbering goes on
                    flight.stats.steps = resume.steps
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
                            from uav_soil.flight._sampling import fly_sampling
                            from uav_soil.plan import sampling_plan
                            status = await fly_sampling(
                                flight, sampling_plan(mission), run_dir,
                                (sim_context or {}).get("world"), resume=resume,
                                confirm_swap=(sim_factory is None if confirm_swap is None
                                              else confirm_swap))
                        flight.phase = "ending"
                        if status in ("sampled", "not_found", "swap_timeout") and flight.landed:
                            # a job of sorties ends landed at the take-off point
                            code = {"sampled": EXIT_FOUND}.get(status, EXIT_NOT_FOUND)
                            vehicle.streamer.stop("landed at the take-off point")
                            events.emit("end_action", action="none (landed)")
                        elif status == "found":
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
                        vehicle, url, sim_context, events, track, live, kept)
                raise leaf from None
        y = vehicle.authority.yielded if vehicle is not None else None
        if y is not None:  # a foreign mode decides, whatever the agent was doing
            status, code, error = y.status, y.exit_code, y.message()
        result = _finish(run_dir, mission, status, code, error, flight, vehicle, url, sim_context,
                         events, track, live, kept)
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
            live: bool, kept: dict[str, Any]) -> FlightResult:
    track.close()
    if flight is not None and flight.images is not None:
        flight.images.close()
    summary = _summary(mission, status, code, error, flight, vehicle, url, sim_context)
    summary.update(kept)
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
        from uav_soil.records._plot import plot_trajectory
        plot_trajectory(run_dir / "trajectory.png", mission, track, flight.stats.captures
                        if flight else [], summary, sim_context,
                        sampling=flight.sampling if flight else None)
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
    if flight is not None and flight.takeoff_point is not None:
        tp = flight.takeoff_point
        out["takeoff_point"] = {"north_m": tp.north_m, "east_m": tp.east_m,
                                "outside_field_m": tp.outside_m,
                                "leg_to_field": list(tp.leg_ne[1]) if tp.leg_ne else None,
                                "ground_step_m": tp.ground_step_m}
    d, cap = st.last_decision, st.last_capture
    if cap is not None and d is not None:
        out["soil_fraction_end"] = d.soil_fraction
        out["level_end"] = d.level
        pos = {"north_m": cap.north_m, "east_m": cap.east_m, "height_m": cap.height_m}
        if vehicle is not None and vehicle.frame is not None:
            g = vehicle.frame.to_geodetic(cap.north_m, cap.east_m, 0.0)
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
        if vehicle.vehicle_home is not None and vehicle.frame is not None:
            h, o = vehicle.vehicle_home, vehicle.frame.home
            out["home"] = {"lat_deg": h.lat_deg, "lon_deg": h.lon_deg, "alt_m": h.alt_m}
            out["frame"] = {"origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg,
                                       "alt_m": o.alt_m},
                            "anchor": "field" if mission.home is not None else "vehicle home"}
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
