"""The full-knowledge limit: the fewest actions any method could need on a given map.

**The action model.** Every action moves the camera by ``(dx, dy)`` with ``|dx|, |dy| <=
R`` (``R = max_step_px``, by default the largest footprint crop, 88 px: the Gymnasium env's
action box) and changes the level by -1, 0 or +1 (clipped to 0..10). Every method of this
package stays inside it (tests/science/test_bound.py checks every action they take) except
the naive lawnmower, which flies to its first corner in one action; the bound does not bound
that method.

**A true find.** The episode's found test (level <= ``found_max_level`` and more than
``found_soil_fraction`` of the binary scan is soil) applied to the *noise-free* view: the
camera at a position ``p`` rounding to pixel ``c`` sees the crop around ``c``, so ``p`` is a
true find when the crop around ``c`` holds at least ``found_min_soil`` soil pixels. The set
``F`` of such pixels is a box filter of the mask (:func:`found_pixels`).

**The bound.** With ``s`` the start, ``L0`` its level and ``d = min over c in F`` of the
Chebyshev distance from ``s`` to the half-pixel square around ``c``,

    bound_steps = max(1, L0 - found_max_level, ceil(d / R)).

*Proof that it is a lower bound.* After ``n`` actions the level is at least ``L0 - n`` and
each coordinate has moved at most ``n R``; the test is applied only after an action. A
true find at step ``n`` needs level <= ``found_max_level`` (so ``n >= L0 - found_max_level``)
and a position within the rounding square of some ``c`` in ``F`` (so ``n R >= d``). The
bound is also reached (so it is the minimum) whenever the start is a whole pixel and ``R``
a whole number, as in the campaign: move along the straight line to ``c`` in ``n`` equal
steps while descending; the map is a rectangle, so the line never leaves it.

``bound_distance`` is ``sqrt(D**2 + Z**2)``: ``D`` the Euclidean distance from ``s`` to the
nearest rounding square of ``F``, ``Z = side(L0) - side(found_max_level)`` the least height
change (height counted as footprint side, as the episode's distance). By Minkowski's
inequality no path to a true find is shorter (whatever its number of steps); it is the
length of the fewest-steps path when ``d <= (L0 - found_max_level) R``, the usual case.

*What it does not bound.* The camera adds false positives (1.5 % of pixels by default), so
an episode can end ``found`` at a position just short of ``F`` (a noise-assisted find) and
so, rarely, in fewer steps than the bound; the campaign counts such episodes
(``below_bound``). Without noise the bound holds for every found episode of every method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.world.camera import LEVELS, Footprint

__all__ = ["ActionModel", "Bound", "found_pixels", "search_bound"]

try:  # optional: the same numbers without it (the window's numpy path), only slower
    import numba as _numba
except ImportError:  # pragma: no cover - exercised when numba is not installed
    _numba = None  # type: ignore[assignment]


@dataclass(frozen=True, kw_only=True)
class ActionModel:
    """What one action can do (the env's action box)."""

    max_step_px: float = 88.0
    """Largest ``|dx|`` and ``|dy|`` of one action, map px (the env's scale: the footprint
    crop at the highest level)."""
    max_dlevel: int = 1
    """Largest level change of one action."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_step_px) and self.max_step_px > 0):
            raise ConfigError(f"max_step_px must be a number > 0, got {self.max_step_px}")
        if self.max_dlevel < 1:
            raise ConfigError(f"max_dlevel must be >= 1, got {self.max_dlevel}")

    @classmethod
    def for_footprint(cls, footprint: Footprint) -> ActionModel:
        """The env's action box for a footprint: the crop side at the highest level."""
        return cls(max_step_px=float(footprint.crop_px(LEVELS)))

    def allows(self, dx: float, dy: float, dlevel: int) -> bool:
        return (abs(dx) <= self.max_step_px and abs(dy) <= self.max_step_px
                and abs(int(dlevel)) <= self.max_dlevel)


@dataclass(frozen=True, slots=True)
class Bound:
    """The full-knowledge limit of one map and start."""

    steps: int | None
    """Fewest actions to a true find, or None when none is within ``max_steps``."""
    distance_px: float
    """Least 3-D path length to a true find (NaN when ``steps`` is None)."""
    target: tuple[int, int] | None
    """A nearest true-find pixel (x, y) in the Chebyshev sense."""


def found_pixels(mask: np.ndarray, crop_px: int, found_min_soil: int) -> np.ndarray:
    """Bool (rows, cols): whether the noise-free view around each pixel passes the found
    test (at least ``found_min_soil`` soil pixels in the ``crop_px`` square centred as
    :func:`uav_soil.world.view.render_view` centres it; outside the map is not soil)."""
    if mask.ndim != 2:
        raise ConfigError(f"mask must be 2-D, got shape {mask.shape}")
    h, w = mask.shape
    k = int(crop_px)
    lo = k // 2  # render_view: x0 = cx - k // 2, x1 = x0 + k
    ii = np.zeros((h + k + 1, w + k + 1), np.int64)
    ii[lo + 1:lo + 1 + h, lo + 1:lo + 1 + w] = (mask != 0)
    ii = ii.cumsum(0).cumsum(1)
    # window of pixel (r, c): padded rows r .. r + k - 1 (padded = original + lo)
    counts = ii[k:k + h, k:k + w] - ii[:h, k:k + w] - ii[k:k + h, :w] + ii[:h, :w]
    return counts >= found_min_soil


def _found_near(mask: np.ndarray, cx: int, cy: int, r: int, k: int, min_soil: int
                ) -> tuple[np.ndarray, int, int]:
    """:func:`found_pixels` restricted to the pixels within Chebyshev ``r`` of (cx, cy):
    (found, x0, y0) with found[0, 0] the pixel (x0, y0)."""
    h, w = mask.shape
    x0, y0 = max(cx - r, 0), max(cy - r, 0)
    x1, y1 = min(cx + r + 1, w), min(cy + r + 1, h)
    lo = k // 2
    # the mask rows/cols the windows of pixels y0..y1-1 touch, zero outside the map
    sub = np.zeros((y1 - y0 + k, x1 - x0 + k), np.uint8)
    my0, my1 = max(y0 - lo, 0), min(y1 - lo + k - 1, h)
    mx0, mx1 = max(x0 - lo, 0), min(x1 - lo + k - 1, w)
    sub[my0 - (y0 - lo):my1 - (y0 - lo), mx0 - (x0 - lo):mx1 - (x0 - lo)] = (
        mask[my0:my1, mx0:mx1] != 0)
    ii = cv2.integral(sub)  # (rows + 1, cols + 1) int32
    n_r, n_c = y1 - y0, x1 - x0
    counts = (ii[k:k + n_r, k:k + n_c] - ii[:n_r, k:k + n_c] - ii[k:k + n_r, :n_c]
              + ii[:n_r, :n_c])
    return counts >= min_soil, x0, y0


def search_bound(mask: np.ndarray, start: tuple[float, float], *, footprint: Footprint,
                 found_min_soil: int, start_level: int, found_max_level: int = 0,
                 max_steps: int = 300, action: ActionModel | None = None) -> Bound:
    """The full-knowledge limit (module docstring) for a map, start and episode rules.

    Costs well under a millisecond when soil is near: the box filter is evaluated in a
    window around the start that doubles until it holds the nearest true find."""
    act = action or ActionModel.for_footprint(footprint)
    crops = {footprint.crop_px(lv) for lv in range(found_max_level + 1)}
    if crops != {footprint.image_px}:
        raise ConfigError("the bound needs the found levels to crop exactly the image size "
                          f"(no resize); crops {sorted(crops)} vs image {footprint.image_px}")
    if mask.ndim != 2:
        raise ConfigError(f"mask must be 2-D, got shape {mask.shape}")
    sx, sy = start
    cx, cy = int(math.floor(sx + 0.5)), int(math.floor(sy + 0.5))
    h, w = mask.shape
    r = 64
    while True:
        if _nearest_compiled is not None:
            x0, y0 = max(cx - r, 0), max(cy - r, 0)
            x1, y1 = min(cx + r + 1, w), min(cy + r + 1, h)
            near = _nearest_compiled(mask, x0, y0, x1, y1, footprint.image_px,
                                     found_min_soil, float(sx), float(sy))
            covers_map = x0 == 0 and y0 == 0 and (x1, y1) == (w, h)
            if near[0] >= 0:
                d_euc, d_inf, tx, ty = near[1], near[2], int(near[3]), int(near[4])
                if d_euc <= r - 1 or covers_map:
                    break
            elif covers_map:
                return Bound(None, math.nan, None)
            r *= 2
            continue
        found, x0, y0 = _found_near(mask, cx, cy, r, footprint.image_px, found_min_soil)
        ys, xs = np.nonzero(found)
        covers_map = x0 == 0 and y0 == 0 and found.shape == (h, w)
        if xs.size:
            # distances to the half-pixel rounding squares of the found pixels
            ex = np.maximum(np.abs(xs + x0 - sx) - 0.5, 0.0)
            ey = np.maximum(np.abs(ys + y0 - sy) - 0.5, 0.0)
            d_euc = float(np.sqrt(ex * ex + ey * ey).min())
            # every pixel within Euclidean r - 1 of the start is in the window
            if d_euc <= r - 1 or covers_map:
                cheb = np.maximum(ex, ey)
                i = int(np.argmin(cheb))
                d_inf = float(cheb[i])
                tx, ty = int(xs[i]) + x0, int(ys[i]) + y0
                break
        elif covers_map:
            return Bound(None, math.nan, None)
        r *= 2
    steps = max(1, start_level - found_max_level, math.ceil(d_inf / act.max_step_px))
    if steps > max_steps:
        return Bound(None, math.nan, None)
    z = max(0.0, footprint.side_px(start_level) - footprint.side_px(found_max_level))
    return Bound(int(steps), math.sqrt(d_euc * d_euc + z * z), (tx, ty))


def _nearest(mask: np.ndarray, x0: int, y0: int, x1: int, y1: int, k: int, min_soil: int,
             sx: float, sy: float) -> tuple[int, float, float, int, int]:
    """The window's true finds in one pass, as the numpy path computes them: (any found ? 1
    : -1, least Euclidean distance, the Chebyshev distance of the first (raster order)
    Chebyshev-nearest found pixel, and that pixel's x, y). Window counts from a summed-area
    table of the mask around it (outside the map is not soil)."""
    h, w = mask.shape
    lo = k // 2
    n_r, n_c = y1 - y0, x1 - x0
    rows, cols = n_r + k, n_c + k
    ii = np.zeros((rows + 1, cols + 1), np.int64)
    for rr in range(rows):
        my = y0 - lo + rr
        acc = 0
        for cc in range(cols):
            mx = x0 - lo + cc
            if 0 <= my < h and 0 <= mx < w and mask[my, mx] != 0:
                acc += 1
            ii[rr + 1, cc + 1] = ii[rr, cc + 1] + acc
    best_e = math.inf
    best_c = math.inf
    tx = ty = -1
    for rr in range(n_r):
        for cc in range(n_c):
            n = ii[rr + k, cc + k] - ii[rr, cc + k] - ii[rr + k, cc] + ii[rr, cc]
            if n < min_soil:
                continue
            ex = max(abs((cc + x0) - sx) - 0.5, 0.0)
            ey = max(abs((rr + y0) - sy) - 0.5, 0.0)
            e = math.sqrt(ex * ex + ey * ey)
            if e < best_e:
                best_e = e
            c = max(ex, ey)
            if c < best_c:
                best_c, tx, ty = c, cc + x0, rr + y0
    return (1 if tx >= 0 else -1), best_e, best_c, tx, ty


_nearest_compiled = (_numba.njit(cache=True, nogil=True)(_nearest) if _numba is not None
                     else None)
