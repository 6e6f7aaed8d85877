"""``uav-soil fly --sim`` with ``[sampling] scheme = "grid"``: the plan's cells flown one by one
over a small field with a pond, against a soil map written here so that the west and east
cells have a soil patch and the middle one has none. The record (samples.geojson/.csv/.kml,
cells.geojson, summary.json) is checked against the field and the simulator's truth; a cell
without soil is ``not_found`` with its reason and the flight goes on; a Ctrl-C mid-field keeps
the samples taken; a plan that does not fit the endurance is refused before take-off."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from tests.agent.conftest import REPO, fly_cmd, pid_alive, run_fly
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._mission import load_mission
from uav_soil.records._samples import COLUMNS

HOME = (47.397742, 8.545594, 488.0)
RES_M = 0.25
MAP_PX = 721  # ±90 m around home at 0.25 m/px
FIELD_NE = [(-20.0, -60.0), (-20.0, 60.0), (20.0, 60.0), (20.0, -60.0)]
"""A 120 m × 40 m field (north, east), home at its centre, cut in three 40 m cells."""
POND_NE = [(-6.0, 6.0), (-6.0, 14.0), (6.0, 14.0), (6.0, 6.0)]
"""A pond in the middle cell, east of home."""
PATCHES_NE = [(0.0, -40.0), (0.0, 40.0)]
"""Soil discs of 8 m radius in the west and the east cell; the middle cell has none."""


def _ring_lonlat(frame: LocalFrame, ring: list[tuple[float, float]]) -> list[list[float]]:
    pts = [frame.to_geodetic(n, e) for n, e in ring]
    out = [[g.lon_deg, g.lat_deg] for g in pts]
    return [*out, out[0]]


def _mission(tmp: Path, *, on_found: str = "land", endurance_s: float = 3000.0,
             speedup: float = 40.0) -> Path:
    frame = LocalFrame(GeoPoint(*HOME))
    field = {"type": "Feature", "properties": {"name": "test field"}, "geometry": {
        "type": "Polygon", "coordinates": [_ring_lonlat(frame, FIELD_NE),
                                           _ring_lonlat(frame, POND_NE[::-1])]}}
    (tmp / "field.geojson").write_text(json.dumps(field))
    mask = np.zeros((MAP_PX, MAP_PX), np.uint8)
    c = MAP_PX // 2
    for n, e in PATCHES_NE:
        cv2.circle(mask, (c + round(e / RES_M), c - round(n / RES_M)), round(8.0 / RES_M),
                   255, -1)
    cv2.imwrite(str(tmp / "soil.png"), mask)
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    text = text.replace('boundary = "fields/demo-farm.geojson"', 'boundary = "field.geojson"')
    text = text.replace("cell_m = 100.0", "cell_m = 40.0")
    text = text.replace('action = "land"', f'action = "{on_found}"')
    text = text.replace("endurance_s = 3000.0", f"endurance_s = {endurance_s}")
    text = text.replace("size_px = 800", f'size_px = {MAP_PX}\nmap = "soil.png"')
    text = text.replace("speedup = 40.0", f"speedup = {speedup}")
    p = tmp / "grid.toml"
    p.write_text(text)
    return p


def _visited(out: Path) -> list[dict]:
    """The features of samples.geojson whose cell was flown."""
    feats = json.loads((out / "samples.geojson").read_text())["features"]
    return [f for f in feats if f["properties"]["status"] not in ("pending", "not_visited")]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _events(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines() if ln]


def _local(lat: float, lon: float) -> tuple[float, float]:
    n, e, _ = LocalFrame(GeoPoint(*HOME)).to_ned(GeoPoint(lat, lon, HOME[2]))
    return n, e


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_grid_flight_samples_cells_and_records_every_one(tmp_path: Path, autopilot: str
                                                         ) -> None:
    mission_path = _mission(tmp_path)
    mission = load_mission(mission_path)
    out = tmp_path / "run"
    # PX4: with the field (and its pond) uploaded as the simulator's fence, which it enforces
    fence = ("--upload-fence",) if autopilot == "px4" else ()
    r = run_fly("--sim", "--autopilot", autopilot, *fence, "--mission", str(mission_path),
                "--out", str(out), "--operator", "A. Pilot", timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["status"] == "sampled" and s["autopilot"] == autopilot
    assert s["sampling"] | {"files": None, "job_date": None, "sorties": None,
                            "battery": None} == {
        "scheme": "grid", "cells": 3, "sampled": 2, "not_found": 1, "not_visited": 0,
        "not_confirmed": 0, "found_action_not_done": 0, "skipped": 0, "samples_in_soil": 2,
        "files": None, "job_date": None, "sorties": None, "battery": None}
    [sortie] = s["sampling"]["sorties"]  # one battery: the tour ends with the RTL
    assert sortie["cells"] == [1, 2, 3] and "swap" not in sortie
    assert s["sampling"]["battery"]["min_pct"] >= s["sampling"]["battery"]["reserve_pct"]
    counters = s["sim"]["final"]["counters"]
    assert counters["setpoints_out_of_fence"] == counters["setpoints_nonfinite"] == 0
    if autopilot == "px4":  # ArduPilot refuses the stream on the ground and in LAND
        assert counters["setpoints_rejected"] == 0
        assert s["fence"]["vertices"] == 8  # the field and the pond, never breached
    assert counters["failsafes"] == []
    assert s["sim"]["final"]["mode"] == "RTL"  # the end of the tour
    assert "2 of 3 cells sampled, 1 not found" in r.stdout

    # samples.geojson: one feature per cell, in tour order; a point where it was sampled
    doc = json.loads((out / "samples.geojson").read_text())
    assert doc["type"] == "FeatureCollection"
    feats = doc["features"]
    assert [f["properties"]["id"] for f in feats] == [1, 2, 3]
    shape = mission.area.shape
    by_status: dict[str, list[dict]] = {}
    today = s["sampling"]["job_date"].replace("-", "")
    for f in feats:
        p = f["properties"]
        assert p["sample_id"] == f"grid-sampling-{today}-{p['cell']}"
        assert p["operator"] == "A. Pilot" and p["field"] == "grid-sampling"
        assert shape.contains(*_local(p["planned_lat"], p["planned_lon"]))
        assert {"cell", "status", "time_utc", "camera_height_m", "soil_fraction", "steps",
                "in_soil", "notes", "planned_lat", "planned_lon", "offset_m", "cores",
                "depth_cm", "field", "operator"} <= set(p)
        assert p["time_utc"].endswith("Z") and 1 <= p["steps"] <= 25
        by_status.setdefault(p["status"], []).append(p)
        if p["status"] != "sampled":
            continue
        assert f["geometry"]["type"] == "Point"
        lon, lat = f["geometry"]["coordinates"]
        assert (p["lat"], p["lon"]) == (lat, lon)
        n, e = _local(lat, lon)
        assert shape.contains(n, e, mission.area.geofence_margin_m - 0.6), (n, e)
        assert abs(n - p["north_m"]) < 0.05 and abs(e - p["east_m"]) < 0.05
        pn, pe = _local(p["planned_lat"], p["planned_lon"])
        assert p["offset_m"] == pytest.approx(math.hypot(n - pn, e - pe), abs=0.05)
        assert p["cores"] == 1
    assert len(by_status["sampled"]) == 2 and len(by_status["not_found"]) == 1
    for p in by_status["sampled"]:
        assert p["in_soil"] is True and p["soil_fraction"] > 0.9
        assert abs(p["north_m"]) < 10 and abs(abs(p["east_m"]) - 40) < 10  # on a patch
        assert p["notes"] == "found; landed"
    empty = by_status["not_found"][0]
    # issue 19: a sample never taken had coordinates; now only its planned point
    assert -20.0 < _local(empty["planned_lat"], empty["planned_lon"])[1] < 20.0  # the middle
    assert feats[[f["properties"]["status"] for f in feats].index("not_found")][
        "geometry"] is None
    assert all(empty[k] is None for k in ("lat", "lon", "north_m", "east_m", "offset_m",
                                          "in_soil"))
    assert empty["steps"] == 25 and empty["cores"] == 0
    assert empty["notes"].startswith("truncated: no image with > 90 % soil")

    # the flight went on after the cell without soil
    ev = _events(out)
    kinds = [(e["event"], e.get("cell")) for e in ev if e["event"] in ("cell_start",
                                                                       "cell_end")]
    assert len(kinds) == 6
    i_empty = kinds.index(("cell_end", empty["cell"]))
    assert i_empty < len(kinds) - 1, kinds
    assert sum(e["event"] == "landed_to_sample" for e in ev) == 2
    assert [e["mode"] for e in ev if e["event"] == "mode_set"][-1] == "rtl"

    # samples.csv: the same rows and columns
    with (out / "samples.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(x["id"]) for x in rows] == [1, 2, 3]
    assert [x["status"] for x in rows] == [f["properties"]["status"] for f in feats]
    assert list(rows[0]) == list(COLUMNS)
    for x, f in zip(rows, feats, strict=True):
        if f["properties"]["lat"] is None:
            assert x["lat"] == x["lon"] == x["offset_m"] == "" and x["planned_lat"]
        else:
            assert float(x["lat"]) == pytest.approx(f["properties"]["lat"], abs=1e-9)

    # samples.gpx: every planned point, and the sampled ones, as waypoints
    gpx = ET.parse(out / "samples.gpx").getroot()
    gns = {"g": "http://www.topografix.com/GPX/1/1"}
    kinds = [w.findtext("g:type", namespaces=gns) for w in gpx.findall("g:wpt", gns)]
    assert kinds.count("planned") == 3 and kinds.count("sampled") == 2

    # samples.kml: a placemark per sample named by its cell
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    kml = ET.parse(out / "samples.kml").getroot()
    names = [pm.findtext("k:name", namespaces=ns) for pm in kml.iter(f"{{{ns['k']}}}Placemark")]
    assert names == [f["properties"]["sample_id"] for f in feats if f["geometry"]]

    # cells.geojson: every cell with its status and polygon
    cells = json.loads((out / "cells.geojson").read_text())["features"]
    assert {c["properties"]["cell"]: c["properties"]["status"] for c in cells} == {
        f["properties"]["cell"]: f["properties"]["status"] for f in feats}
    assert all(c["geometry"]["type"] in ("Polygon", "MultiPolygon") for c in cells)
    middle = next(c for c in cells if c["properties"]["status"] == "not_found")
    assert len(middle["geometry"]["coordinates"]) == 2  # the pond is a hole of the cell
    assert not pid_alive(s["sim"]["pid"])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_each_autopilot_takes_off_again_after_what_it_does_by_itself_on_the_ground(
        tmp_path: Path, autopilot: str) -> None:
    """Issue 19: on both real autopilots the job ended at the first sample. ArduCopter
    dropped the re-take-off for the agent's stream (position targets while still landed) and
    disarmed DISARM_DELAY later ("vehicle disarmed by someone else (pending: taking off)");
    PX4, "Disarmed by landing", went back to OFFBOARD by itself while disarmed ("flight mode
    changed to offboard ... (pending: landing to sample)"). The simulator does both now; at
    20x the 1.2 s spool-up of ArduCopter's take-off is 60 ms of wall, more than a period of
    the 20 Hz stream."""
    mission_path = _mission(tmp_path, speedup=20.0)
    out = tmp_path / "run"
    r = run_fly("--sim", "--autopilot", autopilot, "--mission", str(mission_path), "--out",
                str(out), timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["status"] == "sampled" and s["sampling"]["sampled"] == 2
    assert s["sim"]["final"]["counters"]["takeoffs_overridden"] == 0
    ev = _events(out)
    assert not any(e["event"] == "override" for e in ev)
    landed = [i for i, e in enumerate(ev) if e["event"] == "landed_to_sample"]
    assert len(landed) == 2
    for i in landed:
        after = ev[i:]
        # the stream paused before arming again, streaming again only once airborne
        kinds = [e["event"] for e in after]
        assert kinds.index("stream_paused") < kinds.index("armed") < kinds.index("takeoff")
        # what the autopilot did by itself on the ground, seen before the landing ended
        modes = [(e["mode"], e["armed"]) for e in ev[:i] if e["event"] == "vehicle_mode"]
        assert modes[-1] == (("offboard", False) if autopilot == "px4" else ("land", False))
    texts = [e["text"] for e in ev if e["event"] == "statustext"]
    if autopilot == "px4":
        assert texts.count("Disarmed by landing") >= 2 and "Landing detected" in texts
    else:
        assert texts.count("Disarming motors") >= 2


def _wait_records(out: Path, n: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        # the files are replaced one after the other: wait on the one read next
        if (out / "samples.geojson").exists() and len(_visited(out)) >= n:
            return
        time.sleep(0.1)
    pytest.fail(f"fewer than {n} sample records within {timeout_s} s")


def test_ctrl_c_mid_field_keeps_the_samples_taken(tmp_path: Path) -> None:
    mission_path = _mission(tmp_path, on_found="hover", speedup=10.0)
    out = tmp_path / "run"
    agent = subprocess.Popen(fly_cmd("--sim", "--mission", str(mission_path), "--out",
                                     str(out)), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                             cwd=REPO, start_new_session=True)
    try:
        _wait_records(out, 1, 120)
        before = _visited(out)
        os.killpg(agent.pid, signal.SIGINT)
        _, err = agent.communicate(timeout=60)
    finally:
        if agent.poll() is None:
            os.killpg(agent.pid, signal.SIGKILL)
            agent.communicate(timeout=5)
    assert agent.returncode == 130, err
    s = _summary(out)
    assert s["status"] == "interrupted"
    after = _visited(out)
    assert len(after) >= len(before) >= 1
    assert after[:len(before)] == before  # nothing taken back
    smp = s["sampling"]
    assert smp["sampled"] + smp["not_found"] == len(after)
    assert smp["not_visited"] == 3 - len(after) >= 1
    statuses = [c["properties"]["status"]
                for c in json.loads((out / "cells.geojson").read_text())["features"]]
    assert statuses.count("not_visited") == smp["not_visited"]
    with (out / "samples.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3  # every cell, once
    assert [r["status"] for r in rows].count("not_visited") == smp["not_visited"]
    assert not any(p.name.endswith(".tmp") for p in out.iterdir())
    assert [e["mode"] for e in _events(out) if e["event"] == "mode_set"][-2:] == ["hold",
                                                                                 "rtl"]


def test_a_cell_no_battery_reaches_is_refused_before_take_off(tmp_path: Path) -> None:
    # 150 s of endurance, 120 s usable: not even one cell's worst case (about 160 s) fits
    mission_path = _mission(tmp_path, endurance_s=150.0)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission_path), "--out", str(out), timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "vehicle.endurance_s" in r.stderr and "3 of 3 cells cannot be sampled" in r.stderr
    assert "G001, G002, G003" in r.stderr
    assert not (out / "flight.tlog").exists()  # nothing was started
    dry = run_fly("--dry-run", "--mission", str(mission_path), timeout=60)
    assert dry.returncode == 0, dry.stderr
    assert "DOES NOT FIT" in dry.stdout and "G001, G002, G003" in dry.stdout
    split = run_fly("--dry-run", "--mission", str(_mission(tmp_path, endurance_s=500.0)),
                    timeout=60)  # over one battery: flown in sorties, not refused
    assert "2 sorties (batteries)" in split.stdout or "3 sorties (batteries)" in split.stdout
    ok = run_fly("--dry-run", "--json", "--mission", str(_mission(tmp_path)), timeout=60)
    assert json.loads(ok.stdout)["sampling"]["fits_endurance"] is True


def test_a_job_over_max_sorties_is_refused_before_take_off(tmp_path: Path) -> None:
    # 250 s of endurance: one cell per battery, three sorties; `plan`'s limit holds for fly
    mission_path = _mission(tmp_path, endurance_s=250.0)
    mission_path.write_text(mission_path.read_text().replace(
        "endurance_s = 250.0", "endurance_s = 250.0\nmax_sorties = 2"))
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission_path), "--out", str(out), timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "vehicle.max_sorties" in r.stderr and "needs 3 sorties" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (out / "flight.tlog").exists()  # nothing was started


PX4_LAND = (4 << 16) | (6 << 24)
PX4_HOLD = (4 << 16) | (3 << 24)


def test_a_ground_station_taking_over_during_the_landing_to_sample_ends_the_flight(
        tmp_path: Path) -> None:
    """The authority holds across cells: a mode change while the agent lands on a sample is
    a takeover (exit 4), and the agent neither takes off again nor flies to the next cell."""
    from pymavlink import mavutil

    from tests.agent.conftest import free_udp_port
    from uav_soil.agent._sim import SimProcess

    mission_path = _mission(tmp_path, speedup=4.0)
    agent_port, gcs_port = free_udp_port(), free_udp_port()
    argv = SimProcess(load_mission(mission_path), out_port=agent_port, seed=1, speedup=4.0,
                      extra_args=("--out", f"udp:127.0.0.1:{gcs_port}")).argv()
    simp = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, text=True)
    gcs = None
    agent = None
    out = tmp_path / "run"
    try:
        assert simp.stdout is not None
        assert json.loads(simp.stdout.readline())["event"] == "ready"
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250,
                                         source_component=190)
        agent = subprocess.Popen(
            fly_cmd("--connect", f"udpin://127.0.0.1:{agent_port}", "--allow-arm",
                    "--mission", str(mission_path), "--out", str(out)),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
            text=True, cwd=REPO)
        landing = None
        end = time.monotonic() + 120
        while time.monotonic() < end and landing is None and agent.poll() is None:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if (m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1
                    and m.custom_mode == PX4_LAND
                    and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                landing = m
        assert landing is not None, "the agent never landed to sample"
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1 | 128, 4, 3,
                                  0, 0, 0, 0)
        _, err = agent.communicate(timeout=60)
        assert agent.returncode == 4, err
    finally:
        if agent is not None and agent.poll() is None:
            agent.kill()
            agent.communicate(timeout=5)
        if gcs is not None:
            gcs.close()
        simp.send_signal(signal.SIGINT)
        try:
            simp.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            simp.kill()
            simp.communicate(timeout=5)
    s = _summary(out)
    assert s["status"] == "pilot_override"
    assert "landing to sample" in s["yielded"]["pending"]
    ev = _events(out)
    assert not any(e["event"] == "landed_to_sample" for e in ev)
    starts = [e["cell"] for e in ev if e["event"] == "cell_start"]
    ends = [e["cell"] for e in ev if e["event"] == "cell_end"]
    assert ends == starts[:-1]  # the cell being landed on never ended, no next cell began
    smp = s["sampling"]
    assert smp["sampled"] == 0 and smp["found_action_not_done"] == 1
    assert smp["not_visited"] == 3 - len(ends) - 1
    # the sample found is on disk although its landing never completed
    last = _visited(out)[-1]["properties"]
    assert last["cell"] == starts[-1] and last["status"] == "found"
    assert last["notes"] == "found; land started"
    assert [e["mode"] for e in ev if e["event"] == "mode_set"][-1] == "land"  # nothing after


def test_the_shipped_zone_mission_flies_its_zones(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(REPO / "uav_soil/missions/zone-sampling.toml"),
                "--out", str(out), timeout=240)
    assert r.returncode in (0, 1), r.stdout + r.stderr
    s = _summary(out)
    smp = s["sampling"]
    assert smp["scheme"] == "zones" and smp["cells"] == 5
    assert smp["sampled"] + smp["not_found"] == 5 and smp["not_visited"] == 0
    assert smp["samples_in_soil"] == smp["sampled"]
    feats = json.loads((out / "samples.geojson").read_text())["features"]
    assert [f["properties"]["cell"] for f in feats] == [f"Z{i:02d}" for i in range(1, 6)]
    mission = load_mission(REPO / "uav_soil/missions/zone-sampling.toml")
    for f in feats:
        if f["properties"]["status"] == "sampled":
            n, e = _local(f["properties"]["lat"], f["properties"]["lon"])
            assert mission.area.shape.contains(n, e), (n, e)


def test_pause_holds_in_a_transit_between_cells(tmp_path: Path, mqtt_broker: Any) -> None:
    """An MQTT pause sent as the second cell starts holds the vehicle in the transit to it
    (it was honoured only at that cell's first search step), and resume flies on."""
    import asyncio

    import aiomqtt

    mission_path = _mission(tmp_path, on_found="hover", speedup=10.0)  # vehicle "field1"
    out = tmp_path / "run"

    async def main() -> list[dict]:
        seen: list[dict] = []
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/field1/event", qos=0)
            await c.subscribe("uav-soil/field1/step", qos=1)
            proc = await asyncio.create_subprocess_exec(
                *fly_cmd("--sim", "--mission", str(mission_path), "--mqtt", mqtt_broker.url,
                         "--out", str(out)),
                stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
            try:
                async with asyncio.timeout(150):
                    async for m in c.messages:
                        p = json.loads(m.payload)
                        seen.append(p)
                        kinds = [e.get("event") for e in seen]
                        if p.get("event") == "cell_start" and "cell_end" in kinds \
                                and "paused" not in kinds:
                            await c.publish("uav-soil/field1/cmd", b"pause", qos=1)
                        elif p.get("event") == "paused":
                            await asyncio.sleep(1.0)
                            await c.publish("uav-soil/field1/cmd", b"resume", qos=1)
                        elif p.get("event") == "step" and "resumed" in kinds:
                            await c.publish("uav-soil/field1/cmd", b"abort", qos=1)
                            break
                await asyncio.wait_for(proc.wait(), 60)
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()
        return seen

    seen = asyncio.run(main())
    kinds = [e.get("event") for e in seen]
    i_start = kinds.index("cell_start", kinds.index("cell_end"))
    i_pause = kinds.index("paused")
    steps_between = [k for k in kinds[i_start:i_pause] if k == "step"]
    assert not steps_between, kinds  # held before the cell's first search step
    cell = seen[i_start]
    hold = seen[i_pause]["hold"]  # where it held: on the way, not at the cell's centre
    assert math.hypot(hold["north_m"] - cell["north_m"], hold["east_m"] - cell["east_m"]) > 5.0
    assert seen[i_pause]["phase"].startswith("to "), seen[i_pause]
    assert i_pause < kinds.index("resumed") < len(kinds) - 1
