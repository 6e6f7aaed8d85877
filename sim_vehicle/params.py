"""Parameters: named, typed, range-checked values, spoken over the MAVLink PARAM protocol.

Each flavour names its parameters as the real autopilot does (PX4 ``MIS_TAKEOFF_ALT``, ArduPilot
``RTL_ALT`` in centimetres); the autopilot logic reads them through flavour-independent keys in SI
units (``takeoff_alt_m``). Parameters whose name starts with ``SIM_`` exist only here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sim_vehicle.errors import ConfigError
from sim_vehicle.mav import mavlink

__all__ = ["ParamSpec", "ParamStore"]

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One parameter."""

    name: str
    """Wire name (<= 16 characters)."""
    default: float
    """Default value, in wire units."""
    type: int = REAL32
    """MAV_PARAM_TYPE: REAL32 or INT32."""
    min: float = -math.inf
    """Smallest accepted value (wire units)."""
    max: float = math.inf
    """Largest accepted value (wire units)."""
    key: str | None = None
    """Flavour-independent key the autopilot reads, or None for a value only served."""
    scale: float = 1.0
    """SI value = wire value x scale (0.01 for centimetres)."""
    readonly: bool = False
    """Refuse PARAM_SET."""

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 16:
            raise ConfigError(f"parameter name must be 1..16 characters: {self.name!r}")
        if not self.min <= self.default <= self.max:
            raise ConfigError(f"default of {self.name} outside its range")


class ParamStore:
    """The values of one vehicle's parameters."""

    def __init__(self, specs: list[ParamSpec], *, bytewise_ints: bool) -> None:
        self.specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._by_key = {s.key: s for s in self.specs if s.key}
        self._values = {s.name: float(s.default) for s in self.specs}
        # PX4 sends INT32 values bytewise in the float field; ArduPilot casts (MAVSDK knows both).
        self._bytewise = bytewise_ints
        self.rejected = 0

    def __len__(self) -> int:
        return len(self.specs)

    def get(self, key: str) -> float:
        """SI value of a flavour-independent key."""
        s = self._by_key[key]
        return self._values[s.name] * s.scale

    def has(self, key: str) -> bool:
        return key in self._by_key

    def value(self, name: str) -> float | None:
        return self._values.get(name)

    def set(self, name: str, value: float, *, force: bool = False) -> bool:
        """Set by wire name; False (and counted) when unknown, read-only, NaN or out of range."""
        i = self._index.get(name)
        if i is None or not math.isfinite(value):
            self.rejected += 1
            return False
        s = self.specs[i]
        if (s.readonly and not force) or not s.min <= value <= s.max:
            self.rejected += 1
            return False
        if s.type == INT32:
            value = float(int(round(value)))
        self._values[name] = value
        return True

    def set_key(self, key: str, si_value: float) -> bool:
        s = self._by_key[key]
        return self.set(s.name, si_value / s.scale, force=True)

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def name_at(self, index: int) -> str | None:
        return self.specs[index].name if 0 <= index < len(self.specs) else None

    def encode_value(self, name: str) -> float:
        """The float to put in PARAM_VALUE.param_value."""
        s = self.specs[self._index[name]]
        v = self._values[name]
        if s.type == INT32 and self._bytewise:
            return float(struct.unpack("<f", struct.pack("<i", int(v)))[0])
        return v

    def decode_value(self, name: str, wire: float, wire_type: int) -> float:
        """The value a PARAM_SET carries (bytewise INT32 for PX4)."""
        s = self.specs[self._index[name]]
        if s.type == INT32 and self._bytewise and wire_type == INT32:
            try:
                return float(struct.unpack("<i", struct.pack("<f", wire))[0])
            except (struct.error, OverflowError):  # a double too large for a float
                return math.nan
        return wire

    def param_value_msg(self, name: str) -> mavlink.MAVLink_param_value_message:
        i = self._index[name]
        s = self.specs[i]
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"), self.encode_value(name), s.type, len(self.specs), i)
