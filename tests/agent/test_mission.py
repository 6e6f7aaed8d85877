"""Mission files: the shipped ones load; every malformed one gives its MissionError (file and
field named); the CLI turns it into exit 2 with nothing flown."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from sim_vehicle.world import World, WorldConfig
from tests.agent.conftest import MISSIONS, run_fly
from uav_soil.agent import FlightPlanner, load_mission, parse_mission
from uav_soil.errors import MissionError
from uav_soil.world.camera import LEVELS, Footprint

PAPER = MISSIONS / "paper-high-visibility.toml"


def _base() -> dict:
    return tomllib.loads(PAPER.read_text())


@pytest.mark.parametrize("name", ["paper-high-visibility", "paper-low-visibility",
                                  "field-survey"])
def test_shipped_missions_load(name: str) -> None:
    m = load_mission(MISSIONS / f"{name}.toml")
    assert m.altitude.h_max_m > m.altitude.h_min_m > 0
    assert m.search.spec.name == "ours+lissajous"


def test_paper_geometry_in_metres() -> None:
    hi = load_mission(PAPER)
    lo = load_mission(MISSIONS / "paper-low-visibility.toml")
    assert hi.search.theta == 0.7 and lo.search.theta == 0.2
    assert hi.sim.theta == 0.7 and lo.sim.theta == 0.2
    # 0.1 m/px and 60° hfov: h_min ≈ 2.17 m, h_max ≈ 7.58 m = 3.5 h_min (docs/paper-notes.md)
    assert hi.altitude.h_min_m == pytest.approx(2.165, abs=0.005)
    assert hi.altitude.h_max_m == pytest.approx(7.578, abs=0.005)
    assert hi.res_m == pytest.approx(0.1, rel=1e-3)
    assert hi.sim.size_px * hi.sim.resolution_m_px == pytest.approx(hi.area.width_m)


@pytest.mark.parametrize("name", ["paper-high-visibility", "paper-low-visibility"])
def test_paper_missions_crop_each_level_as_the_simulated_camera_does(name: str) -> None:
    # The flight's policy and sim_vehicle's camera (from the height the agent commands at
    # each level) must cut the paper's crops, 25, 31, 38, 44, ... px, or a simulated flight
    # sees other images than the campaign's episode. h_min 2.16506 (5 digits, 3.5 um low)
    # put the camera's side 4e-5 px under 37.5, 62.5 and 87.5: 37, 62 and 87 px at levels 2,
    # 6 and 10 against the policy's 38, 63 and 88.
    m = load_mission(MISSIONS / f"{name}.toml")
    world = World(WorldConfig(map_size_px=100, resolution_m_px=m.sim.resolution_m_px,
                              hfov_deg=m.camera.hfov_deg))
    levels = range(LEVELS + 1)
    paper = [Footprint().crop_px(k) for k in levels]
    assert paper == [25, 31, 38, 44, 50, 56, 63, 69, 75, 81, 88]
    assert [FlightPlanner(m).footprint.crop_px(k) for k in levels] == paper
    heights = [m.altitude.altitude(k) for k in levels]
    assert [world.crop_px_for_altitude(h) for h in heights] == paper
    assert [world.level_for_altitude(h) for h in heights] == list(levels)
    assert (m.altitude.h_min_m, m.altitude.h_max_m) == pytest.approx(
        (world.h_min_m, world.h_max_m), abs=1e-9)
    assert m.res_m == pytest.approx(m.sim.resolution_m_px, rel=1e-9)


def test_polygon_mission_is_converted_with_home_inside() -> None:
    m = load_mission(MISSIONS / "field-survey.toml")
    assert len(m.area.polygon_ne) == 4
    assert m.area.contains(0.0, 0.0)
    # the polygon is ~156 m north-south: 0.0014° of latitude ≈ 155.7 m
    assert m.area.height_m == pytest.approx(155.7, abs=1.0)
    n, e = m.area.clamp(500.0, -500.0)
    assert m.area.contains(n, e, m.area.geofence_margin_m - 1e-6)


def _set(doc: dict, dotted: str, value: object) -> dict:
    sec, _, key = dotted.partition(".")
    if not key:
        doc[sec] = value
    else:
        doc.setdefault(sec, {})[key] = value
    return doc


def _del(doc: dict, dotted: str) -> dict:
    sec, _, key = dotted.partition(".")
    if key:
        del doc[sec][key]
    else:
        del doc[sec]
    return doc


BAD = [
    ("area.north_min_m", lambda d: _set(d, "area.north_min_m", "south"), "number"),
    ("area.north_min_m", lambda d: _set(d, "area.north_min_m", 5.0), "contain home"),
    ("area.east_max_m", lambda d: _del(d, "area.east_max_m"), "missing"),
    ("area", lambda d: _del(d, "area"), "missing section"),
    ("area.geofence_margin_m", lambda d: _set(d, "area.geofence_margin_m", 60.0), "no room"),
    ("area.polygon", lambda d: _set(d, "area.polygon", [[47.0, 8.0]]), "not both"),
    ("area.polygon", lambda d: _set(d, "area", {"home": [47.0, 8.0, 0.0],
                                                "polygon": [[47.0, 8.0]]}), "at least 3"),
    ("area.home", lambda d: _set(d, "area", {"polygon": [[47.0, 8.0], [47.1, 8.0],
                                                         [47.1, 8.1]]}), "needs home"),
    ("area.home", lambda d: _set(d, "area", {"home": [47.5, 8.5, 0.0], "polygon": [
        [47.0, 8.0], [47.1, 8.0], [47.1, 8.1]]}), "north-east of the field"),
    ("area.polygon[1]", lambda d: _set(d, "area", {"home": [47.0, 8.0, 0.0], "polygon": [
        [47.0, 8.0], [147.1, 8.0], [47.1, 8.1]]}), "[lat_deg, lon_deg]"),
    ("area.bogus", lambda d: _set(d, "area.bogus", 1), "unknown key"),
    ("altitude.h_max_m", lambda d: _set(d, "altitude.h_max_m", 1.0), "> h_min_m"),
    ("altitude.h_min_m", lambda d: _set(d, "altitude.h_min_m", math.nan), "finite"),
    ("altitude.start_level", lambda d: _set(d, "altitude.start_level", 11), "<= 10"),
    ("altitude.start_level", lambda d: _set(d, "altitude.start_level", 2.5), "integer"),
    ("camera.hfov_deg", lambda d: _set(d, "camera.hfov_deg", 200.0), "<= 170"),
    ("search.method", lambda d: _set(d, "search.method", "greedy+spiral"), "unknown method"),
    ("search.theta", lambda d: _set(d, "search.theta", 0.0), "> 0"),
    ("search.max_steps", lambda d: _set(d, "search.max_steps", 0), ">= 1"),
    ("search.lissajous_amplitude_m", lambda d: _set(d, "search.lissajous_amplitude_m", 80.0),
     "leaves the area"),
    ("found.soil_fraction", lambda d: _set(d, "found.soil_fraction", 1.5), "<="),
    ("found.height_fraction", lambda d: _set(d, "found.height_fraction", -0.1), ">="),
    ("on_found.action", lambda d: _set(d, "on_found.action", "explode"), "one of"),
    ("speeds.horizontal_m_s", lambda d: _set(d, "speeds.horizontal_m_s", True), "number"),
    ("vehicle.name", lambda d: _set(d, "vehicle.name", "a/b"), "without"),
    ("vehicle.reserve_fraction", lambda d: _set(d, "vehicle.reserve_fraction", 0.95), "<="),
    ("safety.setpoint_rate_hz", lambda d: _set(d, "safety.setpoint_rate_hz", 5.0), ">= 10"),
    ("safety.stall_timeout_s", lambda d: _set(d, "safety.stall_timeout_s", 0.0), ">="),
    ("sim.home", lambda d: _set(d, "sim.home", [100.0, 8.0, 0.0]), "latitude"),
    ("weather", lambda d: _set(d, "weather", {"wind": 3}), "unknown section"),
]


@pytest.mark.parametrize(("field", "mutate", "text"), BAD, ids=[b[0] + ":" + b[2] for b in BAD])
def test_malformed_mission_names_file_and_field(field: str, mutate, text: str) -> None:
    doc = mutate(_base())
    with pytest.raises(MissionError) as ei:
        parse_mission(doc, "bad.toml")
    assert ei.value.field == field
    assert ei.value.path == "bad.toml"
    assert text in str(ei.value)
    assert str(ei.value).startswith(f"bad.toml: {field}: ")


def test_unreadable_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match=r"no such file .*uav-soil missions"):
        load_mission(tmp_path / "missing.toml")
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path)  # a folder
    bad = tmp_path / "broken.toml"
    bad.write_text("[area\nnorth_min_m = ")
    with pytest.raises(MissionError) as ei:
        load_mission(bad)
    assert ei.value.field == "<toml>" and str(bad) in str(ei.value)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(MissionError, match="UTF-8"):
        load_mission(binary)


def test_cli_bad_mission_exits_2_and_flies_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("h_max_m = 7.5777222831138", "h_max_m = -1.0"))
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(bad), "--out", str(out), timeout=60)
    assert r.returncode == 2, r.stderr
    assert "altitude.h_max_m" in r.stderr and str(bad) in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()  # nothing started, nothing flown


def test_cli_bad_flags_exit_2(tmp_path: Path) -> None:
    r = run_fly("--connect", "carrier-pigeon://home", "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "unsupported connection URL" in r.stderr
    r = run_fly("--sim", "--method", "heuristic+zigzag", "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "--method" in r.stderr
    r = run_fly("--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "--sim or --connect" in r.stderr
    r = run_fly("--sim", "--out", "/proc/no/such/dir")
    assert r.returncode == 2 and "--out" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "r").exists()


def test_a_mission_that_only_fits_without_its_battery_reserve_is_refused(tmp_path: Path
                                                                         ) -> None:
    from uav_soil.flight._planner import plan_summary

    plan = plan_summary(load_mission(PAPER))
    worst = float(plan["worst_case_time_s"])  # type: ignore[arg-type]
    # the full battery covers the worst case, the battery less its 20 % reserve does not
    endurance = worst / 0.9
    tight = tmp_path / "tight.toml"
    tight.write_text(PAPER.read_text().replace("endurance_s = 1500.0",
                                               f"endurance_s = {endurance:.1f}"))
    refused = plan_summary(load_mission(tight))
    assert refused["fits_endurance"] is False
    assert refused["usable_s"] == pytest.approx(0.8 * endurance, abs=0.1)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(tight), "--out", str(out), timeout=60)
    assert r.returncode == 2, r.stderr
    assert "vehicle.endurance_s" in r.stderr and "reserve" in r.stderr
    assert not out.exists()


def test_the_simulated_battery_lasts_the_mission_endurance() -> None:
    from uav_soil.agent._sim import SimProcess

    mission = load_mission(PAPER)
    argv = SimProcess(mission, seed=1, speedup=40.0, out_port=14540).argv()
    i = argv.index("--param")
    assert argv[i + 1] == f"SIM_BAT_DRAIN={1.0 / 1500.0!r}"
