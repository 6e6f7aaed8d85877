"""GIS habits (issue 19): a polygon inside another is a hole, overlaps are errors naming both,
KMZ and ESRI Shapefile boundaries are read. Real files written to tmp_path."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest
import shapefile  # pyshp

from tests.field.conftest import FIELDS, HOME, POND, U, lonlat_ring
from uav_soil.errors import ConfigError
from uav_soil.field import load_boundary
from uav_soil.frames import LocalFrame

SQUARE = [(-100.0, -100.0), (-100.0, 100.0), (100.0, 100.0), (100.0, -100.0)]
YARD = [(-20.0, -20.0), (-20.0, 20.0), (20.0, 20.0), (20.0, -20.0)]


def _feature(ring: list[tuple[float, float]], name: str) -> dict[str, object]:
    return {"type": "Feature", "properties": {"name": name},
            "geometry": {"type": "Polygon", "coordinates": [lonlat_ring(ring)]}}


def _collection(*feats: dict[str, object]) -> dict[str, object]:
    return {"type": "FeatureCollection", "features": list(feats)}


def test_a_farmyard_polygon_inside_the_field_becomes_a_hole(write_geojson) -> None:
    # issue 19: it was merged into the field ("10.21 ha ... 0 holes")
    p = write_geojson(_collection(_feature(SQUARE, "field"), _feature(YARD, "farmyard")))
    b = load_boundary(p)
    shape = b.to_local(LocalFrame(HOME))
    assert len(shape.holes_ne) == 1
    assert shape.area_m2 == pytest.approx(200 * 200 - 40 * 40, rel=1e-3)
    assert not shape.contains(0.0, 0.0)
    assert len(b.notes) == 1 and '"farmyard"' in b.notes[0] and '"field"' in b.notes[0]
    assert "hole" in b.notes[0]


def test_an_island_inside_a_hole_is_field_again_and_two_parts_are_refused(write_geojson
                                                                           ) -> None:
    island = [(-5.0, -5.0), (-5.0, 5.0), (5.0, 5.0), (5.0, -5.0)]
    p = write_geojson(_collection(_feature(SQUARE, "f"), _feature(YARD, "yard"),
                                  _feature(island, "island")))
    with pytest.raises(ConfigError, match="2 separate parts"):
        load_boundary(p)


def test_a_polygon_overlapping_the_field_is_an_error_naming_both(write_geojson) -> None:
    shed = [(80.0, 80.0), (80.0, 130.0), (130.0, 130.0), (130.0, 80.0)]
    p = write_geojson(_collection(_feature(SQUARE, "north field"), _feature(shed, "shed")))
    with pytest.raises(ConfigError, match="overlap") as ei:
        load_boundary(p)
    msg = str(ei.value)
    assert '"north field"' in msg and '"shed"' in msg and str(p) in msg


def test_touching_polygons_are_still_joined(write_geojson) -> None:
    west = [(-50.0, -100.0), (-50.0, 0.0), (50.0, 0.0), (50.0, -100.0)]
    east = [(-50.0, 0.0), (-50.0, 100.0), (50.0, 100.0), (50.0, 0.0)]
    b = load_boundary(write_geojson(_collection(_feature(west, "w"), _feature(east, "e"))))
    assert b.to_local(LocalFrame(HOME)).area_m2 == pytest.approx(200 * 100, rel=1e-3)
    assert b.notes == ()


def test_kml_placemark_inside_another_is_a_hole_named_by_the_placemark(tmp_path: Path) -> None:
    def pm(name: str, ring: list[tuple[float, float]]) -> str:
        coords = " ".join(f"{lon},{lat}" for lon, lat in lonlat_ring(ring))
        return (f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing>"
                f"<coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>"
                "</Polygon></Placemark>")
    p = tmp_path / "f.kml"
    p.write_text('<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
                 + pm("Field 7", SQUARE) + pm("Yard", YARD) + "</Document></kml>")
    b = load_boundary(p)
    assert len(b.polygon.interiors) == 1 and '"Yard"' in b.notes[0]


def test_kmz_is_read_as_its_kml(tmp_path: Path) -> None:
    # issue 19: a KMZ gave "not UTF-8 text"
    kml = (FIELDS / "demo-farm.kml").read_bytes()
    p = tmp_path / "farm.kmz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("files/readme.txt", "x")
        z.writestr("doc.kml", kml)
    got = load_boundary(p).to_local(LocalFrame(HOME))
    want = load_boundary(FIELDS / "demo-farm.kml").to_local(LocalFrame(HOME))
    assert got.area_m2 == pytest.approx(want.area_m2)
    empty = tmp_path / "empty.kmz"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("a.txt", "x")
    with pytest.raises(ConfigError, match=r"no \.kml"):
        load_boundary(empty)


def _write_shp(base: Path, rings_by_name: dict[str, list[list[tuple[float, float]]]]) -> Path:
    with shapefile.Writer(str(base), shapeType=shapefile.POLYGON) as w:
        w.field("name", "C", size=40)
        for name, rings in rings_by_name.items():
            # pyshp writes outer rings clockwise and holes counter-clockwise as given
            w.poly([[tuple(p) for p in lonlat_ring(r)][::-1] if i == 0 else
                    [tuple(p) for p in lonlat_ring(r)] for i, r in enumerate(rings)])
            w.record(name)
    return base.with_suffix(".shp")


def test_shapefile_is_read_with_its_hole_and_a_yard_polygon(tmp_path: Path) -> None:
    p = _write_shp(tmp_path / "farm", {"field": [U, POND]})
    shape = load_boundary(p).to_local(LocalFrame(HOME))
    gj = {"type": "Feature", "properties": {}, "geometry": {
        "type": "Polygon", "coordinates": [lonlat_ring(U), lonlat_ring(POND)]}}
    (tmp_path / "same.geojson").write_text(json.dumps(gj))
    want = load_boundary(tmp_path / "same.geojson").to_local(LocalFrame(HOME))
    assert len(shape.holes_ne) == 1
    assert shape.area_m2 == pytest.approx(want.area_m2, rel=1e-6)
    p2 = _write_shp(tmp_path / "two", {"field": [SQUARE], "yard": [YARD]})
    b = load_boundary(p2)
    assert len(b.polygon.interiors) == 1 and '"yard"' in b.notes[0]


def test_projected_shapefile_is_converted_by_its_prj(tmp_path: Path) -> None:
    from pyproj import CRS, Transformer
    utm = CRS.from_epsg(32632)
    tr = Transformer.from_crs(CRS.from_epsg(4326), utm, always_xy=True)
    ring = [tr.transform(lon, lat) for lon, lat in lonlat_ring(SQUARE)]
    base = tmp_path / "utm"
    with shapefile.Writer(str(base), shapeType=shapefile.POLYGON) as w:
        w.field("name", "C")
        w.poly([ring[::-1]])
        w.record("f")
    base.with_suffix(".prj").write_text(utm.to_wkt(version="WKT1_ESRI"))
    shape = load_boundary(base.with_suffix(".shp")).to_local(LocalFrame(HOME))
    assert shape.area_m2 == pytest.approx(200 * 200, rel=2e-3)


def test_broken_shapefile_is_one_error(tmp_path: Path) -> None:
    p = tmp_path / "x.shp"
    p.write_bytes(b"\0" * 120)
    with pytest.raises(ConfigError, match="Shapefile") as ei:
        load_boundary(p)
    assert str(p) in str(ei.value)


def test_plan_says_the_farmyard_became_a_hole(tmp_path: Path, capsys) -> None:
    from uav_soil.cli import main
    big = [(-150.0, -150.0), (-150.0, 150.0), (150.0, 150.0), (150.0, -150.0)]
    yard = [(40.0, 40.0), (40.0, 100.0), (100.0, 100.0), (100.0, 40.0)]
    (tmp_path / "farm.geojson").write_text(json.dumps(
        _collection(_feature(big, "field 7"), _feature(yard, "farmyard"))))
    text = (FIELDS.parent / "grid-sampling.toml").read_text().replace(
        "fields/demo-farm.geojson", "farm.geojson").replace(
        "endurance_s = 3000.0", "endurance_s = 3000.0\nmax_sorties = 10")
    (tmp_path / "m.toml").write_text(text)
    assert main(["plan", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "1 holes" in out and "8.64 ha" in out
    assert 'note         features[1] "farmyard" lies inside features[0] "field 7"' in out
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert len(doc["boundary_notes"]) == 1 and doc["field"]["holes"] == 1
