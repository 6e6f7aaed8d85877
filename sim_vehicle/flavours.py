"""Autopilot flavours: what differs between PX4 and ArduPilot Copter as seen over MAVLink.

A flavour maps the simulator's internal :class:`Mode` to and from the wire (heartbeat
``custom_mode``, DO_SET_MODE parameters), names the parameters, and says which streams are
pushed unasked (PX4: all a ground station needs; ArduPilot: none until requested).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from sim_vehicle.mav import mavlink
from sim_vehicle.params import INT32, ParamSpec
from sim_vehicle.px4 import EXTRA_STREAMS_HZ

__all__ = ["ARDUPILOT", "PX4", "Flavour", "Mode", "flavour_for"]


class Mode(enum.Enum):
    """Internal flight modes (flavour-independent)."""

    MANUAL = "manual"
    """PX4 manual modes (refused: no RC) / ArduPilot STABILIZE (idle on the ground)."""
    HOLD = "hold"
    """PX4 AUTO_LOITER (Hold) / ArduPilot LOITER: keep a position."""
    TAKEOFF = "takeoff"
    """PX4 AUTO_TAKEOFF. ArduPilot takes off inside GUIDED and never reports this mode."""
    LAND = "land"
    """Descend where we are and disarm on the ground."""
    RTL = "rtl"
    """Climb to the return altitude, fly home, land."""
    OFFBOARD = "offboard"
    """PX4 OFFBOARD / ArduPilot GUIDED: follow external setpoints."""


# PX4 custom mode: main mode in bits 16..23, sub mode in bits 24..31.
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL, PX4_SUB_LAND = 2, 3, 4, 5, 6

APM_STABILIZE, APM_ALT_HOLD, APM_GUIDED, APM_LOITER, APM_RTL, APM_LAND = 0, 2, 4, 5, 6, 9
APM_POSHOLD, APM_BRAKE = 16, 17

# Streams as message id -> rate in Hz (sim time; the vehicle caps the wall rate).
_PX4_STREAMS: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    **EXTRA_STREAMS_HZ,
}


def _p(name: str, default: float, key: str | None = None, *, lo: float = -math.inf,
       hi: float = math.inf, scale: float = 1.0, integer: bool = False,
       readonly: bool = False) -> ParamSpec:
    return ParamSpec(name=name, default=default, key=key, min=lo, max=hi, scale=scale,
                     type=INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32,
                     readonly=readonly)


def _px4_params() -> list[ParamSpec]:
    return [
        _p("MIS_TAKEOFF_ALT", 2.5, "takeoff_alt_m", lo=0.5, hi=100.0),
        _p("RTL_RETURN_ALT", 10.0, "rtl_alt_m", lo=1.0, hi=150.0),
        _p("COM_OF_LOSS_T", 1.0, "of_loss_t_s", lo=0.2, hi=60.0),
        # 0..2 (position/altitude/manual) need sticks we do not have: they hold, like 5.
        _p("COM_OBL_RC_ACT", 3, "obl_action", lo=0, hi=5, integer=True),
        _p("COM_FAIL_ACT_T", 2.0, "fail_act_t_s", lo=0.0, hi=25.0),
        _p("GF_ACTION", 3, "gf_action", lo=0, hi=5, integer=True),
        _p("GF_MAX_VER_DIST", 20.0, "gf_max_alt_m", lo=1.0, hi=1000.0),
        _p("BAT_LOW_THR", 0.15, "bat_low_frac", lo=0.01, hi=0.9),
        _p("BAT_CRIT_THR", 0.07, "bat_crit_frac", lo=0.01, hi=0.9),
        _p("COM_DISARM_LAND", 2.0, "disarm_land_s", lo=0.0, hi=20.0),
        _p("COM_DISARM_PRFLT", 10.0, "disarm_prflt_s", lo=0.0, hi=60.0),
        _p("MPC_XY_VEL_MAX", 8.0, "xy_vel_max_m_s", lo=0.5, hi=20.0),
        _p("MPC_Z_VEL_MAX_UP", 3.0, "z_vel_up_m_s", lo=0.5, hi=8.0),
        _p("MPC_Z_VEL_MAX_DN", 1.5, "z_vel_dn_m_s", lo=0.5, hi=4.0),
        _p("MPC_LAND_SPEED", 0.7, "land_speed_m_s", lo=0.2, hi=4.0),
        _p("MPC_ACC_HOR", 4.0, "acc_m_s2", lo=0.5, hi=15.0),
        _p("NAV_ACC_RAD", 1.0, "acc_rad_m", lo=0.05, hi=20.0),
        _p("SIM_BAT_DRAIN", 1.0 / 1200.0, "bat_drain_frac_s", lo=0.0, hi=1.0),
        # seconds disarmed on the ground before the battery is swapped for a full one (0: never)
        _p("SIM_BAT_SWAP_S", 0.0, "bat_swap_s", lo=0.0, hi=3600.0),
        _p("CAL_ACC0_ID", 1310988, integer=True, readonly=True),
        _p("CAL_GYRO0_ID", 1310988, integer=True, readonly=True),
        _p("CAL_MAG0_ID", 197388, integer=True, readonly=True),
        _p("SYS_HITL", 0, integer=True, readonly=True),
        _p("MAV_SYS_ID", 1, "sysid", integer=True, readonly=True, lo=1, hi=254),
    ]


def _apm_params() -> list[ParamSpec]:
    return [
        _p("PILOT_TKOFF_ALT", 250.0, "takeoff_alt_m", lo=0.0, hi=1000.0, scale=0.01),
        _p("RTL_ALT", 1000.0, "rtl_alt_m", lo=100.0, hi=8000.0, scale=0.01),
        _p("GUID_TIMEOUT", 3.0, "of_loss_t_s", lo=0.1, hi=5.0),
        _p("FENCE_ENABLE", 1, integer=True, lo=0, hi=1, key="fence_enable"),
        # FENCE_ACTION 1 = RTL (or land), 3 = always land, 0 = report only.
        _p("FENCE_ACTION", 1, "apm_fence_action", lo=0, hi=5, integer=True),
        _p("FENCE_ALT_MAX", 20.0, "gf_max_alt_m", lo=1.0, hi=1000.0),
        _p("BATT_LOW_PCT", 15.0, "bat_low_frac", lo=1.0, hi=90.0, scale=0.01),
        _p("BATT_CRT_PCT", 7.0, "bat_crit_frac", lo=1.0, hi=90.0, scale=0.01),
        _p("DISARM_DELAY", 10, "disarm_prflt_s", lo=0, hi=127, integer=True),
        # A GUIDED take-off stays landed while the motors spool up and the throttle slews
        # toward hover: MOT_SPOOL_TIME + TKOFF_SLEW_TIME x MOT_THST_HOVER (1.2 s by default).
        _p("MOT_SPOOL_TIME", 0.5, "spool_s", lo=0.05, hi=2.0),
        _p("TKOFF_SLEW_TIME", 2.0, "tkoff_slew_s", lo=0.25, hi=5.0),
        _p("MOT_THST_HOVER", 0.35, "thst_hover", lo=0.125, hi=0.6875),
        _p("WPNAV_SPEED", 800.0, "xy_vel_max_m_s", lo=50.0, hi=2000.0, scale=0.01),
        _p("WPNAV_SPEED_UP", 300.0, "z_vel_up_m_s", lo=50.0, hi=1000.0, scale=0.01),
        _p("WPNAV_SPEED_DN", 150.0, "z_vel_dn_m_s", lo=50.0, hi=500.0, scale=0.01),
        _p("LAND_SPEED", 70.0, "land_speed_m_s", lo=30.0, hi=200.0, scale=0.01),
        _p("WPNAV_ACCEL", 400.0, "acc_m_s2", lo=50.0, hi=1500.0, scale=0.01),
        _p("WPNAV_RADIUS", 100.0, "acc_rad_m", lo=5.0, hi=1000.0, scale=0.01),
        _p("SIM_BAT_DRAIN", 1.0 / 1200.0, "bat_drain_frac_s", lo=0.0, hi=1.0),
        # seconds disarmed on the ground before the battery is swapped for a full one (0: never)
        _p("SIM_BAT_SWAP_S", 0.0, "bat_swap_s", lo=0.0, hi=3600.0),
        _p("SYSID_THISMAV", 1, "sysid", integer=True, readonly=True, lo=1, hi=254),
    ]


@dataclass(frozen=True, kw_only=True)
class Flavour:
    """What one autopilot family looks like on the wire."""

    name: str
    """``px4`` or ``ardupilot``."""
    mav_autopilot: int
    """HEARTBEAT.autopilot."""
    boot_mode: Mode
    """Mode at boot."""
    ekf_ready_s: float
    """Default sim seconds until the position estimate is good."""
    default_streams: dict[int, float] = field(default_factory=dict)
    """Streams pushed unasked, message id -> Hz."""
    bytewise_int_params: bool = False
    """INT32 parameters sent bytewise in the float (PX4) or cast (ArduPilot)."""
    offboard_needs_setpoint: bool = True
    """PX4 refuses OFFBOARD without a recent setpoint; ArduPilot's GUIDED does not."""
    takeoff_in_mode: Mode | None = None
    """Mode NAV_TAKEOFF requires (ArduPilot: GUIDED), or None (PX4 switches to TAKEOFF)."""
    takeoff_alt_amsl: bool = True
    """NAV_TAKEOFF param7 is AMSL (PX4) or relative to home (ArduPilot)."""
    refuse_result: int = mavlink.MAV_RESULT_DENIED
    """Result of a refused mode change or arm (PX4 DENIED, ArduPilot FAILED)."""

    def params(self) -> list[ParamSpec]:
        return _px4_params() if self.name == "px4" else _apm_params()

    def custom_mode(self, mode: Mode) -> int:
        if self.name == "px4":
            main, sub = {
                Mode.MANUAL: (PX4_MAIN_POSCTL, 0),  # PX4 boots in Position without RC
                Mode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_LOITER),
                Mode.TAKEOFF: (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
                Mode.LAND: (PX4_MAIN_AUTO, PX4_SUB_LAND),
                Mode.RTL: (PX4_MAIN_AUTO, PX4_SUB_RTL),
                Mode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
            }[mode]
            return (main << 16) | (sub << 24)
        return {
            Mode.MANUAL: APM_STABILIZE, Mode.HOLD: APM_LOITER, Mode.TAKEOFF: APM_GUIDED,
            Mode.LAND: APM_LAND, Mode.RTL: APM_RTL, Mode.OFFBOARD: APM_GUIDED,
        }[mode]

    def mode_name(self, mode: Mode) -> str:
        if self.name == "px4":
            return {Mode.MANUAL: "MANUAL", Mode.HOLD: "HOLD", Mode.TAKEOFF: "TAKEOFF",
                    Mode.LAND: "LAND", Mode.RTL: "RTL", Mode.OFFBOARD: "OFFBOARD"}[mode]
        return {Mode.MANUAL: "STABILIZE", Mode.HOLD: "LOITER", Mode.TAKEOFF: "GUIDED",
                Mode.LAND: "LAND", Mode.RTL: "RTL", Mode.OFFBOARD: "GUIDED"}[mode]

    def decode_mode(self, custom_main: float, custom_sub: float) -> Mode | None:
        """The mode a DO_SET_MODE (or SET_MODE) asks for; None if unknown or unavailable."""
        if not (math.isfinite(custom_main) and math.isfinite(custom_sub)):
            return None
        main, sub = int(custom_main), int(custom_sub)
        if self.name == "px4":
            if main == PX4_MAIN_AUTO:
                return {PX4_SUB_TAKEOFF: Mode.TAKEOFF, PX4_SUB_LOITER: Mode.HOLD,
                        PX4_SUB_RTL: Mode.RTL, PX4_SUB_LAND: Mode.LAND}.get(sub)
            if main == PX4_MAIN_OFFBOARD:
                return Mode.OFFBOARD
            if main in (PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_ACRO,
                        PX4_MAIN_STABILIZED):
                return Mode.MANUAL
            return None
        return {APM_STABILIZE: Mode.MANUAL, APM_GUIDED: Mode.OFFBOARD, APM_LOITER: Mode.HOLD,
                APM_RTL: Mode.RTL, APM_LAND: Mode.LAND, APM_POSHOLD: Mode.HOLD,
                APM_ALT_HOLD: Mode.HOLD, APM_BRAKE: Mode.HOLD}.get(main)


PX4 = Flavour(name="px4", mav_autopilot=mavlink.MAV_AUTOPILOT_PX4, boot_mode=Mode.HOLD,
              ekf_ready_s=1.0, default_streams=dict(_PX4_STREAMS), bytewise_int_params=True,
              offboard_needs_setpoint=True, takeoff_in_mode=None, takeoff_alt_amsl=True,
              refuse_result=mavlink.MAV_RESULT_DENIED)

ARDUPILOT = Flavour(name="ardupilot", mav_autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    boot_mode=Mode.MANUAL, ekf_ready_s=5.0, default_streams={},
                    bytewise_int_params=False, offboard_needs_setpoint=False,
                    takeoff_in_mode=Mode.OFFBOARD, takeoff_alt_amsl=False,
                    refuse_result=mavlink.MAV_RESULT_FAILED)


def flavour_for(name: str) -> Flavour:
    return PX4 if name == "px4" else ARDUPILOT
