"""The MAVLink dialect used everywhere in the package (ardupilotmega, a superset of common).

Library code uses the generated codec only (``MAVLink`` class with a file-like sink), never
``pymavlink.mavutil``. This module also holds the message ids and small helpers shared by the
autopilot and the camera.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["COMPID_AUTOPILOT", "COMPID_CAMERA", "Msg", "mavlink", "name_bytes", "pad_name"]

Msg = Any
"""A pymavlink message object (the generated classes are not typed precisely enough to help)."""

COMPID_AUTOPILOT = 1
COMPID_CAMERA = 100


def pad_name(text: str, length: int) -> list[int]:
    """A string as the uint8 array MAVLink uses for vendor/model names."""
    raw = text.encode("ascii", "replace")[:length]
    return list(raw) + [0] * (length - len(raw))


def name_bytes(text: str) -> bytes:
    return text.encode("ascii", "replace")


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float
                        ) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a ZYX Euler rotation, as MAVLink's ATTITUDE_QUATERNION."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
