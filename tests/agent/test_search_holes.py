"""A search step never flies across a hole of the field (or out through a concave notch):
the straight line between two in-field setpoints can leave the field, so a step whose line
does is flown along the shortest path that stays the geofence margin inside.

``uav-soil fly --sim`` over a 120 m x 40 m field with a pond just east of home, no soil, the
naive Lissajous pattern (long steps from waypoint to waypoint, which cross the pond on the
old code): every position the vehicle reported (track.csv) stays out of the pond."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
from shapely.geometry import Point, Polygon

from tests.agent.conftest import REPO, run_fly
from tests.agent.test_sampling_flight import FIELD_NE, HOME, MAP_PX, POND_NE, _ring_lonlat
from uav_soil.frames import GeoPoint, LocalFrame


def _mission(tmp: Path) -> Path:
    frame = LocalFrame(GeoPoint(*HOME))
    field = {"type": "Feature", "properties": {"name": "pond field"}, "geometry": {
        "type": "Polygon", "coordinates": [_ring_lonlat(frame, FIELD_NE),
                                           _ring_lonlat(frame, POND_NE[::-1])]}}
    (tmp / "field.geojson").write_text(json.dumps(field))
    cv2.imwrite(str(tmp / "soil.png"), np.zeros((MAP_PX, MAP_PX), np.uint8))
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    start = text.index("[sampling]")
    end = text.index("[altitude]")
    text = text[:start] + text[end:]  # one search over the whole field
    for old, new in (('boundary = "fields/demo-farm.geojson"', 'boundary = "field.geojson"'),
                     ('method = "ours+lissajous"', 'method = "lissajous"'),
                     ("max_steps = 25", "max_steps = 30"),
                     ("size_px = 800", f'size_px = {MAP_PX}\nmap = "soil.png"')):
        assert old in text
        text = text.replace(old, new)
    p = tmp / "pond.toml"
    p.write_text(text)
    return p


def test_search_steps_fly_around_a_hole(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(_mission(tmp_path)), "--out", str(out),
                timeout=240)
    assert r.returncode == 1, r.stdout + r.stderr  # not found: no soil anywhere
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "not_found" and summary["steps"] == 30
    pond = Polygon([(e, n) for n, e in POND_NE])
    with (out / "track.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) > 100
    inside = [(float(x["north_m"]), float(x["east_m"])) for x in rows
              if pond.contains(Point(float(x["east_m"]), float(x["north_m"])))]
    assert not inside, f"{len(inside)} positions over the pond, first {inside[0]}"
    events = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "step_detour" for e in events)
