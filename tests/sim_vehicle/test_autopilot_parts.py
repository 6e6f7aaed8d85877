"""The simulated autopilot composes its parts (issue 23): each part owns its own state, and
no module but autopilot.py reaches into the Autopilot's private names."""

from __future__ import annotations

import re
from pathlib import Path

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.clock import FakeWallClock, SimClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.failsafes import Failsafes
from sim_vehicle.setpoints import SetpointHandler
from sim_vehicle.world import World
from tests.sim_vehicle.helpers import small_world

PKG = Path(__file__).resolve().parents[2] / "sim_vehicle"


def test_no_part_touches_the_autopilots_private_state() -> None:
    reach = re.compile(r"\b(ap|autopilot|self\.ap)\._[a-z]")
    found = [f"{p.name}:{i}" for p in sorted(PKG.glob("*.py")) if p.name != "autopilot.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if reach.search(line)]
    assert found == []


def test_the_autopilot_owns_one_of_each_part() -> None:
    ap = Autopilot(config=VehicleConfig(), world=World(small_world(map_size_px=64)),
                   clock=SimClock(), wall=FakeWallClock(0.0))
    assert isinstance(ap.failsafes, Failsafes) and isinstance(ap.setpoints, SetpointHandler)
    assert ap.setpoints.counters is ap.counters  # refusals are counted where status reads them
    ap.setpoints.reject("fence")
    assert ap.counters.setpoints_out_of_fence == 1 and ap.setpoint is None
