"""Vehicle time is vehicle time (issue 21, item 4): ``fly --sim`` with the same seed and
mission gives the same vehicle time at 8x, 40x and 200x. Before the agent paced the
simulator (lockstep), this seed took 15.4 s at 8x, 43.2 s at 40x and 194.8 s at 200x: every
wall-clock wait of the agent (its polling, the image fetch, the decision, the stream's
period) was hover time of the vehicle, multiplied by the speed-up."""

from __future__ import annotations

import json
from pathlib import Path

from tests.agent.conftest import run_fly


def _flight(tmp_path: Path, speedup: str) -> dict:
    out = tmp_path / f"run{speedup}"
    r = run_fly("--sim", "--seed", "4", "--out", str(out), "--speedup", speedup)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "summary.json").read_text())


def test_the_same_flight_takes_the_same_vehicle_time_at_any_speedup(tmp_path: Path) -> None:
    runs = {s: _flight(tmp_path, s) for s in ("8", "40", "200")}
    times = {s: r["duration_vehicle_s"] for s, r in runs.items()}
    assert all(r["status"] == "found" for r in runs.values())
    assert len({r["steps"] for r in runs.values()}) == 1, times
    lo, hi = min(times.values()), max(times.values())
    assert hi <= 1.02 * lo, times
