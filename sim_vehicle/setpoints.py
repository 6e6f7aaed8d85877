"""Offboard/guided setpoints: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT, checked (sans-IO).

Split from :mod:`sim_vehicle.autopilot`: a setpoint with NaN/inf in a used field, outside the
geofence, or in a frame or type mask this vehicle does not follow is refused and counted; an
accepted one becomes the autopilot's :class:`Setpoint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_vehicle.flavours import Mode
from sim_vehicle.mav import Msg, mavlink

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["Setpoint", "accept", "on_global_setpoint", "on_local_setpoint", "reject"]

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


def reject(ap: Autopilot, why: str) -> None:
    ap.counters.setpoints_rejected += 1
    if why == "nonfinite":
        ap.counters.setpoints_nonfinite += 1
    elif why == "fence":
        ap.counters.setpoints_out_of_fence += 1
    else:
        ap.counters.setpoints_unsupported += 1

def accept(ap: Autopilot, pos: tuple[float, float, float] | None,
            vel: tuple[float, float, float] | None, yaw_deg: float | None) -> None:
    if pos is not None and not ap.fence.inside(*pos, ap.fence_alt_m):
        reject(ap, "fence")
        return
    if ap.flavour.name == "ardupilot":
        if ap.mode != Mode.OFFBOARD:
            reject(ap, "unsupported")  # ArduPilot takes targets in GUIDED only
            return
        if not ap.in_air and ap._taking_off:
            # ArduCopter: the target replaces the take-off; landed, it never lifts for one.
            ap._taking_off = False
            ap.counters.takeoffs_overridden += 1
    if pos is not None and pos[2] > 0.0:
        pos = (pos[0], pos[1], 0.0)  # below ground means on the ground
    ap.counters.setpoints_accepted += 1
    ap.setpoint = Setpoint(pos, vel, yaw_deg, ap.wall.now())

def on_local_setpoint(ap: Autopilot, m: Msg) -> None:
    mask = int(m.type_mask)
    pos_bits, vel_bits = mask & 0x7, mask & 0x38
    if pos_bits not in (0, 0x7) or vel_bits not in (0, 0x38) or (pos_bits and vel_bits):
        reject(ap, "unsupported")  # partial axes, or acceleration/force only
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
        reject(ap, "nonfinite")
        return
    frame = int(m.coordinate_frame)
    if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                     M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        reject(ap, "unsupported")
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
    accept(ap, pos, vel, yaw)

def on_global_setpoint(ap: Autopilot, m: Msg) -> None:
    mask = int(m.type_mask)
    pos_bits, vel_bits = mask & 0x7, mask & 0x38
    if pos_bits != 0 or vel_bits not in (0, 0x38):
        reject(ap, "unsupported")
        return
    use_vel, use_yaw = vel_bits == 0, not mask & 0x400
    used = [float(m.alt)] + ([m.vx, m.vy, m.vz] if use_vel else []) + (
        [m.yaw] if use_yaw else [])
    if not _finite(*used) or abs(m.lat_int) > 900_000_000 or abs(m.lon_int) > 1_800_000_000:
        reject(ap, "nonfinite")
        return
    frame = int(m.coordinate_frame)
    if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
        alt_amsl = float(m.alt)
    elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        alt_amsl = ap.home_lla[2] + float(m.alt)
    elif frame in (M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        alt_amsl = ap.world.home[2] + float(m.alt)  # a flat field at the origin
    else:
        reject(ap, "unsupported")
        return
    pos = ap.world.geodetic_to_ned(m.lat_int / 1e7, m.lon_int / 1e7, alt_amsl)
    vel = (float(m.vx), float(m.vy), float(m.vz)) if use_vel else None
    yaw = math.degrees(float(m.yaw)) % 360.0 if use_yaw else None
    accept(ap, pos, vel, yaw)
