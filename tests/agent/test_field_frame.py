"""The field is flown where it lies, whatever the take-off point (docs/flying.md, "Frames").

A concave (L-shaped) field with a pond, a soil map written here with soil in some cells, and a
`sim-vehicle` that boots 40 m north and 25 m east of the mission's ``[area] home`` (its
HOME_POSITION and LOCAL_POSITION_NED origin there, as a real vehicle's): flown with
``fly --connect``, every armed track point lies inside the field's inset boundary by geodetic
lat/lon, every sample lies in its cell and outside the pond, and the cells sampled are those of
a take-off at home. A take-off point 2 km away is refused before arming, and ``--sim`` flies a
field of one's own where it is, not at the simulator's default home.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
import shapely
from pymavlink import mavutil

from tests.agent.conftest import PY, REPO, free_udp_port, run_fly
from uav_soil.errors import ConfigError, MissionError
from uav_soil.flight._takeoff import check_takeoff_point
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._area import Area
from uav_soil.mission._mission import load_mission
from uav_soil.records._events import EventLog
from uav_soil.vehicle._modes import Telemetry

HOME = (41.9870, -93.6250, 300.0)
"""The field's reference point ([area] home): a field near Ames, Iowa, far from the
simulator's default home."""
RES_M = 0.25
MAP_PX = 641  # ±80 m around home
FIELD_NE = [(-30.0, -60.0), (-30.0, 60.0), (70.0, 60.0), (70.0, 0.0), (30.0, 0.0),
            (30.0, -60.0)]
"""An L-shaped field (north, east metres about home): a 120 × 60 m strip and an arm to the
north-east."""
POND_NE = [(-8.0, 8.0), (-8.0, 18.0), (6.0, 18.0), (6.0, 8.0)]
PATCHES_NE = [(0.0, -40.0), (50.0, 40.0), (-10.0, 40.0)]
"""Soil discs of 7 m radius: in the west cell, the north-east arm and the south-east cell."""
TAKEOFF_NE = (40.0, 25.0)
"""Where the vehicle boots: 40 m north and 25 m east of [area] home, in the arm."""


def _frame() -> LocalFrame:
    return LocalFrame(GeoPoint(*HOME))


def _ring_lonlat(ring: list[tuple[float, float]]) -> list[list[float]]:
    pts = [_frame().to_geodetic(n, e) for n, e in ring]
    out = [[g.lon_deg, g.lat_deg] for g in pts]
    return [*out, out[0]]


def _latlon(ne: tuple[float, float]) -> tuple[float, float]:
    g = _frame().to_geodetic(*ne)
    return g.lat_deg, g.lon_deg


def _mission(tmp: Path, *, sim_home: str | None = None, extra_area: str = "") -> Path:
    field = {"type": "Feature", "properties": {"name": "Ames test field"}, "geometry": {
        "type": "Polygon", "coordinates": [_ring_lonlat(FIELD_NE), _ring_lonlat(POND_NE[::-1])]}}
    (tmp / "field.geojson").write_text(json.dumps(field))
    mask = np.zeros((MAP_PX, MAP_PX), np.uint8)
    c = MAP_PX // 2
    for n, e in PATCHES_NE:
        cv2.circle(mask, (c + round(e / RES_M), c - round(n / RES_M)), round(7.0 / RES_M),
                   255, -1)
    cv2.imwrite(str(tmp / "soil.png"), mask)
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    text = text.replace('boundary = "fields/demo-farm.geojson"', 'boundary = "field.geojson"')
    text = text.replace("home = [47.397742, 8.545594, 488.0]\ngeofence_margin_m",
                        f"home = [{HOME[0]}, {HOME[1]}, {HOME[2]}]\n{extra_area}"
                        "geofence_margin_m")
    text = text.replace("cell_m = 100.0", "cell_m = 40.0")
    text = text.replace("max_steps_per_sample = 25", "max_steps_per_sample = 15")
    text = text.replace("size_px = 800", f'size_px = {MAP_PX}\nmap = "soil.png"')
    sim_line = "home = [47.397742, 8.545594, 488.0]\nspeedup"
    text = text.replace(sim_line, (f"home = {sim_home}\n" if sim_home else "") + "speedup")
    p = tmp / "grid.toml"
    p.write_text(text)
    return p


def _sim(*, port: int, autopilot: str, takeoff_ne: tuple[float, float] | None,
         tmp: Path, home_alt_m: float = HOME[2], extra: tuple[str, ...] = ()
         ) -> subprocess.Popen[str]:
    args = [PY, "-m", "sim_vehicle", "--bind", "127.0.0.1:0", "--out", f"udp:127.0.0.1:{port}",
            "--autopilot", autopilot, "--speedup", "60", "--seed", "3", "--visibility", "0.5",
            "--hfov", "84.0", "--home", f"{HOME[0]},{HOME[1]},{home_alt_m}",
            # the mission's endurance (3000 s), as fly --sim gives it
            "--param", f"SIM_BAT_DRAIN={1.0 / 3000.0!r}", *extra]
    if not extra:
        args += ["--map", str(tmp / "soil.png"), "--resolution", str(RES_M)]
    if takeoff_ne is not None:
        args += ["--takeoff", "{},{}".format(*_latlon(takeoff_ne))]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         stdin=subprocess.DEVNULL, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()
    assert json.loads(line or "{}").get("event") == "ready", line + (p.stderr.read()
                                                                     if p.stderr else "")
    return p


def _stop(p: subprocess.Popen[str]) -> None:
    p.send_signal(2)
    try:
        p.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate(timeout=5)


def _fly_connect(tmp: Path, name: str, *, autopilot: str, takeoff_ne: tuple[float, float] | None,
                 fence: bool = False) -> tuple[subprocess.CompletedProcess[str], Path]:
    port = free_udp_port()
    sim = _sim(port=port, autopilot=autopilot, takeoff_ne=takeoff_ne, tmp=tmp)
    out = tmp / name
    try:
        r = run_fly("--connect", f"udpin://127.0.0.1:{port}", "--allow-arm", "--mission",
                    str(tmp / "grid.toml"), "--out", str(out), "--command-timeout", "0.15",
                    *(("--upload-fence",) if fence else ()), timeout=300)
    finally:
        _stop(sim)
    return r, out


def _track_ne(out: Path) -> list[tuple[float, float]]:
    """The armed track points, placed about [area] home from their own lat/lon."""
    pts = []
    with (out / "track.csv").open() as f:
        for row in csv.DictReader(f):
            if row["armed"] not in ("1", "True", "true"):
                continue
            lat, lon = float(row["lat_deg"]), float(row["lon_deg"])
            if math.isfinite(lat) and math.isfinite(lon):
                n, e, _ = _frame().to_ned(GeoPoint(lat, lon, HOME[2]))
                pts.append((n, e))
    return pts


def _cells(out: Path) -> dict[str, Any]:
    doc = json.loads((out / "cells.geojson").read_text())
    return {f["properties"]["cell"]: f for f in doc["features"]}


def _samples(out: Path) -> list[dict[str, Any]]:
    return json.loads((out / "samples.geojson").read_text())["features"]


def _polygon_ne(geojson_geom: dict[str, Any]) -> shapely.Polygon:
    def ring(coords: list[list[float]]) -> list[tuple[float, float]]:
        out = []
        for lon, lat in coords:
            n, e, _ = _frame().to_ned(GeoPoint(lat, lon, HOME[2]))
            out.append((e, n))
        return out
    c = geojson_geom["coordinates"]
    if geojson_geom["type"] == "MultiPolygon":
        return shapely.union_all([shapely.Polygon(ring(p[0]), [ring(h) for h in p[1:]])
                                  for p in c])
    return shapely.Polygon(ring(c[0]), [ring(h) for h in c[1:]])


@pytest.fixture(scope="module")
def field_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("field-frame")
    _mission(tmp)
    return tmp


@pytest.fixture(scope="module")
def reference(field_dir: Path) -> dict[str, str]:
    """The cells' outcomes of a take-off at [area] home."""
    r, out = _fly_connect(field_dir, "at-home", autopilot="px4", takeoff_ne=None)
    assert r.returncode == 0, r.stdout + r.stderr
    return {k: f["properties"]["status"] for k, f in _cells(out).items()}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_moved_takeoff_flies_the_field_where_it_is(field_dir: Path, reference: dict[str, str],
                                                     autopilot: str) -> None:
    r, out = _fly_connect(field_dir, f"moved-{autopilot}", autopilot=autopilot,
                          takeoff_ne=TAKEOFF_NE, fence=autopilot == "px4")
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    # the vehicle's own home is the take-off point; the frame is the field's
    assert _frame().to_ned(GeoPoint(s["home"]["lat_deg"], s["home"]["lon_deg"], HOME[2]))[
        :2] == pytest.approx(TAKEOFF_NE, abs=0.05)
    assert s["frame"]["anchor"] == "field"
    assert s["takeoff_point"]["outside_field_m"] == 0.0
    assert (s["takeoff_point"]["north_m"], s["takeoff_point"]["east_m"]) == pytest.approx(
        TAKEOFF_NE, abs=0.1)
    if autopilot == "px4":
        assert s["fence"]["takeoff_corridor"] is False
    mission = load_mission(field_dir / "grid.toml")
    margin = mission.area.geofence_margin_m
    inset = mission.area.shape.inset(margin - 0.75)  # the margin less the arrival tolerance
    track = _track_ne(out)
    assert len(track) > 100
    outside = [p for p in track if not inset.covers(shapely.Point(p[1], p[0]))]
    assert not outside, f"{len(outside)} of {len(track)} armed points outside: {outside[:5]}"
    # every sample in its cell and outside the pond, at the vehicle's own lat/lon
    cells = _cells(out)
    pond = shapely.Polygon([(e, n) for n, e in POND_NE])
    sampled = [f for f in _samples(out) if f["properties"]["status"] == "sampled"]
    assert sampled
    for f in sampled:
        lon, lat = f["geometry"]["coordinates"]
        n, e, _ = _frame().to_ned(GeoPoint(lat, lon, HOME[2]))
        pt = shapely.Point(e, n)
        cell = _polygon_ne(cells[f["properties"]["cell"]]["geometry"])
        assert cell.buffer(0.5).covers(pt), f["properties"]
        assert not pond.covers(pt)
        # the vehicle's GLOBAL_POSITION_INT and the field-frame position agree
        p = f["properties"]
        assert math.hypot(n - p["north_m"], e - p["east_m"]) < 0.5
    assert {k: f["properties"]["status"] for k, f in cells.items()} == reference


def _agent_commands(out: Path) -> list[str]:
    """What the agent sent in its tlog, by message (and command) name."""
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    sent = []
    for _ in range(100_000):
        m = log.recv_match(blocking=False)
        if m is None:
            break
        if m.get_srcSystem() != 255:
            continue
        t = m.get_type()
        if t == "COMMAND_LONG":
            sent.append(mavutil.mavlink.enums["MAV_CMD"][m.command].name)
        elif t not in ("HEARTBEAT",):
            sent.append(t)
    return sent


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_takeoff_2_km_away_is_refused_before_arming(tmp_path: Path, autopilot: str) -> None:
    _mission(tmp_path)
    port = free_udp_port()
    # a world of 5 km, so that the simulated vehicle can stand 2 km south-west of the field
    sim = _sim(port=port, autopilot=autopilot, takeoff_ne=(-1414.0, -1414.0), tmp=tmp_path,
               extra=("--resolution", "5", "--map-size", "1000"))
    out = tmp_path / "run"
    try:
        r = run_fly("--connect", f"udpin://127.0.0.1:{port}", "--allow-arm", "--mission",
                    str(tmp_path / "grid.toml"), "--out", str(out), timeout=60)
    finally:
        _stop(sim)
    assert r.returncode == 2, r.stdout + r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "south-west of the field" in line, line
    bearing = int(line.split("bearing ", 1)[1].split("°", 1)[0])
    assert 40 <= bearing <= 50  # towards the field's south-west corner
    assert "Traceback" not in r.stderr
    dist = float(line.split(" is ", 1)[1].split(" m ", 1)[0].replace(",", ""))
    assert 1900.0 < dist < 2000.0  # to the field's nearest corner, not to its home
    sent = set(_agent_commands(out))
    assert not sent & {"MAV_CMD_COMPONENT_ARM_DISARM", "MAV_CMD_DO_SET_MODE",
                       "MAV_CMD_NAV_TAKEOFF", "SET_POSITION_TARGET_LOCAL_NED"}, sent
    kinds = [json.loads(ln)["event"] for ln in (out / "events.jsonl").read_text().splitlines()]
    assert "ready" in kinds and "armed" not in kinds


def test_sim_flies_a_field_of_ones_own_where_it_is(tmp_path: Path) -> None:
    """No [sim] home: the simulated vehicle starts at [area] home (Iowa), not in Zurich, and
    the samples carry the field's own coordinates."""
    m = _mission(tmp_path)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(m), "--out", str(out), "--speedup", "60",
                timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    field = _polygon_ne({"type": "Polygon", "coordinates": [_ring_lonlat(FIELD_NE)]})
    feats = [f for f in _samples(out) if f["geometry"] is not None]  # the samples taken
    assert feats
    for f in feats:
        lon, lat = f["geometry"]["coordinates"]
        assert abs(lat - HOME[0]) < 0.01 and abs(lon - HOME[1]) < 0.01
        n, e, _ = _frame().to_ned(GeoPoint(lat, lon, HOME[2]))
        assert field.covers(shapely.Point(e, n))


def test_sim_takeoff_outside_the_field_flies_one_leg_in(tmp_path: Path) -> None:
    """--sim-takeoff 15 m south of the field's edge, with the fence uploaded: the fence has a
    corridor for the leg, and the only armed points outside the field are on that leg."""
    m = _mission(tmp_path)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(m), "--out", str(out), "--speedup", "60",
                "--upload-fence", "--sim-takeoff", "{},{}".format(*_latlon((-45.0, -20.0))),
                timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["takeoff_point"]["outside_field_m"] == pytest.approx(15.0, abs=0.2)
    assert s["fence"]["takeoff_corridor"] is True
    mission = load_mission(m)
    field = mission.area.shape.polygon
    leg = shapely.LineString([(-20.0, -45.0), (-20.0, -30.0 + mission.area.geofence_margin_m)])
    off = [p for p in _track_ne(out) if not field.covers(shapely.Point(p[1], p[0]))]
    assert off, "the take-off point is outside the field"
    assert all(leg.distance(shapely.Point(e, n)) < 1.0 for n, e in off), off[:5]
    assert s["sim"]["final"]["counters"]["failsafes"] == []


def test_a_sim_home_far_from_the_field_is_exit_2_naming_both_points(tmp_path: Path) -> None:
    m = _mission(tmp_path, sim_home="[47.397742, 8.545594, 488.0]")
    r = run_fly("--sim", "--mission", str(m), "--out", str(tmp_path / "run"), timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "[sim] home 47.3977420, 8.5455940" in line and "[area] home 41.98700" in line, line
    assert "remove [sim] home" in line


# -- the rules, without a flight ----------------------------------------------------------

def _vehicle(n: float, e: float, home_alt_m: float = HOME[2]) -> Any:
    tel = Telemetry()
    tel.north_m, tel.east_m = n, e
    return SimpleNamespace(tel=tel, vehicle_home=GeoPoint(HOME[0], HOME[1], home_alt_m))


def test_takeoff_rules(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = load_mission(_mission(tmp_path))
    events = EventLog(tmp_path / "events.jsonl")
    inside = check_takeoff_point(mission, _vehicle(*TAKEOFF_NE), events)
    assert inside.leg_ne is None and inside.outside_m == 0.0 and inside.ground_step_m == 0.0
    edge = check_takeoff_point(mission, _vehicle(-50.0, -20.0), events)  # 20 m south
    assert edge.outside_m == pytest.approx(20.0)
    assert edge.leg_ne is not None and edge.leg_ne[1] == pytest.approx((-25.0, -20.0))
    in_pond = check_takeoff_point(mission, _vehicle(0.0, 12.0), events)
    assert in_pond.leg_ne is not None and in_pond.outside_m == pytest.approx(4.0)
    with pytest.raises(ConfigError, match=r"31 m south of the field .*bearing 0°"):
        check_takeoff_point(mission, _vehicle(-61.0, 0.0), events)
    step = check_takeoff_point(mission, _vehicle(0.0, -20.0, HOME[2] + 3.5), events)
    assert step.ground_step_m == pytest.approx(3.5)
    assert "3.5 m above the field's ground altitude" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"4.5 m below .* \(h_min_m 4 m\)"):
        check_takeoff_point(mission, _vehicle(0.0, -20.0, HOME[2] - 4.5), events)
    events.close()
    kinds = [json.loads(ln)["event"] for ln in (tmp_path / "events.jsonl").read_text()
             .splitlines()]
    assert kinds.count("ground_step") == 2


def test_ground_alt_m_overrides_the_home_altitude(tmp_path: Path) -> None:
    mission = load_mission(_mission(tmp_path, extra_area="ground_alt_m = 310.0\n"))
    assert mission.area.ground_alt_m == 310.0
    with pytest.raises(ConfigError, match=r"10\.0 m below"):
        check_takeoff_point(mission, _vehicle(0.0, -20.0), EventLog(tmp_path / "e.jsonl"))


def test_home_outside_the_field_says_how_far_and_where(tmp_path: Path) -> None:
    _mission(tmp_path)
    p = tmp_path / "grid.toml"
    north = _latlon((1020.0 / math.sqrt(2) + 70.0, 1020.0 / math.sqrt(2) + 60.0))
    p.write_text(p.read_text().replace(f"home = [{HOME[0]}, {HOME[1]}, {HOME[2]}]",
                                       f"home = [{north[0]}, {north[1]}, {HOME[2]}]"))
    with pytest.raises(MissionError, match=r"home is 1,020 m north-east of the field"):
        load_mission(p)


def test_swapped_latitude_and_longitude_are_named(tmp_path: Path) -> None:
    """A European field, whose swapped home stays in range."""
    home = (47.0, 8.0, 400.0)
    frame = LocalFrame(GeoPoint(*home))
    ring = [frame.to_geodetic(n, e) for n, e in [(-50, -50), (-50, 50), (50, 50), (50, -50)]]
    coords = [[g.lon_deg, g.lat_deg] for g in ring]
    (tmp_path / "f.geojson").write_text(json.dumps({"type": "Polygon",
                                                    "coordinates": [[*coords, coords[0]]]}))
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    text = text.replace('boundary = "fields/demo-farm.geojson"', 'boundary = "f.geojson"')
    text = text.replace("home = [47.397742, 8.545594, 488.0]\ngeofence",
                        "home = [8.0, 47.0, 400.0]\ngeofence")
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(MissionError, match="latitude and longitude look swapped"):
        load_mission(tmp_path / "m.toml")


def test_area_rules_are_checked() -> None:
    with pytest.raises(ConfigError):
        Area(north_min_m=-1, north_max_m=1, east_min_m=-1, east_max_m=1,
             takeoff_distance_m=-1.0)
