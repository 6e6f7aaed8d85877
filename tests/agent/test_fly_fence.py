"""``uav-soil fly --sim --upload-fence`` on the shipped grid-sampling field: the fence goes up
and is verified after ready and before arming, then the flight takes off inside it; a fence
that cannot be made refuses the take-off (exit 3, the reason in the summary)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.agent.conftest import REPO, run_fly
from uav_soil.frames import GeoPoint, LocalFrame

MISSIONS = REPO / "uav_soil" / "missions"
GRID = MISSIONS / "grid-sampling.toml"


def _events(out: Path) -> list[str]:
    return [json.loads(ln)["event"] for ln in (out / "events.jsonl").read_text().splitlines()]


@pytest.mark.parametrize(("autopilot", "limit"), [("px4", 64), ("ardupilot", 60)])
def test_fly_sim_uploads_the_field_fence_then_takes_off(tmp_path: Path, autopilot: str,
                                                        limit: int) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--upload-fence", "--mission", str(GRID), "--seed", "2",
                "--autopilot", autopilot, "--speedup", "40", "--out", str(out), timeout=150.0)
    enable = "; FENCE_ENABLE set to 1" if autopilot == "ardupilot" else ""
    assert f"fence        18 vertices uploaded and read back{enable}\n" in r.stdout
    assert r.returncode in (0, 1), r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    f = s["fence"]
    # the demo farm: an 8-vertex L (exterior) and a 10-vertex pond, under either limit
    assert f["vertices"] == f["field_vertices"] == 18 and f["polygons"] == 2
    assert f["limit"] == limit and f["tolerance_m"] == 0.0
    assert f["fence_enable_set"] is (autopilot == "ardupilot")  # ArduPilot: FENCE_ENABLE = 1
    ev = _events(out)
    assert ev.index("ready") < ev.index("fence_uploaded") < ev.index("armed") < ev.index(
        "takeoff")
    final = s["sim"]["final"]["counters"]
    assert final["setpoints_accepted"] > 0 and final["setpoints_out_of_fence"] == 0
    assert final["failsafes"] == []


def test_dry_run_shows_the_fence_each_autopilot_would_get(tmp_path: Path) -> None:
    r = run_fly("--dry-run", "--upload-fence", "--mission", str(GRID))
    assert r.returncode == 0, r.stderr
    assert ("fence        PX4: 18 vertices as they are; ArduPilot: 18 vertices as they are"
            in r.stdout)
    r = run_fly("--dry-run", "--upload-fence", "--json", "--mission", str(_wavy(tmp_path)))
    assert r.returncode == 0, r.stderr
    f = json.loads(r.stdout)["fence"]
    assert f["px4"]["limit"] == 64 and "does not fit in 64" in f["px4"]["error"]
    assert "does not fit in 60" in f["ardupilot"]["error"]
    r = run_fly("--dry-run", "--upload-fence", "--mission",
                str(_wavy(tmp_path, margin="geofence_margin_m = 8.0")))
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("fence"))
    assert "PX4: " in line and "of 100 vertices (tolerance" in line and "CANNOT" not in line


def _wavy(tmp_path: Path, margin: str = "geofence_margin_m = 0.0") -> Path:
    """The grid mission over a wavy round field of 100 vertices (no holes)."""
    home = LocalFrame(GeoPoint(47.397742, 8.545594, 488.0))
    ring = []
    for i in range(100):
        a = 2 * math.pi * i / 100
        r = 150.0 + 12.0 * math.sin(9 * a)
        g = home.to_geodetic(r * math.cos(a), r * math.sin(a))
        ring.append([round(g.lon_deg, 8), round(g.lat_deg, 8)])
    field = tmp_path / "wavy.geojson"
    field.write_text(json.dumps({"type": "Polygon", "coordinates": [[*ring, ring[0]]]}))
    text = GRID.read_text()
    text = text.replace('boundary = "fields/demo-farm.geojson"', f'boundary = "{field}"')
    text = text.replace("geofence_margin_m = 5.0", margin)
    mission = tmp_path / "wavy.toml"
    mission.write_text(text)
    return mission


def test_a_fence_that_does_not_fit_refuses_the_take_off(tmp_path: Path) -> None:
    mission = _wavy(tmp_path)
    out = tmp_path / "run"
    r = run_fly("--sim", "--upload-fence", "--mission", str(mission), "--speedup", "40",
                "--out", str(out), timeout=150.0)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "vehicle_error"
    assert "does not fit in 64 fence vertices" in s["error"]
    assert "geofence_margin_m" in s["error"] and "does not fit" in r.stdout
    assert "armed" not in _events(out) and s["steps"] == 0
