"""The sample record the lab takes (issue 19): ids unique across sorties and resumes, the
mission's names, the planned and the sampled point with the offset, an empty sampled position
for samples never taken, samples.csv's documented columns, samples.gpx; and
``[sampling] max_offset_m`` bounding the search around the planned point."""

from __future__ import annotations

import csv
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from uav_soil.agent import FlightPlanner, Setpoint, load_mission
from uav_soil.errors import MissionError
from uav_soil.flight._sampling import _not_found_record
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.plan import sampling_plan
from uav_soil.records._samples import (
    COLUMNS,
    SampleLog,
    SampleRecord,
    job_date_of,
    load_records,
    sample_id,
)

REPO = Path(__file__).resolve().parents[2]
GRID = REPO / "uav_soil/missions/grid-sampling.toml"
FRAME = LocalFrame(GeoPoint(47.397742, 8.545594, 488.0))


def _mission(tmp_path: Path, mission_extra: str = "", sampling_extra: str = "") -> Path:
    text = GRID.read_text().replace(
        'boundary = "fields/demo-farm.geojson"',
        f'boundary = "{REPO / "uav_soil/missions/fields/demo-farm.geojson"}"')
    text = text.replace('description = "1 ha', mission_extra + '\ndescription = "1 ha')
    text = text.replace("max_steps_per_sample = 25", "max_steps_per_sample = 25\n"
                        + sampling_extra)
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


def _rows(d: Path) -> list[dict[str, str]]:
    with (d / "samples.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def _sampled(cell, *, east_off_m: float = 0.0, status: str = "sampled") -> SampleRecord:
    g = FRAME.to_geodetic(cell.north_m, cell.east_m + east_off_m)
    return SampleRecord(id=cell.id, cell=cell.label, status=status, lat=g.lat_deg,
                        lon=g.lon_deg, time_utc="2026-05-04T10:00:00.000Z", height_m=4.0,
                        soil_fraction=0.95, steps=5, in_soil=None, north_m=cell.north_m,
                        east_m=cell.east_m + east_off_m, reason="found; landed")


def test_the_mission_names_and_depth_reach_every_row(tmp_path: Path) -> None:
    m = load_mission(_mission(tmp_path, 'field = "Long Acre"\nfarm = "Hof Müller"\n'
                              'crop = "winter wheat"\noperator = "A. Pilot"',
                              "depth_cm = 30.0"))
    assert (m.field_name, m.farm, m.crop, m.operator) == ("Long Acre", "Hof Müller",
                                                          "winter wheat", "A. Pilot")
    plan = sampling_plan(m)
    log = SampleLog(tmp_path, plan, FRAME, None, mission=m, job_date="2026-05-04")
    log.add(_sampled(plan.cells[0], east_off_m=12.0))
    rows = _rows(tmp_path)
    assert len(rows) == len(plan.cells)  # every cell, once, from the start
    r = rows[0]
    assert r["sample_id"] == f"Long-Acre-20260504-{plan.cells[0].label}"
    assert (r["field"], r["farm"], r["crop"], r["operator"]) == (
        "Long Acre", "Hof Müller", "winter wheat", "A. Pilot")
    assert r["depth_cm"] == "30.0" and r["cores"] == "1" and r["date"] == "2026-05-04"
    assert float(r["offset_m"]) == pytest.approx(12.0, abs=0.01)
    assert float(r["planned_north_m"]) == pytest.approx(plan.cells[0].north_m, abs=1e-3)
    assert len({x["sample_id"] for x in rows}) == len(rows)  # unique within the job
    assert all(x["status"] == "pending" and x["lat"] == "" for x in rows[1:])


def test_a_sample_never_taken_keeps_only_its_planned_point(tmp_path: Path) -> None:
    """issue 19: `not_found` rows carried coordinates of samples never taken, which a careless
    import picks up."""
    m = load_mission(GRID)
    plan = sampling_plan(m)
    cell = plan.cells[1]
    flight = SimpleNamespace(m=m, v=SimpleNamespace(frame=FRAME))
    caps = [{"soil_fraction": 0.4, "level": 3.0, "height_m": 6.0, "north_m": cell.north_m + 3,
             "east_m": cell.east_m - 2}]
    rec = _not_found_record(flight, cell, caps, None, 9.0)  # type: ignore[arg-type]
    assert rec.lat is None and rec.lon is None and rec.north_m is None
    log = SampleLog(tmp_path, plan, FRAME, None, mission=m)
    # even a record that brings a position is written without it when nothing was taken
    g = FRAME.to_geodetic(cell.north_m, cell.east_m)
    log.add(SampleRecord(**{**rec.__dict__, "lat": g.lat_deg, "lon": g.lon_deg}))
    row = next(r for r in _rows(tmp_path) if r["cell"] == cell.label)
    assert row["status"] == "not_found"
    assert row["lat"] == row["lon"] == row["north_m"] == row["east_m"] == row["offset_m"] == ""
    assert float(row["planned_lat"]) == pytest.approx(g.lat_deg, abs=1e-7)
    assert row["cores"] == "0" and "best 40 % soil" in row["notes"]
    feat = next(f for f in json.loads((tmp_path / "samples.geojson").read_text())["features"]
                if f["properties"]["cell"] == cell.label)
    assert feat["geometry"] is None
    assert "<Placemark>" not in (tmp_path / "samples.kml").read_text()


def test_ids_continue_across_a_resume_and_differ_across_days(tmp_path: Path) -> None:
    m = load_mission(GRID)
    plan = sampling_plan(m)
    first = SampleLog(tmp_path, plan, FRAME, None, mission=m, job_date="2026-05-04")
    first.add(_sampled(plan.cells[0]))
    ids = [r["sample_id"] for r in _rows(tmp_path)]
    assert job_date_of(tmp_path) == "2026-05-04"
    # a resume the next day (a new log over the same run folder, with the records so far
    # read back) keeps the job's date and the rows as they were
    before = (tmp_path / "samples.csv").read_text()
    kept = load_records(tmp_path)
    assert [r.sample_id for r in kept] == [ids[0]]
    resumed = SampleLog(tmp_path, plan, FRAME, None, mission=m, records=kept)
    assert resumed.job_date == "2026-05-04"
    assert (tmp_path / "samples.csv").read_text() == before
    resumed.add(_sampled(plan.cells[1]))
    rows = _rows(tmp_path)
    assert [r["sample_id"] for r in rows] == ids and rows[1]["status"] == "sampled"
    assert before.splitlines()[1] == (tmp_path / "samples.csv").read_text().splitlines()[1]
    other = tmp_path / "next-day"
    other.mkdir()
    SampleLog(other, plan, FRAME, None, mission=m, job_date="2026-05-05")
    assert not set(ids) & {r["sample_id"] for r in _rows(other)}


def test_sample_id_patterns(tmp_path: Path) -> None:
    assert sample_id("{farm}/{field}-{date}-{cell}", field="Nord 3", farm="Hof", date=
                     "2026-05-04", cell="G003", zone="") == "Hof/Nord-3-20260504-G003"
    m = load_mission(_mission(tmp_path, sampling_extra='sample_id = "{field}_{cell}"'))
    assert m.sampling.sample_id == "{field}_{cell}"
    for bad, msg in (('"{field}-{date}"', "must hold"), ('"{plot}-{cell}"', "unknown"),
                     ('"{cell"', "sample_id")):
        with pytest.raises(MissionError, match=msg):
            load_mission(_mission(tmp_path, sampling_extra=f"sample_id = {bad}"))
    with pytest.raises(MissionError, match="depth_cm"):
        load_mission(_mission(tmp_path, sampling_extra="depth_cm = -5"))
    with pytest.raises(MissionError, match=r"mission\.operator"):
        load_mission(_mission(tmp_path, 'operator = "a\\u0007b"'))


def test_samples_gpx_has_the_planned_and_the_sampled_points(tmp_path: Path) -> None:
    m = load_mission(GRID)
    plan = sampling_plan(m)
    log = SampleLog(tmp_path, plan, FRAME, None, mission=m, job_date="2026-05-04")
    log.add(_sampled(plan.cells[0], east_off_m=5.0))
    root = ET.parse(tmp_path / "samples.gpx").getroot()
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    assert root.tag == "{http://www.topografix.com/GPX/1/1}gpx" and root.get("version") == "1.1"
    wpts = root.findall("g:wpt", ns)
    kinds = [w.findtext("g:type", namespaces=ns) for w in wpts]
    assert kinds.count("planned") == len(plan.cells) and kinds.count("sampled") == 1
    sampled = wpts[kinds.index("sampled")]
    n, e, _ = FRAME.to_ned(GeoPoint(float(sampled.get("lat")), float(sampled.get("lon")),
                                    488.0))
    assert (n, e) == pytest.approx((plan.cells[0].north_m, plan.cells[0].east_m + 5.0),
                                   abs=0.01)
    assert sampled.findtext("g:time", namespaces=ns) == "2026-05-04T10:00:00.000Z"


def test_max_offset_m_keeps_the_cells_search_near_its_planned_point(tmp_path: Path) -> None:
    """issue 19: G003 was sampled 44.8 m from its planned point in a 100 m cell, with no
    limit option."""
    m = load_mission(_mission(tmp_path, sampling_extra="max_offset_m = 20.0"))
    assert m.sampling.max_offset_m == 20.0
    plan = sampling_plan(m)
    cell = max(plan.cells, key=lambda c: c.area_m2)
    pl = FlightPlanner(m, cell=cell, rng=np.random.default_rng(0))
    here = shapely.Point(cell.east_m, cell.north_m)
    for dn, de in ((60.0, 0.0), (-45.0, 30.0), (0.0, -80.0), (33.0, 33.0)):
        sp, changed = pl.clamp(Setpoint(cell.north_m + dn, cell.east_m + de, -6.0, 0.0))
        assert changed
        assert math.dist((sp.north_m, sp.east_m), (cell.north_m, cell.east_m)) <= 20.0 + 1e-6
        assert cell.polygon.buffer(1e-6).covers(shapely.Point(sp.east_m, sp.north_m))
    r = pl.res_m
    wp = [shapely.Point(x * r, -y * r) for x, y in pl.waypoints]
    assert all(here.distance(p) <= 20.0 + 1.0 for p in wp)
    # without the key the search has the whole cell
    whole = FlightPlanner(load_mission(GRID), cell=cell, rng=np.random.default_rng(0))
    sp, _ = whole.clamp(Setpoint(cell.north_m + 40.0, cell.east_m, -6.0, 0.0))
    assert math.dist((sp.north_m, sp.east_m), (cell.north_m, cell.east_m)) > 30.0


def test_every_column_is_documented_in_sampling_md() -> None:
    doc = (REPO / "docs" / "sampling.md").read_text()
    table = re.findall(r"^\| `([a-z_]+)` \|", doc, flags=re.M)
    assert [c for c in table if c in COLUMNS] == list(COLUMNS)
    header = ",".join(COLUMNS)
    assert header in doc  # the example's header line
