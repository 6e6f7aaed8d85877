"""What the decision rules over the largest blob share: the step record, their constants
and state, the reason codes, and the moves they are made of.

Every function here is written once and runs two ways: interpreted by the plain path
(:class:`~uav_soil.search.policy.SearchPolicy`) and compiled into the campaign's loop
(``_fast``). Only +, -, *, / touch floats, and the one distance is :func:`exact_hypot`
(Python's math.hypot, bit for bit, in both), so the two agree to the last bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_soil.search._jit import AVAILABLE, jitable
from uav_soil.search.rules._record import Record
from uav_soil.world.camera import LEVELS, Footprint, level_to_zh
from uav_soil.world.visibility import sigmoid

__all__ = ["BLOB_CONSTANTS", "BLOB_STATE", "REASONS", "STEP", "blob_constants",
           "exact_hypot", "explore", "no_sighting", "toward"]

# reason codes: an Action.reason, or a request to the caller (then the state is unchanged)
R_PATTERN, R_CENTROID, R_DIVE, R_EXPLORE, R_EXHAUSTED = 0, 1, 2, 3, 4
R_NEED_DRAW = 5
"""The rule needs a uniform draw in ``io.draw`` (NaN there): draw one and call again."""
R_NEED_DEEPEST = 6
"""The rule needs the blob's deepest pixel in ``io.deep_u, io.deep_v``: find it and call
again."""
REASONS = ("pattern", "centroid", "dive", "explore", "exhausted")
"""Action.reason of each reason code below R_NEED_DRAW."""

_NL = LEVELS + 1

STEP = Record("Step", [
    ("x", np.float64), ("y", np.float64), ("level", np.int64),  # the capture's position
    ("cos_yaw", np.float64), ("sin_yaw", np.float64),  # the camera's yaw
    ("area", np.float64), ("cu", np.float64), ("cv", np.float64),  # the largest blob (0: none)
    ("deep_u", np.float64), ("deep_v", np.float64),  # its deepest pixel, once asked
    ("draw", np.float64),  # the next uniform draw, NaN until asked (R_NEED_DRAW)
    ("dx", np.float64), ("dy", np.float64), ("dlevel", np.int64),  # the decision
])
"""One step's inputs (the observation, reduced to its blob) and output (the action)."""

BLOB_CONSTANTS = Record("BlobConstants", [
    ("centre", np.float64),  # the image centre, image px
    ("gamma", np.float64, _NL),  # per level: world px per image px
    ("side", np.float64, _NL),  # per level: the footprint side, world px
    ("fprob", np.float64, _NL),  # per level: f = sigmoid(zh / theta)
    ("descend", np.bool_), ("dive", np.bool_),  # on a sighting descend (else ascend); f means dive
    ("stall_steps", np.int64), ("stall_r2", np.float64), ("exhausted_r2", np.float64),
])
"""The constants of naive, heuristic and ours."""

BLOB_STATE = Record("BlobState", [
    ("wp", np.int64),  # the next waypoint of the pattern
    ("reads", np.int64),  # waypoints asked of the pattern
    ("draws", np.int64),  # uniform draws used
    ("n_recent", np.int64),  # ours: level-0 positions in ``recent``
    ("n_exhausted", np.int64),  # ours: blobs in ``exhausted``
])
"""The state of naive, heuristic and ours (ours' positions and blobs are arrays beside it)."""


def blob_constants(heuristic: Any, footprint: Footprint) -> dict[str, Any]:
    """The values of :data:`BLOB_CONSTANTS` for a HeuristicConfig and a footprint."""
    levels = range(_NL)
    return {
        "centre": (footprint.image_px - 1) / 2.0,
        "gamma": [footprint.gamma(lv) for lv in levels],
        "side": [footprint.side_px(lv) for lv in levels],
        "fprob": [sigmoid(level_to_zh(lv) / heuristic.theta) for lv in levels],
        "descend": heuristic.on_sighting == "descend",
        "dive": heuristic.f_means == "dive",
        "stall_steps": heuristic.stall_steps,
        "stall_r2": heuristic.stall_radius ** 2,
        "exhausted_r2": heuristic.exhausted_radius ** 2,
    }


def exact_hypot(a: float, b: float) -> float:
    """math.hypot; in compiled code :func:`_hypot`, which gives the same bits (numba's own,
    libm's, differs in the last bit for ~0.5 % of inputs)."""
    return math.hypot(a, b)


@jitable
def _exact_product(x: float, y: float) -> tuple[float, float]:
    """x * y as hi + lo exactly (Dekker's split; no FMA, which numba does not promise)."""
    z = x * y
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    c = 134217729.0 * y
    yh = c - (c - y)
    yl = y - yh
    return z, ((xh * yh - z) + xh * yl + xl * yh) + xl * yl


@jitable
def _hypot(a: float, b: float) -> float:
    """Python's math.hypot for two finite values, bit for bit: scale to [0.5, 1), sum the
    exact squares with compensation, take the root and correct it once by the residual."""
    a, b = abs(a), abs(b)
    mx = a if a > b else b
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale):
        hi, lo = _exact_product(x, x)
        s = csum + hi
        frac2 += hi - (s - csum)
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _exact_product(-h, h)
    s = csum + hi
    frac2 += hi - (s - csum)
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


if AVAILABLE:
    from numba.extending import overload

    @overload(exact_hypot)
    def _exact_hypot_compiled(a: Any, b: Any) -> Any:
        def impl(a: Any, b: Any) -> Any:
            return _hypot(a, b)

        return impl


@jitable
def toward(io: Any, cfg: Any, u: float, v: float) -> int:
    """Move by gamma * (image point - image centre) in map axes, one level down (or up)."""
    level = io.level
    g = cfg.gamma[level]
    du = g * (u - cfg.centre)
    dv = g * (v - cfg.centre)
    io.dx = du * io.cos_yaw - dv * io.sin_yaw
    io.dy = du * io.sin_yaw + dv * io.cos_yaw
    if cfg.descend:
        io.dlevel = -1 if level > 0 else 0
    else:
        io.dlevel = 1 if level < LEVELS else 0
    return R_CENTROID


@jitable
def explore(io: Any, cfg: Any, st: Any, wps: np.ndarray, reason: int) -> int:
    """At most one footprint toward the next waypoint (passed once within reach), one level
    up."""
    i = st.wp % wps.shape[0]
    st.reads += 1
    dx = wps[i, 0] - io.x
    dy = wps[i, 1] - io.y
    dist = exact_hypot(dx, dy)
    level = io.level
    reach = cfg.side[level]
    if dist <= reach:
        st.wp += 1
    else:
        dx, dy = dx * reach / dist, dy * reach / dist
    io.dx = dx
    io.dy = dy
    io.dlevel = 1 if level < LEVELS else 0
    return reason


@jitable
def no_sighting(io: Any, cfg: Any, st: Any, wps: np.ndarray) -> int:
    """Nothing in view: dive with probability f = sigmoid(zh / theta), else explore (or the
    reverse: ``cfg.dive`` false is Eq. 4's literal reading)."""
    if math.isnan(io.draw):
        return R_NEED_DRAW
    hit = io.draw < cfg.fprob[io.level]
    st.draws += 1
    io.draw = math.nan
    dive = hit if cfg.dive else not hit
    if dive:
        io.dx = 0.0
        io.dy = 0.0
        io.dlevel = -1 if io.level > 0 else 0
        return R_DIVE
    return explore(io, cfg, st, wps, R_EXPLORE)
