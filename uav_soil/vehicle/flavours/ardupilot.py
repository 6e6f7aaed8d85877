"""ArduPilot (ArduCopter): numbered modes, GUIDED for both arming and setpoints; readiness
from EKF_STATUS_REPORT and the GPS fix of streams it must be asked for; take-off altitude
relative to home; a fence is enforced only once FENCE_ENABLE is set."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from uav_soil.errors import CommandError
from uav_soil.vehicle._link import mavlink
from uav_soil.vehicle._modes import FlightMode
from uav_soil.vehicle.flavours import Flavour, register

if TYPE_CHECKING:
    from uav_soil.vehicle._telemetry import Readiness

__all__ = ["ARDUPILOT"]

_MODES = {0: FlightMode.MANUAL, 2: FlightMode.MANUAL, 4: FlightMode.OFFBOARD,
          5: FlightMode.HOLD, 6: FlightMode.RTL, 9: FlightMode.LAND, 16: FlightMode.HOLD,
          17: FlightMode.HOLD}
_SET = {FlightMode.OFFBOARD: 4, FlightMode.HOLD: 5, FlightMode.RTL: 6, FlightMode.LAND: 9}

_STREAMS = tuple((msg_id, 1_000_000 if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT else 100_000)
                 for msg_id in (
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,  # the landed state, for the authority
))
"""(message id, interval µs): 10 Hz, the heartbeat 1 Hz."""


@dataclass(frozen=True, kw_only=True)
class ArduPilotFlavour(Flavour):
    """ArduCopter's modes and readiness."""

    def decode_mode(self, custom_mode: int) -> FlightMode:
        return _MODES.get(custom_mode, FlightMode.OTHER)

    def set_mode_args(self, mode: FlightMode, *, armed: bool) -> tuple[float, ...]:
        if mode not in _SET:
            raise CommandError(f"ArduPilot has no mode for {mode.value}")
        return (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(_SET[mode]), 0.0)

    def ready(self, r: Readiness) -> bool:
        return r.ekf and r.gps and r.home and r.local_pos and r.global_pos


ARDUPILOT = ArduPilotFlavour(
    name="ardupilot", label="ArduPilot", mav_autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    pre_arm_mode=FlightMode.OFFBOARD,  # GUIDED
    takeoff_modes=frozenset({FlightMode.OFFBOARD}),
    takeoff_alt_amsl=False,
    # ArduCopter 4.7 SITL accepted 60 and refused 70 (measured).
    fence_vertex_limit=60,
    # ArduPilot sends only what is asked for; MAVSDK asks for nothing
    # (docs/mavlink-notes.md).
    streams=_STREAMS,
    fence_enable_param="FENCE_ENABLE")
register(ARDUPILOT)
