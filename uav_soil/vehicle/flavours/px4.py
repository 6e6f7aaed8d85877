"""PX4: ``custom_mode`` is ``main << 16 | sub << 24``; readiness from SYS_STATUS health and
pre-arm; take-off altitude AMSL; OFFBOARD only after a primed setpoint stream."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from uav_soil.errors import CommandError
from uav_soil.vehicle._link import mavlink
from uav_soil.vehicle._modes import FlightMode
from uav_soil.vehicle.flavours import Flavour, register

if TYPE_CHECKING:
    from uav_soil.vehicle._telemetry import Readiness

__all__ = ["PX4"]

_MAIN = {1: FlightMode.MANUAL, 2: FlightMode.MANUAL, 3: FlightMode.MANUAL,
         5: FlightMode.MANUAL, 6: FlightMode.OFFBOARD, 7: FlightMode.MANUAL}
_AUTO_SUB = {2: FlightMode.TAKEOFF, 3: FlightMode.HOLD, 5: FlightMode.RTL, 6: FlightMode.LAND}
_SET = {FlightMode.HOLD: (4, 3), FlightMode.RTL: (4, 5), FlightMode.LAND: (4, 6),
        FlightMode.OFFBOARD: (6, 0), FlightMode.TAKEOFF: (4, 2)}


@dataclass(frozen=True, kw_only=True)
class Px4Flavour(Flavour):
    """PX4's modes and readiness."""

    def decode_mode(self, custom_mode: int) -> FlightMode:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == 4:
            return _AUTO_SUB.get(sub, FlightMode.OTHER)
        return _MAIN.get(main, FlightMode.OTHER)

    def set_mode_args(self, mode: FlightMode, *, armed: bool) -> tuple[float, ...]:
        if mode not in _SET:
            raise CommandError(f"PX4 has no mode for {mode.value}")
        main, sub = _SET[mode]
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return (float(base), float(main), float(sub))

    def ready(self, r: Readiness) -> bool:
        return r.sys_status and r.home and r.global_pos and r.local_pos

    def sys_status_ok(self, health: int) -> bool:
        # PX4 reports its pre-arm result in health only (never in present).
        return super().sys_status_ok(health) and bool(
            health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)

    def missing(self, r: Readiness) -> list[str]:
        return [("sys_status (health or pre-arm)" if k == "sys_status" else k)
                for k in r.missing()]


PX4 = Px4Flavour(
    name="px4", label="PX4", mav_autopilot=mavlink.MAV_AUTOPILOT_PX4,
    # Hold arms without RC (a manual mode without RC is refused); the take-off goes through
    # TAKEOFF to HOLD.
    pre_arm_mode=FlightMode.HOLD,
    takeoff_modes=frozenset({FlightMode.HOLD, FlightMode.TAKEOFF}),
    takeoff_alt_amsl=True,
    fence_vertex_limit=64,
    # PX4 refuses OFFBOARD without a recent setpoint stream: prime it first.
    offboard_prime_s=0.3, offboard_reset=True)
register(PX4)
