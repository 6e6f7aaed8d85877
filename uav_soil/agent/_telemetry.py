"""Telemetry and readiness decoded from the autopilot's messages, without I/O.

Positions are kept in mission NED relative to home: GLOBAL_POSITION_INT through the home's
local frame until LOCAL_POSITION_NED arrives, then LOCAL_POSITION_NED minus an offset fixed once
from the first pair of both. Readiness is per flavour:

* PX4: SYS_STATUS health of gyro, accelerometer and GPS, and MAV_SYS_STATUS_PREARM_CHECK in
  ``onboard_control_sensors_health`` (PX4 sets that bit only in *health*, never in *present*);
  position; home.
* ArduPilot: EKF_STATUS_REPORT absolute horizontal position (not constant-position mode), a 3D
  GPS fix, position, home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uav_soil.agent._link import Msg, mavlink
from uav_soil.agent._modes import Telemetry
from uav_soil.frames import GeoPoint, LocalFrame

__all__ = ["Readiness", "TelemetryDecoder"]

_NEED = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
         | mavlink.MAV_SYS_STATUS_SENSOR_GPS)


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

    def ok(self, autopilot: str) -> bool:
        if autopilot == "ardupilot":
            return self.ekf and self.gps and self.home and self.local_pos and self.global_pos
        return self.sys_status and self.home and self.global_pos and self.local_pos

    def missing(self) -> list[str]:
        return [k for k, v in vars(self).items() if v is False]


class TelemetryDecoder:
    """Messages of the selected autopilot in, :class:`Telemetry` and :class:`Readiness` out."""

    def __init__(self, autopilot: str = "") -> None:
        self.autopilot = autopilot
        self.tel = Telemetry()
        self.ready = Readiness()
        self.home: LocalFrame | None = None
        self.local_offset = (0.0, 0.0, 0.0)
        self.local_offset_set = False
        self._local: tuple[float, float, float] | None = None

    def feed(self, m: Msg, now_s: float) -> bool:
        """One message; returns True when it set home (the first HOME_POSITION)."""
        t = m.get_type()
        tel = self.tel
        if t == "GLOBAL_POSITION_INT":
            tel.lat_deg, tel.lon_deg = m.lat / 1e7, m.lon / 1e7
            tel.alt_amsl_m = m.alt / 1000.0
            tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = m.vx / 100.0, m.vy / 100.0, m.vz / 100.0
            if m.hdg != 65535:
                tel.yaw_deg = m.hdg / 100.0
            self.ready.global_pos = True
            if self.home is not None and self._local is None:
                n, e, d = self.home.to_ned(GeoPoint(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m))
                tel.north_m, tel.east_m, tel.down_m = n, e, d
                tel.updated = now_s
                tel.time_boot_ms = m.time_boot_ms
        elif t == "LOCAL_POSITION_NED":
            self.ready.local_pos = True
            self._local = (m.x, m.y, m.z)
            if not self.local_offset_set and self.home is not None and self.ready.global_pos:
                n, e, d = self.home.to_ned(GeoPoint(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m))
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
            if self.home is None:
                self.home = LocalFrame(GeoPoint(m.latitude / 1e7, m.longitude / 1e7,
                                                m.altitude / 1000.0))
                return True
        elif t == "SYS_STATUS":
            health = m.onboard_control_sensors_health
            ok = (health & _NEED) == _NEED
            if self.autopilot == "px4":
                # PX4 reports its pre-arm result in health only (never in present).
                ok = ok and bool(health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
            self.ready.sys_status = ok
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
