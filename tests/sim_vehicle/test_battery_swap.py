"""SIM_BAT_SWAP_S: the battery is swapped for a full one after standing disarmed on the ground."""

from __future__ import annotations

import pytest

from sim_vehicle.flavours import Mode
from tests.sim_vehicle.test_autopilot import airborne, make, run


def test_battery_swapped_after_standing_disarmed() -> None:
    ap, wall = make(SIM_BAT_DRAIN=0.005, SIM_BAT_SWAP_S=20.0)
    airborne(ap, wall)
    run(ap, wall, 20)
    assert ap.state.battery_frac < 0.95
    ap.set_mode(Mode.LAND)
    run(ap, wall, 60, until=lambda: not ap.armed)
    assert not ap.armed and ap.battery_swaps == 0
    low = ap.state.battery_frac
    run(ap, wall, 15)  # not yet: 20 s of standing
    assert ap.state.battery_frac == low and ap.battery_swaps == 0
    ap.outbox.clear()
    run(ap, wall, 6)
    assert ap.state.battery_frac == 1.0 and ap.battery_swaps == 1
    said = b"".join(bytes(m.text, "latin-1") if isinstance(m.text, str) else bytes(m.text)
                    for m in ap.outbox if m.get_type() == "STATUSTEXT")
    assert b"Battery swapped" in said
    run(ap, wall, 30)
    assert ap.battery_swaps == 1  # a full battery is not swapped again
    ap.set_mode(Mode.HOLD)
    assert ap.prearm_ok()  # a low battery would refuse the arming


def test_no_swap_by_default() -> None:
    ap, wall = make(SIM_BAT_DRAIN=0.005)
    airborne(ap, wall)
    run(ap, wall, 20)
    ap.set_mode(Mode.LAND)
    run(ap, wall, 60, until=lambda: not ap.armed)
    low = ap.state.battery_frac
    run(ap, wall, 200)
    assert ap.state.battery_frac == low < 1.0 and ap.battery_swaps == 0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_both_flavours_have_the_parameter(autopilot: str) -> None:
    ap, _ = make(autopilot, SIM_BAT_SWAP_S=30.0)
    assert ap.p("bat_swap_s", 0.0) == 30.0
