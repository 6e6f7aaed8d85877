"""Field boundaries from the files farm and GIS tools write: GeoJSON, KML, QGroundControl plans.

* **GeoJSON** (RFC 7946): a ``Polygon`` or ``MultiPolygon`` geometry, bare or in a
  ``Feature`` / ``FeatureCollection`` (other geometries are ignored); positions are
  ``[lon, lat(, alt)]``; each ring is closed (first position = last) with at least four.
* **KML** (OGC 2.2): every ``Polygon`` (also inside ``MultiGeometry``), its
  ``outerBoundaryIs`` and each ``innerBoundaryIs`` ``LinearRing``; ``coordinates`` are
  ``lon,lat[,alt]`` tuples separated by white space, rings closed. **KMZ** is the same KML
  in a zip archive (its ``doc.kml``, else its first ``.kml``).
* **ESRI Shapefile** (``.shp`` with its ``.shx``/``.dbf`` beside it, read with pyshp, no
  GDAL): its polygons, in WGS84; a ``.prj`` of another system is converted with pyproj.
* **QGroundControl plan** (``fileType`` "Plan"): the ``geoFence.polygons``; inclusion polygons
  make the field, exclusion polygons are cut out of it (holes); ``[lat, lon]`` points, ring
  implicitly closed. ``mission.plannedHomePosition`` gives a home when the mission has none.

Everything read becomes one polygon with holes. A polygon that lies inside another is a hole
of it (a farmyard or a pond exported as its own feature, the usual way GIS users store an
exclusion; :attr:`GeoBoundary.notes` says which), a polygon inside that hole an island of
field again; polygons that only touch are joined. A polygon that overlaps another without
lying inside it is an error naming both. Several separate parts, a self-intersecting ring, a
hole outside the field, a field too large (:data:`MAX_AREA_HA`, :data:`MAX_SPAN_M`) each
give one :class:`ConfigError` that names the file and says where.
"""

from __future__ import annotations

import itertools
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import shapely
from shapely import Polygon

from uav_soil.errors import ConfigError
from uav_soil.field._packed import MAX_FILE_BYTES, kml_of_kmz, shapefile_features
from uav_soil.field.geometry import FieldShape, polygon_parts
from uav_soil.frames import GeoPoint, LocalFrame

__all__ = ["MAX_AREA_HA", "MAX_FILE_BYTES", "MAX_SPAN_M", "MAX_VERTICES", "GeoBoundary",
           "load_boundary", "load_polygons", "parse_boundary"]

MAX_VERTICES = 20_000
"""Most vertices (all rings) of a field."""
MAX_AREA_HA = 1000.0
"""Largest field, hectares (10 km²)."""
MAX_SPAN_M = 10_000.0
"""Largest side of the field's bounding box, metres."""

LonLat = tuple[float, float]


@dataclass(frozen=True, eq=False)
class GeoBoundary:
    """A field boundary in WGS84: one polygon with holes (shapely, x = lon, y = lat)."""

    path: str
    """The file it was read from (for messages)."""
    polygon: Polygon
    """The field in degrees (x = longitude, y = latitude), valid."""
    home: GeoPoint | None = None
    """A home position the file gives (a plan's plannedHomePosition), else None."""
    notes: tuple[str, ...] = ()
    """What the reading did that the user should know (a polygon made a hole)."""

    def suggest_home(self) -> str:
        """A point inside the field as a ``home = [...]`` suggestion (altitude to fill in)."""
        p = self.polygon.representative_point()
        return f"home = [{p.y:.7f}, {p.x:.7f}, ALT_AMSL_M]"

    def to_local(self, frame: LocalFrame) -> FieldShape:
        """The field in local metres around ``frame``'s home (pymap3d, WGS84), validated
        again in metres and against the size limits."""
        alt = frame.home.alt_m

        def ring(coords: Any) -> list[tuple[float, float]]:
            return [frame.to_ned(GeoPoint(lat, lon, alt))[:2] for lon, lat in list(coords)[:-1]]

        try:
            shape = FieldShape.from_rings(ring(self.polygon.exterior.coords),
                                          [ring(h.coords) for h in self.polygon.interiors])
        except ConfigError as exc:
            raise ConfigError(f"{self.path}: {exc}") from exc
        n0, n1, e0, e1 = shape.bounds_ne
        span = max(n1 - n0, e1 - e0)
        if span > MAX_SPAN_M:
            raise ConfigError(f"{self.path}: the field spans {span:.0f} m; at most "
                              f"{MAX_SPAN_M:.0f} m is accepted")
        if shape.area_m2 > MAX_AREA_HA * 1e4:
            raise ConfigError(f"{self.path}: the field covers {shape.area_m2 / 1e4:.0f} ha; at "
                              f"most {MAX_AREA_HA:.0f} ha is accepted")
        if shape.area_m2 < 1.0:
            raise ConfigError(f"{self.path}: the field encloses less than 1 m²")
        return shape


# -- reading ---------------------------------------------------------------------------------

def load_boundary(path: str | Path) -> GeoBoundary:
    """Read a boundary file; the format is chosen by its suffix (.geojson/.json, .kml, .kmz,
    .shp, .plan). Any problem is one ConfigError naming the file."""
    p = Path(path)
    if p.suffix.lower() == ".shp":
        poly, notes = _one_polygon(_geojson(shapefile_features(p), str(p)), [], str(p))
        return GeoBoundary(str(p), poly, None, notes)
    return parse_boundary(_read(p), str(p))


def load_polygons(path: str | Path) -> list[tuple[str, Polygon]]:
    """Every polygon of a GeoJSON, KML, KMZ or Shapefile, each with its name (the feature's
    ``name`` property or placemark name, else where it is in the file), not joined: the
    management zones of a ``[sampling] zones`` file. x = longitude, y = latitude."""
    return [(_bare(n), poly) for n, poly in _named(Path(path))]


def _bare(where: str) -> str:
    """``features[1] "farmyard"`` -> ``farmyard``; a place without a name as it is."""
    i = where.find(' "')
    return where[i + 2:-1] if i >= 0 and where.endswith('"') else where


def _named(p: Path) -> Named:
    suffix = p.suffix.lower()
    if suffix == ".shp":
        return _geojson(shapefile_features(p), str(p))
    raw = _read(p)
    if suffix == ".kmz":
        raw, suffix = kml_of_kmz(raw, str(p)), ".kml"
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text ({exc})") from exc
    if suffix in (".geojson", ".json"):
        return _geojson(_json(text, str(p)), str(p))
    if suffix == ".kml":
        return _kml(text, str(p))
    raise ConfigError(f"{p}: unknown polygon format {suffix or '(no suffix)'}; use .geojson, "
                      ".kml, .kmz or .shp")


def _read(p: Path) -> bytes:
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{p}: {size} bytes; a boundary file may have at most "
                              f"{MAX_FILE_BYTES}")
        return p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the boundary: {exc.strerror or exc}") from exc


def parse_boundary(raw: bytes, path: str) -> GeoBoundary:
    """Parse boundary bytes; ``path``'s suffix selects the format and names the file."""
    suffix = Path(path).suffix.lower()
    if suffix == ".kmz":
        raw, suffix = kml_of_kmz(raw, path), ".kml"
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc})") from exc
    home: GeoPoint | None = None
    holes: list[Polygon] = []
    if suffix in (".geojson", ".json"):
        parts = _geojson(_json(text, path), path)
    elif suffix == ".kml":
        parts = _kml(text, path)
    elif suffix == ".plan":
        parts, holes, home = _plan(_json(text, path), path)
    else:
        raise ConfigError(f"{path}: unknown boundary format {suffix or '(no suffix)'}; use "
                          ".geojson, .kml, .kmz, .shp or a QGroundControl .plan")
    poly, notes = _one_polygon(parts, holes, path)
    return GeoBoundary(path, poly, home, notes)


def _json(text: str, path: str) -> Any:
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: not valid JSON: {exc}") from exc
    except RecursionError:
        raise ConfigError(f"{path}: JSON nested too deeply") from None


def _position(p: Any, where: str, path: str, *, lat_first: bool) -> LonLat:
    if (not isinstance(p, list | tuple) or len(p) < 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in p[:2])):
        raise ConfigError(f"{path}: {where}: a position must be numbers, got {p!r}")
    a, b = float(p[0]), float(p[1])
    lat, lon = (a, b) if lat_first else (b, a)
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90
            and -180 <= lon <= 180):
        raise ConfigError(f"{path}: {where}: latitude {lat} / longitude {lon} out of range"
                          + ("" if lat_first else " (GeoJSON and KML give longitude first)"))
    return lon, lat


def _ring(positions: Sequence[LonLat], where: str, path: str, *, closed: bool
          ) -> list[LonLat]:
    pts = list(positions)
    if closed:
        if len(pts) < 4:
            raise ConfigError(f"{path}: {where}: a closed ring needs at least 4 positions "
                              f"(3 corners and the first again), got {len(pts)}")
        if pts[0] != pts[-1]:
            raise ConfigError(f"{path}: {where}: the ring is not closed (the last position "
                              f"{pts[-1]} must repeat the first {pts[0]})")
        pts = pts[:-1]
    elif len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(set(pts)) < 3:
        raise ConfigError(f"{path}: {where}: a ring needs at least 3 distinct corners")
    if len(pts) > MAX_VERTICES:
        raise ConfigError(f"{path}: {where}: {len(pts)} vertices; at most {MAX_VERTICES}")
    ring = shapely.linearrings(pts)
    if not ring.is_simple:
        raise ConfigError(f"{path}: {where}: the ring crosses itself "
                          f"({shapely.is_valid_reason(Polygon(pts))})")
    return pts


def _polygon(rings: Sequence[list[LonLat]], where: str, path: str) -> Polygon:
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        raise ConfigError(f"{path}: {where}: not a valid polygon: "
                          f"{shapely.is_valid_reason(poly)} (holes must lie inside the outer "
                          "ring without crossing it or each other)")
    return poly


Named = list[tuple[str, Polygon]]
"""Polygons with the name each is called by in messages (``features[1] "farmyard"``)."""


def _geojson(doc: Any, path: str) -> Named:
    if not isinstance(doc, dict) or "type" not in doc:
        raise ConfigError(f"{path}: not a GeoJSON object (no \"type\")")
    crs = doc.get("crs")
    if crs is not None:
        name = str(crs.get("properties", {}).get("name", "")) if isinstance(crs, dict) else ""
        if not any(t in name for t in ("CRS84", "4326")):
            raise ConfigError(f"{path}: crs {name or crs!r}: GeoJSON must be WGS84 "
                              "longitude/latitude (RFC 7946)")
    geoms: list[tuple[str, Any]] = []

    def collect(obj: Any, where: str) -> None:
        if not isinstance(obj, dict):
            raise ConfigError(f"{path}: {where}: not a GeoJSON object")
        t = obj.get("type")
        if t == "FeatureCollection":
            feats = obj.get("features")
            if not isinstance(feats, list):
                raise ConfigError(f"{path}: {where}: \"features\" must be a list")
            for i, f in enumerate(feats):
                collect(f, f"features[{i}]")
        elif t == "Feature":
            props = obj.get("properties")
            name = next((str(props[k]) for k in ("name", "Name", "NAME", "label", "id")
                         if isinstance(props, dict) and props.get(k) not in (None, "")), "")
            if obj.get("geometry") is not None:
                collect(obj["geometry"], (f"{where}" if where else "feature")
                        + (f" \"{name}\"" if name else ""))
        elif t == "GeometryCollection":
            gs = obj.get("geometries")
            if not isinstance(gs, list):
                raise ConfigError(f"{path}: {where}: \"geometries\" must be a list")
            for i, g in enumerate(gs):
                collect(g, f"{where}.geometries[{i}]")
        elif t in ("Polygon", "MultiPolygon"):
            geoms.append((where, obj))
        elif t not in ("Point", "MultiPoint", "LineString", "MultiLineString"):
            raise ConfigError(f"{path}: {where}: unknown GeoJSON type {t!r}")

    try:
        collect(doc, "")
    except RecursionError:
        raise ConfigError(f"{path}: GeoJSON nested too deeply") from None
    polys: Named = []
    for where, g in geoms:
        coords = g.get("coordinates")
        nested = [coords] if g["type"] == "Polygon" else coords
        if not isinstance(nested, list):
            raise ConfigError(f"{path}: {where or g['type']}: coordinates must be a list")
        for k, rings in enumerate(nested):
            w = (where or g["type"]) + (f"[{k}]" if g["type"] == "MultiPolygon" else "")
            if not isinstance(rings, list) or not rings:
                raise ConfigError(f"{path}: {w}: a polygon needs at least an exterior ring")
            rs = []
            for j, r in enumerate(rings):
                rw = f"{w} {'exterior ring' if j == 0 else f'hole {j}'}"
                if not isinstance(r, list):
                    raise ConfigError(f"{path}: {rw}: must be a list of positions")
                rs.append(_ring([_position(p, rw, path, lat_first=False) for p in r], rw, path,
                                closed=True))
            polys.append((w, _polygon(rs, w, path)))
    if not polys:
        raise ConfigError(f"{path}: no Polygon or MultiPolygon in this GeoJSON")
    return polys


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _kml_coords(el: ET.Element | None, where: str, path: str) -> list[LonLat]:
    node = None
    if el is not None:
        node = next((c for c in el.iter() if _local(c.tag) == "coordinates"), None)
    if node is None or not (node.text or "").strip():
        raise ConfigError(f"{path}: {where}: no LinearRing coordinates")
    out = []
    for tok in (node.text or "").split():
        parts = tok.split(",")
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise ConfigError(f"{path}: {where}: bad coordinate {tok!r} (lon,lat[,alt])") from None
        out.append(_position(vals, where, path, lat_first=False))
    return out


def _kml(text: str, path: str) -> Named:
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise ConfigError(f"{path}: KML with a DOCTYPE or entities is not read")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError(f"{path}: not well-formed XML: {exc}") from exc
    polys: Named = []
    names: dict[int, str] = {}  # Polygon element -> its Placemark's name
    for pm in (e for e in root.iter() if _local(e.tag) == "Placemark"):
        nm = next((c.text or "" for c in pm if _local(c.tag) == "name"), "").strip()
        for e in pm.iter():
            if _local(e.tag) == "Polygon" and nm:
                names[id(e)] = nm
    for k, pel in enumerate(e for e in root.iter() if _local(e.tag) == "Polygon"):
        where = f"Polygon {k + 1}" + (f" \"{names[id(pel)]}\"" if id(pel) in names else "")
        outer = [c for c in pel if _local(c.tag) == "outerBoundaryIs"]
        if len(outer) != 1:
            raise ConfigError(f"{path}: {where}: needs exactly one outerBoundaryIs")
        rings = [_ring(_kml_coords(outer[0], f"{where} outerBoundaryIs", path),
                       f"{where} outerBoundaryIs", path, closed=True)]
        for j, inner in enumerate(c for c in pel if _local(c.tag) == "innerBoundaryIs"):
            w = f"{where} innerBoundaryIs {j + 1}"
            rings.append(_ring(_kml_coords(inner, w, path), w, path, closed=True))
        polys.append((where, _polygon(rings, where, path)))
    if not polys:
        raise ConfigError(f"{path}: no Polygon in this KML")
    return polys


def _plan(doc: Any, path: str) -> tuple[Named, list[Polygon], GeoPoint | None]:
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ConfigError(f"{path}: not a QGroundControl plan (fileType must be \"Plan\")")
    fence = doc.get("geoFence")
    if not isinstance(fence, dict) or not isinstance(fence.get("polygons", []), list):
        raise ConfigError(f"{path}: geoFence.polygons must be a list")
    circles = fence.get("circles", [])
    if not isinstance(circles, list):
        raise ConfigError(f"{path}: geoFence.circles must be a list")
    if any(isinstance(c, dict) and c.get("inclusion", True) for c in circles):
        raise ConfigError(f"{path}: geoFence: an inclusion circle cannot be a field; draw "
                          "the field as a polygon")
    inc: Named = []
    exc: list[Polygon] = []
    for i, item in enumerate(fence.get("polygons", [])):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(item, dict) or not isinstance(item.get("polygon"), list):
            raise ConfigError(f"{path}: {where}: needs a \"polygon\" list of [lat, lon]")
        pts = [_position(p, where, path, lat_first=True) for p in item["polygon"]]
        poly = _polygon([_ring(pts, where, path, closed=False)], where, path)
        if item.get("inclusion", True) is not False:
            inc.append((where, poly))
        else:
            exc.append(poly)
    if not inc:
        raise ConfigError(f"{path}: the plan has no inclusion geoFence polygon (the field)")
    home = None
    mission = doc.get("mission")
    hp = mission.get("plannedHomePosition") if isinstance(mission, dict) else None
    if isinstance(hp, list) and len(hp) == 3 and all(
            isinstance(c, int | float) and not isinstance(c, bool) for c in hp):
        try:
            home = LocalFrame(GeoPoint(float(hp[0]), float(hp[1]), float(hp[2]))).home
        except ConfigError as err:
            raise ConfigError(f"{path}: mission.plannedHomePosition: {err}") from err
    return inc, exc, home


def _one_polygon(parts: Named, holes: list[Polygon], path: str
                 ) -> tuple[Polygon, tuple[str, ...]]:
    """One field of the named parts, less ``holes`` (a plan's exclusions): a part inside
    another is a hole of it (inside a hole, field again), touching parts are joined, and a
    part that overlaps another without lying inside it is an error naming both."""
    notes: list[str] = []

    def inside(a: Polygon, b: Polygon) -> bool:  # within, up to the rounding of lon/lat files
        return a is not b and a.area <= b.area and a.difference(b).area <= 1e-6 * a.area

    for (na, a), (nb, b) in itertools.combinations(parts, 2):
        if inside(a, b) or inside(b, a):
            continue
        shared = a.intersection(b).area
        if shared > 1e-6 * min(a.area, b.area):
            raise ConfigError(
                f"{path}: {na} and {nb} overlap ({100 * shared / min(a.area, b.area):.0f} % of "
                "the smaller) without one lying inside the other: a polygon inside the field "
                "is taken as a hole (an exclusion), but these cross; fix the boundary in the "
                "GIS or give one field per file")
    total = max(sum(b.area for _, b in parts), 1e-30)
    depth: list[tuple[int, str, Polygon]] = []
    for name, a in parts:
        outer = [nb for nb, b in parts if inside(a, b)]
        depth.append((len(outer), name, a))
        if len(outer) % 2 == 1:
            notes.append(f"{name} lies inside {outer[-1]}: made a hole of it "
                         f"({100 * a.area / total:.1f} % of the outline), never flown over")
    field: Any = Polygon()
    for d, _, a in sorted(depth, key=lambda t: t[0]):  # outermost first: field, hole, island
        field = field.union(a) if d % 2 == 0 else field.difference(a)
    if holes:
        field = field.difference(shapely.union_all(holes))
    pieces = polygon_parts(field)
    if len(pieces) != 1:
        raise ConfigError(f"{path}: the field is {len(pieces)} separate parts; give one "
                          "connected field per mission (fly each part as its own mission)")
    return pieces[0], tuple(notes)
