"""Synthetic fields for benchmarks, tests and the campaign: concave, with holes, any size.

A field is a star-shaped ring (a smooth random radius per angle, with a deep bay so it is
concave) scaled to the asked area, with round-ish holes (ponds) placed inside it clear of the
edge and of each other. Every draw comes from the caller's Generator.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely import Polygon

from uav_soil.errors import ConfigError
from uav_soil.field.geometry import FieldShape

__all__ = ["make_field"]


def make_field(rng: np.random.Generator, *, area_m2: float, vertices: int = 200,
               holes: int = 2, hole_fraction: float = 0.02, bay: bool = True) -> FieldShape:
    """A concave field of about ``area_m2`` without its holes (each hole has about
    ``hole_fraction`` of the outline's area) with ``vertices`` outer vertices, around home
    (0, 0), home outside the holes."""
    if not (math.isfinite(area_m2) and area_m2 > 0):
        raise ConfigError(f"area_m2 must be > 0, got {area_m2}")
    if vertices < 8:
        raise ConfigError(f"a synthetic field needs at least 8 vertices, got {vertices}")
    t = np.linspace(0.0, 2.0 * math.pi, vertices, endpoint=False)
    r = np.ones_like(t)
    for k in range(2, 6):  # a few smooth harmonics
        r += 0.06 * rng.standard_normal() * np.cos(k * t + rng.uniform(0, 2 * math.pi))
    r += 0.01 * rng.standard_normal(vertices)
    if bay:  # a deep, narrow bay: the field is concave
        a0 = rng.uniform(0, 2 * math.pi)
        d = np.angle(np.exp(1j * (t - a0)))
        r -= 0.55 * np.exp(-(d / 0.18) ** 2)
    r = np.clip(r, 0.3, None)
    outline = Polygon(np.c_[r * np.cos(t), r * np.sin(t)])
    scale = math.sqrt(area_m2 / (1.0 - holes * hole_fraction) / outline.area)
    outline = shapely.affinity.scale(outline, scale, scale, origin=(0, 0))
    hole_polys: list[Polygon] = []
    hole_r = math.sqrt(hole_fraction * outline.area / math.pi)
    inner = outline.buffer(-2.5 * hole_r)
    x0, y0, x1, y1 = inner.bounds
    for _ in range(200 * max(1, holes)):
        if len(hole_polys) >= holes:
            break
        cx, cy = rng.uniform((x0, y0), (x1, y1))
        c = shapely.Point(cx, cy)
        if not inner.contains(c) or c.distance(shapely.Point(0, 0)) < 2.5 * hole_r:
            continue
        if any(c.distance(h) < 1.5 * hole_r for h in hole_polys):
            continue
        k = 12
        a = np.linspace(0, 2 * math.pi, k, endpoint=False)
        rr = hole_r * (1 + 0.2 * rng.uniform(-1, 1, k))
        hole_polys.append(Polygon(np.c_[cx + rr * np.cos(a), cy + rr * np.sin(a)]))
    if len(hole_polys) < holes:
        raise ConfigError(f"no room for {holes} holes in this field")
    ext = [(float(y), float(x)) for x, y in list(outline.exterior.coords)[:-1]]
    hs = [[(float(y), float(x)) for x, y in list(h.exterior.coords)[:-1]] for h in hole_polys]
    return FieldShape.from_rings(ext, hs)
