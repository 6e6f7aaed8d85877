"""Where a move may fly straight, and the way round a hole or a concave edge when it may not.

Setpoints are clamped the geofence margin inside the field, but the straight line between
two such points can still cross a hole or cut a concave corner. Every move (a search step,
a transit piece, the climb to the start) is checked here: a line that keeps half the margin
from every edge is flown straight; any other is flown along the shortest path that keeps
the whole margin (shapely, :meth:`uav_soil.field.FieldShape.path`), corner to corner. No
path at all is a :class:`~uav_soil.errors.VehicleError`: the agent returns home rather than
fly a line that could cross a hole.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

from uav_soil.errors import ConfigError, VehicleError
from uav_soil.mission._area import Area

__all__ = ["STRAIGHT_CLEARANCE", "in_field_path", "move_legs", "split_path"]

PointNE = tuple[float, float]

STRAIGHT_CLEARANCE = 0.5
"""A straight move must stay this fraction of the geofence margin from every edge. Less than
one so that a vehicle resting within its arrival tolerance of a clamped setpoint (on the
margin's edge) does not detour for every step along that edge."""

_DEEPER_M = 0.25
"""A path end on the inset's edge (within rounding) is moved this much deeper to plan."""


def in_field_path(area: Area, a_ne: PointNE, b_ne: PointNE,
                  emit: Callable[..., Any] | None = None) -> list[PointNE]:
    """The shortest path a → b that stays the geofence margin inside the field, from a to b.
    An end on the margin's edge by a rounding is moved slightly deeper first (a short step,
    reported as ``transit_deeper``); no path at all is a VehicleError."""
    shape, margin = area.shape, area.geofence_margin_m
    try:
        return shape.path(a_ne, b_ne, margin)
    except ConfigError:
        pass
    a2, b2 = (shape.clamp(*p, margin + _DEEPER_M) for p in (a_ne, b_ne))
    try:
        path = shape.path(a2, b2, margin)
    except ConfigError as exc:
        raise VehicleError(f"no path {margin:g} m inside the field from (N {a_ne[0]:+.1f}, "
                           f"E {a_ne[1]:+.1f}) to (N {b_ne[0]:+.1f}, E {b_ne[1]:+.1f}): "
                           f"{exc}") from exc
    if emit is not None:
        emit("transit_deeper", start=a2, end=b2)
    return [a_ne, *path, b_ne]


def move_legs(area: Area, a_ne: PointNE, b_ne: PointNE,
              emit: Callable[..., Any] | None = None) -> list[PointNE]:
    """The horizontal legs of one move from a to b, ending with b: ``[b]`` when the straight
    line keeps :data:`STRAIGHT_CLEARANCE` of the margin from every edge, else the corners
    of the in-field path and b."""
    margin = area.geofence_margin_m
    if area.shape.segment_inside(a_ne, b_ne, STRAIGHT_CLEARANCE * margin):
        return [b_ne]
    return in_field_path(area, a_ne, b_ne, emit)[1:]


def split_path(path: list[PointNE], piece_m: float) -> list[PointNE]:
    """The points after the first, with every leg cut into pieces of at most ``piece_m``."""
    if not (math.isfinite(piece_m) and piece_m > 0):
        raise ValueError(f"piece_m must be a positive length, got {piece_m}")
    out: list[PointNE] = []
    for (n0, e0), (n1, e1) in itertools.pairwise(path):
        k = max(1, math.ceil(math.hypot(n1 - n0, e1 - e0) / piece_m))
        out.extend((n0 + i / k * (n1 - n0), e0 + i / k * (e1 - e0)) for i in range(1, k + 1))
    return out
