"""Simulated flights are a function of their seed and mission, and their record is kept in
vehicle time: the same seed flies the same steps to the same found point at 10x, 40x and
200x; track.csv holds every position message from the ground to the found point; the path
length is summed from it; every image is saved with its pose; a step that does not move the
vehicle although the policy asked for a move is a fault, not progress."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from pymavlink import mavutil

from tests.agent.conftest import MISSIONS, run_fly

PAPER = MISSIONS / "paper-high-visibility.toml"
SPEEDUPS = (10, 40, 200)


def _summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def _steps(out: Path) -> list[dict[str, Any]]:
    return [e for e in (json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines())
            if e["event"] == "step"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """``fly --sim --seed 3`` (the seed that once took 43-45 steps at 40x and 134-141 at
    10x) at three speed-ups."""
    out = {}
    for speedup in SPEEDUPS:
        d = tmp_path_factory.mktemp(f"seed3-{speedup}x") / "run"
        r = run_fly("--sim", "--seed", "3", "--speedup", str(speedup), "--out", str(d),
                    timeout=240)
        assert r.returncode == 0, r.stdout + r.stderr
        out[speedup] = d
    return out


def test_same_seed_same_steps_and_found_point_at_any_speedup(flights: dict[int, Path]) -> None:
    runs = {k: (_summary(d), _steps(d)) for k, d in flights.items()}
    base_summary, base_steps = runs[SPEEDUPS[0]]
    assert base_summary["status"] == "found"
    for speedup, (s, steps) in runs.items():
        assert s["steps"] == base_summary["steps"], speedup
        assert s["found"] == base_summary["found"], speedup
        # not only the end: every capture pose and every decision is the same (only the
        # vehicle time of a capture depends on the speed-up)
        assert [_pose_and_decision(e) for e in steps] == [
            _pose_and_decision(e) for e in base_steps], speedup


def _position_times(tlog: Path) -> set[int]:
    log = mavutil.mavlink_connection(str(tlog))
    times: set[int] = set()
    for _ in range(1_000_000):
        m = log.recv_match(type="LOCAL_POSITION_NED")
        if m is None:
            break
        if m.get_srcSystem() == 1:
            times.add(m.time_boot_ms)
    return times


def _pose_and_decision(step: dict[str, Any]) -> tuple[object, ...]:
    cap = {k: v for k, v in step["capture"].items() if k != "time_s"}
    return cap, step["setpoint"], step["reason"], step["soil_fraction"]


@pytest.mark.parametrize("speedup", [40, 200])
def test_track_is_every_position_message_from_the_ground_to_the_found_point(
        flights: dict[int, Path], speedup: int) -> None:
    out = flights[speedup]
    s = _summary(out)
    rows = _rows(out / "track.csv")
    assert len(rows) == s["track_rows"] > 100
    t = [float(r["t_vehicle_s"]) for r in rows]
    assert t == sorted(t) and t[0] == 0.0
    armed = [r for r in rows if r["armed"] == "1"]
    before = rows[:rows.index(armed[0]) + 1]
    assert min(float(r["height_m"]) for r in before) < 0.3  # on the ground before take-off
    # How many vehicle seconds lie between two position messages is the simulator's business
    # (its 100 Hz wall-time cap leaves one per 0.4 vehicle-s at 40x, fewer when the host is
    # busy), so the record is checked against what was sent, not against a rate: one row per
    # position message the autopilot sent (its rate, not the agent's), every one of them from
    # the first the agent could place (once it knew home). A recorder that polled at its own
    # rate (5 Hz wall once: a row per 8 vehicle-s at 40x) misses messages here.
    sent = _position_times(out / "flight.tlog")
    recorded = {int(r["time_boot_ms"]) for r in rows}
    assert len(recorded) == len(rows)
    assert recorded == {ms for ms in sent if ms >= min(recorded)}
    f = s["found"]
    ends = [math.hypot(float(r["north_m"]) - f["north_m"], float(r["east_m"]) - f["east_m"])
            for r in armed[-5:]]
    assert min(ends) < 0.3  # the found point is in the record
    # distance: summed from the full-rate track while armed, so at least the climb plus the
    # straight line from home to the found point
    pts = [(float(r["north_m"]), float(r["east_m"]), float(r["down_m"])) for r in rows]
    arm = [r["armed"] == "1" for r in rows]
    total = sum(math.dist(a, b) for a, b, on in zip(pts, pts[1:], arm[1:], strict=False) if on)
    assert s["distance_m"] == pytest.approx(total, rel=1e-6)
    assert s["distance_m"] >= math.hypot(f["north_m"], f["east_m"]) + f["height_m"] - 0.3


def test_every_image_is_saved_with_its_capture_pose(flights: dict[int, Path]) -> None:
    out = flights[40]
    s = _summary(out)
    poses = _rows(out / "images" / "poses.csv")
    steps = _steps(out)
    assert len(poses) == s["steps"] == len(steps) == s["images"]["saved"]
    for row, ev in zip(poses, steps, strict=True):
        img = cv2.imread(str(out / "images" / row["file"]), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.shape[0] > 0
        assert int(row["image_index"]) == ev["capture"]["index"]
        for k in ("north_m", "east_m", "height_m"):
            assert float(row[k]) == pytest.approx(ev["capture"][k], abs=1e-6)


def _edge_mission(tmp_path: Path) -> Path:
    """The paper's heuristic next to a blob that lies mostly beyond the area's east edge
    (east limit 3 m with a 1 m margin): every centroid step east is clamped back."""
    mask = np.zeros((400, 400), np.uint8)  # 0.1 m/px, home = pixel (200, 200)
    cv2.rectangle(mask, (225, 150), (280, 250), 255, -1)  # east 2.5..8.0 m, north -5..5 m
    cv2.imwrite(str(tmp_path / "edge.png"), mask)
    text = PAPER.read_text()
    for old, new in (("north_min_m = -50.0", "north_min_m = -15.0"),
                     ("north_max_m = 50.0", "north_max_m = 15.0"),
                     ("east_min_m = -50.0", "east_min_m = -15.0"),
                     ("east_max_m = 50.0", "east_max_m = 3.0"),
                     ('method = "ours+lissajous"', 'method = "heuristic+lissajous"'),
                     ("size_px = 1000", 'size_px = 400\nmap = "edge.png"')):
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / "edge.toml"
    p.write_text(text)
    return p


def test_steps_that_do_not_move_the_vehicle_are_a_fault_not_progress(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(_edge_mission(tmp_path)), "--out", str(out),
                "--speedup", "40", timeout=240)
    s = _summary(out)
    assert r.returncode == 3, r.stdout + r.stderr
    assert s["status"] == "vehicle_error" and "no progress" in s["error"]
    assert s["no_progress_steps"] == 5 and s["steps"] < 30
    stuck = [e for e in _steps(out) if e["no_progress"]]
    assert len(stuck) == 5 and all(e["clamped"] for e in stuck)
    assert s["sim"]["final"]["mode"] == "RTL"  # a fault: the vehicle returns
