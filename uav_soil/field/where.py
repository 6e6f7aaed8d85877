"""Where a point lies from a field, in words a person can act on.

"home is 1,020 m north-east of the field", "the take-off point is 2,003 m south-west of the
field (the field is at bearing 45° from it)": the distance is to the field's nearest point
(shapely), the bearing is the compass direction, clockwise from north, in the field's local
north/east metres. Used by the mission checks (``[area] home``, ``[sim] home``) and by the
agent's take-off check before arming.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import shapely
from shapely.ops import nearest_points

from uav_soil.field.geometry import FieldShape

__all__ = ["FieldOffset", "compass", "offset_from_field"]

_POINTS = ("north", "north-east", "east", "south-east", "south", "south-west", "west",
           "north-west")


def compass(bearing_deg: float) -> str:
    """The nearest of the eight compass points of a bearing (degrees clockwise from north)."""
    return _POINTS[int(((bearing_deg % 360.0) + 22.5) // 45.0) % 8]


@dataclass(frozen=True, kw_only=True)
class FieldOffset:
    """A point outside a field (or in one of its holes), seen from the field."""

    distance_m: float
    """Distance from the point to the field's nearest point, metres."""
    bearing_to_field_deg: float
    """Bearing from the point to that nearest point, degrees clockwise from north."""
    in_hole: bool
    """The point lies in a hole of the field (a pond, a farmyard), not outside its edge."""

    @property
    def direction_from_field(self) -> str:
        """Where the point lies seen from the field: ``north-east`` and so on."""
        return compass(self.bearing_to_field_deg + 180.0)

    def describe(self, what: str) -> str:
        """``"<what> is 1,020 m north-east of the field (the field is at bearing 225°)"``."""
        where = ("in a hole of the field (a part never flown)," if self.in_hole
                 else f"{self.direction_from_field} of the field")
        bearing = round(self.bearing_to_field_deg) % 360
        return (f"{what} is {self.distance_m:,.0f} m {where} "
                f"(the field's nearest point is at bearing {bearing}° from it)")


def offset_from_field(shape: FieldShape, north_m: float, east_m: float) -> FieldOffset | None:
    """None when the point lies in the field (its edge included, its holes not); else the
    distance and bearing from it to the field."""
    p = shapely.Point(east_m, north_m)
    poly = shape.polygon
    if poly.covers(p):
        return None
    q = nearest_points(poly, p)[0]
    de, dn = q.x - east_m, q.y - north_m
    in_hole = shapely.Polygon(poly.exterior).covers(p)
    return FieldOffset(distance_m=math.hypot(dn, de),
                       bearing_to_field_deg=math.degrees(math.atan2(de, dn)) % 360.0,
                       in_hole=in_hole)
