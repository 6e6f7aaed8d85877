"""Files for the tools operators already use: GeoJSON, KML, CSV and QGroundControl plans.

Point writers (:func:`points_geojson`, :func:`points_kml`, :func:`write_points_csv`) take
:class:`PointRecord` rows (lat/lon and flat properties), so a record of samples uses the same
code as the plan. Geometry is converted from local metres with :class:`uav_soil.frames.
LocalFrame` (pymap3d); GeoJSON follows RFC 7946 (``[lon, lat]``, exterior rings
counter-clockwise, holes clockwise, rings closed), KML OGC 2.2 (``lon,lat,alt``), and the
plan QGroundControl's "Plan File Format" (``uav_soil/field/schemas/qgc-plan.schema.json``).
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import shapely
from shapely import Polygon
from shapely.geometry.base import BaseGeometry

from uav_soil.field.geometry import FenceRings, polygon_parts
from uav_soil.field.sampling import SamplingPlan
from uav_soil.frames import LocalFrame

__all__ = [
    "GPX_NS",
    "KML_NS",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "GpxWaypoint",
    "PointRecord",
    "geometry_lonlat",
    "plan_geojson",
    "plan_kml",
    "plan_schema",
    "points_geojson",
    "points_kml",
    "qgc_plan",
    "sample_points",
    "waypoints_gpx",
    "write_json",
    "write_points_csv",
]

KML_NS = "http://www.opengis.net/kml/2.2"
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
_MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
_DIGITS = 8  # ~1 mm in latitude


@dataclass(frozen=True, kw_only=True)
class PointRecord:
    """One point of a record (a planned or taken sample) with flat properties."""

    lat_deg: float
    """WGS84 latitude, degrees."""
    lon_deg: float
    """WGS84 longitude, degrees."""
    properties: dict[str, Any] = field(default_factory=dict)
    """Column → value (str, int, float, bool or None); written in this order."""


@dataclass(frozen=True, kw_only=True)
class GpxWaypoint:
    """One GPX waypoint (``wpt``)."""

    lat_deg: float
    """WGS84 latitude, degrees."""
    lon_deg: float
    """WGS84 longitude, degrees."""
    name: str
    """What a handheld shows (the sample id)."""
    kind: str = ""
    """GPX ``type``: ``planned`` or ``sampled``."""
    description: str = ""
    """GPX ``desc``."""
    time_utc: str = ""
    """ISO 8601 UTC (GPX ``time``), '' for none."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90 <= self.lat_deg <= 90
                and math.isfinite(self.lon_deg) and -180 <= self.lon_deg <= 180):
            raise ValueError(f"waypoint {self.name!r}: bad position {self.lat_deg}, "
                             f"{self.lon_deg}")


GPX_NS = "http://www.topografix.com/GPX/1/1"
"""The GPX 1.1 namespace."""


def waypoints_gpx(waypoints: Iterable[GpxWaypoint], *, name: str) -> str:
    """A GPX 1.1 document of waypoints (the planned and sampled points, for a handheld GPS or
    a phone to walk to)."""
    root = ET.Element("gpx", {"version": "1.1", "creator": "uav-soil", "xmlns": GPX_NS})
    meta = ET.SubElement(root, "metadata")
    ET.SubElement(meta, "name").text = name
    for w in waypoints:
        el = ET.SubElement(root, "wpt", {"lat": f"{w.lat_deg:.{_DIGITS}f}",
                                         "lon": f"{w.lon_deg:.{_DIGITS}f}"})
        if w.time_utc:  # the schema's order: time, name, desc, ..., type
            ET.SubElement(el, "time").text = w.time_utc
        ET.SubElement(el, "name").text = w.name
        if w.description:
            ET.SubElement(el, "desc").text = w.description
        if w.kind:
            ET.SubElement(el, "type").text = w.kind
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def geometry_lonlat(geom: BaseGeometry, frame: LocalFrame) -> BaseGeometry:
    """A local geometry (x = east_m, y = north_m) in lon/lat degrees around ``frame``."""
    def conv(xy: Any) -> Any:
        out = [frame.to_geodetic(float(y), float(x)) for x, y in xy]
        return [(round(g.lon_deg, _DIGITS), round(g.lat_deg, _DIGITS)) for g in out]
    return shapely.transform(geom, conv)


def _lonlat(frame: LocalFrame, north_m: float, east_m: float) -> tuple[float, float]:
    g = frame.to_geodetic(north_m, east_m)
    return round(g.lon_deg, _DIGITS), round(g.lat_deg, _DIGITS)


def _geojson_geometry(geom: BaseGeometry) -> dict[str, Any]:
    g = shapely.orient_polygons(geom)  # RFC 7946 right-hand rule
    return json.loads(shapely.to_geojson(g))


def _feature(geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "properties": props, "geometry": geometry}


def points_geojson(records: Iterable[PointRecord]) -> dict[str, Any]:
    """A FeatureCollection of Points with the records' properties (lat/lon repeated in them
    as ``lat``/``lon`` for tools that read only properties)."""
    feats = [_feature({"type": "Point", "coordinates": [r.lon_deg, r.lat_deg]},
                      **r.properties, lat=r.lat_deg, lon=r.lon_deg) for r in records]
    return {"type": "FeatureCollection", "features": feats}


def write_points_csv(path: str | Path, records: Sequence[PointRecord],
                     columns: Sequence[str] | None = None) -> None:
    """A CSV with ``lat``, ``lon`` and the properties (the first record's keys by default)."""
    cols = list(columns) if columns is not None else (
        list(records[0].properties) if records else [])
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*cols, "lat", "lon"])
        for r in records:
            w.writerow([_csv(r.properties.get(c)) for c in cols] + [r.lat_deg, r.lon_deg])


def _csv(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return v


def write_json(path: str | Path, doc: Any) -> None:
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")


# -- KML -------------------------------------------------------------------------------------

def _k(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
    el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}")
    if text is not None:
        el.text = text
    return el


def _kml_doc(name: str) -> tuple[ET.Element, ET.Element]:
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _k(root, "Document")
    _k(doc, "name", name)
    for sid, line, fill in (("field", "ff00aa00", "2000aa00"), ("hole", "ffff0000", "40ff0000"),
                            ("cell", "ff00ffff", "00000000"), ("skipped", "ff888888", "30888888"),
                            ("tour", "ff0000ff", "00000000")):
        st = _k(doc, "Style")
        st.set("id", sid)
        ls = _k(st, "LineStyle")
        _k(ls, "color", line)
        _k(ls, "width", "2")
        _k(_k(st, "PolyStyle"), "color", fill)
    return root, doc


def _kml_text(root: ET.Element) -> str:
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _kml_coords(coords: Iterable[Sequence[float]]) -> str:
    return " ".join(f"{c[0]:.{_DIGITS}f},{c[1]:.{_DIGITS}f},0" for c in coords)


def _kml_placemark(parent: ET.Element, name: str, style: str, geom: BaseGeometry,
                   description: str = "") -> None:
    pm = _k(parent, "Placemark")
    _k(pm, "name", name)
    if description:
        _k(pm, "description", description)
    _k(pm, "styleUrl", f"#{style}")
    parts = polygon_parts(geom) if geom.geom_type != "LineString" else []
    target = _k(pm, "MultiGeometry") if len(parts) > 1 else pm
    if geom.geom_type == "LineString":
        _k(_k(target, "LineString"), "coordinates", _kml_coords(geom.coords))
        return
    for p in parts:
        pel = _k(target, "Polygon")
        _k(_k(_k(pel, "outerBoundaryIs"), "LinearRing"), "coordinates",
           _kml_coords(p.exterior.coords))
        for h in p.interiors:
            _k(_k(_k(pel, "innerBoundaryIs"), "LinearRing"), "coordinates",
               _kml_coords(h.coords))


def points_kml(records: Iterable[PointRecord], name: str, *, label: str = "label") -> str:
    """A KML document of Placemark points named by ``properties[label]`` with every property
    as ExtendedData."""
    root, doc = _kml_doc(name)
    for r in records:
        pm = _k(doc, "Placemark")
        _k(pm, "name", str(r.properties.get(label, "")))
        ext = _k(pm, "ExtendedData")
        for key, v in r.properties.items():
            d = _k(ext, "Data")
            d.set("name", key)
            _k(d, "value", "" if v is None else str(v))
        _k(_k(pm, "Point"), "coordinates", f"{r.lon_deg:.{_DIGITS}f},{r.lat_deg:.{_DIGITS}f},0")
    return _kml_text(root)


# -- the plan ----------------------------------------------------------------------------------

def sample_points(plan: SamplingPlan, frame: LocalFrame) -> list[PointRecord]:
    """The planned sample points as records (id, cell label, local position, area)."""
    out = []
    for c in plan.cells:
        lon, lat = _lonlat(frame, c.north_m, c.east_m)
        out.append(PointRecord(lat_deg=lat, lon_deg=lon, properties={
            "id": c.id, "label": c.label, "north_m": round(c.north_m, 3),
            "east_m": round(c.east_m, 3), "area_m2": round(c.area_m2, 1),
            "fraction": round(c.fraction, 4), "merged": c.merged}))
    return out


def _tour_line(plan: SamplingPlan) -> BaseGeometry:
    pts = [plan.legs[0][0]] + [p for leg in plan.legs for p in leg[1:]]
    return shapely.linestrings([(e, n) for n, e in pts])


def plan_geojson(plan: SamplingPlan, frame: LocalFrame) -> dict[str, Any]:
    """A FeatureCollection: the field (``role`` field), each cell (``cell``), each skipped
    piece (``skipped`` with its reason), the sample points (``sample``) and the tour."""
    ll = lambda g: _geojson_geometry(geometry_lonlat(g, frame))  # noqa: E731
    feats = [_feature(ll(plan.shape.polygon), role="field",
                      area_m2=round(plan.shape.area_m2, 1), holes=len(plan.shape.holes_ne),
                      scheme=plan.spec.scheme, margin_m=plan.margin_m)]
    feats += [_feature(ll(c.polygon), role="cell", id=c.id, label=c.label,
                       area_m2=round(c.area_m2, 1), fraction=round(c.fraction, 4),
                       merged=c.merged) for c in plan.cells]
    feats += [_feature(ll(s.polygon), role="skipped", label=s.label, reason=s.reason,
                       area_m2=round(float(s.polygon.area), 1)) for s in plan.skipped]
    feats += [_feature({"type": "Point", "coordinates": [r.lon_deg, r.lat_deg]}, role="sample",
                       **r.properties) for r in sample_points(plan, frame)]
    feats.append(_feature(ll(_tour_line(plan)), role="tour",
                          length_m=round(plan.tour_length_m, 1)))
    return {"type": "FeatureCollection", "features": feats}


def plan_kml(plan: SamplingPlan, frame: LocalFrame, name: str) -> str:
    """The plan as KML: folders Field, Cells, Skipped, Samples and Tour."""
    root, doc = _kml_doc(name)
    ll = lambda g: geometry_lonlat(g, frame)  # noqa: E731
    f = _k(doc, "Folder")
    _k(f, "name", "Field")
    _kml_placemark(f, "field", "field", ll(plan.shape.polygon),
                   f"{plan.shape.area_m2 / 1e4:.2f} ha, {len(plan.shape.holes_ne)} holes")
    cells = _k(doc, "Folder")
    _k(cells, "name", "Cells")
    for c in plan.cells:
        _kml_placemark(cells, c.label, "cell", ll(c.polygon),
                       f"sample {c.id}, {c.area_m2 / 1e4:.3f} ha")
    if plan.skipped:
        sk = _k(doc, "Folder")
        _k(sk, "name", "Skipped")
        for s in plan.skipped:
            _kml_placemark(sk, s.label, "skipped", ll(s.polygon), s.reason)
    pts = _k(doc, "Folder")
    _k(pts, "name", "Samples")
    for r in sample_points(plan, frame):
        pm = _k(pts, "Placemark")
        _k(pm, "name", str(r.properties["label"]))
        _k(_k(pm, "Point"), "coordinates", f"{r.lon_deg:.{_DIGITS}f},{r.lat_deg:.{_DIGITS}f},0")
    t = _k(doc, "Folder")
    _k(t, "name", "Tour")
    _kml_placemark(t, f"tour {plan.tour_length_m:.0f} m", "tour", ll(_tour_line(plan)))
    return _kml_text(root)


def _fence_polygon(ring: BaseGeometry, inclusion: bool) -> dict[str, Any]:
    coords = list(ring.coords)[:-1]
    if shapely.is_ccw(ring):  # QGroundControl documents a clockwise winding
        coords = coords[::-1]
    return {"inclusion": inclusion, "version": 1,
            "polygon": [[round(lat, _DIGITS), round(lon, _DIGITS)] for lon, lat in coords]}


def _item(seq: int, command: int, lat: float, lon: float, alt_m: float,
          p1: float = 0.0) -> dict[str, Any]:
    return {"type": "SimpleItem", "command": command, "frame": _MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "autoContinue": True, "doJumpId": seq, "AMSLAltAboveTerrain": None,
            "Altitude": alt_m, "AltitudeMode": 1,
            "params": [p1, 0, 0, None, round(lat, _DIGITS), round(lon, _DIGITS), alt_m]}


def qgc_plan(plan: SamplingPlan, frame: LocalFrame, *, height_m: float, hover_speed_m_s: float,
             firmware_type: int = 12, vehicle_type: int = 2,
             fence: FenceRings | None = None) -> dict[str, Any]:
    """A QGroundControl Plan: the field as the inclusion fence and each hole as an exclusion
    fence; take-off, then a waypoint at every sample point (and at the in-field turns between
    them, so the route QGroundControl draws stays inside the fence), then return to launch.
    ``firmware_type`` is MAV_AUTOPILOT (12 PX4, 3 ArduPilot), ``vehicle_type`` MAV_TYPE
    (2 quadrotor). ``fence``: the field as simplified to the autopilot's vertex limit
    (:func:`~uav_soil.field.geometry.fence_rings`), else the field as it is."""
    if fence is not None:
        def ring_ll(ring_ne: Any) -> Any:
            return geometry_lonlat(Polygon([(e, n) for n, e in ring_ne]), frame).exterior
        fences = [_fence_polygon(ring_ll(fence.inclusion_ne), True)]
        fences += [_fence_polygon(ring_ll(r), False) for r in fence.exclusions_ne]
    else:
        field_ll = geometry_lonlat(plan.shape.polygon, frame)
        assert isinstance(field_ll, Polygon)
        fences = [_fence_polygon(field_ll.exterior, True)]
        fences += [_fence_polygon(h, False) for h in field_ll.interiors]
    h = frame.home
    alt = round(float(height_m), 3)
    items = [_item(1, MAV_CMD_NAV_TAKEOFF, h.lat_deg, h.lon_deg, alt)]
    for leg in plan.legs[:-1]:
        for n, e in leg[1:]:
            lon, lat = _lonlat(frame, n, e)
            items.append(_item(len(items) + 1, MAV_CMD_NAV_WAYPOINT, lat, lon, alt))
    for n, e in plan.legs[-1][1:-1]:  # the way back, then RTL
        lon, lat = _lonlat(frame, n, e)
        items.append(_item(len(items) + 1, MAV_CMD_NAV_WAYPOINT, lat, lon, alt))
    rtl = _item(len(items) + 1, MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0)
    rtl["params"] = [0, 0, 0, 0, 0, 0, 0]
    items.append(rtl)
    return {
        "fileType": "Plan", "version": 1, "groundStation": "uav-soil",
        "mission": {"version": 2, "firmwareType": firmware_type, "vehicleType": vehicle_type,
                    "globalPlanAltitudeMode": 1, "cruiseSpeed": hover_speed_m_s,
                    "hoverSpeed": hover_speed_m_s, "items": items,
                    "plannedHomePosition": [round(h.lat_deg, _DIGITS), round(h.lon_deg, _DIGITS),
                                            round(h.alt_m, 3)]},
        "geoFence": {"version": 2, "circles": [], "polygons": fences},
        "rallyPoints": {"version": 2, "points": []},
    }


def plan_schema() -> dict[str, Any]:
    """The JSON schema of QGroundControl plans shipped with the package."""
    text = resources.files("uav_soil.field").joinpath("schemas/qgc-plan.schema.json").read_text()
    doc: dict[str, Any] = json.loads(text)
    return doc
