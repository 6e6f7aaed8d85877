"""Offline search patterns as waypoint lists, in any planar unit (map pixels or metres).

Axes are the map's: x east, y south (image rows). Expanding square (IAMSAR) legs go east,
south, west, north with lengths ceil(k/2)*d; Lissajous (Steckenrider et al. 2024)
``x = cx + A sin(a t + delta), y = cy + A sin(b t)``; parallel track (lawnmower) sweeps rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from uav_soil.errors import ConfigError

__all__ = [
    "PATTERNS",
    "PatternConfig",
    "PatternName",
    "expanding_square",
    "lawnmower",
    "lissajous",
    "make_pattern",
]

PatternName = Literal["expanding_square", "lissajous", "lawnmower"]
PATTERNS: tuple[PatternName, ...] = ("expanding_square", "lissajous", "lawnmower")

# East, south, west, north in (x east, y south).
_ES_DIRS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def expanding_square(center: tuple[float, float], spacing: float, reach: float) -> np.ndarray:
    """Waypoints every ``spacing`` along an expanding square from ``center`` (excluded),
    until a leg reaches ``reach`` from the centre. Shape (N, 2)."""
    if not spacing > 0:
        raise ConfigError(f"pattern spacing must be > 0, got {spacing}")
    pts: list[tuple[float, float]] = []
    x, y = center
    k = 1
    while True:
        n_steps = (k + 1) // 2  # ceil(k/2) waypoints of one spacing
        dx, dy = _ES_DIRS[(k - 1) % 4]
        for _ in range(n_steps):
            x += dx * spacing
            y += dy * spacing
            pts.append((x, y))
        if n_steps * spacing > 2.0 * reach + spacing:
            break
        k += 1
    return np.asarray(pts, dtype=np.float64)


def lissajous(center: tuple[float, float], amplitude: float, *, a: float = 3.0, b: float = 4.0,
              delta: float = 0.0, n_points: int = 408) -> np.ndarray:
    """``n_points`` scan points at linearly spaced t in (0, 2*pi] (t = 0 is the centre when
    delta = 0). With an irrational ratio the curve never closes; one 2*pi sweep is used.
    Shape (N, 2)."""
    if not amplitude > 0:
        raise ConfigError(f"Lissajous amplitude must be > 0, got {amplitude}")
    if n_points < 2:
        raise ConfigError(f"Lissajous needs at least 2 points, got {n_points}")
    if not (a > 0 and b > 0):
        raise ConfigError(f"Lissajous frequencies must be > 0, got a={a}, b={b}")
    t = np.linspace(0.0, 2.0 * math.pi, n_points + 1)[1:]
    cx, cy = center
    return np.column_stack((cx + amplitude * np.sin(a * t + delta), cy + amplitude * np.sin(b * t)))


def lawnmower(bounds: tuple[float, float, float, float], spacing: float,
              start: tuple[float, float] | None = None) -> np.ndarray:
    """Parallel-track sweep of ``bounds = (x_min, y_min, x_max, y_max)`` with tracks
    ``spacing`` apart, waypoints every ``spacing`` along them. With ``start`` the sweep begins
    at the corner nearest to it. Shape (N, 2)."""
    x_min, y_min, x_max, y_max = bounds
    if not spacing > 0:
        raise ConfigError(f"pattern spacing must be > 0, got {spacing}")
    if not (x_max > x_min and y_max > y_min):
        raise ConfigError(f"lawnmower bounds are empty: {bounds}")
    half = spacing / 2.0
    xs = np.arange(x_min + half, x_max - half + 1e-9, spacing)
    ys = np.arange(y_min + half, y_max - half + 1e-9, spacing)
    if xs.size == 0:
        xs = np.array([(x_min + x_max) / 2.0])
    if ys.size == 0:
        ys = np.array([(y_min + y_max) / 2.0])
    if start is not None:
        sx, sy = start
        if abs(sx - xs[-1]) < abs(sx - xs[0]):
            xs = xs[::-1]
        if abs(sy - ys[-1]) < abs(sy - ys[0]):
            ys = ys[::-1]
    rows = []
    for i, y in enumerate(ys):
        row_x = xs if i % 2 == 0 else xs[::-1]
        rows.append(np.column_stack((row_x, np.full_like(row_x, y))))
    return np.concatenate(rows)


@dataclass(frozen=True, kw_only=True)
class PatternConfig:
    """Geometry of the search patterns, in the unit of the world they run in."""

    spacing: float = 25.0
    """Waypoint spacing d (expanding square, lawnmower): the footprint at the operating
    height with no overlap; 25 px at zh = 0 for the paper."""
    lissajous_amplitude: float = 480.0
    """Lissajous amplitude A (480 px for a 1000 px map)."""
    lissajous_a: float = 3.0
    """Lissajous x frequency a (3:4 by default; Steckenrider et al. favour a/b near 0.8)."""
    lissajous_b: float = 4.0
    """Lissajous y frequency b."""
    lissajous_delta: float = 0.0
    """Lissajous phase delta; 0 starts the curve at the centre."""
    lissajous_points: int = 408
    """Scan points over one period (mean spacing about 25 px at the defaults)."""

    def __post_init__(self) -> None:
        for name in ("spacing", "lissajous_amplitude", "lissajous_a", "lissajous_b"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a number > 0, got {v}")
        if not math.isfinite(self.lissajous_delta):
            raise ConfigError(f"lissajous_delta must be finite, got {self.lissajous_delta}")
        if self.lissajous_points < 2:
            raise ConfigError(f"lissajous_points must be >= 2, got {self.lissajous_points}")

    @classmethod
    def irrational(cls, **kw: float) -> PatternConfig:
        """Lissajous with the irrational ratio a/b = golden ratio / 2 ≈ 0.809 (b = 4)."""
        return cls(lissajous_a=2.0 * (1.0 + math.sqrt(5.0)) / 2.0, lissajous_b=4.0, **kw)  # type: ignore[arg-type]


def make_pattern(name: PatternName, cfg: PatternConfig, center: tuple[float, float],
                 bounds: tuple[float, float, float, float]) -> np.ndarray:
    """Waypoints of a named pattern around ``center`` inside ``bounds``."""
    if name == "expanding_square":
        x_min, y_min, x_max, y_max = bounds
        reach = max(center[0] - x_min, x_max - center[0], center[1] - y_min, y_max - center[1])
        return expanding_square(center, cfg.spacing, reach)
    if name == "lissajous":
        return lissajous(center, cfg.lissajous_amplitude, a=cfg.lissajous_a, b=cfg.lissajous_b,
                         delta=cfg.lissajous_delta, n_points=cfg.lissajous_points)
    if name == "lawnmower":
        return lawnmower(bounds, cfg.spacing, start=center)
    raise ConfigError(f"unknown pattern {name!r}; choose from {', '.join(PATTERNS)}")
