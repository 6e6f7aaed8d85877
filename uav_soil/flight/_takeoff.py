"""The take-off point, checked before arming rather than assumed.

A real day starts wherever the truck stopped, so the agent never takes the vehicle's home to be
the field's ``[area] home``: positions are in the field frame (:mod:`._telemetry`), and before
arming the vehicle's reported position must lie in the field or within
``[area] takeoff_distance_m`` of it. Farther: a :class:`~uav_soil.errors.ConfigError` (exit 2)
before anything is commanded, with the distance and the bearing to the field. A take-off point
outside the field (or in a hole, a farmyard) is joined to it by one straight leg at the start
height to the nearest point of the field inset by its margin; that leg is the only flight
outside the field.

Heights are above the take-off point and the ground is taken as flat. When the mission gives
the field's ground altitude (``[area] ground_alt_m``, else ``[area] home``'s altitude), a take-off
altitude that differs by more than ``[area] max_ground_step_m`` is warned about and recorded, and
one that differs by more than the altitude band's floor is refused (exit 2): the lowest level
would be flown at the wrong height above the field, or into it.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uav_soil.errors import ConfigError, UnknownStateError
from uav_soil.field.where import offset_from_field
from uav_soil.mission._mission import Mission
from uav_soil.records._events import EventLog

if TYPE_CHECKING:
    from uav_soil.vehicle._vehicle import Vehicle

__all__ = ["TakeoffPoint", "check_takeoff_point"]


@dataclass(frozen=True, kw_only=True)
class TakeoffPoint:
    """Where the vehicle stood before arming, seen from the field."""

    north_m: float
    """Field frame, metres north of the field's reference point."""
    east_m: float
    """Field frame, metres east."""
    outside_m: float
    """Distance to the field's edge when outside it (or in a hole), else 0."""
    leg_ne: tuple[tuple[float, float], tuple[float, float]] | None
    """The straight leg (from, to) that joins a take-off point outside the field's inset to
    it; None when the vehicle takes off inside."""
    ground_step_m: float | None
    """The vehicle's home altitude minus the field's ground altitude, metres (None when the
    mission gives no ground altitude)."""


def check_takeoff_point(mission: Mission, vehicle: Vehicle, events: EventLog) -> TakeoffPoint:
    """Apply the take-off rules (module docstring) to the vehicle's reported position;
    ConfigError when they refuse the flight."""
    a, tel = mission.area, vehicle.tel
    n, e = tel.north_m, tel.east_m
    if not (math.isfinite(n) and math.isfinite(e)):
        raise UnknownStateError("the vehicle's position is unknown before take-off: "
                                "refusing to arm")
    off = offset_from_field(a.shape, n, e)
    if off is not None and off.distance_m > a.takeoff_distance_m:
        raise ConfigError(
            off.describe("the vehicle's take-off point")
            + f", farther than [area] takeoff_distance_m = {a.takeoff_distance_m:g} m: carry "
            "it to the field's edge (nothing was commanded)")
    leg = None
    if not a.contains(n, e, a.geofence_margin_m):
        leg = ((n, e), a.clamp(n, e))
    step = None
    home = vehicle.vehicle_home
    if a.ground_alt_m is not None and home is not None:
        step = home.alt_m - a.ground_alt_m
        band = mission.altitude
        if abs(step) > a.max_ground_step_m:
            where = "above" if step > 0 else "below"
            text = (f"the take-off point is {abs(step):.1f} m {where} the field's ground "
                    f"altitude ({home.alt_m:.1f} m against {a.ground_alt_m:.1f} m AMSL): "
                    "heights are flown above the take-off point")
            events.emit("ground_step", step_m=step, vehicle_home_alt_m=home.alt_m,
                        ground_alt_m=a.ground_alt_m, refused=abs(step) > band.h_min_m)
            if abs(step) > band.h_min_m:
                raise ConfigError(
                    text + f", and the difference exceeds the band's floor (h_min_m "
                    f"{band.h_min_m:g} m): set [area] ground_alt_m to the field's ground "
                    "altitude, or take off from the field")
            print(f"uav-soil fly: warning: {text} ([area] max_ground_step_m = "
                  f"{a.max_ground_step_m:g} m)", file=sys.stderr, flush=True)
    point = TakeoffPoint(north_m=n, east_m=e, outside_m=off.distance_m if off else 0.0,
                         leg_ne=leg, ground_step_m=step)
    events.emit("takeoff_point", north_m=n, east_m=e, lat_deg=tel.lat_deg, lon_deg=tel.lon_deg,
                outside_m=point.outside_m, in_hole=bool(off and off.in_hole),
                leg_to=list(leg[1]) if leg else None, ground_step_m=step)
    return point
