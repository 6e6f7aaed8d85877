"""The agent against real PX4 SIH (``make sitl-test``): five seeds, a takeover, a Ctrl-C.

The wiring of docs/flying.md: PX4 sends to 14540 (the agent, ``--connect udpin://
127.0.0.1:14540 --allow-arm``) and 14550 (the follower camera, ``sim-vehicle camera
--follow udpin:127.0.0.1:14550 --out udp:127.0.0.1:14540``, home from PX4's HOME_POSITION).
Issue 12's target: every seed found, on soil. The follower's world is recomputed here (the
same recipe, :class:`uav_soil.agent._sim.SimWorld`) to judge where the agent stopped.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from tests.sitl.conftest import (
    MISSION,
    Px4,
    agent,
    events,
    finish,
    follower,
    wait_for_event,
)


def _seeds(text: str | None) -> list[int]:
    """``PX4_SIH_SEEDS``: comma-separated seeds or ranges (``1-10``); default five seeds."""
    if not text:
        return [1, 2, 3, 5, 7]
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


SEEDS = _seeds(os.environ.get("PX4_SIH_SEEDS"))
FLIGHT_TIMEOUT_S = 1800.0  # real time: ~3-4 s a step on PX4 SIH, up to 300 steps

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(FLIGHT_TIMEOUT_S + 300)]


def _world(seed: int) -> object:
    from uav_soil.mission._mission import load_mission
    from uav_soil.mission._sim_world import SimWorld
    s = load_mission(MISSION).sim
    return SimWorld.generate(seed, s.size_px, s.resolution_m_px,
                             s.abundance if s.abundance > 0 else None)


@pytest.mark.parametrize("seed", SEEDS)
def test_agent_finds_soil_on_px4_sih(px4: Px4, tmp_path: Path, seed: int) -> None:
    out = tmp_path / "run"
    with follower(seed, tmp_path) as ready:
        assert ready["home"] == "autopilot"
        code, stdout, stderr = finish(agent(out), FLIGHT_TIMEOUT_S)
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["status"] == "found", (stdout + stderr)[-3000:]
    found = summary["found"]
    world = _world(seed)
    assert world.is_soil_ne(found["north_m"], found["east_m"])  # type: ignore[attr-defined]
    # found at the lowest level of the band, not below its floor (issue 12: one reference)
    from uav_soil.mission._mission import load_mission
    h_min = load_mission(MISSION).altitude.h_min_m
    assert abs(found["height_m"] - h_min) <= 0.3, found
    assert summary["steps"] <= 300


def test_a_takeover_on_the_px4_console_stops_the_agent(px4: Px4, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with follower(3, tmp_path):
        proc = agent(out)
        assert wait_for_event(proc, out, "step", 240.0), "no search step within 240 s"
        t0 = time.monotonic()
        r = px4.console("commander", "mode", "auto:loiter")
        assert r.returncode == 0, r.stdout + r.stderr
        code, stdout, stderr = finish(proc, 60.0)
    assert code == 4, (stdout + stderr)[-3000:]
    assert time.monotonic() - t0 < 30.0
    assert json.loads((out / "summary.json").read_text())["status"] == "pilot_override"
    assert any(e.get("event") == "override" for e in events(out))


def test_ctrl_c_holds_then_returns_and_px4_lands(px4: Px4, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with follower(3, tmp_path):
        proc = agent(out)
        assert wait_for_event(proc, out, "step", 240.0), "no search step within 240 s"
        proc.send_signal(signal.SIGINT)
        code, stdout, stderr = finish(proc, 90.0)
    assert code == 130, (stdout + stderr)[-3000:]
    modes = [e["mode"] for e in events(out) if e.get("event") == "mode_set"]
    assert modes[-2:] == ["hold", "rtl"]
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    # PX4 flies home and lands by itself: its log says so (bounded, real time).
    end = time.monotonic() + 180.0
    while time.monotonic() < end and b"Landing detected" not in px4.log.read_bytes():
        time.sleep(1.0)
    assert b"Landing detected" in px4.log.read_bytes()
