"""Telemetry and readiness decoded from the autopilot's messages, without I/O.

Positions are kept in the **field frame**: NED metres about the field's own reference point
(the mission's ``[area] home``, its planned take-off point) at the altitude of the vehicle's
home, so the field is flown where it lies whatever the take-off point, and heights are above
the take-off point. A mission without a geodetic anchor (a north/east box) is flown about the
vehicle's home. The frame is fixed by the first HOME_POSITION and never moves after (PX4
re-sets and re-estimates home; the field does not move with it). GLOBAL_POSITION_INT is placed
in it with pymap3d until LOCAL_POSITION_NED arrives, then LOCAL_POSITION_NED (about the
vehicle's EKF origin) minus an offset fixed once from the first pair of both. Readiness is
gathered here and judged by the flavour (:mod:`.flavours`):

* PX4: SYS_STATUS health of gyro, accelerometer and GPS, and MAV_SYS_STATUS_PREARM_CHECK in
  ``onboard_control_sensors_health`` (PX4 sets that bit only in *health*, never in *present*);
  position; home.
* ArduPilot: EKF_STATUS_REPORT absolute horizontal position (not constant-position mode), a 3D
  GPS fix, position, home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.vehicle import flavours
from uav_soil.vehicle._link import Msg, mavlink
from uav_soil.vehicle._modes import Telemetry
from uav_soil.vehicle.flavours import HEALTH_NEEDED, Flavour

__all__ = ["Readiness", "TelemetryDecoder"]


@dataclass
class Readiness:
    """What the vehicle has shown so far before it may fly."""

    sys_status: bool = False
    """PX4: health (and pre-arm check) good in the last SYS_STATUS."""
    home: bool = False
    """A HOME_POSITION arrived."""
    global_pos: bool = False
    """A GLOBAL_POSITION_INT arrived."""
    local_pos: bool = False
    """A LOCAL_POSITION_NED arrived."""
    ekf: bool = False
    """ArduPilot: the EKF has an absolute horizontal position."""
    gps: bool = False
    """ArduPilot: a 3D GPS fix."""

    def missing(self) -> list[str]:
        return [k for k, v in vars(self).items() if v is False]


class TelemetryDecoder:
    """Messages of the selected autopilot in, :class:`Telemetry` and :class:`Readiness` out.

    ``flavour`` (or its registered name) judges SYS_STATUS health (None: not known yet, the
    health bits every flavour needs); ``anchor`` is the field's reference point (None: the
    vehicle's home is the origin)."""

    def __init__(self, flavour: Flavour | str | None = None, *,
                 anchor: GeoPoint | None = None) -> None:
        self.flavour = flavours.named(flavour) if isinstance(flavour, str) else flavour
        self.anchor = anchor
        self.tel = Telemetry()
        self.ready = Readiness()
        self.frame: LocalFrame | None = None
        """The field frame, fixed by the first HOME_POSITION (module docstring)."""
        self.vehicle_home: GeoPoint | None = None
        """The vehicle's home as first reported (HOME_POSITION): its take-off point."""
        self.local_offset = (0.0, 0.0, 0.0)
        self.local_offset_set = False
        self._local: tuple[float, float, float] | None = None

    def feed(self, m: Msg, now_s: float) -> bool:
        """One message; returns True when it fixed the frame (the first HOME_POSITION)."""
        t = m.get_type()
        tel = self.tel
        if t == "GLOBAL_POSITION_INT":
            tel.lat_deg, tel.lon_deg = m.lat / 1e7, m.lon / 1e7
            tel.alt_amsl_m = m.alt / 1000.0
            tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = m.vx / 100.0, m.vy / 100.0, m.vz / 100.0
            if m.hdg != 65535:
                tel.yaw_deg = m.hdg / 100.0
            self.ready.global_pos = True
            if self.frame is not None and self._local is None:
                n, e, d = self.frame.to_ned(GeoPoint(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m))
                tel.north_m, tel.east_m, tel.down_m = n, e, d
                tel.updated = now_s
                tel.time_boot_ms = m.time_boot_ms
        elif t == "LOCAL_POSITION_NED":
            self.ready.local_pos = True
            self._local = (m.x, m.y, m.z)
            if not self.local_offset_set and self.frame is not None and self.ready.global_pos:
                n, e, d = self.frame.to_ned(GeoPoint(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m))
                if all(math.isfinite(v) for v in (n, e, d, m.x, m.y, m.z)):
                    self.local_offset = (m.x - n, m.y - e, m.z - d)
                    self.local_offset_set = True
            ox, oy, oz = self.local_offset
            tel.north_m, tel.east_m, tel.down_m = m.x - ox, m.y - oy, m.z - oz
            tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = m.vx, m.vy, m.vz
            tel.updated = now_s
            tel.time_boot_ms = m.time_boot_ms
        elif t == "ATTITUDE":
            tel.yaw_deg = math.degrees(m.yaw) % 360.0
        elif t == "HOME_POSITION":
            self.ready.home = True
            if self.frame is None:
                home = GeoPoint(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
                self.vehicle_home = LocalFrame(home).home  # range-checked
                a = self.anchor
                self.frame = LocalFrame(home if a is None else GeoPoint(
                    a.lat_deg, a.lon_deg, home.alt_m))
                return True
        elif t == "SYS_STATUS":
            health = m.onboard_control_sensors_health
            self.ready.sys_status = (self.flavour.sys_status_ok(health) if self.flavour
                                     else (health & HEALTH_NEEDED) == HEALTH_NEEDED)
            if m.battery_remaining >= 0:
                tel.battery_pct = float(m.battery_remaining)
        elif t == "BATTERY_STATUS":
            if m.battery_remaining >= 0:
                tel.battery_pct = float(m.battery_remaining)
        elif t == "EKF_STATUS_REPORT":
            f = m.flags
            self.ready.ekf = bool(f & mavlink.EKF_POS_HORIZ_ABS
                                  and f & mavlink.EKF_PRED_POS_HORIZ_ABS
                                  and not f & mavlink.EKF_CONST_POS_MODE)
        elif t == "GPS_RAW_INT":
            self.ready.gps = m.fix_type >= 3
        return False
