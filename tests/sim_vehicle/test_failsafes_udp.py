"""Failsafes over the wire: offboard setpoint loss, geofence, battery; bad setpoints counted."""

from __future__ import annotations

import time

from sim_vehicle.mav import mavlink as M
from tests.sim_vehicle.helpers import Gcs, sim_thread, wait_until

NAN = float("nan")
HOLD, RTL, LAND, OFFBOARD = (4, 3), (4, 5), (4, 6), (6, 0)


def mode_of(m: object) -> tuple[int, int]:
    cm = int(m.custom_mode)  # type: ignore[attr-defined]
    return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF


def wait_mode(gcs: Gcs, mode: tuple[int, int], timeout_s: float) -> object:
    return gcs.recv("HEARTBEAT", timeout_s, src_comp=1, cond=lambda m: mode_of(m) == mode)


def setpoint(gcs: Gcs, n: float, e: float, d: float) -> None:
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x9F8,
                                               n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)


def take_off(gcs: Gcs, alt_m: float = 5.0) -> None:
    assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
    gcs.recv("SYS_STATUS", 3.0, cond=lambda m: m.onboard_control_sensors_health
             & M.MAV_SYS_STATUS_PREARM_CHECK)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN,
                       488.0 + alt_m).result == 0
    assert wait_mode(gcs, HOLD, 10.0) is not None


def test_offboard_setpoint_loss_holds_then_returns(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0,
                    params=(("COM_OF_LOSS_T", 1.0), ("COM_FAIL_ACT_T", 4.0))) as st:
        take_off(gcs)
        for _ in range(5):
            setpoint(gcs, 2.0, 0.0, -5.0)
            time.sleep(0.05)
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0).result == 0
        # 10 Hz of wall time is one setpoint per 2 sim-s at 20x: a loss judged in sim time
        # (1 s) would fire; judged in wall time, as PX4's, it must not. When the loss fires
        # (1 s of wall time after the last setpoint, with no sim time involved) is checked
        # on a clock the test moves, in test_autopilot.py.
        for _ in range(15):  # 30 sim-s
            setpoint(gcs, 2.0, 0.0, -5.0)
            time.sleep(0.1)
        assert st.vehicle.autopilot.counters.failsafes == []
        assert mode_of(gcs.recv("HEARTBEAT", 2.0, src_comp=1)) == OFFBOARD
        # the stream stops: hold, then (COM_FAIL_ACT_T later) the configured action
        assert wait_mode(gcs, HOLD, 10.0) is not None
        assert wait_mode(gcs, RTL, 10.0) is not None
        assert st.vehicle.autopilot.counters.failsafes == ["offboard_loss"]
        txt = gcs.recv("STATUSTEXT", 2.0)
        assert txt is not None


def test_geofence_height_breach_returns(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0) as st:
        take_off(gcs, 6.0)
        gcs.mav.param_set_send(1, 1, b"GF_MAX_VER_DIST", 4.0, M.MAV_PARAM_TYPE_REAL32)
        assert wait_mode(gcs, RTL, 3.0) is not None
        assert "geofence" in st.vehicle.autopilot.counters.failsafes
        hb = gcs.recv("HEARTBEAT", 15.0, src_comp=1,
                      cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None


def test_low_battery_returns_then_lands(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0) as st:
        take_off(gcs)
        gcs.mav.param_set_send(1, 1, b"SIM_BAT_DRAIN", 0.03, M.MAV_PARAM_TYPE_REAL32)
        assert wait_mode(gcs, RTL, 5.0) is not None
        bs = gcs.recv("BATTERY_STATUS", 3.0)
        assert bs is not None and bs.battery_remaining <= 15
        assert bs.charge_state >= M.MAV_BATTERY_CHARGE_STATE_LOW
        assert wait_mode(gcs, LAND, 5.0) is not None
        assert st.vehicle.autopilot.counters.failsafes[:2] == ["battery_low",
                                                               "battery_critical"]


def test_nan_and_out_of_fence_setpoints_over_udp_are_counted(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0) as st:
        take_off(gcs)
        setpoint(gcs, 1.0, 1.0, -5.0)
        for _ in range(10):
            setpoint(gcs, NAN, 0.0, -5.0)
            setpoint(gcs, 0.0, 0.0, float("inf"))
            setpoint(gcs, 9000.0, 0.0, -5.0)
        c = st.vehicle.autopilot.counters
        # every packet counted once it is processed (seconds, on a loaded machine)
        wait_until(lambda: c.setpoints_nonfinite + c.setpoints_out_of_fence >= 30, 10.0)
        assert c.setpoints_accepted == 1
        assert (c.setpoints_nonfinite, c.setpoints_out_of_fence) == (20, 10)
        # The refused stream does not keep OFFBOARD alive: switching is refused once stale.
        time.sleep(1.2)
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 6, 0).result == M.MAV_RESULT_DENIED
