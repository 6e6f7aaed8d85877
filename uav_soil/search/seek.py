"""``seek``: a search that looks where it can see, aims where a find is, and remembers.

The method uses only what the camera gives (the binary image, the position and level of the
capture, the camera yaw) and its own history. Each step:

1. **Blind.** Above the highest level at which the believed visibility shows soil
   (``sigmoid(zh / theta) <= max_noise_weight``) it descends, moving on along the pattern
   as it explores (below): the descent has to happen anyway, and the ground it passes is
   not marked seen (``move_blind=False`` descends on the spot: more steps, less distance).
2. **Aim.** In a trusted view it scores every image point by the soil share of the found
   window (the level-0 footprint, scaled into this image) centred there, over the part of
   the window in view, ignoring the isolated pixels of the camera's false positives and
   ground it has marked exhausted. If the best window is at least ``go_fill`` full it flies
   straight to it and descends one level: a true find needs level 0 over a window > 95 %
   soil, so the window's fill is the direct estimate of a find, where the paper's centroid
   is not. A best window at least ``min_fill`` full that leaves the image is a blob cut by
   the frame: it moves there (descending only if the part in view is ``go_fill`` full) to
   see the rest. A best window inside the image that is not full enough is a blob too
   small or thin for a find: it is marked exhausted.
3. **Settle.** At level 0 the view is the found window itself; it steps to the fullest
   (partial) window, and after ``settle_steps`` level-0 steps without a find it marks the
   spot exhausted and leaves (the paper's looping cannot last).
4. **Explore.** Otherwise it follows the pattern at its operating level (the highest
   trusted level, at most ``max_explore_level``), ``stride`` footprints a step (clipped to
   the action box), skipping the waypoints whose cell it has already seen from a trusted
   level (a coverage grid of ``cell_px`` cells). A find needs a blob wider than the level-0
   footprint, so views further apart than edge to edge still meet every such blob's
   surroundings; the gaps cost less than the steps they save. After ``blind_views`` trusted
   views in a row with no soil at all it doubts its belief and lowers the operating level
   by one, forgetting the coverage it trusted (a wrong, too optimistic theta costs steps,
   not the search).

Every action stays inside the env's action box (|dx|, |dy| <= 88 px, one level). The same
source runs two ways: interpreted by :class:`~uav_soil.search.policy.SearchPolicy` (the
plain path) and compiled by numba inside the campaign's loop (``_fast``); the tests check
the two agree bit for bit. Only +, -, *, / and sqrt touch floats, so they can.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.search.rules._record import Record
from uav_soil.world.camera import LEVELS, Footprint

__all__ = ["SEEK_CAPACITY", "SEEK_CONSTANTS", "SEEK_REASONS", "SEEK_STATE", "SeekConfig",
           "seek_grid", "seek_step", "seek_tables"]

# reason codes, and the Action.reason of each
R_EXPLORE, R_AIM, R_DESCEND, R_EXHAUSTED = 0, 1, 2, 3
SEEK_REASONS: tuple[Literal["explore", "centroid", "dive", "exhausted"], ...] = (
    "explore", "centroid", "dive", "exhausted")
"""Action.reason of each reason code (aiming reuses ``centroid``, descending ``dive``)."""
SEEK_CAPACITY = 512
"""Exhausted spots remembered (further ones are not recorded)."""

_NL = LEVELS + 1
SEEK_CONSTANTS = Record("SeekConstants", [
    ("gamma", np.float64, _NL), ("side", np.float64, _NL),  # per level, as BLOB_CONSTANTS
    ("win", np.int64, _NL),  # per level: the found window's side, image px
    ("see", np.int64), ("op0", np.int64),  # the highest trusted level; the first operating one
    ("go_fill", np.float64), ("min_fill", np.float64), ("exhausted_r2", np.float64),
    ("settle_steps", np.int64), ("blind_views", np.int64), ("cell", np.float64),
    ("stride", np.float64), ("move_blind", np.bool_),  # SeekConfig's (cell = cell_px)
    ("x_min", np.float64), ("y_min", np.float64), ("x_max", np.float64),
    ("y_max", np.float64), ("max_step", np.float64),  # the area and the action box, world px
])
"""seek's constants."""
SEEK_STATE = Record("SeekState", [
    ("wp", np.int64),  # the next waypoint of the pattern
    ("op", np.int64),  # the operating level
    ("empty", np.int64),  # trusted views in a row without soil
    ("stay", np.int64),  # aiming steps in a row (at level 0, or at a blob cut by the frame)
    ("n_exhausted", np.int64),  # spots in ``exhausted``
])
"""seek's counters (its spots, coverage grid and scratch are arrays beside it)."""


@dataclass(frozen=True, kw_only=True)
class SeekConfig:
    """Parameters of the ``seek`` method.

    The defaults were chosen on maps of seeds 5000-5999 (not the campaign's seed 0). What
    mattered: ``stride`` (1 -> 2.5: 9.3 -> 7.0 mean steps at theta 0.7 on 300 maps) and
    descending on a full window cut by the frame (7.0 -> 6.3 on 1000 maps), moving on while
    descending blind (7.3 -> 6.9 at theta 0.2); go_fill 0.6-0.9,
    settle_steps 2-4 and blind_views 8-12 change the mean by at most ~0.5 steps."""

    max_noise_weight: float = 0.83
    """A level is trusted when the believed noise weight sigmoid(zh / theta) is at most this
    (with the calibrated camera, soil stays above the threshold up to about 0.84): up to
    level 3 at theta 0.2, 7 at 0.45, 10 at 0.7."""
    max_explore_level: int = 2
    """Highest operating level: a higher view sees more per step but costs one descent step
    a level once soil is seen (2: a 37.5 px footprint, below the highest level that shows
    soil at theta 0.2, so a belief of 0.7 in a 0.2 world loses little)."""
    go_fill: float = 0.8
    """Least fill of the best found window that makes it fly there and descend."""
    min_fill: float = 0.2
    """Least fill of the best window that counts as soil at all (isolated pixels, the
    camera's false positives, are never counted)."""
    exhausted_radius: float = 25.0
    """World px around an exhausted spot whose soil is ignored afterwards."""
    settle_steps: int = 3
    """Level-0 steps without a find before the spot is marked exhausted."""
    blind_views: int = 8
    """Trusted views in a row with no soil before the operating level is lowered."""
    cell_px: float = 12.5
    """Side of a coverage cell, world px."""
    move_blind: bool = True
    """Above the trusted height, move on along the pattern while descending (fewer steps,
    more distance); False descends on the spot."""
    stride: float = 2.5
    """Explore step as a multiple of the footprint side (1: views edge to edge); at the
    default level the step is the action box's 88 px."""

    def __post_init__(self) -> None:
        if not 0.5 < self.max_noise_weight < 1.0:
            raise ConfigError(f"max_noise_weight must be in (0.5, 1), got "
                              f"{self.max_noise_weight}")
        if not 0 <= self.max_explore_level <= LEVELS:
            raise ConfigError(f"max_explore_level must be in 0..{LEVELS}")
        if not 0.0 < self.go_fill <= 1.0:
            raise ConfigError(f"go_fill must be in (0, 1], got {self.go_fill}")
        if not 0.0 < self.min_fill <= self.go_fill:
            raise ConfigError(f"min_fill must be in (0, go_fill], got {self.min_fill}")
        if not (math.isfinite(self.exhausted_radius) and self.exhausted_radius >= 0):
            raise ConfigError(f"exhausted_radius must be >= 0, got {self.exhausted_radius}")
        if self.settle_steps < 1:
            raise ConfigError(f"settle_steps must be >= 1, got {self.settle_steps}")
        if self.blind_views < 1:
            raise ConfigError(f"blind_views must be >= 1, got {self.blind_views}")
        if not (math.isfinite(self.cell_px) and self.cell_px > 0):
            raise ConfigError(f"cell_px must be > 0, got {self.cell_px}")
        if not (math.isfinite(self.stride) and 0.1 <= self.stride <= 3.0):
            raise ConfigError(f"stride must be in [0.1, 3], got {self.stride}")


def _sigmoid(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


def seek_tables(cfg: SeekConfig, *, theta: float, footprint: Footprint,
                bounds: tuple[float, float, float, float], max_step_px: float
                ) -> dict[str, Any]:
    """The values of :data:`SEEK_CONSTANTS`: per-level gamma, footprint side and found-window
    size in image px, the trusted and operating levels, the rest of the config and the
    area."""
    fp = footprint
    see = max((lv for lv in range(_NL) if _sigmoid(lv / LEVELS / theta) <= cfg.max_noise_weight),
              default=0)
    win0 = fp.crop_px(0)
    wins = [min(fp.image_px, max(1, int(math.floor(win0 / fp.gamma(lv) + 0.5))))
            for lv in range(_NL)]
    x_min, y_min, x_max, y_max = bounds
    return {"gamma": [fp.gamma(lv) for lv in range(_NL)],
            "side": [fp.side_px(lv) for lv in range(_NL)], "win": wins, "see": see,
            "op0": min(see, cfg.max_explore_level), "go_fill": cfg.go_fill,
            "min_fill": cfg.min_fill, "exhausted_r2": cfg.exhausted_radius ** 2,
            "settle_steps": cfg.settle_steps, "blind_views": cfg.blind_views,
            "cell": cfg.cell_px, "stride": cfg.stride, "move_blind": cfg.move_blind,
            "x_min": x_min, "y_min": y_min, "x_max": x_max, "y_max": y_max,
            "max_step": max_step_px}


def seek_grid(tables: dict[str, Any]) -> np.ndarray:
    """A fresh coverage grid for the area of :func:`seek_tables`' values (rows = y cells;
    1 = seen)."""
    cell = tables["cell"]
    nx = int(math.ceil((tables["x_max"] - tables["x_min"]) / cell)) + 1
    ny = int(math.ceil((tables["y_max"] - tables["y_min"]) / cell)) + 1
    return np.zeros((ny, nx), np.uint8)


def seek_step(io: Any, cfg: Any, st: Any, binary: np.ndarray, wps: np.ndarray,
              exhausted: np.ndarray, seen: np.ndarray, soil: np.ndarray) -> int:
    """One decision (module docstring) on the image ``binary`` (nonzero = soil) taken at
    ``io``'s position and camera yaw: writes ``io.dx, dy, dlevel`` and returns the reason
    code. ``exhausted`` holds the spots given up (``st.n_exhausted`` rows, at most its
    length), ``seen`` the coverage grid (:func:`seek_grid`), ``soil`` is scratch (int64,
    image side + 1 square).

    One function without helpers, so that numba can compile this very source
    (:data:`seek_step_compiled`) while the plain path interprets it."""
    x = io.x
    y = io.y
    level = io.level
    cos_p = io.cos_yaw
    sin_p = io.sin_yaw
    n = binary.shape[0]
    c = (n - 1) / 2.0
    g = cfg.gamma[level]
    cell = cfg.cell
    ny, nx = seen.shape
    explore = False
    code = R_EXPLORE
    dx = 0.0
    dy = 0.0
    dlevel = 0
    if level > cfg.see:  # blind: descend, moving on along the pattern (or on the spot)
        st.stay = 0
        if cfg.move_blind:
            explore = True
        else:
            dlevel = -1
        code = R_DESCEND
    else:
        # integral image of the soil, without isolated pixels (the camera's false positives)
        for v in range(n + 1):
            soil[v, 0] = 0
        for u in range(n + 1):
            soil[0, u] = 0
        for v in range(n):
            run = 0
            for u in range(n):
                on = binary[v, u] != 0
                if on:
                    lone = True
                    for rr in range(max(v - 1, 0), min(v + 2, n)):
                        for cc in range(max(u - 1, 0), min(u + 2, n)):
                            if (rr != v or cc != u) and binary[rr, cc] != 0:
                                lone = False
                    on = not lone
                run += 1 if on else 0
                soil[v + 1, u + 1] = soil[v, u + 1] + run
        # The fullest found window: soil over the part of it in view (at least half of it),
        # not centred near an exhausted spot; ties go to the one nearest the image centre.
        n_exh = st.n_exhausted
        r2 = cfg.exhausted_r2
        w = cfg.win[level]
        h = w // 2
        fill = -1.0
        best_d = 0
        bu = 0
        bv = 0
        for v in range(n):
            v0 = max(v - h, 0)
            v1 = min(v - h + w, n)
            for u in range(n):
                u0 = max(u - h, 0)
                u1 = min(u - h + w, n)
                area = (v1 - v0) * (u1 - u0)
                if 2 * area < w * w:
                    continue
                cnt = soil[v1, u1] - soil[v0, u1] - soil[v1, u0] + soil[v0, u0]
                f = cnt / area
                d2 = (2 * u - n + 1) * (2 * u - n + 1) + (2 * v - n + 1) * (2 * v - n + 1)
                if f < fill or (f == fill and d2 >= best_d):
                    continue
                if n_exh > 0 and cnt > 0:
                    du = g * (u - c)
                    dv = g * (v - c)
                    mx = x + (du * cos_p - dv * sin_p)
                    my = y + (du * sin_p + dv * cos_p)
                    near = False
                    for k in range(n_exh):
                        ax = mx - exhausted[k, 0]
                        ay = my - exhausted[k, 1]
                        if ax * ax + ay * ay <= r2:
                            near = True
                            break
                    if near:
                        continue
                fill = f
                best_d = d2
                bu = u
                bv = v
        du = g * (bu - c)
        dv = g * (bv - c)
        tx = du * cos_p - dv * sin_p
        ty = du * sin_p + dv * cos_p
        some = fill >= cfg.min_fill
        inside = bu - h >= 0 and bv - h >= 0 and bu - h + w <= n and bv - h + w <= n
        exhaust = False
        ex_x = x + tx
        ex_y = y + ty
        if level > 0:
            # coverage: the cells wholly inside this view
            half = 0.5 * cfg.side[level] / (abs(cos_p) + abs(sin_p))
            c0 = int(math.ceil((x - half - cfg.x_min) / cell))
            c1 = int(math.floor((x + half - cfg.x_min) / cell)) - 1
            r0 = int(math.ceil((y - half - cfg.y_min) / cell))
            r1 = int(math.floor((y + half - cfg.y_min) / cell)) - 1
            for r in range(max(r0, 0), min(r1, ny - 1) + 1):
                for cc in range(max(c0, 0), min(c1, nx - 1) + 1):
                    seen[r, cc] = 1
        if level > 0 and inside and fill >= cfg.go_fill:  # a find is there: go and descend
            st.empty = 0
            st.stay = 0
            dx = tx
            dy = ty
            dlevel = -1
            code = R_AIM
        elif some and (level == 0 or not inside):
            # at level 0: settle on the fullest window; above: a blob cut by the frame, look
            # at the rest of it. Both at most settle_steps times in a row.
            st.empty = 0
            st.stay += 1
            if st.stay <= cfg.settle_steps:
                dx = tx
                dy = ty
                code = R_AIM
                if level > 0 and fill >= cfg.go_fill:
                    dlevel = -1
            else:
                exhaust = True
                if level == 0:
                    ex_x = x
                    ex_y = y
        elif some:  # a blob too small or thin for a find
            st.empty = 0
            exhaust = True
        else:
            st.empty += 1
            if level > 0 and st.empty >= cfg.blind_views and st.op > 1:
                st.op -= 1  # doubt the belief
                st.empty = 0
                seen[:, :] = 0
        if code != R_AIM:
            st.stay = 0
            explore = True
        if exhaust:
            e = st.n_exhausted
            if e < exhausted.shape[0]:
                exhausted[e, 0] = ex_x
                exhausted[e, 1] = ex_y
                st.n_exhausted = e + 1
            code = R_EXHAUSTED
    if explore:
        # toward the next unseen waypoint at the operating level, at most one footprint
        op = st.op
        dlevel = 1 if level < op else (-1 if level > op else 0)
        n_wp = wps.shape[0]
        skipped = 0
        while skipped < n_wp:
            i = st.wp % n_wp
            ci = int(math.floor((wps[i, 0] - cfg.x_min) / cell))
            ri = int(math.floor((wps[i, 1] - cfg.y_min) / cell))
            if 0 <= ri < ny and 0 <= ci < nx and seen[ri, ci] == 0:
                break
            st.wp += 1
            skipped += 1
        if skipped == n_wp:  # everything seen: look again
            seen[:, :] = 0
        # as far along the pattern as one footprint reaches
        reach = cfg.stride * min(cfg.side[level], cfg.side[level + dlevel])
        i = st.wp % n_wp
        dx = wps[i, 0] - x
        dy = wps[i, 1] - y
        dist = math.sqrt(dx * dx + dy * dy)
        if dist <= reach:
            for _ in range(n_wp):
                j = (st.wp + 1) % n_wp
                ex = wps[j, 0] - x
                ey = wps[j, 1] - y
                if math.sqrt(ex * ex + ey * ey) > reach:
                    break
                st.wp += 1
                dx = ex
                dy = ey
            st.wp += 1
        else:
            dx = dx * reach / dist
            dy = dy * reach / dist
    # stay in the action box and in the area
    lim = cfg.max_step
    dx = min(lim, max(-lim, dx))
    dy = min(lim, max(-lim, dy))
    if x + dx < cfg.x_min:
        dx = cfg.x_min - x
    elif x + dx > cfg.x_max:
        dx = cfg.x_max - x
    if y + dy < cfg.y_min:
        dy = cfg.y_min - y
    elif y + dy > cfg.y_max:
        dy = cfg.y_max - y
    io.dx = dx
    io.dy = dy
    io.dlevel = dlevel
    return code


seek_step_compiled: Any = None
"""The same source compiled by numba, for the campaign's loop (None without numba)."""
try:
    import numba as _numba

    seek_step_compiled = _numba.njit(cache=True, nogil=True)(seek_step)
except ImportError:  # pragma: no cover - exercised when numba is not installed
    pass
