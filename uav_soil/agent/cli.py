"""``uav-soil fly``: the mission agent's command line.

Exit codes: 0 found, 1 not found (or aborted), 2 bad input, 3 vehicle/link failure, 4 pilot
override, 70 internal error (a bug), 130 interrupted (after hold → RTL).

Every flag and the mission are checked before anything starts, with ``--dry-run`` too: a bad
one is exit 2 and one line naming the flag or the mission field.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import glob
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from uav_soil.argtypes import DEFAULT_SEED, SPEEDUP_MAX, SPEEDUP_MIN, int_in, nonempty
from uav_soil.argtypes import finite_float as _float
from uav_soil.argtypes import seed as _seed
from uav_soil.errors import EXIT_INTERNAL, ConfigError, MapError, MissionError

if TYPE_CHECKING:
    from uav_soil.mission._mission import Mission

__all__ = ["DEFAULT_MISSION", "register", "run"]

DEFAULT_MISSION = "paper-high-visibility"
"""A shipped mission's name: found in the installed package (``uav-soil missions`` lists them)."""
_CAMERA_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp")


def _resolve_mission(text: str) -> Path:
    from uav_soil.shipped import resolve_mission

    return resolve_mission(text)


def _check_camera(source: str) -> None:
    """The --camera source must exist: a glob that matches, a device or file that is there,
    or a stream URL (whether a stream answers is only known when it is opened: exit 3)."""
    if any(ch in source for ch in "*?[") or source.endswith((".png", ".jpg", ".jpeg")):
        if not glob.glob(source):
            raise ConfigError(f"--camera {source!r}: no files match")
        return
    scheme = urlsplit(source).scheme.lower()
    if scheme in _CAMERA_SCHEMES:
        return
    if not os.path.exists(source):
        raise ConfigError(f"--camera {source!r}: no such device or file (use /dev/videoN, "
                          "rtsp://..., or a glob like 'frames/*.png')")


def _check_sim_map(mission: Mission) -> None:
    if not mission.sim.map_png:
        return
    from uav_soil.world.soilmap import load_map_png

    try:
        load_map_png(mission.sim.map_png, mission.sim.resolution_m_px)
    except MapError as exc:
        raise MissionError(mission.path, "sim.map", str(exc)) from exc


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fly", help="fly the soil search over MAVLink (simulator, SITL or a real autopilot)",
        description="Take off, search for soil with the paper's method or ours, stop over the "
                    "centre of the soil and report where it is. See docs/flying.md.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit codes: 0 found, 1 not found/aborted, 2 bad input (one line naming the "
               "flag or mission field), 3 vehicle or link failure or the autopilot's failsafe, "
               f"4 pilot override (a person took over), {EXIT_INTERNAL} internal error (a bug), "
               "130 interrupted")
    p.add_argument("--mission", type=nonempty, default=DEFAULT_MISSION, metavar="FILE",
                   help="mission TOML file, or the name of a shipped one (`uav-soil missions` "
                        f"lists them; default {DEFAULT_MISSION})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true",
                       help="start sim-vehicle as a child process with a matching world")
    where.add_argument("--connect", metavar="URL",
                       help="MAVSDK-style URL: udpin://HOST:PORT, udpout://HOST:PORT, "
                            "tcpout://HOST:PORT, serial:///dev/ttyUSB0:57600")
    p.add_argument("--dry-run", action="store_true", help="print the plan and fly nothing")
    p.add_argument("--upload-fence", action="store_true",
                   help="upload the area (holes as exclusions) as the vehicle's geofence and "
                        "verify it before arming; a failure refuses to take off (exit 3)")
    p.add_argument("--allow-arm", action="store_true",
                   help="allow arming a vehicle this agent did not start (--connect)")
    p.add_argument("--sysid", type=int_in(0, 255), default=0, metavar="N",
                   help="MAVLink system id of the autopilot to fly (default 0: the first heard; "
                        "it is logged and shown)")
    p.add_argument("--seed", type=_seed, default=DEFAULT_SEED,
                   help=f"simulator world seed, >= 0 (default {DEFAULT_SEED}); `uav-soil demo "
                        "--seed N` draws the same map")
    p.add_argument("--speedup", type=_float, default=None, metavar="F",
                   help="simulation speed-up in [0.05, 1000] (default: the mission's [sim] "
                        "speedup)")
    p.add_argument("--sim-takeoff", type=_latlon, default=None, metavar="LAT,LON",
                   help="with --sim: rehearse a take-off from this point (the simulated "
                        "vehicle's home; the world stays on the field). Default: [sim] home, "
                        "which defaults to [area] home")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="simulator flavour (default px4)")
    p.add_argument("--operator", default=None, metavar="NAME",
                   help="who flies, written in the sample record (default: the mission's "
                        "[mission] operator)")
    p.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT",
                   help="with --sim: the simulator also talks to this ground station "
                        "(repeatable; QGroundControl, MAVProxy), which may take over")
    p.add_argument("--loss", type=_float, default=0.0, metavar="P",
                   help="simulated packet loss probability, both ways (default 0)")
    p.add_argument("--command-timeout", type=_float, default=None, metavar="S",
                   help="COMMAND_ACK wait per attempt (default: 0.15 s with --sim on loopback, "
                        "else the mission's safety.command_timeout_s)")
    p.add_argument("--method", default=None,
                   help="override the mission's method, e.g. heuristic+lissajous")
    p.add_argument("--camera", default=None, metavar="SOURCE",
                   help="OpenCV source instead of the MAVLink camera: rtsp://..., "
                        "/dev/video0 or 'frames/*.png' (colour-segmented)")
    p.add_argument("--mqtt", default=None, metavar="URL", help="mqtt://HOST:PORT telemetry "
                   "and commands (see docs/mqtt.md)")
    p.add_argument("--web", default=None, metavar="[HOST:]PORT",
                   help="serve the live mission view (host default 127.0.0.1, port 0 = any "
                        "free one; the printed URL carries the control token; docs/web.md)")
    p.add_argument("--basemap", default=None, metavar="FILE",
                   help="with --web: draw this georeferenced image (GeoTIFF, or PNG/JPEG "
                        "with a world file) under the field, placed by lat/lon")
    p.add_argument("--out", type=nonempty, default=None, metavar="DIR",
                   help="artefact directory (default runs/<UTC time>)")
    p.add_argument("--live", action=argparse.BooleanOptionalAction, default=None,
                   help="one-line live status on stderr (default: when stderr is a terminal)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--confirm-swap", action=argparse.BooleanOptionalAction, default=None,
                   help="between battery sorties wait for the operator's go-ahead (Enter, or "
                        "MQTT continue) besides a charged battery (default: with --connect; "
                        "with --sim the simulator's swap is enough)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="go on with an interrupted sampling job in RUN_DIR: its own copy of "
                        "the mission, only the cells without a record, records appended "
                        "(docs/sampling.md)")
    p.set_defaults(func=run)


def _latlon(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise argparse.ArgumentTypeError(f"expected a latitude in [-90, 90] and a longitude in "
                                         f"[-180, 180], got {text!r}")
    return lat, lon


def _print_plan(plan: dict[str, Any]) -> None:
    alt = plan["altitude_m"]
    area = plan["area_m"]
    fp = plan["footprint_m"]
    lines = [
        f"mission      {plan['mission']}  ({plan['file']})",
        f"method       {plan['method']}  (visibility belief θ = {plan['theta']})",
        f"area         north {area['north'][0]:+.1f}..{area['north'][1]:+.1f} m, east "
        f"{area['east'][0]:+.1f}..{area['east'][1]:+.1f} m"
        + (f", polygon of {area['polygon_vertices']} vertices" if area["polygon_vertices"]
           else "") + f", margin {area['geofence_margin_m']} m",
        f"altitudes    h_min {alt['h_min']:.2f} m, h_max {alt['h_max']:.2f} m, start "
        f"{alt['start']:.2f} m (11 levels)",
        f"footprint    {fp['h_min']:.2f} m at h_min, {fp['h_max']:.2f} m at h_max; virtual "
        f"pixel {plan['virtual_pixel_m']:.4f} m",
        f"spacing      {plan['spacing_m']:.2f} m between scans at h_min",
        f"pattern      {plan['pattern']['name']}: {plan['pattern']['waypoints']} waypoints, "
        f"{plan['pattern']['length_m']:.0f} m",
        f"max steps    {plan['max_steps']}; found: > {100 * plan['found']['soil_fraction']:.0f}"
        f" % soil at level <= {plan['found']['max_level']}; then {plan['on_found']}",
        f"worst case   {plan['worst_case_time_s']:.0f} s, {plan['worst_case_energy_wh']:.1f} "
        f"Wh; endurance {plan['endurance_s']:.0f} s, {plan['endurance_energy_wh']:.1f} Wh, "
        f"usable {plan['usable_s']:.0f} s with a {100 * plan['reserve_fraction']:.0f} % "
        "reserve -> "
        + ("fits" if plan["fits_endurance"] else "DOES NOT FIT"),
    ]
    smp: Any = plan.get("sampling")
    if smp:
        lines[-1] += " (one search; the sampling flight's is below)"
        lines.append(
            f"sampling     {smp['cells']} cells, tour {smp['tour_length_m']:.0f} m; worst case "
            f"{smp['worst_case_time_s']:.0f} s of usable {smp['usable_s']:.0f} s -> "
            + ("fits one battery" if smp["fits_endurance"] else
               f"{smp['batteries']} sorties (batteries)" if smp["fits_sorties"] else
               f"DOES NOT FIT (out of reach of one battery: "
               f"{', '.join(smp['out_of_reach'])})"))
    if "fence" in plan:  # --upload-fence
        from uav_soil.vehicle._fence import describe_preview
        fence = describe_preview(plan["fence"], plan["fence_field_vertices"])
        lines.append(f"fence        {fence}")
    print("\n".join(lines))


def _report(summary: dict[str, Any], run_dir: Path) -> None:
    st = summary.get("status")
    print(f"status       {st} (exit {summary.get('exit_code')})"
          + (f": {summary['error']}" if summary.get("error") else ""))
    if summary.get("autopilot"):
        print(f"vehicle      {summary['autopilot']} sysid {summary.get('sysid')}")
    for failed in summary.get("end_action_failed") or ():
        print(f"END ACTION   FAILED: {failed}")
    print(f"steps        {summary.get('steps')}, distance {summary.get('distance_m', 0):.1f} m, "
          f"wall {summary.get('duration_wall_s', 0):.1f} s"
          + (f", vehicle {summary['duration_vehicle_s']:.1f} s"
             if summary.get("duration_vehicle_s") is not None else ""))
    smp = summary.get("sampling")
    if smp:
        print(f"sampling     {smp['sampled']} of {smp['cells']} cells sampled, "
              f"{smp['not_found']} not found, {smp['not_visited']} not visited, "
              f"{smp['skipped']} skipped (samples.csv, .geojson, .kml, .gpx, cells.geojson)")
        sorties, bat = smp.get("sorties") or [], smp.get("battery") or {}
        if len(sorties) > 1 or bat.get("early_returns"):
            low = bat.get("min_pct")
            print(f"sorties      {len(sorties)} flown, "
                  f"{sum(1 for x in sorties if x.get('swap'))} battery swaps, "
                  f"{bat.get('early_returns', 0)} early returns; lowest battery "
                  + (f"{low:.0f} %" if low is not None else "not reported")
                  + f" (reserve {bat.get('reserve_pct', 0):.0f} %)")
    why = summary.get("not_found_reason")
    if why:
        print(f"why          {why['text']}")
    f = summary.get("found")
    if f:
        print(f"found        N {f['north_m']:+.2f} m, E {f['east_m']:+.2f} m"
              + (f"  ({f['lat_deg']:.7f}, {f['lon_deg']:.7f})" if "lat_deg" in f else "")
              + f", soil {100 * summary.get('soil_fraction_end', 0):.0f} % of the image")
    if "landed" in summary:
        print(f"landed       {'yes' if summary['landed'] else 'NO (timed out)'}")
    fence = summary.get("fence")
    if fence:  # --upload-fence
        print(f"fence        {fence['vertices']} vertices uploaded and read back"
              + ("; FENCE_ENABLE set to 1" if fence.get("fence_enable_set") else ""))
    sim = summary.get("sim")
    if sim and "found_in_soil" in sim:
        print(f"simulator    found point {'IS' if sim['found_in_soil'] else 'is NOT'} in soil "
              f"(true soil {100 * sim['soil_fraction_true']:.0f} % under the footprint)")
    mq = summary.get("mqtt")
    if mq:
        print(f"mqtt         {mq['text']}")
    smp = summary.get("sampling") or {}
    if smp.get("not_visited") and st in ("interrupted", "swap_timeout", "link_lost",
                                         "vehicle_error", "pilot_override", "aborted"):
        print(f"resume       uav-soil fly {'--sim ' if summary.get('sim') else ''}--resume "
              f"{run_dir}  ({smp['not_visited']} cells left)")
    print(f"artefacts    {run_dir}")


def _sampling_check(mission: Mission) -> dict[str, Any]:
    """The sampling plan's worst case against the endurance (``uav-soil plan``'s)."""
    from uav_soil.field.budget import endurance_check
    from uav_soil.plan import sampling_budget, sampling_plan

    return endurance_check(sampling_plan(mission), sampling_budget(mission))


def _refuse_sampling(mission: Mission, check: dict[str, Any], resume: Any = None) -> None:
    """A sampling mission is flown in as many battery sorties as it needs, up to
    ``[vehicle] max_sorties``; one with a cell that no battery reaches (alone, there and
    back, over the usable endurance) is refused before take-off, naming the cells."""
    if not check["fits_sorties"]:
        out = check["out_of_reach"]
        raise MissionError(mission.path, "vehicle.endurance_s",
                           f"{len(out)} of {check['cells']} cells cannot be sampled within one "
                           f"battery (the worst case there and back exceeds the usable "
                           f"endurance, {check['usable_s']:.0f} s): {', '.join(out[:8])}"
                           + (" ..." if len(out) > 8 else "") + ": lower "
                           "sampling.max_steps_per_sample, raise cell_m or the endurance")
    most = mission.vehicle.max_sorties
    if resume is None and check["batteries"] > most:  # `plan`'s limit; a resume goes on
        raise MissionError(mission.path, "vehicle.max_sorties",
                           f"the tour needs {check['batteries']} sorties (batteries of "
                           f"{check['usable_s']:.0f} s usable), over max_sorties = {most}")


def run(args: argparse.Namespace) -> int:
    from uav_soil.agent._agent import fly_mission
    from uav_soil.agent._sim import SimProcess
    from uav_soil.flight._planner import plan_summary
    from uav_soil.mission._mission import load_mission
    from uav_soil.search.policy import MethodSpec

    resume = None
    if args.resume is not None:
        from uav_soil.flight._sortie import load_resume
        if args.mission != DEFAULT_MISSION or args.out is not None or args.dry_run:
            raise ConfigError("--resume flies the run's own copy of its mission into its own "
                              "folder: leave out --mission, --out and --dry-run")
        resume = load_resume(args.resume)
        mission = load_mission(str(resume.mission_file))
        if mission.sampling.scheme == "single":
            raise ConfigError(f"--resume {args.resume}: a single search has no cells to go on "
                              "with; fly it again")
        from uav_soil.plan import sampling_plan
        if all(c.id in resume.done for c in sampling_plan(mission).cells):
            raise ConfigError(f"--resume {args.resume}: every cell of the plan has a final "
                              "record (sampled or not_found): nothing is left to fly")
    else:
        mission = load_mission(_resolve_mission(args.mission))
    if getattr(args, "operator", None) is not None:
        who = str(args.operator).strip()
        if not who or len(who) > 200 or any(ord(ch) < 32 for ch in who):
            raise ConfigError(f"--operator must be 1-200 printable characters, got {who!r}")
        mission = dataclasses.replace(mission, operator=who)
    if args.method:
        try:
            MethodSpec.parse(args.method)
        except ConfigError as exc:
            raise ConfigError(f"--method: {exc}") from exc
        mission = dataclasses.replace(
            mission, search=dataclasses.replace(mission.search, method=args.method))
    cmd_timeout = args.command_timeout
    if cmd_timeout is None and args.sim:
        cmd_timeout = 0.15  # loopback answers in milliseconds even at 50x
    if cmd_timeout is not None:
        if not 0.02 <= cmd_timeout <= 10.0:
            raise ConfigError(f"--command-timeout must be in [0.02, 10] s, got {cmd_timeout}")
        mission = dataclasses.replace(mission, safety=dataclasses.replace(
            mission.safety, command_timeout_s=cmd_timeout))
    if args.mqtt:
        from uav_soil.agent._mqtt import parse_mqtt_url
        parse_mqtt_url(args.mqtt)
    elif mission.sampler.confirm == "mqtt" and not args.dry_run:
        raise MissionError(mission.path, "on_found.confirm",
                           '"mqtt" waits for an MQTT sample_done: give --mqtt URL')
    if args.web is not None:
        from uav_soil.web import parse_web_address
        parse_web_address(args.web)
    basemap = None
    if args.basemap is not None:
        if args.web is None:
            raise ConfigError("--basemap is drawn in the mission view: give --web too")
        from uav_soil.field.basemap import load_basemap, place
        basemap = load_basemap(args.basemap)  # a bad file says so before anything flies
        if args.sim or mission.home is not None:  # where home will be is known: near it?
            from uav_soil.plan import _frame
            place(basemap, _frame(mission)[0])
    if not 0.0 <= args.loss < 1.0:
        raise ConfigError(f"--loss must be in [0, 1), got {args.loss}")
    if args.connect:
        from uav_soil.vehicle._link import parse_url
        try:
            parse_url(args.connect)  # bad URL -> ConfigError before anything starts
        except ConfigError as exc:
            raise ConfigError(f"--connect: {exc}") from exc
    speedup = args.speedup if args.speedup is not None else mission.sim.speedup
    if not SPEEDUP_MIN <= speedup <= SPEEDUP_MAX:
        raise ConfigError(f"--speedup must be in [{SPEEDUP_MIN}, {SPEEDUP_MAX:.0f}], got "
                          f"{speedup}")
    if args.camera is not None:
        _check_camera(args.camera)
    _check_sim_map(mission)
    if args.sim_takeoff is not None and not args.sim:
        raise ConfigError("--sim-takeoff is for --sim (a real vehicle takes off where it is)")
    if args.gcs and not args.sim:
        raise ConfigError("--gcs is for --sim (a real autopilot has its own ground-station link)")
    for url in args.gcs:
        host, _, port = url.partition(":")[2].rpartition(":")
        if url.split(":", 1)[0] not in ("udp", "udpout") or not host or not port.isdigit():
            raise ConfigError(f"--gcs {url!r}: expected udp:HOST:PORT, where the station listens")
    plan = plan_summary(mission)
    check = _sampling_check(mission) if mission.sampling.scheme != "single" else None
    if check is not None:
        plan["sampling"] = check
    if args.upload_fence:  # the fence each autopilot would get, shown by --dry-run
        from uav_soil.vehicle._fence import fence_preview
        plan["fence"] = fence_preview(mission.area.shape, mission.area.geofence_margin_m)
        plan["fence_field_vertices"] = mission.area.shape.vertex_count
    if args.dry_run:
        if args.json:
            print(json.dumps(plan, indent=2))
        else:
            _print_plan(plan)
        return 0
    if check is not None:
        _refuse_sampling(mission, check, resume)
    elif not plan["fits_endurance"]:
        raise MissionError(mission.path, "vehicle.endurance_s",
                           f"the worst case ({plan['worst_case_time_s']:.0f} s) exceeds the "
                           f"usable endurance ({plan['usable_s']:.0f} s of "
                           f"{mission.vehicle.endurance_s:.0f} s, keeping "
                           f"{100 * mission.vehicle.reserve_fraction:.0f} % in reserve); "
                           "lower search.max_steps or raise the endurance")
    if not args.sim and not args.connect:
        raise ConfigError("fly needs --sim or --connect URL (or --dry-run)")
    run_dir = Path(args.out) if args.out else Path("runs") / time.strftime(
        "%Y%m%dT%H%M%SZ", time.gmtime())
    if resume is not None:
        run_dir = resume.run_dir
    elif args.out is None and run_dir.exists():
        run_dir = run_dir.with_name(run_dir.name + f"-{time.monotonic_ns() % 10**6}")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {run_dir}: cannot create it: {exc.strerror or exc}") from exc
    live = args.live if args.live is not None else sys.stderr.isatty()
    factory = None
    if args.sim:
        url = "udpin://127.0.0.1:0"

        def factory(port: int) -> SimProcess:
            return SimProcess(mission, out_port=port, seed=args.seed, speedup=speedup,
                              autopilot=args.autopilot, loss=args.loss,
                              log_dir=run_dir if resume is None else run_dir / (
                                  f"sim-resume{resume.resumes + 1}"),
                              gcs=tuple(args.gcs), takeoff=args.sim_takeoff)
        factory(0).check_takeoff()  # before anything starts: exit 2 naming both points
    else:
        url = args.connect
    result = asyncio.run(fly_mission(mission, url, run_dir, started_by_us=bool(args.sim),
                                     sysid=args.sysid,
                                     allow_arm=args.allow_arm, camera_source=args.camera,
                                     mqtt_url=args.mqtt, live=live, sim_factory=factory,
                                     web=args.web, upload_fence=args.upload_fence,
                                     basemap=basemap, resume=resume,
                                     confirm_swap=(args.confirm_swap if args.confirm_swap
                                                   is not None else not args.sim)))
    try:
        if args.json:
            print(json.dumps(result.summary, indent=2))
        else:
            _report(result.summary, result.run_dir)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader went away (| head); the flight result stands
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return result.exit_code
