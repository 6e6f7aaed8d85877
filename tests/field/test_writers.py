"""The point writers a record of samples reuses: GeoJSON, CSV and KML of PointRecords."""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

from uav_soil.field.writers import (
    KML_NS,
    PointRecord,
    points_geojson,
    points_kml,
    write_json,
    write_points_csv,
)

RECORDS = [
    PointRecord(lat_deg=47.3971, lon_deg=8.5452, properties={
        "id": 1, "cell": "G001", "status": "sampled", "soil_fraction": 0.97, "steps": 12}),
    PointRecord(lat_deg=47.3975, lon_deg=8.5461, properties={
        "id": 2, "cell": "G002", "status": "not_found", "soil_fraction": math.nan,
        "steps": 25}),
]


def test_points_geojson_is_a_feature_collection_of_points(tmp_path: Path) -> None:
    doc = points_geojson(RECORDS[:1])
    write_json(tmp_path / "s.geojson", doc)
    back = json.loads((tmp_path / "s.geojson").read_text())
    f = back["features"][0]
    assert back["type"] == "FeatureCollection" and f["geometry"]["type"] == "Point"
    assert f["geometry"]["coordinates"] == [8.5452, 47.3971]  # lon, lat (RFC 7946)
    assert f["properties"]["cell"] == "G001" and f["properties"]["lat"] == 47.3971


def test_points_csv_has_the_columns_and_blanks_for_unknowns(tmp_path: Path) -> None:
    p = tmp_path / "s.csv"
    write_points_csv(p, RECORDS)
    rows = list(csv.DictReader(p.open()))
    assert list(rows[0]) == ["id", "cell", "status", "soil_fraction", "steps", "lat", "lon"]
    assert rows[1]["soil_fraction"] == "" and rows[1]["status"] == "not_found"
    assert float(rows[0]["lat"]) == 47.3971


def test_points_kml_has_a_named_placemark_per_point_with_its_data() -> None:
    root = ET.fromstring(points_kml(RECORDS, "samples", label="cell"))
    ns = {"k": KML_NS}
    pms = root.findall(".//k:Placemark", ns)
    assert [pm.findtext("k:name", namespaces=ns) for pm in pms] == ["G001", "G002"]
    coords = pms[0].findtext("k:Point/k:coordinates", namespaces=ns)
    assert coords is not None and coords.startswith("8.54520000,47.39710000")
    data = {d.get("name"): d.findtext("k:value", namespaces=ns)
            for d in pms[0].findall(".//k:Data", ns)}
    assert data["status"] == "sampled" and data["steps"] == "12"
