"""The pieces of a sampling flight without a vehicle: a cell's planner (pattern fitted to the
cell, targets kept in it, memory carried in), the authority while landing to sample, and the
record files (written atomically, complete after every change)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from uav_soil.agent import FlightPlanner, Setpoint, load_mission
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.plan import sampling_plan
from uav_soil.records._samples import SampleLog, SampleRecord
from uav_soil.vehicle._authority import Authority
from uav_soil.vehicle._modes import FlightMode

REPO = Path(__file__).resolve().parents[2]
GRID = REPO / "uav_soil/missions/grid-sampling.toml"
F = FlightMode


def test_a_cell_planner_searches_the_cell_and_keeps_its_targets_in_it() -> None:
    m = load_mission(GRID)
    plan = sampling_plan(m)
    whole = FlightPlanner(m)
    cell = plan.cells[2]
    pl = FlightPlanner(m, cell=cell, rng=np.random.default_rng(0))
    r = pl.res_m
    # the pattern is the cell's: every waypoint inside the cell, none of the whole field's
    wp_ne = np.c_[-pl.waypoints[:, 1] * r, pl.waypoints[:, 0] * r]
    assert shapely.contains_xy(cell.polygon.buffer(1e-6), wp_ne[:, 1], wp_ne[:, 0]).all()
    assert len(pl.waypoints) != len(whole.waypoints) or not np.allclose(pl.waypoints,
                                                                       whole.waypoints)
    assert pl.policy.center == pytest.approx(cell.center_px(r))
    # a target far outside the cell comes back into it (and stays in the field)
    far = Setpoint(cell.north_m + 500.0, cell.east_m - 500.0, -6.0, 0.0)
    sp, clamped = pl.clamp(far)
    assert clamped
    assert cell.polygon.buffer(1e-6).covers(shapely.Point(sp.east_m, sp.north_m))
    assert m.area.contains(sp.north_m, sp.east_m, m.area.geofence_margin_m - 1e-3)
    # the sample point itself is unchanged
    sp0, c0 = pl.clamp(Setpoint(cell.north_m, cell.east_m, -6.0, 0.0))
    assert not c0 and (sp0.north_m, sp0.east_m) == (cell.north_m, cell.east_m)
    # the field's planner does not clamp to the cell
    assert whole.clamp(far)[0] != sp


def test_blobs_remembered_in_earlier_cells_are_carried_into_the_next() -> None:
    m = load_mission(GRID)
    cell = sampling_plan(m).cells[0]
    pl = FlightPlanner(m, cell=cell, rng=np.random.default_rng(0),
                       remembered_px=((10.0, -20.0), (3.5, 4.5)))
    assert pl.policy.exhausted_blobs == [(10.0, -20.0), (3.5, 4.5)]
    assert FlightPlanner(m, cell=cell).policy.exhausted_blobs == []


def _landing_to_sample() -> Authority:
    """Armed and searching in OFFBOARD, then LAND commanded and confirmed to sample."""
    a = Authority()
    a.heartbeat(mode=F.HOLD, armed=False, now_s=0.0)
    assert a.request_mode(F.OFFBOARD)
    a.heartbeat(mode=F.OFFBOARD, armed=True, now_s=0.1)
    a.mode_confirmed(F.OFFBOARD)
    a.armed_by_agent()
    a.doing("landing to sample", (F.LAND,))
    assert a.request_mode(F.LAND)
    a.heartbeat(mode=F.LAND, armed=True, now_s=0.2)
    a.mode_confirmed(F.LAND)
    a.touchdown_planned()
    assert a.yielded is None
    return a


def test_landing_to_sample_expects_the_disarm_but_not_a_foreign_mode() -> None:
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=0.25)  # the autopilot says it is down
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=0.3) is None  # and disarms
    assert a.may_command and a.step == "landing to sample"  # the flight is not over
    y = a.heartbeat(mode=F.HOLD, armed=False, now_s=0.4)  # a person, on the ground
    assert y is not None and y.by == "pilot" and not a.may_command
    assert "landing to sample" in y.pending


def test_a_foreign_mode_during_the_descent_to_sample_ends_authority() -> None:
    a = _landing_to_sample()
    y = a.heartbeat(mode=F.MANUAL, armed=True, now_s=0.3)  # a pilot's stick mode
    assert y is not None and y.by == "pilot"
    assert not a.may_command and not a.request_mode(F.HOLD)


def test_after_taking_off_again_a_disarm_is_someone_elses() -> None:
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=0.25)
    a.heartbeat(mode=F.LAND, armed=False, now_s=0.3)
    assert a.request_mode(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=False, now_s=0.4)
    a.mode_confirmed(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=True, now_s=0.5)
    a.armed_by_agent()
    a.expect(frozenset({F.HOLD, F.TAKEOFF}))
    y = a.heartbeat(mode=F.HOLD, armed=False, now_s=0.6)
    assert y is not None and y.reason.startswith("vehicle disarmed")


def test_the_record_is_complete_after_every_change(tmp_path: Path) -> None:
    m = load_mission(GRID)
    plan = sampling_plan(m)
    frame = LocalFrame(GeoPoint(47.397742, 8.545594, 488.0))
    log = SampleLog(tmp_path, plan, frame, world=None)
    cells = json.loads((tmp_path / "cells.geojson").read_text())["features"]
    assert [c["properties"]["status"] for c in cells] == ["pending"] * len(plan.cells)
    # every cell has its row from the start, with its planned point only
    first = json.loads((tmp_path / "samples.geojson").read_text())["features"]
    assert len(first) == len(plan.cells)
    assert all(f["geometry"] is None and f["properties"]["status"] == "pending"
               for f in first)
    c = plan.cells[0]
    g = frame.to_geodetic(c.north_m, c.east_m)
    log.add(SampleRecord(id=1, cell=c.label, status="sampled", lat=g.lat_deg, lon=g.lon_deg,
                         time_utc="2026-01-01T00:00:00.000Z", height_m=4.1, soil_fraction=0.97,
                         steps=6, in_soil=None, north_m=c.north_m, east_m=c.east_m,
                         reason="found; landed"))
    feats = json.loads((tmp_path / "samples.geojson").read_text())["features"]
    assert len(feats) == len(plan.cells) and feats[0]["properties"]["cell"] == c.label
    assert feats[0]["geometry"]["type"] == "Point" and feats[1]["geometry"] is None
    assert "in_soil" not in feats[0]["properties"]  # not a simulation: no truth to give
    with (tmp_path / "samples.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["status"] == "sampled" and "in_soil" not in rows[0]
    log.close()
    sts = [c["properties"]["status"]
           for c in json.loads((tmp_path / "cells.geojson").read_text())["features"]]
    assert sts == ["sampled"] + ["not_visited"] * (len(plan.cells) - 1)
    assert log.counts()["sampled"] == 1 and log.counts()["not_visited"] == len(plan.cells) - 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "cells.geojson", "samples.csv", "samples.geojson", "samples.gpx", "samples.kml"]


def test_a_transit_from_the_margins_edge_goes_around_the_pond(tmp_path: Path) -> None:
    """Seen in flight: the vehicle settled on the pond's margin within a rounding, the
    in-field path refused that end, and a straight line across the pond breached the fence.
    The end is moved slightly deeper instead; the path never crosses the pond."""
    from tests.agent.test_sampling_flight import POND_NE, _mission
    from uav_soil.flight._route import in_field_path

    m = load_mission(_mission(tmp_path))
    emitted: list[str] = []

    def emit(kind: str, **_: object) -> None:
        emitted.append(kind)

    start = (-0.05183, 19.0059109)  # east of the pond, on its 5 m margin (from a flight)
    path = in_field_path(m.area, start, (0.0, -40.0), emit)
    assert path[0] == start and path[-1] == (0.0, -40.0)
    pond = shapely.Polygon([(e, n) for n, e in POND_NE])
    line = shapely.LineString([(e, n) for n, e in path])
    assert not line.intersects(pond)
    assert line.distance(pond) > m.area.geofence_margin_m - 0.3
    assert emitted == ["transit_deeper"]
    # a point well inside needs no help, and the path is the plan's kind of path
    direct = in_field_path(m.area, (-13.0, -50.0), (-13.0, 50.0), emit)
    assert direct == [(-13.0, -50.0), (-13.0, 50.0)] and emitted == ["transit_deeper"]
