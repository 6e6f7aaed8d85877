"""What the autopilot says, decoded without I/O: flight modes, telemetry and STATUSTEXT.

* Each flavour (:mod:`.flavours`) maps its ``custom_mode`` onto the flavour-independent
  :class:`FlightMode`, and back for MAV_CMD_DO_SET_MODE.
* PX4 splits a text longer than 50 characters into STATUSTEXT chunks sharing an ``id`` with a
  rising ``chunk_seq`` (the last chunk is shorter than 50 characters or NUL-padded) and pads
  each chunk with NULs: :class:`StatusTextJoiner` joins and strips them.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

from uav_soil.vehicle._link import mavlink

__all__ = ["FlightMode", "StatusText", "StatusTextJoiner", "Telemetry", "VehicleState",
           "command_name", "result_name"]


class FlightMode(enum.Enum):
    """Flavour-independent flight modes."""

    MANUAL = "manual"
    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"
    """PX4 OFFBOARD / ArduPilot GUIDED."""
    OTHER = "other"


class VehicleState(enum.Enum):
    """Where the link is in its life."""

    DISCONNECTED = "disconnected"
    CONNECTED = "connected"
    READY = "ready"
    ARMED = "armed"
    AIRBORNE = "airborne"
    COMMANDING = "commanding"
    ENDING = "ending"
    OVERRIDDEN = "overridden"
    LINK_LOST = "link_lost"
    CLOSED = "closed"


def result_name(result: int) -> str:
    """MAV_RESULT by name (``TEMPORARILY_REJECTED``), the number when unknown."""
    e = mavlink.enums["MAV_RESULT"]
    return e[result].name.removeprefix("MAV_RESULT_") if result in e else str(result)


def command_name(cmd: int) -> str:
    """MAV_CMD by name, the number when unknown."""
    e = mavlink.enums["MAV_CMD"]
    return e[cmd].name if cmd in e else str(cmd)


@dataclass
class Telemetry:
    """The latest state of the vehicle, in mission NED (relative to home)."""

    north_m: float = math.nan
    east_m: float = math.nan
    down_m: float = math.nan
    vn_m_s: float = math.nan
    ve_m_s: float = math.nan
    vd_m_s: float = math.nan
    yaw_deg: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    armed: bool = False
    mode: FlightMode = FlightMode.OTHER
    custom_mode: int = -1
    battery_pct: float = math.nan
    time_boot_ms: int = 0
    """Vehicle clock of the last position (sim time in the simulator)."""
    updated: float = 0.0
    """time.monotonic() of the last position."""

    @property
    def height_m(self) -> float:
        return -self.down_m

    @property
    def position_known(self) -> bool:
        """North, east and height are all finite."""
        return all(math.isfinite(v) for v in (self.north_m, self.east_m, self.down_m))

    def as_dict(self) -> dict[str, Any]:
        return {"north_m": self.north_m, "east_m": self.east_m, "down_m": self.down_m,
                "height_m": self.height_m, "yaw_deg": self.yaw_deg, "lat_deg": self.lat_deg,
                "lon_deg": self.lon_deg, "alt_amsl_m": self.alt_amsl_m, "armed": self.armed,
                "mode": self.mode.value, "battery_pct": self.battery_pct,
                "speed_m_s": math.hypot(self.vn_m_s, self.ve_m_s)}


@dataclass(frozen=True, kw_only=True)
class StatusText:
    """One whole text from the autopilot (chunks joined, padding stripped)."""

    severity: int
    """MAV_SEVERITY (0 emergency … 7 debug)."""
    text: str
    """The words, without NUL padding or surrounding white space."""

    def __post_init__(self) -> None:
        if not 0 <= self.severity <= 7:
            raise ValueError(f"MAV_SEVERITY is 0..7, got {self.severity}")


_CHUNK_LEN = 50
_MAX_PENDING = 8
"""Chunked texts joined at once (per source); the oldest incomplete one is flushed beyond."""


def _text_of(raw: object) -> str:
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).decode(errors="replace")
    return str(raw)


class StatusTextJoiner:
    """STATUSTEXT chunks in, whole texts out (sans-IO; one per link, any number of sources).

    ``id == 0`` is a text of its own. A chunked text ends with a chunk whose text is shorter
    than 50 characters (PX4 pads the last one with NULs) or when a newer id starts; a chunk
    sequence with a gap is delivered with ``…`` where the missing part was.
    """

    def __init__(self) -> None:
        self._pending: dict[tuple[int, int, int], tuple[int, list[tuple[int, str]]]] = {}

    def feed(self, *, source: tuple[int, int], severity: int, text: object, text_id: int = 0,
             chunk_seq: int = 0) -> list[StatusText]:
        """One STATUSTEXT; returns the texts it completes (zero, one or two)."""
        raw = _text_of(text)
        sev = min(7, max(0, int(severity)))
        if text_id == 0:
            return [StatusText(severity=sev, text=raw.replace("\x00", "").strip())]
        out: list[StatusText] = []
        key = (source[0], source[1], int(text_id))
        for other in [k for k in self._pending if k[:2] == key[:2] and k != key]:
            out.append(self._flush(other))  # a newer text started: the older is complete
        _, chunks = self._pending.setdefault(key, (sev, []))
        body = raw.split("\x00", 1)[0]
        chunks.append((int(chunk_seq), body))
        if len(body) < _CHUNK_LEN:
            out.append(self._flush(key))
        while len(self._pending) > _MAX_PENDING:
            out.append(self._flush(next(iter(self._pending))))
        return out

    def _flush(self, key: tuple[int, int, int]) -> StatusText:
        sev, chunks = self._pending.pop(key)
        chunks.sort()
        parts: list[str] = []
        expect = 0
        for seq, body in chunks:
            if seq == expect - 1:
                continue  # a duplicate chunk
            if seq != expect:
                parts.append("…")
            parts.append(body)
            expect = seq + 1
        return StatusText(severity=sev, text="".join(parts).strip())
