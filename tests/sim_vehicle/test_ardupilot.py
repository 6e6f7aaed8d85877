"""The ArduPilot flavour flown through GUIDED by a pymavlink ground station, traps included."""

from __future__ import annotations

import math

from sim_vehicle.mav import mavlink as M
from tests.sim_vehicle.helpers import Gcs, sim_thread, wait_until

STREAMS = (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
           M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
           M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_SYSTEM_TIME)
EKF_READY = M.EKF_POS_HORIZ_ABS | M.EKF_PRED_POS_HORIZ_ABS


def set_mode(gcs: Gcs, mode: int) -> object:
    # The SET_MODE message, as pymavlink's set_mode_apm sends it.
    gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
    return gcs.recv("COMMAND_ACK", 3.0, cond=lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)


def test_guided_flight_with_ardupilot_traps(gcs: Gcs, gcs_port: int) -> None:
    # EKF ready after 20 sim-s (2 s of wall at 10x) leaves time to meet the trap.
    with sim_thread(out_port=gcs_port, speedup=10.0, autopilot="ardupilot",
                    ekf_ready_s=20.0) as st:
        hb = gcs.recv("HEARTBEAT", 5.0, src_comp=1)
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
        # ArduPilot streams nothing unasked.
        assert gcs.recv(["GLOBAL_POSITION_INT", "SYS_STATUS", "LOCAL_POSITION_NED"], 0.5) is None
        # GUIDED right after boot does not stick (EKF not ready).
        ack = set_mode(gcs, 4)
        assert ack is not None and ack.result == M.MAV_RESULT_FAILED
        for msg_id in STREAMS:
            assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000).result == 0
        ekf = gcs.recv("EKF_STATUS_REPORT", 10.0,
                       cond=lambda m: m.flags & EKF_READY == EKF_READY
                       and not m.flags & M.EKF_CONST_POS_MODE)
        assert ekf is not None
        assert gcs.recv("GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type >= 3) is not None
        assert set_mode(gcs, 4).result == 0
        assert gcs.recv("HEARTBEAT", 3.0, src_comp=1, cond=lambda m: m.custom_mode == 4)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0).result == 0
        lp = gcs.recv("LOCAL_POSITION_NED", 15.0, cond=lambda m: m.z < -3.8)
        assert lp is not None
        for _ in range(100):  # a short stream of position targets, as GUIDED expects
            gcs.mav.set_position_target_local_ned_send(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0xDF8, 5.0, -3.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)
            lp = gcs.recv("LOCAL_POSITION_NED", 0.2)
            if lp is not None and math.dist((lp.x, lp.y, lp.z), (5.0, -3.0, -4.0)) < 0.3:
                break
        assert lp is not None and math.dist((lp.x, lp.y, lp.z), (5.0, -3.0, -4.0)) < 0.3
        assert set_mode(gcs, 9).result == 0  # LAND
        hb = gcs.recv("HEARTBEAT", 20.0, src_comp=1,
                      cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.custom_mode == 9
        assert st.vehicle.autopilot.counters.setpoints_accepted > 0


def test_ardupilot_disarms_itself_without_takeoff(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0, autopilot="ardupilot",
                    ekf_ready_s=0.5):
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        assert wait_until(lambda: gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == 0, 5.0,
                          step_s=0.1)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.recv("HEARTBEAT", 2.0, src_comp=1,
                        cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        # 10 sim-seconds later (0.5 s of wall at 20x) it disarms on its own.
        hb = gcs.recv("HEARTBEAT", 5.0, src_comp=1,
                      cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None
        txt = gcs.recv("STATUSTEXT", 2.0)
        assert txt is None or "isarm" in txt.text
