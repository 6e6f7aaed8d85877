"""The autopilot's parameter, mission, stream-request and FTP protocols (sans-IO).

Split from :mod:`sim_vehicle.autopilot`: each function takes the autopilot and a decoded
message and returns the replies. Missions are empty but valid (the agent flies offboard);
MAVLink FTP is NAKed at once so ground stations fall back to the PARAM protocol.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim_vehicle.mav import Msg, mavlink

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["ftp_nak", "on_mission", "on_param", "on_request_data_stream", "param_name"]

M = mavlink


def on_param(ap: Autopilot, m: Msg) -> list[Msg]:
    t = m.get_msgId()
    if t == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
        return [ap.params.param_value_msg(s.name) for s in ap.params.specs]
    if t == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
        name: str | None = param_name(m.param_id)
        if int(m.param_index) >= 0:
            name = ap.params.name_at(int(m.param_index))
        if name is None or ap.params.index_of(name) is None:
            return []  # PX4 and ArduPilot stay silent about unknown parameters
        return [ap.params.param_value_msg(name)]
    name = param_name(m.param_id)
    if ap.params.index_of(name) is None:
        ap.counters.params_rejected += 1
        return []
    value = ap.params.decode_value(name, float(m.param_value), int(m.param_type))
    if not ap.params.set(name, value):
        ap.counters.params_rejected += 1
    ap.params_changed()
    return [ap.params.param_value_msg(name)]  # echo the value now in force

def on_mission(m: Msg, src_sys: int, src_comp: int) -> list[Msg]:
    t = m.get_msgId()
    mtype = int(getattr(m, "mission_type", 0))
    if mtype not in (0, 1, 2):
        return [M.MAVLink_mission_ack_message(src_sys, src_comp,
                                              M.MAV_MISSION_UNSUPPORTED, mtype)]
    if t == M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
        return [M.MAVLink_mission_count_message(src_sys, src_comp, 0, mtype)]
    if t == M.MAVLINK_MSG_ID_MISSION_COUNT:
        result = M.MAV_MISSION_ACCEPTED if int(m.count) == 0 else M.MAV_MISSION_UNSUPPORTED
        return [M.MAVLink_mission_ack_message(src_sys, src_comp, result, mtype)]
    if t == M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
        return [M.MAVLink_mission_ack_message(src_sys, src_comp, M.MAV_MISSION_ACCEPTED,
                                              mtype)]
    return [M.MAVLink_mission_ack_message(src_sys, src_comp,
                                          M.MAV_MISSION_INVALID_SEQUENCE, mtype)]

def on_request_data_stream(ap: Autopilot, m: Msg) -> None:
    groups = {
        M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS,
                                            M.MAVLINK_MSG_ID_GPS_RAW_INT),
        M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                     M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
        M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
        M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
        M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                                   M.MAVLINK_MSG_ID_BATTERY_STATUS,
                                   M.MAVLINK_MSG_ID_SYSTEM_TIME),
    }
    sid, rate, start = int(m.req_stream_id), int(m.req_message_rate), int(m.start_stop)
    ids: tuple[int, ...] = ()
    if sid == M.MAV_DATA_STREAM_ALL:
        ids = tuple(i for g in groups.values() for i in g)
    else:
        ids = groups.get(sid, ())
    for i in ids:
        ap.requested_intervals[i] = (1e6 / rate) if (start and rate > 0) else -1.0


def param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


_FTP_NAK = 129
_FTP_ERR_UNKNOWN_COMMAND = 7


def ftp_nak(m: Msg, src_sys: int, src_comp: int) -> Msg:
    """No MAVLink FTP here: NAK every request at once, so ground stations (MAVProxy, QGC) fall
    back to the PARAM protocol without waiting for their FTP timeouts."""
    req = bytes(m.payload)
    seq = int.from_bytes(req[0:2], "little") if len(req) >= 2 else 0
    session = req[2] if len(req) > 2 else 0
    req_opcode = req[3] if len(req) > 3 else 0
    payload = bytearray(251)
    payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
    payload[2] = session
    payload[3] = _FTP_NAK
    payload[4] = 1  # size of the data: one error byte
    payload[5] = req_opcode
    payload[12] = _FTP_ERR_UNKNOWN_COMMAND
    return M.MAVLink_file_transfer_protocol_message(0, src_sys, src_comp, list(payload))
