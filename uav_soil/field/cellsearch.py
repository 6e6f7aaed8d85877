"""A cell's own search: the mission's pattern fitted to the cell instead of the whole field.

A cell gives a centre (its sample point) and bounds, in the pixels the search runs in (the
agent's virtual pixels, :meth:`~uav_soil.field.sampling.Cell.bounds_px`, or a campaign map's).
The Lissajous amplitude is 96 % of the distance from the centre to the nearest bound (as the
agent sizes it for a whole area) with about one footprint between scan points; the expanding
square and the lawnmower take the bounds as they are. Waypoints outside the cell itself are
dropped (a clipped cell is not its bounding box), keeping their order.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from uav_soil.errors import ConfigError
from uav_soil.search.patterns import PatternConfig, PatternName, make_pattern

__all__ = ["cell_waypoints", "fitted_patterns"]


def fitted_patterns(center: tuple[float, float], bounds: tuple[float, float, float, float], *,
                    spacing: float, lissajous_a: float = 3.0, lissajous_b: float = 4.0
                    ) -> PatternConfig:
    """Pattern geometry for a search from ``center`` inside ``bounds`` = (x_min, y_min,
    x_max, y_max), with scans ``spacing`` apart (one footprint at the lowest level)."""
    x0, y0, x1, y1 = bounds
    cx, cy = center
    half = min(cx - x0, x1 - cx, cy - y0, y1 - cy)
    if not half > 0:
        raise ConfigError(f"the search centre {center} is not inside its bounds {bounds}")
    amp = 0.96 * half
    points = max(8, int(round(408.0 * amp / 480.0 * 25.0 / spacing)))
    return PatternConfig(spacing=spacing, lissajous_amplitude=amp, lissajous_a=lissajous_a,
                         lissajous_b=lissajous_b, lissajous_points=points)


def cell_waypoints(pattern: PatternName, cfg: PatternConfig, center: tuple[float, float],
                   bounds: tuple[float, float, float, float],
                   cell: BaseGeometry | None = None) -> np.ndarray:
    """The pattern's waypoints, those outside ``cell`` (in the same pixel axes) dropped; at
    least the centre is left."""
    wp = make_pattern(pattern, cfg, center, bounds)
    if cell is not None and len(wp):
        keep = shapely.contains_xy(cell, wp[:, 0], wp[:, 1])
        wp = wp[keep]
    if len(wp) == 0:
        wp = np.asarray([center], dtype=np.float64)
    return wp
