"""Mission files: TOML read with tomllib, validated on load into frozen dataclasses.

Every problem is a :class:`~uav_soil.errors.MissionError` naming the file and the field
(``section.key``); nothing is flown from a mission that did not load. See missions/*.toml for
commented examples and docs/flying.md for the reference.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from uav_soil.errors import ConfigError, MissionError, UnknownStateError
from uav_soil.field.sampling import SamplingSpec
from uav_soil.field.world import world_size_px
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._area import Area, parse_area, parse_sampling
from uav_soil.mission._on_found import SamplerSpec, parse_sampler
from uav_soil.mission._reader import _Reader
from uav_soil.search.policy import MethodSpec
from uav_soil.world.camera import LEVELS, CameraModel

__all__ = [
    "AltitudeBand",
    "Area",
    "CameraSpec",
    "FoundCriteria",
    "Mission",
    "SafetySpec",
    "SearchSpec",
    "SimSpec",
    "SpeedSpec",
    "VehicleSpec",
    "load_mission",
    "parse_mission",
]

EndAction = Literal["hover", "land", "rtl"]


@dataclass(frozen=True, kw_only=True)
class AltitudeBand:
    """Heights above home; the policy's levels 0..10 map linearly onto [h_min, h_max]."""

    h_min_m: float
    """Height of level 0 (zh = 0), metres; its footprint defines the virtual pixel."""
    h_max_m: float
    """Height of level 10 (zh = 1), metres; the paper's geometry has h_max = 3.5 · h_min."""
    start_level: int = 5
    """Level the search starts at (the paper: zh = 0.5)."""

    def altitude(self, level: int) -> float:
        level = min(LEVELS, max(0, int(level)))
        return self.h_min_m + (self.h_max_m - self.h_min_m) * level / LEVELS

    def level(self, altitude_m: float) -> int:
        """The nearest level of a height (clamped to 0..10). An unknown (non-finite) height
        has no level: UnknownStateError, never the lowest level."""
        if not math.isfinite(altitude_m):
            raise UnknownStateError(f"no level for an unknown height ({altitude_m})")
        z = (altitude_m - self.h_min_m) / (self.h_max_m - self.h_min_m)
        return min(LEVELS, max(0, int(round(z * LEVELS))))

    @property
    def level_spacing_m(self) -> float:
        """Height between two neighbouring levels, metres."""
        return (self.h_max_m - self.h_min_m) / LEVELS

    def contains(self, altitude_m: float, slack_m: float = 0.0) -> bool:
        """Whether a known height lies in [h_min - slack, h_max + slack] (NaN: False)."""
        return (math.isfinite(altitude_m)
                and self.h_min_m - slack_m <= altitude_m <= self.h_max_m + slack_m)

    def clamp(self, altitude_m: float) -> float:
        return min(self.h_max_m, max(self.h_min_m, altitude_m))


@dataclass(frozen=True, kw_only=True)
class CameraSpec:
    """The nadir camera."""

    hfov_deg: float = 60.0
    """Horizontal (= vertical, the image is square) field of view, degrees."""
    image_px: int = 25
    """Side of the image the policy sees, pixels."""

    @property
    def model(self) -> CameraModel:
        return CameraModel(hfov_deg=self.hfov_deg, image_px=self.image_px)


@dataclass(frozen=True, kw_only=True)
class SearchSpec:
    """The method and its parameters."""

    method: str = "ours+lissajous"
    """PATTERN or KIND+PATTERN (naive, heuristic = the paper's, ours); see MethodSpec.parse."""
    theta: float = 0.7
    """The agent's visibility belief θ used in f(zh, θ) (0.7 high, 0.2 low)."""
    max_steps: int = 300
    """Search steps (images) before giving up."""
    on_sighting: Literal["descend", "ascend"] = "descend"
    """Height change on a sighting (the paper's text: descend; Algorithm 1: ascend)."""
    f_means: Literal["dive", "explore"] = "dive"
    """Which action has probability f with nothing in view."""
    lissajous_a: float = 3.0
    """Lissajous x frequency."""
    lissajous_b: float = 4.0
    """Lissajous y frequency."""
    lissajous_amplitude_m: float = 0.0
    """Lissajous amplitude, metres; 0 = 96 % of the distance from home to the nearest edge."""
    lissajous_points: int = 0
    """Scan points per period; 0 = about one footprint at h_min between points."""
    yaw_deg: float = 0.0
    """Heading flown during the search, degrees clockwise from north."""
    seed: int = 0
    """Seed of the policy's own random stream (dive/explore draws)."""

    @property
    def spec(self) -> MethodSpec:
        return MethodSpec.parse(self.method)


@dataclass(frozen=True, kw_only=True)
class FoundCriteria:
    """When the soil counts as found (checked on each image)."""

    soil_fraction: float = 0.95
    """The image must hold strictly more than this share of soil pixels..."""
    height_fraction: float = 0.0
    """...taken at a normalised height zh no higher than this (0 = the lowest level)."""

    @property
    def max_level(self) -> int:
        return int(math.floor(self.height_fraction * LEVELS + 1e-9))


@dataclass(frozen=True, kw_only=True)
class SpeedSpec:
    """Speeds and arrival tolerances."""

    horizontal_m_s: float = 4.0
    """Horizontal cruise speed used for time estimates and arrival timeouts, m/s."""
    vertical_m_s: float = 1.5
    """Vertical speed, m/s."""
    arrive_tolerance_m: float = 0.25
    """A setpoint is reached when the vehicle is this close (3-D), metres."""


@dataclass(frozen=True, kw_only=True)
class VehicleSpec:
    """The vehicle, for planning and naming."""

    name: str = "uav1"
    """Name used in MQTT topics (uav-soil/<name>/...)."""
    endurance_s: float = 1200.0
    """Flight time on a full battery, seconds (in ``--sim`` also the simulated battery's)."""
    reserve_fraction: float = 0.2
    """Share of the battery kept in reserve: the worst case must fit in
    ``endurance_s * (1 - reserve_fraction)`` or the mission is refused."""
    power_w: float = 250.0
    """Mean electrical power in flight, watts (energy = time × power)."""
    takeoff_timeout_s: float = 60.0
    """Time allowed from arming to reaching the start height, seconds."""
    max_sorties: int = 10
    """Most batteries (sorties) a job may take; ``uav-soil plan`` exits 2 and ``fly`` refuses
    when the tour's split into sorties needs more."""
    charged_pct: float = 95.0
    """Between sorties: the battery must read at least this charge (SYS_STATUS /
    BATTERY_STATUS ``battery_remaining``, percent) before the next take-off."""
    swap_timeout_s: float = 1800.0
    """Between sorties: the wall seconds allowed for the battery swap and the operator's
    go-ahead; then the run ends on the ground (resume it with ``fly --resume``)."""


@dataclass(frozen=True, kw_only=True)
class SafetySpec:
    """The agent's own safety limits."""

    setpoint_rate_hz: float = 20.0
    """Rate of the setpoint stream (≥ 10 Hz)."""
    stall_timeout_s: float = 1.0
    """The setpoint stream stops when the decision loop has not checked in for this long,
    so the autopilot's offboard-loss failsafe takes over."""
    heartbeat_timeout_s: float = 3.0
    """No heartbeat for this long means the link is lost."""
    link_loss_wait_s: float = 10.0
    """After a link loss, wait this long for it to come back, then end (exit 3)."""
    connect_timeout_s: float = 30.0
    """Time allowed for the first heartbeat and the readiness checks, seconds."""
    step_timeout_s: float = 60.0
    """Upper bound of the time to reach one setpoint, seconds (wall)."""
    command_timeout_s: float = 0.5
    """Wait for a COMMAND_ACK (or a capture) per attempt, seconds (MAVSDK uses 0.5)."""
    command_retries: int = 6
    """Attempts per command before it counts as failed."""


SIM_EFFECT_KEYS = {"gps_noise_m": 50.0, "gps_bias_walk_m_s": 10.0, "wind_m_s": 40.0,
                   "wind_from_deg": 360.0, "gust_m_s": 60.0, "capture_latency_ms": 5000.0}
"""``[sim]`` keys of single field effects (each sim-vehicle's flag of that name), and their
upper bounds."""


@dataclass(frozen=True, kw_only=True)
class SimSpec:
    """The simulated world for ``fly --sim`` (passed to sim-vehicle)."""

    resolution_m_px: float = 0.1
    """Ground size of a map pixel, metres."""
    size_px: int = 1000
    """Side of the square generated map, pixels."""
    abundance: float = 0.0
    """Soil fraction of the generated map; 0 = drawn by the simulator from its seed."""
    theta: float = 0.7
    """The true visibility θ of the simulated camera."""
    home_lat_deg: float = 47.397742
    """Latitude of the simulated vehicle's take-off point (its home): ``[sim] home``, else
    ``[area] home`` (the field is flown where it is), else PX4 SITL's default."""
    home_lon_deg: float = 8.545594
    """Its longitude."""
    home_alt_m: float = 488.0
    """Its altitude AMSL (the simulated ground is flat at the field's altitude)."""
    home_from: Literal["sim", "area", "default"] = "default"
    """Where that take-off point came from, for messages: ``[sim] home``, ``[area] home`` or
    the default."""
    speedup: float = 10.0
    """Default simulation speed-up."""
    image_mode: Literal["gray", "rgb"] = "gray"
    """Simulated camera images: ``gray`` segmentation (the paper's binary view) or ``rgb``
    colour images that the agent segments with its colour segmenter."""
    battery_swap_s: float = 60.0
    """Simulated seconds the vehicle stands disarmed on the ground before the simulator swaps
    its battery for a full one (``SIM_BAT_SWAP_S``; 0: never)."""
    battery_wear: float = 1.0
    """The simulated battery drains this many times faster than ``[vehicle] endurance_s``
    says (an aged battery: the plan's sorties are too long for it, the battery check in
    flight must bring the vehicle back early)."""
    map_png: str = ""
    """A soil mask PNG (>= 128 is soil, home at its centre pixel) instead of a generated
    map; relative paths are relative to the mission file. Empty = generated from --seed."""
    realism: Literal["off", "field"] = "off"
    """The simulator's field effects preset (sim-vehicle ``--realism``): ``field`` is
    consumer GNSS, 5 m/s wind gusting 8 and 50 ms capture latency (docs/sim_vehicle.md)."""
    effects: tuple[tuple[str, float], ...] = ()
    """Field effects set one by one (:data:`SIM_EFFECT_KEYS`), over the preset."""


@dataclass(frozen=True, kw_only=True)
class Mission:
    """A whole mission."""

    path: str
    """The file it came from (for messages)."""
    name: str
    """A short name."""
    description: str
    """Free text."""
    area: Area
    """Where to search."""
    altitude: AltitudeBand
    """The height band."""
    camera: CameraSpec
    """The camera."""
    search: SearchSpec
    """The method."""
    found: FoundCriteria
    """Found criteria."""
    on_found: EndAction
    """What to do when found: hover (hold), land (to sample) or rtl."""
    speeds: SpeedSpec
    """Speeds."""
    vehicle: VehicleSpec
    """The vehicle."""
    safety: SafetySpec
    """The agent's safety limits."""
    sim: SimSpec = field(default_factory=SimSpec)
    """The world used by ``fly --sim``."""
    home: GeoPoint | None = None
    """Home given in the file (needed for a lat/lon polygon); None = the vehicle's."""
    sampling: SamplingSpec = field(default_factory=SamplingSpec)
    """The sampling protocol (``[sampling]``): one search (default), a grid or zones."""
    field_name: str = ""
    """``[mission] field``: the field's name in the sample record and ids (default: the
    mission's name)."""
    farm: str = ""
    """``[mission] farm``: the farm, for the lab record."""
    crop: str = ""
    """``[mission] crop``: the crop, for the lab record."""
    operator: str = ""
    """``[mission] operator`` (or ``fly --operator``): who flew, for the lab record."""
    sampler: SamplerSpec = field(default_factory=SamplerSpec)
    """The sampler's time at each found point (``[on_found]`` dwell, command, confirmation)."""

    @property
    def res_m(self) -> float:
        """Size of the policy's virtual pixel: footprint at h_min / image side."""
        return self.camera.model.footprint_m(self.altitude.h_min_m) / self.camera.image_px


# -- loading -------------------------------------------------------------------------------

_SECTIONS = ("mission", "area", "altitude", "camera", "search", "found", "on_found", "speeds",
             "vehicle", "safety", "sim", "sampling")


def parse_mission(data: dict[str, Any], path: str = "<mission>") -> Mission:
    """Validate a parsed TOML document into a :class:`Mission`."""
    r = _Reader(path, data)
    for key in data:
        if key not in _SECTIONS:
            raise r.fail(key, f"unknown section (allowed: {', '.join(_SECTIONS)})")

    m = r.section("mission")
    r.check_keys("mission", m, ("name", "description", "field", "farm", "crop", "operator"))
    name = r.str_("mission", m, "name", Path(path).stem)
    description = r.str_("mission", m, "description", "")
    ident = {k: r.str_("mission", m, k, "").strip() for k in ("field", "farm", "crop",
                                                               "operator")}
    for key, text in ident.items():
        if len(text) > 200 or any(ord(ch) < 32 for ch in text):
            raise r.fail(f"mission.{key}", f"at most 200 printable characters, got {text!r}")

    area, home = parse_area(r)

    a = r.section("altitude", required=True)
    r.check_keys("altitude", a, ("h_min_m", "h_max_m", "start_level"))
    h_min = r.num("altitude", a, "h_min_m", None, lo=0.5)
    h_max = r.num("altitude", a, "h_max_m", None, hi=500.0)
    if not h_max > h_min:
        raise r.fail("altitude.h_max_m", f"must be > h_min_m ({h_min}), got {h_max}")
    altitude = AltitudeBand(h_min_m=h_min, h_max_m=h_max,
                            start_level=r.int_("altitude", a, "start_level", 5, lo=0, hi=LEVELS))

    c = r.section("camera")
    r.check_keys("camera", c, ("hfov_deg", "image_px"))
    camera = CameraSpec(hfov_deg=r.num("camera", c, "hfov_deg", 60.0, lo=1.0, hi=170.0),
                        image_px=r.int_("camera", c, "image_px", 25, lo=3, hi=4096))

    s = r.section("search")
    r.check_keys("search", s, ("method", "theta", "max_steps", "on_sighting", "f_means",
                               "lissajous_a", "lissajous_b", "lissajous_amplitude_m",
                               "lissajous_points", "yaw_deg", "seed"))
    method = r.str_("search", s, "method", "ours+lissajous")
    try:
        MethodSpec.parse(method)
    except ConfigError as exc:
        raise r.fail("search.method", str(exc)) from exc
    search = SearchSpec(
        method=method,
        theta=r.num("search", s, "theta", 0.7, lo=0.0, lo_open=True, hi=100.0),
        max_steps=r.int_("search", s, "max_steps", 300, lo=1, hi=100_000),
        on_sighting=r.str_("search", s, "on_sighting", "descend",  # type: ignore[arg-type]
                           ("descend", "ascend")),
        f_means=r.str_("search", s, "f_means", "dive", ("dive", "explore")),  # type: ignore[arg-type]
        lissajous_a=r.num("search", s, "lissajous_a", 3.0, lo=0.0, lo_open=True),
        lissajous_b=r.num("search", s, "lissajous_b", 4.0, lo=0.0, lo_open=True),
        lissajous_amplitude_m=r.num("search", s, "lissajous_amplitude_m", 0.0, lo=0.0),
        lissajous_points=r.int_("search", s, "lissajous_points", 0, lo=0, hi=100_000),
        yaw_deg=r.num("search", s, "yaw_deg", 0.0, lo=-360.0, hi=360.0),
        seed=r.int_("search", s, "seed", 0, lo=0),
    )
    if search.lissajous_points == 1:
        raise r.fail("search.lissajous_points", "must be 0 (auto) or >= 2")
    half = min(-area.north_min_m, area.north_max_m, -area.east_min_m, area.east_max_m)
    if search.lissajous_amplitude_m > half:
        raise r.fail("search.lissajous_amplitude_m", f"{search.lissajous_amplitude_m} m leaves "
                     f"the area (at most {half:.1f} m from home)")

    f = r.section("found")
    r.check_keys("found", f, ("soil_fraction", "height_fraction"))
    found = FoundCriteria(soil_fraction=r.num("found", f, "soil_fraction", 0.95, lo=0.0, hi=0.999),
                          height_fraction=r.num("found", f, "height_fraction", 0.0, lo=0.0,
                                                hi=1.0))

    o = r.section("on_found")
    r.check_keys("on_found", o, ("action", "dwell_s", "command", "command_timeout_s",
                                 "confirm", "confirm_timeout_s", "on_timeout"))
    on_found = r.str_("on_found", o, "action", "hover", ("hover", "land", "rtl"))
    sampler = parse_sampler(r, o)

    sp = r.section("speeds")
    r.check_keys("speeds", sp, ("horizontal_m_s", "vertical_m_s", "arrive_tolerance_m"))
    speeds = SpeedSpec(
        horizontal_m_s=r.num("speeds", sp, "horizontal_m_s", 4.0, lo=0.1, hi=30.0),
        vertical_m_s=r.num("speeds", sp, "vertical_m_s", 1.5, lo=0.1, hi=10.0),
        arrive_tolerance_m=r.num("speeds", sp, "arrive_tolerance_m", 0.25, lo=0.01, hi=10.0))

    v = r.section("vehicle")
    r.check_keys("vehicle", v, ("name", "endurance_s", "reserve_fraction", "power_w",
                                "takeoff_timeout_s", "max_sorties", "charged_pct",
                                "swap_timeout_s"))
    vname = r.str_("vehicle", v, "name", "uav1")
    if not vname or any(ch in vname for ch in "/#+ ") or len(vname) > 64:
        raise r.fail("vehicle.name", f"must be 1-64 characters without / # + or spaces, "
                     f"got {vname!r}")
    vehicle = VehicleSpec(
        name=vname,
        endurance_s=r.num("vehicle", v, "endurance_s", 1200.0, lo=1.0),
        reserve_fraction=r.num("vehicle", v, "reserve_fraction", 0.2, lo=0.0, hi=0.9),
        power_w=r.num("vehicle", v, "power_w", 250.0, lo=0.0),
        takeoff_timeout_s=r.num("vehicle", v, "takeoff_timeout_s", 60.0, lo=1.0),
        max_sorties=r.int_("vehicle", v, "max_sorties", 10, lo=1, hi=1000),
        charged_pct=r.num("vehicle", v, "charged_pct", 95.0, lo=1.0, hi=100.0),
        swap_timeout_s=r.num("vehicle", v, "swap_timeout_s", 1800.0, lo=1.0, hi=86400.0))

    sf = r.section("safety")
    r.check_keys("safety", sf, ("setpoint_rate_hz", "stall_timeout_s", "heartbeat_timeout_s",
                                "link_loss_wait_s", "connect_timeout_s", "step_timeout_s",
                                "command_timeout_s", "command_retries"))
    safety = SafetySpec(
        setpoint_rate_hz=r.num("safety", sf, "setpoint_rate_hz", 20.0, lo=10.0, hi=100.0),
        stall_timeout_s=r.num("safety", sf, "stall_timeout_s", 1.0, lo=0.1, hi=10.0),
        heartbeat_timeout_s=r.num("safety", sf, "heartbeat_timeout_s", 3.0, lo=0.5, hi=60.0),
        link_loss_wait_s=r.num("safety", sf, "link_loss_wait_s", 10.0, lo=0.0, hi=600.0),
        connect_timeout_s=r.num("safety", sf, "connect_timeout_s", 30.0, lo=1.0, hi=600.0),
        step_timeout_s=r.num("safety", sf, "step_timeout_s", 60.0, lo=1.0, hi=3600.0),
        command_timeout_s=r.num("safety", sf, "command_timeout_s", 0.5, lo=0.02, hi=10.0),
        command_retries=r.int_("safety", sf, "command_retries", 6, lo=1, hi=50))

    si = r.section("sim")
    r.check_keys("sim", si, ("resolution_m_px", "size_px", "abundance", "theta", "home",
                             "speedup", "map", "image_mode", "realism", "battery_swap_s",
                             "battery_wear", *SIM_EFFECT_KEYS))
    map_png = r.str_("sim", si, "map", "")
    if map_png:
        mp = Path(map_png)
        if not mp.is_absolute():
            mp = Path(path).parent / mp
        if not mp.is_file():
            raise r.fail("sim.map", f"no such file: {mp}")
        map_png = str(mp)
    home_from = "sim" if "home" in si else "area" if home is not None else "default"
    sim_home = si.get("home", [home.lat_deg, home.lon_deg, home.alt_m] if home is not None
                      else [47.397742, 8.545594, 488.0])
    if (not isinstance(sim_home, list) or len(sim_home) != 3
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in sim_home)):
        raise r.fail("sim.home", f"must be [lat_deg, lon_deg, alt_m], got {sim_home!r}")
    try:
        LocalFrame(GeoPoint(float(sim_home[0]), float(sim_home[1]), float(sim_home[2])))
    except ConfigError as exc:
        raise r.fail("sim.home", str(exc)) from exc
    sim = SimSpec(
        resolution_m_px=r.num("sim", si, "resolution_m_px", 0.1, lo=0.0, lo_open=True, hi=100.0),
        size_px=r.int_("sim", si, "size_px", 1000, lo=32, hi=20000),
        abundance=r.num("sim", si, "abundance", 0.0, lo=0.0, hi=0.95),
        theta=r.num("sim", si, "theta", 0.7, lo=0.0, lo_open=True, hi=100.0),
        home_lat_deg=float(sim_home[0]), home_lon_deg=float(sim_home[1]),
        home_alt_m=float(sim_home[2]), home_from=home_from,  # type: ignore[arg-type]
        speedup=r.num("sim", si, "speedup", 10.0, lo=0.1, hi=1000.0), map_png=map_png,
        battery_swap_s=r.num("sim", si, "battery_swap_s", 60.0, lo=0.0, hi=3600.0),
        battery_wear=r.num("sim", si, "battery_wear", 1.0, lo=0.5, hi=10.0),
        image_mode=r.str_("sim", si, "image_mode", "gray", ("gray", "rgb")),  # type: ignore[arg-type]
        realism=r.str_("sim", si, "realism", "off", ("off", "field")),  # type: ignore[arg-type]
        effects=tuple((k, r.num("sim", si, k, None, lo=0.0, hi=hi))
                      for k, hi in SIM_EFFECT_KEYS.items() if k in si))

    sampling = parse_sampling(r, search.max_steps, home)
    if area.boundary_path:  # the simulated world is sized to the field (fly --sim)
        try:
            world_size_px(area.shape.bounds_ne, sim.resolution_m_px, at_least_px=sim.size_px)
        except ConfigError as exc:
            raise r.fail("sim.resolution_m_px", str(exc)) from exc
    return Mission(path=path, name=name, description=description, area=area,
                   altitude=altitude, camera=camera, search=search, found=found,
                   on_found=on_found, speeds=speeds, vehicle=vehicle,  # type: ignore[arg-type]
                   safety=safety, sim=sim, home=home, sampling=sampling, sampler=sampler,
                   field_name=ident["field"] or name, farm=ident["farm"], crop=ident["crop"],
                   operator=ident["operator"])


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; any problem is a MissionError naming file and field."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError as exc:
        raise MissionError(str(p), "<file>", "no such file (`uav-soil missions` lists the "
                           "shipped missions, which the commands also take by name)") from exc
    except OSError as exc:
        raise MissionError(str(p), "<file>", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise MissionError(str(p), "<file>", f"not UTF-8 text: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(str(p), "<toml>", f"not valid TOML: {exc}") from exc
    return parse_mission(data, str(p))
