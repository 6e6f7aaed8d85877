"""``sim-vehicle``: command line of the simulator (``python -m sim_vehicle`` is the same).

Two commands: the default runs N full vehicles; ``sim-vehicle camera --follow URL`` runs only
the camera component beside a real SITL. On start one JSON line goes to stdout (the ready
record with ports and camera URLs); on SIGINT/SIGTERM the process stops cleanly and prints a
second JSON line with the final status and counters. Errors go to stderr as one line.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

from sim_vehicle.config import LinkConfig, SimConfig, VehicleConfig, parse_host_port
from sim_vehicle.errors import ConfigError, SimVehicleError
from sim_vehicle.px4 import DEFAULT_QUIRKS, QUIRKS
from sim_vehicle.realism import PRESETS, RealismConfig
from sim_vehicle.world import WorldConfig
from uav_soil.argtypes import (
    DEFAULT_SEED,
    SPEEDUP_MAX,
    SPEEDUP_MIN,
    float_in,
    int_in,
    nonempty,
    seed,
)
from uav_soil.argtypes import finite_float as _float
from uav_soil.errors import EXIT_INTERNAL, UavSoilError

__all__ = ["build_parser", "main", "sim_config_from_args"]

_DEFAULT_OUTS = ("udp:127.0.0.1:14540", "udp:127.0.0.1:14550")
_WORLD_KEYS = {"seed", "abundance", "map", "resolution_m_px", "visibility_theta", "hfov_deg",
               "home", "takeoff", "map_size_px", "fence_margin_m", "image_mode", "rgb_px"}

_EPILOG = """\
Ports: vehicle i (i = instance + index in --count) binds --bind's port + i and sends to every
--out port + i; sysid = --sysid + i. Point MAVSDK at udpin://127.0.0.1:14540, a ground
station (QGroundControl, MAVProxy --master=udpin:127.0.0.1:14550) at 14550.

World JSON (--world-json FILE): an object with any of the keys seed, abundance, map,
resolution_m_px, visibility_theta, hfov_deg, home ([lat, lon, alt]), takeoff ([lat, lon]),
map_size_px, fence_margin_m, image_mode, rgb_px; explicit flags override it.

Output: one JSON line {"event": "ready", ..., "vehicles": [{"sysid", "bind", "out",
"camera_url"}]} on start; on SIGINT/SIGTERM a {"event": "stopped", ...} line with each
vehicle's counters, exit code 0. A malformed flag, a value out of range or an unusable world:
exit code 2 and one {"event": "error"} JSON line on stderr naming the flag or field; an
internal error (a bug): exit code 70 and the same line. `sim-vehicle run ...` is the same as
`sim-vehicle ...`;
`sim-vehicle camera --help` documents the camera-only follower. See docs/sim_vehicle.md."""


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("--home takes LAT,LON,ALT (degrees, degrees, m AMSL)")
    lat, lon, alt = (_float(p) for p in parts)
    return lat, lon, alt


def _latlon(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError("--takeoff takes LAT,LON (degrees, degrees)")
    lat, lon = (_float(p) for p in parts)
    return lat, lon


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError("--param takes NAME=VALUE")
    return name.strip(), _float(value)


class _Parser(argparse.ArgumentParser):
    """Errors as the one JSON line of the other errors, exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, json.dumps({"event": "error", "error": message,
                                 "usage": f"{self.prog} --help"}) + "\n")


def _add_world_flags(p: argparse.ArgumentParser, *, fence: bool = True) -> None:
    g = p.add_argument_group("world")
    g.add_argument("--world-json", type=nonempty, metavar="FILE",
                   help="world description as JSON (keys in the epilog); flags override it")
    g.add_argument("--seed", type=seed, default=None,
                   help="seed of the map generator and camera noise, >= 0 (default "
                        f"{DEFAULT_SEED}, as `uav-soil fly --sim`: the same seed draws the "
                        "same map)")
    g.add_argument("--abundance", type=_float, default=None,
                   help="target soil fraction of the generated map, (0, 1) "
                        "(default: drawn from U(0.05, 0.50))")
    g.add_argument("--map", type=nonempty, metavar="PNG", default=None,
                   help="use this binary soil mask (white is soil, black is not; a colour or "
                        "grey image is refused) instead of generating one")
    g.add_argument("--map-size", type=int_in(32, 20000), default=None, metavar="PX",
                   help="side of a generated map in pixels (default 1000)")
    g.add_argument("--resolution", type=_float, default=None, metavar="M_PER_PX",
                   help="ground size of a map pixel in metres (default 0.1: a 100 m field)")
    g.add_argument("--visibility", type=_float, default=None, metavar="THETA",
                   help="visibility factor theta of the paper (0.7 high [default], 0.2 low)")
    g.add_argument("--hfov", type=_float, default=None, metavar="DEG",
                   help="camera field of view in degrees (default 60)")
    g.add_argument("--home", type=_home, default=None, metavar="LAT,LON,ALT",
                   help="geodetic home at the map centre (default 47.397742,8.545594,488; "
                        "`camera --follow`: the followed autopilot's HOME_POSITION)")
    if fence:  # the vehicle's geofence and take-off point; the camera follower has neither
        g.add_argument("--takeoff", type=_latlon, default=None, metavar="LAT,LON",
                       help="where the vehicle stands at boot: its home and EKF origin, at "
                            "the map's ground altitude (default: the map centre, --home)")
        g.add_argument("--fence-margin", type=_float, default=None, metavar="M",
                       help="geofence = map extent plus this margin (default 10 m)")
    g.add_argument("--image-mode", choices=("gray", "rgb"), default=None,
                   help="gray: observed binary 25 px segmentation [default]; rgb: textured "
                        "colour image for a real segmenter")
    g.add_argument("--rgb-px", type=int_in(16, 2000), default=None, metavar="PX",
                   help="side of RGB images (default 200)")


def _add_link_flags(p: argparse.ArgumentParser, *, default_bind: str) -> None:
    g = p.add_argument_group("links")
    g.add_argument("--out", action="append", default=None, metavar="udp:HOST:PORT",
                   help="send to this address unprompted (repeatable; default "
                        "udp:127.0.0.1:14540 and udp:127.0.0.1:14550); whoever speaks to the "
                        "vehicle is answered too")
    g.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT",
                   help="also talk to this ground station (repeatable), e.g. QGroundControl "
                        "or MAVProxy --master=udpin:127.0.0.1:PORT: it sees every vehicle "
                        "(ports not shifted by --instance/--count) and may command them")
    g.add_argument("--bind", default=default_bind, metavar="HOST:PORT",
                   help=f"local UDP address (port 0 = a free port; default {default_bind})")
    g.add_argument("--http-port", type=int_in(0, 65535), default=0,
                   help="image server port (0 = a free port, the default)")
    g.add_argument("--http-host", default="127.0.0.1", help="image server address")
    g.add_argument("--signing-key", metavar="HEX", default=None,
                   help="MAVLink 2 signing secret, 64 hex digits; unsigned commands are "
                        "then rejected (heartbeats excepted)")
    g.add_argument("--loss", type=float_in(0.0, 1.0, hi_open=True), default=0.0, metavar="P",
                   help="drop each datagram with probability P, both ways (seeded)")
    g.add_argument("--latency-ms", type=float_in(0.0, 10000.0), default=0.0, metavar="MS",
                   help="delay every datagram by MS milliseconds, both ways")
    g.add_argument("--log", type=nonempty, metavar="FILE", default=None,
                   help="write a .tlog of every packet sent and received")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="sim-vehicle",
        description="A PX4-compatible kinematic multicopter speaking MAVLink 2 on UDP, with a "
                    "bird's-eye camera over a soil map. Prints one JSON ready line on start.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    v = p.add_argument_group("vehicle")
    v.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="autopilot semantics: px4 [default] or ardupilot (Copter: GUIDED, "
                        "requested streams only, EKF wait, auto-disarm)")
    v.add_argument("--speedup", type=float_in(SPEEDUP_MIN, SPEEDUP_MAX), default=1.0,
                   metavar="F",
                   help=f"sim seconds per wall second, in [{SPEEDUP_MIN}, {SPEEDUP_MAX:.0f}] "
                        "(default 1; the cap of `uav-soil fly`: beyond it the physics cannot "
                        "keep up)")
    v.add_argument("--physics-hz", type=float_in(10.0, 1000.0), default=50.0,
                   help="physics rate, in [10, 1000] (default 50)")
    v.add_argument("--sysid", type=int_in(1, 254), default=1,
                   help="system id of vehicle 0 (default 1)")
    v.add_argument("--instance", type=int_in(0, 200), default=0, metavar="N",
                   help="offset ports and system id by N, like PX4 SITL's -i (default 0)")
    v.add_argument("--count", type=int_in(1, 100), default=1, metavar="N",
                   help="run N vehicles in this process (instances instance..instance+N-1)")
    v.add_argument("--no-camera", action="store_true", help="run without the camera component")
    v.add_argument("--ekf-ready-s", type=_float, default=None, metavar="S",
                   help="sim seconds until the position estimate is good (px4 1, ardupilot 5)")
    v.add_argument("--max-stream-hz", type=_float, default=100.0, metavar="HZ",
                   help="wall-time cap on each telemetry stream; rates are in sim time, so "
                        "they grow with --speedup up to this (default 100)")
    v.add_argument("--lockstep", action="store_true",
                   help="let the client pace sim time: after its first NAMED_VALUE_INT "
                        "'sim_until' (a time_boot_ms) the physics runs no further than the "
                        "latest one, so its thinking time is not vehicle time; --speedup is "
                        "then a ceiling (free running again after 2 s of wall without one)")
    v.add_argument("--param", action="append", type=_param, default=[], metavar="NAME=VALUE",
                   help="set a parameter at boot (repeatable), e.g. COM_OF_LOSS_T=0.5")
    v.add_argument("--px4-quirks", default=None, metavar="LIST",
                   help="real-PX4 behaviour to switch on, comma-separated: "
                        f"{', '.join(QUIRKS)}; 'all' or 'none' (default: "
                        f"{','.join(sorted(DEFAULT_QUIRKS)) or 'none'}). home-drift: home "
                        "re-set at arming and its altitude re-estimated after take-off; "
                        "manual-mode: boots in Position, arming refused until Hold; "
                        "duplicate-camera: camera commands and captures delivered twice; "
                        "double-ack: DO_SET_MODE acknowledged twice")
    v.add_argument("--duplicate-camera", action="store_true",
                   help="the same as adding duplicate-camera to --px4-quirks")
    _add_realism_flags(p)
    _add_world_flags(p)
    _add_link_flags(p, default_bind="127.0.0.1:18570")
    return p


def _add_realism_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("a field as it is (seeded by --seed; all off by default)")
    g.add_argument("--realism", choices=sorted(PRESETS), default="off",
                   help="a preset: off [default], or field (consumer GNSS without RTK, 5 m/s "
                        "wind gusting 8, 50 ms capture latency; docs/sim_vehicle.md); the "
                        "flags below override its values")
    g.add_argument("--gps-noise", type=float_in(0.0, 50.0), default=None, metavar="M",
                   help="white noise on each reported horizontal position, σ per axis (m)")
    g.add_argument("--gps-bias-walk", type=float_in(0.0, 10.0), default=None, metavar="M_S",
                   help="random walk of the estimate's bias, m/√s (it moves the true vehicle "
                        "away from where it reports; mean-reverting over 60 s)")
    g.add_argument("--wind", type=float_in(0.0, 40.0), default=None, metavar="M_S",
                   help="mean wind speed, m/s")
    g.add_argument("--wind-from", type=_float, default=None, metavar="DEG",
                   help="where the wind blows from, degrees clockwise from north (default 270)")
    g.add_argument("--gust", type=float_in(0.0, 60.0), default=None, metavar="M_S",
                   help="gust peaks, m/s (0: none; else at least --wind)")
    g.add_argument("--capture-latency-ms", type=float_in(0.0, 5000.0), default=None,
                   metavar="MS", help="from a capture request to its exposure, ms")


def realism_from_args(args: argparse.Namespace) -> RealismConfig:
    """The preset with the explicit flags over it."""
    over = {"gps_noise_m": args.gps_noise, "gps_bias_walk_m_s": args.gps_bias_walk,
            "wind_m_s": args.wind, "wind_from_deg": args.wind_from, "gust_m_s": args.gust,
            "capture_latency_ms": args.capture_latency_ms}
    return replace(PRESETS[args.realism], **{k: v for k, v in over.items() if v is not None})


def build_camera_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="sim-vehicle camera",
        description="Run only the camera component (compid 100) beside a real autopilot: it "
                    "follows that autopilot's GLOBAL_POSITION_INT/ATTITUDE and renders the "
                    "world at its pose. Prints one JSON ready line on start.")
    p.add_argument("--follow", required=True, metavar="URL",
                   help="udpin:HOST:PORT to listen where the SITL sends, or udpout:HOST:PORT "
                        "to send to an autopilot that waits for a peer")
    p.add_argument("--sysid", type=int_in(1, 254), default=1,
                   help="system id of the followed autopilot; the camera joins it (default 1)")
    _add_world_flags(p, fence=False)
    _add_link_flags(p, default_bind="127.0.0.1:0")
    return p


def _world_config(args: argparse.Namespace) -> WorldConfig:
    data: dict[str, Any] = {}
    if args.world_json:
        try:
            data = json.loads(Path(args.world_json).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read --world-json {args.world_json}: {exc}") from exc
        if not isinstance(data, dict) or set(data) - _WORLD_KEYS:
            raise ConfigError(f"--world-json: unknown keys {sorted(set(data) - _WORLD_KEYS)}"
                              if isinstance(data, dict) else "--world-json must be an object")
    explicit = {"seed": args.seed, "abundance": args.abundance, "map": args.map,
                "resolution_m_px": args.resolution, "visibility_theta": args.visibility,
                "hfov_deg": args.hfov, "home": args.home,
                "takeoff": getattr(args, "takeoff", None), "map_size_px": args.map_size,
                "fence_margin_m": getattr(args, "fence_margin", None),
                "image_mode": args.image_mode,
                "rgb_px": args.rgb_px}
    data.update({k: v for k, v in explicit.items() if v is not None})
    data.setdefault("seed", DEFAULT_SEED)
    kw: dict[str, Any] = {}
    key = ""
    try:  # flags are checked by argparse already: a failure here is the JSON's
        for key in ("seed", "map_size_px", "rgb_px"):
            if key in data:
                kw[key] = int(data[key])
        for key in ("abundance", "resolution_m_px", "visibility_theta", "hfov_deg",
                    "fence_margin_m"):
            if key in data and data[key] is not None:
                kw[key] = float(data[key])
        key = "map"
        if "map" in data and data["map"] is not None:
            kw["map_path"] = str(data["map"])
        key = "image_mode"
        if "image_mode" in data:
            kw["image_mode"] = str(data["image_mode"])
        key = "home"
        if "home" in data:
            lat, lon, alt = (float(x) for x in data["home"])
            kw.update(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)
        key = "takeoff"
        if data.get("takeoff") is not None:
            lat, lon = (float(x) for x in data["takeoff"])
            kw.update(takeoff_lat_deg=lat, takeoff_lon_deg=lon)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--world-json {key}: {data.get(key)!r} is not valid: {exc}"
                          ) from exc
    if kw.get("seed", 0) < 0:
        raise ConfigError(f"--world-json seed: must be an integer >= 0, got {kw['seed']}")
    world = WorldConfig(**kw)
    if world.map_path is not None:  # refuse a bad mask here, naming where it came from
        from uav_soil.world.soilmap import load_map_png

        try:
            load_map_png(world.map_path, world.resolution_m_px)
        except UavSoilError as exc:
            source = "--map" if args.map is not None else "--world-json map"
            raise ConfigError(f"{source}: {exc}") from exc
    return world


def _quirks(args: argparse.Namespace) -> frozenset[str]:
    text = args.px4_quirks
    if text is None:
        chosen = set(DEFAULT_QUIRKS)
    else:
        names = {t.strip() for t in text.split(",") if t.strip()}
        if names == {"all"}:
            chosen = set(QUIRKS)
        elif names <= {"none"}:
            chosen = set()
        else:
            unknown = sorted(names - set(QUIRKS))
            if unknown:
                raise ConfigError(f"--px4-quirks: unknown {', '.join(unknown)}; choose from "
                                  f"{', '.join(QUIRKS)}, all or none")
            chosen = names
    if args.duplicate_camera:
        chosen.add("duplicate-camera")
    return frozenset(chosen)


def _gcs(texts: list[str]) -> tuple[tuple[str, int], ...]:
    out = []
    for t in texts:
        if t.strip().startswith("udpin"):
            raise ConfigError(f"--gcs {t!r}: give the address the ground station listens on, "
                              "udp:HOST:PORT (the simulator sends there)")
        host, port = parse_host_port(t)
        if port == 0:
            raise ConfigError(f"--gcs {t!r}: needs a port")
        out.append((host, port))
    return tuple(dict.fromkeys(out))


def _link_config(args: argparse.Namespace, *, instance: int) -> LinkConfig:
    outs_text = args.out if args.out is not None else list(_DEFAULT_OUTS)
    outs = []
    for o in outs_text:
        host, port = parse_host_port(o)
        outs.append((host, port + instance if port else port))
    host, port = parse_host_port(args.bind)
    key = None
    if args.signing_key is not None:
        try:
            key = bytes.fromhex(args.signing_key)
        except ValueError as exc:
            raise ConfigError("--signing-key must be hex") from exc
    return LinkConfig(bind=(host, port + instance if port else port), outs=tuple(outs),
                      loss=args.loss, latency_ms=args.latency_ms, signing_key=key,
                      gcs=_gcs(args.gcs))


def sim_config_from_args(args: argparse.Namespace) -> SimConfig:
    if args.instance < 0 or args.instance > 200:
        raise ConfigError(f"--instance must be in [0, 200], got {args.instance}")
    world = _world_config(args)
    vehicle = VehicleConfig(autopilot=args.autopilot, sysid=args.sysid + args.instance,
                            camera=not args.no_camera, physics_hz=args.physics_hz,
                            ekf_ready_s=args.ekf_ready_s, seed=world.seed + args.instance,
                            params=tuple(args.param), max_stream_hz=args.max_stream_hz,
                            quirks=_quirks(args), lockstep=args.lockstep,
                            realism=realism_from_args(args))
    link = _link_config(args, instance=args.instance)
    return SimConfig(world=world, vehicle=vehicle, link=link, count=args.count,
                     speedup=args.speedup, http_host=args.http_host, http_port=args.http_port,
                     log_path=args.log, seed=world.seed)


def _print_result(result: dict[str, object]) -> None:
    # The parent may have closed our stdout already (it read the ready line and left).
    with contextlib.suppress(BrokenPipeError, OSError):
        print(json.dumps(result), flush=True)


def _fail(exc: BaseException, code: int = 2) -> int:
    error = str(exc) if code == 2 else f"internal error (a bug): {type(exc).__name__}: {exc}"
    print(json.dumps({"event": "error", "error": error}), file=sys.stderr, flush=True)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "camera":
        return _camera_main(argv[1:])
    if argv and argv[0] == "run":
        argv = argv[1:]
    args = build_parser().parse_args(argv)
    try:
        config = sim_config_from_args(args)
        from sim_vehicle.shell import Simulation
        sim = Simulation(config)
        result = asyncio.run(sim.main())
    except (SimVehicleError, ValueError) as exc:
        return _fail(exc)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # a bug, not bad input
        return _fail(exc, EXIT_INTERNAL)
    _print_result(result)
    return 0


def _camera_main(argv: list[str]) -> int:
    args = build_camera_parser().parse_args(argv)
    try:
        world = _world_config(args)
        link = _link_config(args, instance=0) if args.out is not None else replace(
            _link_config(args, instance=0), outs=())
        from sim_vehicle.follow import FollowCamera
        explicit_home = args.home is not None or (
            args.world_json is not None and "home" in json.loads(Path(args.world_json)
                                                                 .read_text()))
        cam = FollowCamera(world_config=world, follow=args.follow, sysid=args.sysid, link=link,
                           http_host=args.http_host, http_port=args.http_port, seed=world.seed,
                           log_path=args.log, home_from_autopilot=not explicit_home)
        result = asyncio.run(cam.main())
    except (SimVehicleError, ValueError) as exc:
        return _fail(exc)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # a bug, not bad input
        return _fail(exc, EXIT_INTERNAL)
    _print_result(result)
    return 0
