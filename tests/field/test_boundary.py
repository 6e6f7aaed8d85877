"""Boundary files: GeoJSON, KML and QGroundControl plans, and one clear error per bad file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.field.conftest import FIELDS, HOME, POND, U, lonlat_ring, polygon_doc
from uav_soil.cli import main
from uav_soil.errors import ConfigError, MissionError
from uav_soil.field import load_boundary
from uav_soil.frames import LocalFrame


def test_geojson_u_with_a_hole_round_trips_to_local_metres(write_geojson) -> None:
    p = write_geojson(polygon_doc(U, POND))
    shape = load_boundary(p).to_local(LocalFrame(HOME))
    assert len(shape.holes_ne) == 1
    assert shape.area_m2 == pytest.approx(100 * 100 - 60 * 80 - 20 * 10, rel=1e-4)
    n0, n1, e0, e1 = shape.bounds_ne
    assert (n0, n1, e0, e1) == pytest.approx((-50, 50, -50, 50), abs=0.01)
    assert not shape.contains(0.0, 0.0)  # the U's gap
    assert not shape.contains(-40.0, 0.0)  # the pond
    assert shape.contains(-40.0, 20.0)


def test_multipolygon_feature_collection_and_kml_give_the_same_field(tmp_path: Path,
                                                                    write_geojson) -> None:
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "home"},
         "geometry": {"type": "Point", "coordinates": [HOME.lon_deg, HOME.lat_deg]}},
        {"type": "Feature", "properties": {}, "geometry": {
            "type": "MultiPolygon", "coordinates": [[lonlat_ring(U), lonlat_ring(POND)]]}}]}
    gj = load_boundary(write_geojson(doc)).to_local(LocalFrame(HOME))

    def coords(r: list[tuple[float, float]]) -> str:
        return " ".join(f"{x},{y},0" for x, y in lonlat_ring(r))
    kml = tmp_path / "field.kml"
    kml.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><MultiGeometry><Polygon>
<outerBoundaryIs><LinearRing><coordinates>{coords(U)}</coordinates></LinearRing></outerBoundaryIs>
<innerBoundaryIs><LinearRing><coordinates>{coords(POND)}</coordinates></LinearRing></innerBoundaryIs>
</Polygon></MultiGeometry></Placemark></Document></kml>""")
    km = load_boundary(kml).to_local(LocalFrame(HOME))
    assert km.polygon.symmetric_difference(gj.polygon).area < 1e-3


def test_plan_file_inclusion_and_exclusion_polygons(tmp_path: Path) -> None:
    def latlon(r: list[tuple[float, float]]) -> list[list[float]]:
        return [[lat, lon] for lon, lat in lonlat_ring(r, close=False)]
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"plannedHomePosition": [HOME.lat_deg, HOME.lon_deg, HOME.alt_m]},
            "geoFence": {"version": 2, "circles": [], "polygons": [
                {"inclusion": True, "polygon": latlon(U), "version": 1},
                {"inclusion": False, "polygon": latlon(POND), "version": 1}]},
            "rallyPoints": {"version": 2, "points": []}}
    p = tmp_path / "field.plan"
    p.write_text(json.dumps(plan))
    b = load_boundary(p)
    assert b.home == HOME
    shape = b.to_local(LocalFrame(HOME))
    assert len(shape.holes_ne) == 1 and not shape.contains(-40.0, 0.0)


def test_shipped_demo_farm_geojson_and_kml_agree() -> None:
    a = load_boundary(FIELDS / "demo-farm.geojson").to_local(LocalFrame(HOME))
    b = load_boundary(FIELDS / "demo-farm.kml").to_local(LocalFrame(HOME))
    assert a.polygon.symmetric_difference(b.polygon).area < 1e-2
    assert len(a.holes_ne) == 1 and a.contains(0.0, 0.0)
    assert 9.0e4 < a.area_m2 < 1.0e5
    assert a.polygon.convex_hull.area > a.area_m2 * 1.1  # concave


BOWTIE = [(0.0, 0.0), (50.0, 50.0), (0.0, 50.0), (50.0, 0.0)]
FAR = [(3000.0, 3000.0), (3000.0, 3010.0), (3010.0, 3010.0)]


@pytest.mark.parametrize(("doc", "text"), [
    ("{not json", "not valid JSON"),
    ({"type": "Feature", "properties": {}, "geometry": {"type": "Point",
                                                       "coordinates": [8.5, 47.4]}},
     "no Polygon"),
    (polygon_doc(BOWTIE), "crosses itself"),
    ({"type": "Polygon", "coordinates": [lonlat_ring(U)[:-1]]}, "not closed"),
    ({"type": "Polygon", "coordinates": [[[8.5, 47.4], [8.6, 47.4], [8.5, 47.4]]]},
     "at least 4 positions"),
    ({"type": "Polygon", "coordinates": [[[47.4, 200.0], [47.5, 8.6], [47.4, 8.6],
                                          [47.4, 200.0]]]}, "out of range"),
    (polygon_doc(U, [(n + 200, e) for n, e in POND]), "not a valid polygon"),
    ({"type": "MultiPolygon", "coordinates": [[lonlat_ring(U)],
                                              [lonlat_ring([(n + 500, e) for n, e in U])]]},
     "2 separate parts"),
    (polygon_doc([(0.0, 0.0), (0.0, 12000.0), (100.0, 12000.0), (100.0, 0.0)]), "spans"),
])
def test_bad_geojson_is_one_clear_error_naming_the_file(write_geojson, doc: object,
                                                        text: str) -> None:
    p = write_geojson(doc)
    with pytest.raises(ConfigError) as ei:
        load_boundary(p).to_local(LocalFrame(HOME))
    assert str(p) in str(ei.value) and text in str(ei.value)


def test_bad_kml_and_unknown_formats(tmp_path: Path) -> None:
    cases = {
        "a.kml": ("<kml><Document><Placemark><Polygon><outerBoundaryIs><LinearRing>"
                  "<coordinates>8.5,47.4 8.6,47.4</coordinates></LinearRing></outerBoundaryIs>"
                  "</Polygon></Placemark></Document></kml>", "at least 4"),
        "b.kml": ("<kml><Document>", "not well-formed"),
        "c.kml": ('<!DOCTYPE kml [<!ENTITY a "b">]><kml/>', "DOCTYPE"),
        "d.shp": ("", "not a readable ESRI Shapefile"),
        "e.kmz": ("", "not a readable KMZ"),
        "g.txt": ("", "unknown boundary format"),
        "f.plan": (json.dumps({"fileType": "Mission"}), "not a QGroundControl plan"),
    }
    for name, (text, msg) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ConfigError, match=msg) as ei:
            load_boundary(p)
        assert str(p) in str(ei.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_boundary(tmp_path / "missing.geojson")


def _mission(tmp_path: Path, area: str, extra: str = "") -> Path:
    src = (FIELDS.parent / "grid-sampling.toml").read_text()
    start, end = src.index("[area]"), src.index("[sampling]")
    text = src[:start] + area + "\n" + src[end:] + extra
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


def test_mission_boundary_errors_name_mission_field_and_boundary_file(tmp_path: Path,
                                                                      write_geojson) -> None:
    from uav_soil.mission._mission import load_mission

    write_geojson(polygon_doc(BOWTIE), "bad.geojson")
    m = _mission(tmp_path, '[area]\nboundary = "bad.geojson"\nhome = [47.397742, 8.545594, 488]')
    with pytest.raises(MissionError) as ei:
        load_mission(m)
    assert ei.value.field == "area.boundary" and "bad.geojson" in str(ei.value)
    assert str(m) in str(ei.value)
    # no home: the message suggests one inside the field
    write_geojson(polygon_doc(U), "u.geojson")
    m = _mission(tmp_path, '[area]\nboundary = "u.geojson"')
    with pytest.raises(MissionError, match=r"needs a home.*home = \[47\.39"):
        load_mission(m)
    # home in the U's gap: outside the field
    m = _mission(tmp_path, '[area]\nboundary = "u.geojson"\nhome = [47.397742, 8.545594, 488]')
    with pytest.raises(MissionError, match="must lie inside the field"):
        load_mission(m)
    # the CLI turns it into exit 2 and one line
    assert main(["plan", str(m), "--out", str(tmp_path / "o")]) == 2


def test_mission_with_a_boundary_keeps_the_clamp_inside(tmp_path: Path, write_geojson) -> None:
    from uav_soil.mission._mission import load_mission

    write_geojson(polygon_doc(U, POND), "u.geojson")
    fr = LocalFrame(HOME)  # take off in the U's west arm, 40 m west of the U's centre
    h = fr.to_geodetic(0.0, -40.0)
    m = _mission(tmp_path, f'[area]\nboundary = "u.geojson"\nhome = [{h.lat_deg}, '
                           f'{h.lon_deg}, 488.0]\ngeofence_margin_m = 2.0')
    mission = load_mission(m)
    a = mission.area
    assert a.boundary_path.endswith("u.geojson") and len(a.holes_ne) == 1
    assert a.contains(0.0, 0.0) and not a.contains(0.0, 40.0)  # home; the gap
    for n, e in [(0.0, 40.0), (-100.0, 0.0), (5.0, 40.0), (-40.0, 40.0)]:  # gap, south, pond
        cn, ce = a.clamp(n, e)
        assert a.contains(cn, ce, 2.0)


def _mutations(doc: object, rng: np.random.Generator) -> object:
    """A copy of a JSON document with one random node replaced, dropped or emptied."""
    doc = json.loads(json.dumps(doc))
    nodes: list[tuple[object, object]] = []

    def walk(x: object) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                nodes.append((x, k))
                walk(v)
        elif isinstance(x, list):
            for i, v in enumerate(x):
                nodes.append((x, i))
                walk(v)
    walk(doc)
    parent, key = nodes[int(rng.integers(len(nodes)))]
    choice = int(rng.integers(6))
    junk: list[object] = [None, "x", 1e308, -1, [], {}, True]
    if choice == 0 and isinstance(parent, dict):
        del parent[key]  # type: ignore[arg-type]
    elif choice == 1 and isinstance(parent, list):
        del parent[key]  # type: ignore[call-overload]
    else:
        parent[key] = junk[int(rng.integers(len(junk)))]  # type: ignore[index]
    return doc


@pytest.mark.parametrize("suffix", [".geojson", ".plan"])
def test_mangled_files_give_a_boundary_or_one_config_error(tmp_path: Path, suffix: str) -> None:
    def latlon(r: list[tuple[float, float]]) -> list[list[float]]:
        return [[lat, lon] for lon, lat in lonlat_ring(r, close=False)]
    base: object = polygon_doc(U, POND) if suffix == ".geojson" else {
        "fileType": "Plan", "version": 1, "mission": {"plannedHomePosition": [47.4, 8.5, 400]},
        "geoFence": {"version": 2, "circles": [], "polygons": [
            {"inclusion": True, "polygon": latlon(U), "version": 1},
            {"inclusion": False, "polygon": latlon(POND), "version": 1}]}}
    rng = np.random.default_rng(17)
    p = tmp_path / f"f{suffix}"
    for _ in range(300):
        p.write_text(json.dumps(_mutations(base, rng)))
        try:
            load_boundary(p).to_local(LocalFrame(HOME))
        except ConfigError as exc:
            assert str(p) in str(exc)


def test_deeply_nested_json_is_refused_not_a_crash(tmp_path: Path) -> None:
    p = tmp_path / "deep.geojson"
    p.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_boundary(p)


def test_mangled_kml_gives_a_boundary_or_one_config_error(tmp_path: Path) -> None:
    text = (FIELDS / "demo-farm.kml").read_text()
    rng = np.random.default_rng(23)
    p = tmp_path / "f.kml"
    for _ in range(300):
        chars = list(text)
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(chars)))
            op = int(rng.integers(3))
            if op == 0:
                del chars[i]
            elif op == 1:
                chars[i] = str(rng.choice(list("<>/,. -0123456789x&")))
            else:
                chars.insert(i, str(rng.choice(list("<>,. -9e"))))
        p.write_text("".join(chars))
        try:
            load_boundary(p).to_local(LocalFrame(HOME))
        except ConfigError as exc:
            assert str(p) in str(exc)
