"""What a message to the autopilot does: routing, commands and their acknowledgements (sans-IO).

Split from :mod:`sim_vehicle.autopilot` (whose :meth:`~sim_vehicle.autopilot.Autopilot.handle`
calls :func:`handle`): a message addressed to another system is counted and dropped;
setpoints go to :mod:`sim_vehicle.setpoints`, parameters, missions, stream requests and FTP to
:mod:`sim_vehicle.protocol`, fence missions to the geofence; COMMAND_LONG/INT and SET_MODE are
answered here - arming checks, takeoff, land, RTL, mode requests, reposition, speed, message
requests and intervals - with a HEARTBEAT first whenever the mode or arming changed, then the
COMMAND_ACK. Broadcast camera commands are left to the camera.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sim_vehicle import protocol
from sim_vehicle.failsafes import Action
from sim_vehicle.flavours import Mode
from sim_vehicle.mav import COMPID_AUTOPILOT, Msg, mavlink
from sim_vehicle.setpoints import Setpoint

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["handle"]

M = mavlink
_CAMERA_MSGS = frozenset({259, 260, 261, 262, 263, 269, 270, 271})
_CAMERA_CMDS = frozenset({M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE,
                          M.MAV_CMD_REQUEST_CAMERA_INFORMATION,
                          M.MAV_CMD_REQUEST_CAMERA_SETTINGS,
                          M.MAV_CMD_REQUEST_STORAGE_INFORMATION,
                          M.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS,
                          M.MAV_CMD_SET_CAMERA_MODE, M.MAV_CMD_VIDEO_START_CAPTURE,
                          M.MAV_CMD_VIDEO_STOP_CAPTURE})
_FORCE_DISARM = 21196
_MISSION_MSGS = frozenset({M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_COUNT,
                           M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                           M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                           M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ACK})


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


def handle(ap: Autopilot, msg: Msg, src_sys: int, src_comp: int) -> list[Msg]:
    """React to one message; returns the replies (component 1) for the sender's link."""
    t = msg.get_msgId()
    tgt_sys = getattr(msg, "target_system", None)
    if tgt_sys is not None and tgt_sys not in (0, ap.sysid):
        ap.counters.wrong_target += 1
        return []
    tgt_comp = getattr(msg, "target_component", 0)
    if t in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
        if tgt_comp not in (0, COMPID_AUTOPILOT):
            return []
        return _on_command(ap, msg, src_sys, src_comp, tgt_comp)
    if t == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
        ap.setpoints.on_local(ap, msg)
    elif t == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
        ap.setpoints.on_global(ap, msg)
    elif t == M.MAVLINK_MSG_ID_SET_MODE:
        return _on_set_mode_msg(ap, msg, src_sys, src_comp)
    elif t in (M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
               M.MAVLINK_MSG_ID_PARAM_SET):
        if tgt_comp not in (0, COMPID_AUTOPILOT):
            return []
        return protocol.on_param(ap, msg)
    elif (t in _MISSION_MSGS
          and int(getattr(msg, "mission_type", 0)) == M.MAV_MISSION_TYPE_FENCE):
        if tgt_comp not in (0, COMPID_AUTOPILOT):
            return []
        return ap.fence.on_message(msg, src_sys, src_comp)
    elif t in (M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_COUNT,
               M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
               M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT):
        if tgt_comp not in (0, COMPID_AUTOPILOT):
            return []
        return protocol.on_mission(msg, src_sys, src_comp)
    elif t == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
        protocol.on_request_data_stream(ap, msg)
    elif t == M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL and tgt_comp in (0, COMPID_AUTOPILOT):
        return [protocol.ftp_nak(msg, src_sys, src_comp)]
    return []


def _ack(ap: Autopilot, command: int, result: int, src_sys: int, src_comp: int) -> Msg:
    if result == M.MAV_RESULT_ACCEPTED:
        ap.counters.commands_accepted += 1
    elif result == M.MAV_RESULT_UNSUPPORTED:
        ap.counters.commands_unsupported += 1
    elif result != M.MAV_RESULT_IN_PROGRESS:
        ap.counters.commands_denied += 1
    return M.MAVLink_command_ack_message(command, result, 0, 0, src_sys, src_comp)


def _on_command(ap: Autopilot, m: Msg, src_sys: int, src_comp: int, tgt_comp: int) -> list[Msg]:
    is_int = m.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_INT
    cmd = int(m.command)
    params = [float(m.param1), float(m.param2), float(m.param3), float(m.param4)]
    if is_int:
        p5, p6, p7 = float(m.x), float(m.y), float(m.z)
    else:
        p5, p6, p7 = float(m.param5), float(m.param6), float(m.param7)
    params += [p5, p6, p7]
    if tgt_comp == 0 and (cmd in _CAMERA_CMDS or (
            cmd == M.MAV_CMD_REQUEST_MESSAGE and _finite(params[0])
            and int(params[0]) in _CAMERA_MSGS)):
        return []  # broadcast camera requests are the camera's to answer
    modes_before, armed_before = ap.mode_changes, ap.armed
    result, extra = _execute(ap, cmd, params, is_int, m)
    if ap.mode_changes != modes_before:
        ap.user_mode()
    replies: list[Msg] = []
    if ap.mode_changes != modes_before or ap.armed != armed_before:
        replies.append(ap.heartbeat())  # state first, so client caches are fresh
    replies.append(_ack(ap, cmd, result, src_sys, src_comp))
    if cmd == M.MAV_CMD_DO_SET_MODE and "double-ack" in ap.quirks:
        # PX4 main acknowledges DO_SET_MODE twice (seen on every one in SIH).
        replies.append(M.MAVLink_command_ack_message(cmd, result, 0, 0, src_sys, src_comp))
    replies.extend(extra)
    return replies


def _execute(ap: Autopilot, cmd: int, p: list[float], is_int: bool, m: Msg
             ) -> tuple[int, list[Msg]]:
    ok, refuse = M.MAV_RESULT_ACCEPTED, ap.flavour.refuse_result
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
        if not math.isfinite(p[0]):
            return M.MAV_RESULT_DENIED, []
        if p[0] >= 0.5:
            return _arm(ap), []
        return _disarm(ap, force=_finite(p[1]) and int(p[1]) == _FORCE_DISARM), []
    if cmd == M.MAV_CMD_NAV_TAKEOFF:
        return _takeoff(ap, p[6]), []
    if cmd == M.MAV_CMD_NAV_LAND:
        if not ap.armed:
            return refuse, []
        ap.set_mode(Mode.LAND)
        return ok, []
    if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return _request_mode(ap, Mode.RTL), []
    if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
        return _request_mode(ap, Mode.HOLD), []
    if cmd == M.MAV_CMD_DO_SET_MODE:
        if not (math.isfinite(p[0]) and int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return refuse, []
        mode = ap.flavour.decode_mode(p[1], p[2] if ap.flavour.name == "px4" else 0)
        if mode is None:
            return refuse, []
        return _request_mode(ap, mode), []
    if cmd == M.MAV_CMD_DO_REPOSITION:
        return _reposition(ap, p, is_int, m), []
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        if not (math.isfinite(p[1])):
            return M.MAV_RESULT_DENIED, []
        ap.guidance.speed_limit_m_s = None if p[1] <= 0 else min(p[1], 50.0)
        return ok, []
    if cmd == M.MAV_CMD_REQUEST_MESSAGE:
        if not math.isfinite(p[0]):
            return M.MAV_RESULT_DENIED, []
        msg = ap.message(int(p[0]))
        return (ok, [msg]) if msg is not None else (M.MAV_RESULT_UNSUPPORTED, [])
    if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return ok, [ap.message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)]
    if cmd == M.MAV_CMD_GET_HOME_POSITION:
        return ok, [ap.message(M.MAVLINK_MSG_ID_HOME_POSITION)]
    if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
        if not (_finite(p[0], p[1]) and 0 <= p[0] < 2**24):
            return M.MAV_RESULT_DENIED, []
        if ap.message(int(p[0])) is None:
            return M.MAV_RESULT_UNSUPPORTED, []
        ap.requested_intervals[int(p[0])] = p[1]
        return ok, []
    return M.MAV_RESULT_UNSUPPORTED, []


def _arm(ap: Autopilot) -> int:
    if ap.armed:
        return M.MAV_RESULT_ACCEPTED
    refuse = ap.flavour.refuse_result
    if not ap.ekf_ready:
        ap.text(M.MAV_SEVERITY_CRITICAL, "Arming denied: position estimate not ready")
        return M.MAV_RESULT_TEMPORARILY_REJECTED if ap.flavour.name == "px4" else refuse
    if ap.state.battery_frac <= ap.p("bat_low_frac", 0.15):
        ap.text(M.MAV_SEVERITY_CRITICAL, "Arming denied: battery low")
        return refuse
    if not ap.fence.inside(*ap.state.pos_ned_m, ap.fence_alt_m):
        ap.text(M.MAV_SEVERITY_CRITICAL, "Arming denied: outside geofence")
        return refuse
    if ap.mode == Mode.MANUAL and ap.flavour.name == "px4":
        # PX4 without RC: a manual mode fails the health checks; Hold/Loiter arms.
        text = "Arming denied: Resolve system health failures first\t"  # PX4's own tab
        ap.text(M.MAV_SEVERITY_CRITICAL, text)
        ap.outbox.append(ap.events.event("commander_arm_denied_resolve_failures",
                                         ap.clock.time_boot_ms))
        return M.MAV_RESULT_TEMPORARILY_REJECTED
    if ap.mode in (Mode.LAND, Mode.RTL):
        ap.text(M.MAV_SEVERITY_CRITICAL, "Arming denied: mode not armable")
        return refuse
    ap.armed = True
    if ap.home.on_arm():
        ap.outbox.append(ap.message(M.MAVLINK_MSG_ID_HOME_POSITION))
    ap.guidance.ground_since_s = ap.clock.time_s
    ap.failsafes.armed()
    s = ap.state
    ap.guidance.hold_ned_m = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
    ap.guidance.hold_yaw_deg = s.yaw_deg
    return M.MAV_RESULT_ACCEPTED


def _disarm(ap: Autopilot, *, force: bool) -> int:
    if not ap.armed:
        return M.MAV_RESULT_ACCEPTED
    if ap.in_air and not force:
        ap.text(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
        return ap.flavour.refuse_result
    ap.disarm("Disarmed by external command" if ap.flavour.name == "px4"
              else "Disarming motors")
    return M.MAV_RESULT_ACCEPTED


def _takeoff(ap: Autopilot, p7: float) -> int:
    refuse = ap.flavour.refuse_result
    if not ap.armed:
        return refuse
    if ap.flavour.takeoff_in_mode is not None and ap.mode != ap.flavour.takeoff_in_mode:
        ap.text(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: switch to GUIDED first")
        return refuse
    if math.isfinite(p7):
        alt = p7 - ap.world.home[2] if ap.flavour.takeoff_alt_amsl else p7
    else:
        alt = math.nan
    if not (math.isfinite(alt) and alt >= 0.5):
        alt = ap.p("takeoff_alt_m", 2.5)
        if not alt >= 0.5:
            return refuse
    if alt >= ap.fence_alt_m:
        ap.text(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: above the fence")
        return refuse
    s = ap.state
    ap.guidance.takeoff_down_m = -alt
    if ap.flavour.takeoff_in_mode is None:
        ap.set_mode(Mode.TAKEOFF)
        ap.guidance.hold_ned_m = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
    else:
        if ap.in_air:
            return refuse  # ArduPilot: takeoff only from the ground
        ap.guidance.taking_off = True
        ap.guidance.ground_since_s = ap.clock.time_s  # spooling up: DISARM_DELAY starts again
        ap.guidance.liftoff_s = ap.clock.time_s + ap.p("spool_s", 0.5) + (
            ap.p("tkoff_slew_s", 2.0) * ap.p("thst_hover", 0.35))
        ap.setpoint = Setpoint((s.pos_ned_m[0], s.pos_ned_m[1], -alt), None, None, math.inf)
    return M.MAV_RESULT_ACCEPTED


def _request_mode(ap: Autopilot, mode: Mode) -> int:
    refuse = ap.flavour.refuse_result
    if mode == ap.mode:
        return M.MAV_RESULT_ACCEPTED
    px4 = ap.flavour.name == "px4"
    if mode == Mode.MANUAL:
        if px4 and ap.armed:
            ap.text(M.MAV_SEVERITY_CRITICAL, "Mode denied: no RC")
            return refuse  # on the ground PX4 takes Position/Manual (and cannot arm there)
        if ap.in_air:
            # STABILIZE without RC: the RC failsafe lands at once.
            ap.failsafes.fire(ap, Action.LAND, "no_rc")
            return M.MAV_RESULT_ACCEPTED
    if mode == Mode.OFFBOARD:
        if px4:
            sp = ap.setpoint
            if sp is None or ap.wall.now() - sp.wall_s > ap.p("of_loss_t_s", 1.0):
                ap.text(M.MAV_SEVERITY_CRITICAL, "Offboard denied: no setpoints")
                return refuse
        elif not ap.ekf_ready:
            ap.text(M.MAV_SEVERITY_CRITICAL, "Mode change failed: requires position")
            return refuse
    if mode in (Mode.HOLD, Mode.RTL, Mode.LAND, Mode.TAKEOFF) and not ap.ekf_ready:
        return refuse
    if mode in (Mode.RTL, Mode.LAND) and not ap.armed:
        return refuse
    if mode == Mode.TAKEOFF:
        if not ap.armed:
            return refuse
        ap.guidance.takeoff_down_m = -ap.p("takeoff_alt_m", 2.5)
    ap.set_mode(mode)
    return M.MAV_RESULT_ACCEPTED


def _reposition(ap: Autopilot, p: list[float], is_int: bool, m: Msg) -> int:
    refuse = ap.flavour.refuse_result
    if not (ap.armed and ap.in_air):
        return refuse
    n0, e0, d0 = ap.state.pos_ned_m
    lat0, lon0, alt0 = ap.world.ned_to_geodetic(n0, e0, d0)
    if is_int:
        x, y = int(m.x), int(m.y)
        lat = lat0 if x in (0, 2**31 - 1) else x / 1e7
        lon = lon0 if y in (0, 2**31 - 1) else y / 1e7
        frame = int(m.frame)
    else:
        lat = p[4] if math.isfinite(p[4]) else lat0
        lon = p[5] if math.isfinite(p[5]) else lon0
        frame = M.MAV_FRAME_GLOBAL
    z = p[6]
    if not math.isfinite(z):
        alt = alt0
    elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        alt = ap.home_lla[2] + z
    else:
        alt = z
    if not (_finite(lat, lon, alt) and abs(lat) <= 90 and abs(lon) <= 180):
        ap.setpoints.reject("nonfinite")
        return M.MAV_RESULT_DENIED
    target = ap.world.geodetic_to_ned(lat, lon, alt)
    if not ap.fence.inside(*target, ap.fence_alt_m):
        ap.setpoints.reject("fence")
        return M.MAV_RESULT_DENIED
    speed = p[0]
    if math.isfinite(speed) and speed > 0:
        ap.guidance.speed_limit_m_s = speed
    ap.set_mode(Mode.HOLD)
    ap.guidance.hold_ned_m = (target[0], target[1], min(target[2], 0.0))
    if math.isfinite(p[3]):
        ap.guidance.hold_yaw_deg = math.degrees(p[3]) % 360.0
    return M.MAV_RESULT_ACCEPTED


def _on_set_mode_msg(ap: Autopilot, m: Msg, src_sys: int, src_comp: int) -> list[Msg]:
    # The SET_MODE message (pymavlink's set_mode for ArduPilot): custom_mode carries it all.
    before = ap.mode_changes
    if not int(m.base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        result = ap.flavour.refuse_result
    else:
        cm = int(m.custom_mode)
        if ap.flavour.name == "px4":
            mode = ap.flavour.decode_mode((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        else:
            mode = ap.flavour.decode_mode(cm, 0)
        result = (_request_mode(ap, mode) if mode is not None
                  else ap.flavour.refuse_result)
    if ap.mode_changes != before:
        ap.user_mode()
    out = [ap.heartbeat()] if ap.mode_changes != before else []
    return [*out, _ack(ap, M.MAVLINK_MSG_ID_SET_MODE, result, src_sys, src_comp)]
