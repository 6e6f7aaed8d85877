"""The mission's ``[area]``: where the agent may fly, with the field package's geometry.

An area is a north/east box, a lat/lon polygon, or a field boundary file (GeoJSON, KML or a
QGroundControl plan, read by :mod:`uav_soil.field.boundary`). Containment, clamping and the
area are :class:`uav_soil.field.FieldShape`'s (shapely): concave fields and holes included.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from uav_soil.errors import ConfigError
from uav_soil.field import FieldShape, RingNE, load_boundary
from uav_soil.field.boundary import GeoBoundary, load_polygons
from uav_soil.field.sampling import MAX_CELLS, SCHEMES, SamplingSpec
from uav_soil.field.where import offset_from_field
from uav_soil.frames import GeoPoint, LocalFrame

if TYPE_CHECKING:
    from uav_soil.mission._reader import _Reader

__all__ = ["Area", "parse_area", "parse_sampling"]

_BOX_KEYS = ("north_min_m", "north_max_m", "east_min_m", "east_max_m")


@dataclass(frozen=True, kw_only=True)
class Area:
    """The search area in local NED metres around home (a polygon is converted on load)."""

    north_min_m: float
    """Southern edge, metres north of home (negative = south)."""
    north_max_m: float
    """Northern edge, metres north of home."""
    east_min_m: float
    """Western edge, metres east of home."""
    east_max_m: float
    """Eastern edge, metres east of home."""
    polygon_ne: RingNE = ()
    """The polygon's exterior vertices in (north, east) metres when the area was given as
    lat/lon or a boundary file; empty for a box. The box above is then its bounding box."""
    holes_ne: tuple[RingNE, ...] = ()
    """Holes (pond, building, tree line) in (north, east) metres; never flown over."""
    geofence_margin_m: float = 1.0
    """Setpoints are kept this far inside the area (from every edge, holes included)."""
    boundary_path: str = ""
    """The boundary file the polygon came from ("" when given in the mission)."""
    boundary_notes: tuple[str, ...] = ()
    """What reading the boundary file did that the user should know (a polygon inside
    another made a hole); ``uav-soil plan`` prints them."""
    takeoff_distance_m: float = 30.0
    """Before arming, the vehicle must stand in the field or at most this far from its edge
    (the edge of a field is where people stand); it then flies one straight leg in."""
    max_ground_step_m: float = 3.0
    """A take-off altitude this far from the field's ground altitude is warned about and
    recorded (heights are above the take-off point; the ground is taken as flat)."""
    ground_alt_m: float | None = None
    """The field's ground altitude AMSL, metres (``ground_alt_m``, else ``[area] home``'s
    altitude; None for a box flown about the take-off point)."""
    shape: FieldShape = field(init=False, repr=False, compare=False)
    """The area as a shapely polygon (x east, y north), built from the fields above."""

    def __post_init__(self) -> None:
        vals = (self.north_min_m, self.north_max_m, self.east_min_m, self.east_max_m,
                self.geofence_margin_m)
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"area bounds and margin must be finite, got {vals}")
        if not (math.isfinite(self.takeoff_distance_m) and self.takeoff_distance_m >= 0
                and math.isfinite(self.max_ground_step_m) and self.max_ground_step_m >= 0):
            raise ConfigError("takeoff_distance_m and max_ground_step_m must be finite and "
                              f">= 0, got {self.takeoff_distance_m}, {self.max_ground_step_m}")
        if self.ground_alt_m is not None and not math.isfinite(self.ground_alt_m):
            raise ConfigError(f"ground_alt_m must be finite, got {self.ground_alt_m}")
        if self.geofence_margin_m < 0:
            raise ConfigError(f"geofence margin must be >= 0 m, got {self.geofence_margin_m}")
        if self.holes_ne and not self.polygon_ne:
            raise ConfigError("holes need a polygon area")
        if self.polygon_ne:
            shape = FieldShape.from_rings(self.polygon_ne, self.holes_ne)
        else:
            shape = FieldShape.box(north_min_m=self.north_min_m, north_max_m=self.north_max_m,
                                   east_min_m=self.east_min_m, east_max_m=self.east_max_m)
        object.__setattr__(self, "shape", shape)

    @classmethod
    def from_shape(cls, shape: FieldShape, *, geofence_margin_m: float,
                   boundary_path: str = "") -> Area:
        """An area of a field shape (its bounding box filled in)."""
        n0, n1, e0, e1 = shape.bounds_ne
        return cls(north_min_m=n0, north_max_m=n1, east_min_m=e0, east_max_m=e1,
                   polygon_ne=shape.exterior_ne, holes_ne=shape.holes_ne,
                   geofence_margin_m=geofence_margin_m, boundary_path=boundary_path)

    def contains(self, north: float, east: float, margin: float = 0.0) -> bool:
        """Whether a point is in the area and at least ``margin`` metres from its edges."""
        return self.shape.contains(north, east, margin)

    def clamp(self, north: float, east: float) -> tuple[float, float]:
        """The nearest point at least ``geofence_margin_m`` inside the area (the point itself
        when it already is): inside the polygon, outside its holes, for any shape. A
        non-finite coordinate is refused with a ConfigError, never replaced by a guess."""
        return self.shape.clamp(north, east, self.geofence_margin_m)

    @property
    def width_m(self) -> float:
        return self.east_max_m - self.east_min_m

    @property
    def height_m(self) -> float:
        return self.north_max_m - self.north_min_m

    @property
    def area_m2(self) -> float:
        """Surface of the area without its holes, square metres."""
        return self.shape.area_m2


def _home(r: _Reader, sec: dict[str, Any]) -> GeoPoint | None:
    if "home" not in sec:
        return None
    v = sec["home"]
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in v)):
        raise r.fail("area.home", f"must be [lat_deg, lon_deg, alt_m], got {v!r}")
    try:
        return LocalFrame(GeoPoint(float(v[0]), float(v[1]), float(v[2]))).home
    except ConfigError as exc:
        raise r.fail("area.home", str(exc)) from exc


def _latlon_polygon(r: _Reader, pts: object) -> list[tuple[float, float]]:
    if not isinstance(pts, list) or len(pts) < 3:
        raise r.fail("area.polygon", "must be a list of at least 3 [lat, lon] points")
    out = []
    for i, p in enumerate(pts):
        if (not isinstance(p, list) or len(p) != 2
                or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
                or not all(math.isfinite(float(c)) for c in p)
                or not (-90 <= p[0] <= 90 and -180 <= p[1] <= 180)):
            raise r.fail(f"area.polygon[{i}]", f"must be [lat_deg, lon_deg], got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def parse_area(r: _Reader) -> tuple[Area, GeoPoint | None]:
    """The ``[area]`` section: a box, a lat/lon ``polygon`` or a ``boundary`` file."""
    sec = r.section("area", required=True)
    r.check_keys("area", sec, (*_BOX_KEYS, "polygon", "boundary", "home", "geofence_margin_m",
                               "takeoff_distance_m", "max_ground_step_m", "ground_alt_m"))
    margin = r.num("area", sec, "geofence_margin_m", 1.0, lo=0.0)
    takeoff_m = r.num("area", sec, "takeoff_distance_m", 30.0, lo=0.0, hi=10_000.0)
    step_m = r.num("area", sec, "max_ground_step_m", 3.0, lo=0.0, hi=1000.0)
    ground_alt: float | None = None
    if "ground_alt_m" in sec:
        ground_alt = r.num("area", sec, "ground_alt_m", None, lo=-500.0, hi=9000.0)
    home = _home(r, sec)
    swapped_inside: Callable[[], bool] = lambda: False  # noqa: E731
    given: list[str] = [k for k in ("polygon", "boundary") if k in sec]
    if any(k in sec for k in _BOX_KEYS):
        given.append("north/east box")
    if len(given) > 1:
        raise r.fail(f"area.{given[0]}", f"give one of a polygon, a boundary file or a "
                     f"north/east box, not both {' and '.join(given)}")
    where = "area"
    try:
        if "boundary" in sec:
            where = "area.boundary"
            bpath = r.str_("area", sec, "boundary", "")
            p = Path(bpath)
            if not p.is_absolute():
                p = Path(r.path).parent / p
            boundary = load_boundary(p)
            if home is None:
                home = boundary.home
            if home is None:
                raise ConfigError(
                    f"{p}: a boundary needs a home: give [area] home = [lat, lon, alt] inside "
                    f"the field, for example {boundary.suggest_home()}")
            area = dataclasses.replace(
                Area.from_shape(boundary.to_local(LocalFrame(home)), geofence_margin_m=margin,
                                boundary_path=str(p)), boundary_notes=boundary.notes)
            h0 = home

            def swapped_inside() -> bool:
                sw = _swapped(h0)
                return sw is not None and boundary.to_local(LocalFrame(sw)).contains(0.0, 0.0)
        elif "polygon" in sec:
            where = "area.polygon"
            if home is None:
                raise r.fail("area.home", "a lat/lon polygon needs home = [lat, lon, alt]")
            latlon = _latlon_polygon(r, sec["polygon"])
            area = Area.from_shape(_latlon_shape(latlon, home), geofence_margin_m=margin)
            if area.area_m2 < 1.0:
                raise ConfigError("encloses less than 1 m²")
            h1 = home

            def swapped_inside() -> bool:
                sw = _swapped(h1)
                return sw is not None and _latlon_shape(latlon, sw).contains(0.0, 0.0)
        else:
            vals = {k: r.num("area", sec, k, None) for k in _BOX_KEYS}
            area = Area(north_min_m=vals["north_min_m"], north_max_m=vals["north_max_m"],
                        east_min_m=vals["east_min_m"], east_max_m=vals["east_max_m"],
                        geofence_margin_m=margin)
    except ConfigError as exc:
        if getattr(exc, "field", None):
            raise
        raise r.fail(where, str(exc)) from exc
    if area.polygon_ne:
        off = offset_from_field(area.shape, 0.0, 0.0)
        if off is not None:
            hint = ("; its latitude and longitude look swapped (swapped, it lies in the field)"
                    if swapped_inside() else "")
            raise r.fail("area.home", off.describe("home") + ": [area] home is the planned "
                         "take-off point and must lie inside the field (not in a hole)" + hint)
    else:
        if not area.north_min_m < 0.0 < area.north_max_m:
            raise r.fail("area.north_min_m", "the box must contain home: north_min_m < 0 < "
                         f"north_max_m, got {area.north_min_m}, {area.north_max_m}")
        if not area.east_min_m < 0.0 < area.east_max_m:
            raise r.fail("area.east_min_m", "the box must contain home: east_min_m < 0 < "
                         f"east_max_m, got {area.east_min_m}, {area.east_max_m}")
    if 2 * margin >= min(area.width_m, area.height_m) or area.shape.inset(margin).is_empty:
        raise r.fail("area.geofence_margin_m", f"margin {margin} m leaves no room in a "
                     f"{area.width_m:.1f} × {area.height_m:.1f} m area")
    if home is not None:
        ground_alt = home.alt_m if ground_alt is None else ground_alt
    return dataclasses.replace(area, ground_alt_m=ground_alt, takeoff_distance_m=takeoff_m,
                               max_ground_step_m=step_m), home


def _swapped(home: GeoPoint) -> GeoPoint | None:
    """``home`` with latitude and longitude exchanged, when that is a valid position."""
    if abs(home.lon_deg) > 90.0 or home.lat_deg == home.lon_deg:
        return None
    return GeoPoint(home.lon_deg, home.lat_deg, home.alt_m)


def _latlon_shape(latlon: list[tuple[float, float]], home: GeoPoint) -> FieldShape:
    frame = LocalFrame(home)
    return FieldShape.from_rings([frame.to_ned(GeoPoint(lat, lon, home.alt_m))[:2]
                                  for lat, lon in latlon])


def _zone_polygons(r: _Reader, rel: str, home: GeoPoint | None
                   ) -> tuple[str, tuple[tuple[str, Any], ...]]:
    """``[sampling] zones``: the file (relative to the mission) and its named polygons in
    local metres about home."""
    p = Path(rel)
    if not p.is_absolute():
        p = Path(r.path).parent / p
    if home is None:
        raise r.fail("sampling.zones", "a zones file needs [area] home (or a boundary that "
                     "gives one) to place it")
    frame = LocalFrame(home)
    out = []
    try:
        for name, poly in load_polygons(p):
            shape = GeoBoundary(str(p), poly).to_local(frame)
            out.append((name, shape.polygon))
    except ConfigError as exc:
        raise r.fail("sampling.zones", str(exc)) from exc
    if len(out) > MAX_CELLS:
        raise r.fail("sampling.zones", f"{p}: {len(out)} zones; at most {MAX_CELLS}")
    return str(p), tuple(out)


def parse_sampling(r: _Reader, max_steps: int, home: GeoPoint | None = None) -> SamplingSpec:
    """The ``[sampling]`` section (default: one search over the whole field)."""
    sec = r.section("sampling")
    r.check_keys("sampling", sec, ("scheme", "cell_m", "min_cell_fraction", "small_cells",
                                   "count", "min_separation_m", "max_steps_per_sample",
                                   "seed", "zones", "max_zone_ha", "depth_cm", "max_offset_m",
                                   "sample_id", "cores_per_sample", "core_spacing_m"))
    scheme = r.str_("sampling", sec, "scheme", "single", SCHEMES)
    for key, needs in (("cell_m", "grid"), ("min_cell_fraction", "grid"),
                       ("small_cells", "grid"), ("count", "zones"),
                       ("min_separation_m", "zones"), ("zones", "zones"),
                       ("max_zone_ha", "zones")):
        if key in sec and scheme != needs:
            raise r.fail(f"sampling.{key}", f"only applies to scheme = \"{needs}\"")
    if "zones" in sec and ("count" in sec or "max_zone_ha" in sec):
        raise r.fail("sampling.zones", "a zones file gives the zones: count and max_zone_ha "
                     "are for zones generated from the outline")
    zones_file, zone_polys = "", cast("tuple[tuple[str, Any], ...]", ())
    if "zones" in sec:
        zones_file, zone_polys = _zone_polygons(r, r.str_("sampling", sec, "zones", ""), home)
    try:
        return SamplingSpec(
            scheme=scheme,  # type: ignore[arg-type]
            cell_m=r.num("sampling", sec, "cell_m", 100.0, lo=1.0, hi=5000.0),
            min_cell_fraction=r.num("sampling", sec, "min_cell_fraction", 0.25, lo=0.0,
                                    hi=0.95),
            small_cells=r.str_("sampling", sec, "small_cells", "merge",  # type: ignore[arg-type]
                               ("merge", "skip")),
            count=r.int_("sampling", sec, "count", 5, lo=1, hi=MAX_CELLS),
            min_separation_m=r.num("sampling", sec, "min_separation_m", 0.0, lo=0.0),
            max_steps_per_sample=r.int_("sampling", sec, "max_steps_per_sample", max_steps,
                                        lo=1, hi=100_000),
            seed=r.int_("sampling", sec, "seed", 0, lo=0),
            max_zone_ha=r.num("sampling", sec, "max_zone_ha", 0.0, lo=0.0),
            zones_file=zones_file, zone_polygons=zone_polys,
            depth_cm=(r.num("sampling", sec, "depth_cm", None, lo=0.0, lo_open=True, hi=500.0)
                      if "depth_cm" in sec else None),
            max_offset_m=r.num("sampling", sec, "max_offset_m", 0.0, lo=0.0),
            sample_id=r.str_("sampling", sec, "sample_id", "{field}-{date}-{cell}"),
            cores_per_sample=r.int_("sampling", sec, "cores_per_sample", 1, lo=1, hi=50),
            core_spacing_m=r.num("sampling", sec, "core_spacing_m", 5.0, lo=0.0, hi=1000.0))
    except ConfigError as exc:
        if getattr(exc, "field", None):
            raise
        raise r.fail("sampling", str(exc)) from exc
