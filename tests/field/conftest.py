"""Shared helpers: real boundary files written to tmp_path, and the shipped demo farm."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uav_soil.frames import GeoPoint, LocalFrame

REPO = Path(__file__).resolve().parents[2]
FIELDS = REPO / "uav_soil" / "missions" / "fields"
HOME = GeoPoint(47.397742, 8.545594, 488.0)


def lonlat_ring(ring_ne: list[tuple[float, float]], close: bool = True) -> list[list[float]]:
    fr = LocalFrame(HOME)
    out = []
    for n, e in ring_ne:
        g = fr.to_geodetic(n, e)
        out.append([round(g.lon_deg, 8), round(g.lat_deg, 8)])
    return [*out, out[0]] if close else out


# a U opening north (north_m, east_m) and a square pond in its base
U = [(-50.0, -50.0), (-50.0, 50.0), (50.0, 50.0), (50.0, 30.0), (-30.0, 30.0), (-30.0, -30.0),
     (50.0, -30.0), (50.0, -50.0)]
POND = [(-45.0, -10.0), (-45.0, 10.0), (-35.0, 10.0), (-35.0, -10.0)]


@pytest.fixture
def write_geojson(tmp_path: Path):
    def write(doc: object, name: str = "field.geojson") -> Path:
        p = tmp_path / name
        p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        return p
    return write


def polygon_doc(*rings: list[tuple[float, float]]) -> dict[str, object]:
    return {"type": "Feature", "properties": {},
            "geometry": {"type": "Polygon", "coordinates": [lonlat_ring(r) for r in rings]}}
