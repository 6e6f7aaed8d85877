"""What the vehicle is told and what it sees: a position target and an image with the
pose of its capture, both in the field frame (:mod:`uav_soil.vehicle._telemetry`).
Below the flight's planner and the vehicle's streamer and camera, which both use them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Capture", "Setpoint"]


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A position target in mission NED (relative to home), metres, with a heading."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.north_m, self.east_m, self.down_m,
                                              self.yaw_deg))


@dataclass(frozen=True, slots=True)
class Capture:
    """One image with the pose of its capture."""

    image: np.ndarray
    """Grey (uint8) or boolean segmentation, soil bright; any square size."""
    north_m: float
    """Capture position, metres north of home."""
    east_m: float
    """Capture position, metres east of home."""
    height_m: float
    """Capture height above home, metres."""
    yaw_deg: float
    """Heading at capture, clockwise from north (the image top)."""
    time_s: float = math.nan
    """Capture time (vehicle clock), seconds, for the record."""
    index: int = -1
    """Image index from the camera."""
