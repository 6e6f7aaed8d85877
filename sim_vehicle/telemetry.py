"""Telemetry the autopilot sends: each message built on demand from the current state.

Split from :mod:`sim_vehicle.autopilot` (sans-IO, no clocks of its own): the vehicle's stream
scheduler asks for a message id and gets the message, or None for an id it does not send.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from sim_vehicle.flavours import Mode
from sim_vehicle.mav import Msg, euler_to_quaternion, mavlink
from sim_vehicle.px4 import extra_message

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["build_message", "current_ca", "voltage_mv"]

M = mavlink
_CELLS = 4
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_BATTERY
            | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)
_GEOFENCE_BIT = M.MAV_SYS_STATUS_GEOFENCE


def _i32(v: float) -> int:
    return int(max(-2**31, min(2**31 - 1, round(v))))


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def build_message(ap: Autopilot, msg_id: int) -> Msg | None:
    """Build telemetry message ``msg_id`` from the current state, or None if unknown."""
    s = ap.state
    n, e, d = s.pos_ned_m
    vn, ve, vd = s.vel_ned_m_s
    # what the estimate reports: its jitter on the position, the wind's push in the velocity
    n, e = n + ap.report_offset_ne_m[0], e + ap.report_offset_ne_m[1]
    vn, ve = vn + ap.report_vel_ne_m_s[0], ve + ap.report_vel_ne_m_s[1]
    tb = ap.clock.time_boot_ms
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        return ap.heartbeat()
    if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        lat, lon, alt = ap.world.ned_to_geodetic(n, e, d)
        return M.MAVLink_global_position_int_message(
            tb, _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
            _i32(ap.height_above_home_m() * 1000),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), int(s.yaw_deg * 100) % 36000)
    if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        ln, le, ld = ap.to_local_ned((n, e, d))
        return M.MAVLink_local_position_ned_message(tb, ln, le, ld, vn, ve, vd)
    if msg_id in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        roll, pitch, yaw = ap.attitude_rad()
        yr = math.radians(s.yaw_rate_deg_s)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(tb, roll, pitch, yaw, 0.0, 0.0, yr)
        q = euler_to_quaternion(roll, pitch, yaw)
        return M.MAVLink_attitude_quaternion_message(tb, *q, 0.0, 0.0, yr, [0.0] * 4)
    if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        if s.on_ground:
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif ap.mode == Mode.TAKEOFF or ap.guidance.taking_off:
            landed = M.MAV_LANDED_STATE_TAKEOFF
        elif ap.mode == Mode.LAND or (ap.mode == Mode.RTL and ap.guidance.rtl_phase == "land"):
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)
    if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
        health = _SENSORS
        if not ap.ekf_ready:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if not ap.prearm_ok():
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        present = _SENSORS | _GEOFENCE_BIT
        if ap.flavour.name == "px4":
            present &= ~M.MAV_SYS_STATUS_PREARM_CHECK  # PX4 reports pre-arm in health only
        if ap.world.inside_fence(n, e, d, ap.fence_alt_m):
            health |= _GEOFENCE_BIT
        return M.MAVLink_sys_status_message(
            present, present, health, 200, voltage_mv(ap), current_ca(ap),
            int(round(s.battery_frac * 100)), 0, 0, 0, 0, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
        frac = s.battery_frac
        charge = (M.MAV_BATTERY_CHARGE_STATE_CRITICAL if frac <= ap.p("bat_crit_frac", .07)
                  else M.MAV_BATTERY_CHARGE_STATE_LOW if frac <= ap.p("bat_low_frac", .15)
                  else M.MAV_BATTERY_CHARGE_STATE_OK)
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
            [voltage_mv(ap)] + [65535] * 9, current_ca(ap),
            int((1.0 - frac) * 5000), -1, int(round(frac * 100)), 0, charge)
    if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
        lat, lon, alt = ap.home_lla
        hx, hy, hz = ap.to_local_ned(ap.home.home_ned_m)
        return M.MAVLink_home_position_message(
            _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), hx, hy, hz,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(ap.clock.time_s * 1e6))
    if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
        lat, lon, alt = ap.world.ned_to_geodetic(n, e, d)
        fix = 3 if ap.ekf_ready else 1
        return M.MAVLink_gps_raw_int_message(
            int(ap.clock.time_s * 1e6), fix, _i32(lat * 1e7), _i32(lon * 1e7),
            _i32(alt * 1000), 80, 120, int(min(s.speed_h_m_s * 100, 65534)),
            int(s.yaw_deg * 100) % 36000, 12 if ap.ekf_ready else 3)
    if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
        lat, lon, alt = ap.world.ned_to_geodetic(n, e, d)
        return M.MAVLink_vfr_hud_message(s.speed_h_m_s, s.speed_h_m_s, int(s.yaw_deg) % 360,
                                         50 if ap.armed and ap.in_air else 0, alt, -vd)
    if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
        return M.MAVLink_system_time_message(int(time.time() * 1e6), tb)
    if msg_id == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
        flags = (0x37F & ~M.EKF_CONST_POS_MODE) | M.EKF_PRED_POS_HORIZ_ABS \
            if ap.ekf_ready else (M.EKF_ATTITUDE | M.EKF_CONST_POS_MODE)
        return M.MAVLink_ekf_status_report_message(flags, 0.05, 0.05, 0.05, 0.05, 0.0)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)
        if ap.config.autopilot == "px4":
            sw = (1 << 24) | (15 << 16) | (0 << 8) | 255
        else:
            sw = (4 << 24) | (6 << 16) | (0 << 8) | 255
        return M.MAVLink_autopilot_version_message(
            caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5EED0000 + ap.sysid,
            [0] * 18)
    if ap.flavour.name == "px4":
        return extra_message(msg_id, ap.events, ap.clock.time_s, ap.counters.commands_accepted)
    return None


def voltage_mv(ap: Autopilot) -> int:
    return int((3.5 + 0.7 * ap.state.battery_frac) * 1000 * _CELLS)

def current_ca(ap: Autopilot) -> int:
    return 1500 if ap.armed else 50
