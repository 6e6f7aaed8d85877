"""Sizing the simulated world to a field: its bounding box plus a margin, at a resolution.

The simulator's map is square with home at its centre pixel (:mod:`uav_soil.frames`), so the
side must reach the farthest edge of the field's bounding box from home, plus the margin, on
both sides. Generated with the ``fast`` map generator this stays seconds even for a 60 ha
field at 0.25 m/px.
"""

from __future__ import annotations

import math

from uav_soil.errors import ConfigError

__all__ = ["MAX_WORLD_PX", "world_size_px"]

MAX_WORLD_PX = 20_000
"""The simulator's largest map side, pixels."""


def world_size_px(bounds_ne: tuple[float, float, float, float], resolution_m_px: float, *,
                  margin_m: float = 20.0, at_least_px: int = 0) -> int:
    """Side (pixels, odd) of a square map centred on home that covers ``bounds_ne``
    (north_min_m, north_max_m, east_min_m, east_max_m) plus ``margin_m``, and at least
    ``at_least_px``. Too large for the simulator is a ConfigError that says what to change."""
    if not (math.isfinite(resolution_m_px) and resolution_m_px > 0):
        raise ConfigError(f"resolution must be > 0 m/px, got {resolution_m_px}")
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise ConfigError(f"world margin must be >= 0 m, got {margin_m}")
    if not all(math.isfinite(v) for v in bounds_ne):
        raise ConfigError(f"field bounds must be finite, got {bounds_ne}")
    reach_m = max(abs(v) for v in bounds_ne) + margin_m
    side = 2 * math.ceil(reach_m / resolution_m_px) + 1
    side = max(side, at_least_px)
    if side > MAX_WORLD_PX:
        need = 2 * reach_m / (MAX_WORLD_PX - 1)
        raise ConfigError(f"the field needs a {side} px simulated world at {resolution_m_px} "
                          f"m/px; the simulator takes at most {MAX_WORLD_PX} px: use "
                          f"[sim] resolution_m_px >= {need:.3f}")
    return side
