"""pymavlink as a ground station against the PX4 flavour: discovery, streams, parameters,
missions, modes, arm/takeoff/land."""

from __future__ import annotations

import math
import struct

from sim_vehicle.mav import mavlink as M
from tests.sim_vehicle.helpers import Gcs, sim_thread, wait_until

NAN = float("nan")


def px4_mode(hb: object) -> tuple[int, int]:
    cm = int(hb.custom_mode)  # type: ignore[attr-defined]
    return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF


def test_ground_station_session(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0) as st:
        hb = gcs.recv("HEARTBEAT", 5.0, src_comp=1)
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        cam = gcs.recv("HEARTBEAT", 5.0, src_comp=100)
        assert cam.type == M.MAV_TYPE_CAMERA and cam.autopilot == M.MAV_AUTOPILOT_INVALID
        # PX4 pushes the streams a ground station needs, unasked.
        seen: set[str] = set()
        want = {"SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE",
                "BATTERY_STATUS", "HOME_POSITION", "ATTITUDE", "ATTITUDE_QUATERNION"}
        assert wait_until(lambda: bool(seen.update(
            [m.get_type() for m in [gcs.conn.recv_match(blocking=True, timeout=0.05)] if m])
        ) or want <= seen, 5.0)

        # REQUEST_MESSAGE answers from the commanded component.
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ver = gcs.recv("AUTOPILOT_VERSION", 3.0)
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_CAMERA_INFORMATION,
                          comp=100)
        assert ack.result == 0 and ack.get_srcComponent() == 100
        info = gcs.recv("CAMERA_INFORMATION", 3.0)
        assert info.resolution_h == 25 and info.focal_length > 5.0

        # SET_MESSAGE_INTERVAL -1 turns a stream off.
        ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)
        assert ack.result == 0
        gcs.recv("HEARTBEAT", 1.0)
        assert gcs.recv("VFR_HUD", 1.5) is None

        # Parameters: the whole list, then a set echoed with the new value.
        gcs.mav.param_request_list_send(1, 1)
        names: dict[int, str] = {}
        total = None
        for _ in range(200):
            pv = gcs.recv("PARAM_VALUE", 2.0)
            if pv is None:
                break
            names[pv.param_index] = pv.param_id
            total = pv.param_count
            if len(names) == total:
                break
        assert total and len(names) == total and "MIS_TAKEOFF_ALT" in names.values()
        gcs.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32)
        pv = gcs.recv("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert pv.param_value == 3.0
        gcs.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
        pv = gcs.recv("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "COM_OBL_RC_ACT")
        assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 3

        # Missions and fences: empty but valid.
        for mtype in (0, 1, 2):
            gcs.mav.mission_request_list_send(1, 1, mtype)
            mc = gcs.recv("MISSION_COUNT", 3.0, cond=lambda m, t=mtype: m.mission_type == t)
            assert mc.count == 0

        # On the ground PX4 takes Position (as real PX4 SIH does) but cannot arm there
        # without RC; from Hold it arms.
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 3, 0).result == 0
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            M.MAV_RESULT_TEMPORARILY_REJECTED
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 129, 4, 3).result == 0

        # Arm, take off (NaN -> MIS_TAKEOFF_ALT = 3 m), land, auto-disarm.
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        hb = gcs.recv("HEARTBEAT", 2.0, src_comp=1)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7).result == 0
        hold = gcs.recv("HEARTBEAT", 10.0, src_comp=1,
                        cond=lambda m: px4_mode(m) == (4, 3))  # back to Hold at altitude
        assert hold is not None
        gp = gcs.recv("GLOBAL_POSITION_INT", 3.0, cond=lambda m: m.relative_alt > 2800)
        assert gp is not None and abs(gp.relative_alt - 3000) < 200
        assert gcs.command(M.MAV_CMD_NAV_LAND, *[NAN] * 7).result == 0
        es = gcs.recv("EXTENDED_SYS_STATE", 10.0,
                      cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        assert es is not None
        hb = gcs.recv("HEARTBEAT", 10.0, src_comp=1,
                      cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None
        assert st.vehicle.autopilot.counters.setpoints_rejected == 0
        assert st.sim.links[0].handler_errors == 0
        assert math.isfinite(st.vehicle.autopilot.state.pos_ned_m[0])
