"""Offboard/guided setpoints: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT, checked (sans-IO).

:class:`SetpointHandler` owns the current target and counts what it refuses; the
:class:`~sim_vehicle.autopilot.Autopilot` makes it and routes the two messages to it. A
setpoint with NaN/inf in a used field, outside the geofence, or in a frame or type mask this
vehicle does not follow is refused and counted; an accepted one becomes the current
:class:`Setpoint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_vehicle.flavours import Mode
from sim_vehicle.mav import Msg, mavlink

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot, Counters

__all__ = ["Setpoint", "SetpointHandler"]

M = mavlink


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An accepted offboard/guided target in local NED."""

    pos_ned_m: tuple[float, float, float] | None
    """Position target, or None (velocity only)."""
    vel_ned_m_s: tuple[float, float, float] | None
    """Velocity target / feed-forward, or None."""
    yaw_deg: float | None
    """Heading target, or None."""
    wall_s: float
    """Wall time it arrived (inf for internal targets that never time out)."""


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


class SetpointHandler:
    """The offboard/guided target and the checks a new one passes."""

    def __init__(self, counters: Counters) -> None:
        self.counters = counters
        """Where accepted and refused setpoints are counted (the autopilot's)."""
        self.current: Setpoint | None = None
        """The target flown in OFFBOARD/GUIDED (None: hold where it is)."""

    def reject(self, why: str) -> None:
        """Count a refused setpoint (``nonfinite``, ``fence`` or ``unsupported``)."""
        self.counters.setpoints_rejected += 1
        if why == "nonfinite":
            self.counters.setpoints_nonfinite += 1
        elif why == "fence":
            self.counters.setpoints_out_of_fence += 1
        else:
            self.counters.setpoints_unsupported += 1

    def accept(self, ap: Autopilot, pos: tuple[float, float, float] | None,
               vel: tuple[float, float, float] | None, yaw_deg: float | None) -> None:
        """A checked target in world NED: taken unless outside the fence or the mode."""
        if pos is not None and not ap.fence.inside(*pos, ap.fence_alt_m):
            self.reject("fence")
            return
        if ap.flavour.name == "ardupilot":
            if ap.mode != Mode.OFFBOARD:
                self.reject("unsupported")  # ArduPilot takes targets in GUIDED only
                return
            if not ap.in_air and ap.guidance.taking_off:
                # ArduCopter: the target replaces the take-off; landed, it never lifts for one.
                ap.guidance.taking_off = False
                self.counters.takeoffs_overridden += 1
        if pos is not None and pos[2] > 0.0:
            pos = (pos[0], pos[1], 0.0)  # below ground means on the ground
        self.counters.setpoints_accepted += 1
        self.current = Setpoint(pos, vel, yaw_deg, ap.wall.now())

    def on_local(self, ap: Autopilot, m: Msg) -> None:
        """SET_POSITION_TARGET_LOCAL_NED."""
        mask = int(m.type_mask)
        pos_bits, vel_bits = mask & 0x7, mask & 0x38
        if pos_bits not in (0, 0x7) or vel_bits not in (0, 0x38) or (pos_bits and vel_bits):
            self.reject("unsupported")  # partial axes, or acceleration/force only
            return
        use_pos, use_vel, use_yaw = pos_bits == 0, vel_bits == 0, not mask & 0x400
        used: list[float] = []
        if use_pos:
            used += [m.x, m.y, m.z]
        if use_vel:
            used += [m.vx, m.vy, m.vz]
        if use_yaw:
            used.append(m.yaw)
        if not _finite(*used):
            self.reject("nonfinite")
            return
        frame = int(m.coordinate_frame)
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                         M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            self.reject("unsupported")
            return
        x, y, z = float(m.x), float(m.y), float(m.z)
        vx, vy, vz = float(m.vx), float(m.vy), float(m.vz)
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            psi = math.radians(ap.state.yaw_deg)
            c, sn = math.cos(psi), math.sin(psi)
            x, y = c * x - sn * y, sn * x + c * y
            vx, vy = c * vx - sn * vy, sn * vx + c * vy
        if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED,
                     M.MAV_FRAME_BODY_NED):
            n0, e0, d0 = ap.state.pos_ned_m
            x, y, z = x + n0, y + e0, z + d0
        else:  # MAV_FRAME_LOCAL_NED is about the EKF origin, not the map centre
            x, y, z = ap.from_local_ned((x, y, z))
        pos = (x, y, z) if use_pos else None
        vel = (vx, vy, vz) if use_vel else None
        yaw = math.degrees(float(m.yaw)) % 360.0 if use_yaw else None
        self.accept(ap, pos, vel, yaw)

    def on_global(self, ap: Autopilot, m: Msg) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT."""
        mask = int(m.type_mask)
        pos_bits, vel_bits = mask & 0x7, mask & 0x38
        if pos_bits != 0 or vel_bits not in (0, 0x38):
            self.reject("unsupported")
            return
        use_vel, use_yaw = vel_bits == 0, not mask & 0x400
        used = [float(m.alt)] + ([m.vx, m.vy, m.vz] if use_vel else []) + (
            [m.yaw] if use_yaw else [])
        if not _finite(*used) or abs(m.lat_int) > 900_000_000 or abs(m.lon_int) > 1_800_000_000:
            self.reject("nonfinite")
            return
        frame = int(m.coordinate_frame)
        if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            alt_amsl = float(m.alt)
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt_amsl = ap.home_lla[2] + float(m.alt)
        elif frame in (M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            alt_amsl = ap.world.home[2] + float(m.alt)  # a flat field at the origin
        else:
            self.reject("unsupported")
            return
        pos = ap.world.geodetic_to_ned(m.lat_int / 1e7, m.lon_int / 1e7, alt_amsl)
        vel = (float(m.vx), float(m.vy), float(m.vz)) if use_vel else None
        yaw = math.degrees(float(m.yaw)) % 360.0 if use_yaw else None
        self.accept(ap, pos, vel, yaw)
