"""A compiled episode loop for the search methods (numba, optional).

Bit-identical to :func:`uav_soil.search.episode.run_episode` for the same Generators: the
random draws are the same numbers in the same order (``normal`` then ``random(25, 25)`` per
observation from the observation stream, read off its raw PCG64 outputs with numpy's own
ziggurat and 53-bit rule: a trial's episodes all start from the same state, so the outputs
are drawn once a trial and shared, ``_fast_run.ObservationDraws``; one ``random()`` per
dive/explore decision from the policy stream, drawn ahead in one call, which yields the same
numbers), the view is OpenCV's INTER_AREA reproduced (``_area_resize``), every per-level
constant comes from the same Python functions, and the distance to a waypoint is computed
with Python's ``math.hypot`` (numba's differs in the last bit). What the compiled part
replaces is the Python overhead: the blend and threshold, the found test, the largest
external contour with its area and centroid (border following on the binary image, exact in
integer arithmetic, checked against cv2.findContours/contourArea/moments in the tests) and
the decision rules (naive, heuristic, ours; ours' rare deepest-pixel step is handed back to
the policy's own OpenCV code; seek's rule is its own source compiled, see ``_fast_seek``).

Without numba, :func:`uav_soil.search._fast_run.run_fast` returns None and callers use the
plain path.

Its parts: the blob analysis in ``_fast_blob``, the views in ``_fast_view``, the draws in
``_fast_draws``; here the state, the decision rules and the loops; the Python driver in
``_fast_run``, seek's loop in ``_fast_seek``. numba checks a cached function against its own
file only, so this module's compiled functions, whose code includes those modules', have
their caches stamped with those files too (``_jit.stamp_with_callees``).
"""

from __future__ import annotations

import math

import numpy as np

from uav_soil.search import _fast_blob, _fast_draws, _fast_view
from uav_soil.search._fast_blob import _blob
from uav_soil.search._fast_draws import _draw_observation
from uav_soil.search._fast_view import _cached_view
from uav_soil.search._jit import AVAILABLE, stamp_with_callees
from uav_soil.search._jit import njit as _njit
from uav_soil.world.camera import LEVELS

__all__ = ["AVAILABLE"]

_RUNNING, _DONE, _EXPLORE, _DEEPEST, _REFILL = 0, 1, 2, 3, 4
_ST_RUNNING, _ST_FOUND, _ST_TRUNCATED, _ST_OOB = 0, 1, 2, 3
_STATUS_NAMES = ("running", "found", "truncated", "out_of_bounds")

_N_FS, _N_PRM, _N_LV = 5, 15, LEVELS + 1
_N_IST = 7
_N_FIXED = _N_FS + _N_PRM + 4 * _N_LV + 3  # fs, prm, four level tables, blob


@_njit
def _float_parts(fl: np.ndarray) -> tuple[np.ndarray, ...]:
    a = _N_FS
    b = a + _N_PRM
    c = b + _N_LV
    d = c + _N_LV
    e = d + _N_LV
    f = e + _N_LV
    return fl[:a], fl[a:b], fl[b:c], fl[c:d], fl[d:e], fl[e:f], fl[f:f + 3]


@_njit
def _int_parts(it: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The integer state and the two flood-fill queues (the labels are ``work[2]``)."""
    n = side * side
    return it[:_N_IST], it[_N_IST:_N_IST + n], it[_N_IST + n:_N_IST + 2 * n]


@_njit
def _apply(fs: np.ndarray, ist: np.ndarray, side: np.ndarray, xmax: float, ymax: float,
           dx: float, dy: float, dlevel: int) -> int:
    """Episode.step: count the action, stop out of bounds, else move and add the distance."""
    ist[2] += 1
    nx, ny = fs[0] + dx, fs[1] + dy
    if not (0.0 <= nx <= xmax and 0.0 <= ny <= ymax):
        ist[3] = _ST_OOB
        return _DONE
    level = ist[0]
    new_level = min(LEVELS, max(0, level + dlevel))
    dz = side[new_level] - side[level]
    fs[2] += math.sqrt(dx * dx + dy * dy + dz * dz)
    fs[0], fs[1] = nx, ny
    ist[0] = new_level
    return _RUNNING


@_njit
def _observe_end(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                 prm: np.ndarray, ist: np.ndarray, pad: np.ndarray) -> bool:
    """Threshold the new view into ``pad`` and test found/truncated (not on the first)."""
    h, w = view.shape
    threshold, frac = prm[0], prm[1]
    # np.rint(v) >= t without a ufunc call per pixel: v > t - 0.5, or exactly t - 0.5 when
    # rounding half to even goes up (t even). t - 0.5 is exact in binary.
    half_below = threshold - 0.5
    tie_up = int(threshold) % 2 == 0
    keep = 1.0 - alpha
    bump = 255.0 * alpha
    count = 0
    for r in range(h):
        for c in range(w):
            v = view[r, c] * keep
            if uni[r, c] < frac:
                v = v + bump
            on = v > half_below or (v == half_below and tie_up)
            pad[r + 1, c + 1] = 1 if on else 0
            count += 1 if on else 0
    level = ist[0]
    if not first:
        if level <= prm[3] and count >= prm[2]:
            ist[3] = _ST_FOUND
            return True
        if ist[2] >= prm[4]:
            ist[3] = _ST_TRUNCATED
            return True
    return False


@_njit
def _observe_decide(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                    fl: np.ndarray, it: np.ndarray, wps: np.ndarray, pol: np.ndarray,
                    work: np.ndarray) -> int:
    """Threshold the new view, test found/truncated, decide and apply the next action.

    Returns _DONE, _RUNNING (render the next view), _EXPLORE (the caller computes the
    waypoint distance with math.hypot and calls _explore) or _DEEPEST (the caller finds the
    blob's deepest pixel and calls _toward). The state is packed into few
    arrays because numba's call overhead grows with the number of arguments.
    """
    fs, prm, side, gamma, fprob, _, blob = _float_parts(fl)
    ist, qr, qc = _int_parts(it, work.shape[1])
    pad, ext, lab = work[0], work[1], work[2]
    if _observe_end(view, alpha, uni, first, prm, ist, pad):
        return _DONE
    level = ist[0]
    down = -1 if level > 0 else 0
    up = 1 if level < LEVELS else 0
    n_wp = wps.shape[0]
    if prm[5] == 0:  # naive: next waypoint at the lowest height
        i = ist[1] % n_wp
        ist[1] += 1
        return _apply(fs, ist, side, prm[6], prm[7], wps[i, 0] - fs[0], wps[i, 1] - fs[1],
                      down)
    has = _blob(pad, lab, ext, qr, qc, blob)
    if prm[5] == 2:
        return _ours(has, fl, ist, pad, wps, pol)
    if has:
        g = gamma[level]
        du = g * (blob[1] - prm[8])
        dv = g * (blob[2] - prm[8])
        # image_to_map_offset at yaw 0: cos = 1, sin = 0, the same float operations.
        dx = du * 1.0 - dv * 0.0
        dy = du * 0.0 + dv * 1.0
        return _apply(fs, ist, side, prm[6], prm[7], dx, dy, down if prm[9] == 1 else up)
    hit = pol[ist[4]] < fprob[level]
    ist[4] += 1
    dive = hit if prm[10] == 1 else not hit
    if dive:
        return _apply(fs, ist, side, prm[6], prm[7], 0.0, 0.0, down)
    i = ist[1] % n_wp
    fs[3] = wps[i, 0] - fs[0]
    fs[4] = wps[i, 1] - fs[1]
    return _EXPLORE


@_njit
def _to_explore(fs: np.ndarray, ist: np.ndarray, wps: np.ndarray) -> int:
    i = ist[1] % wps.shape[0]
    fs[3] = wps[i, 0] - fs[0]
    fs[4] = wps[i, 1] - fs[1]
    return _EXPLORE


@_njit
def _toward(u: float, v: float, fl: np.ndarray, ist: np.ndarray) -> int:
    """SearchPolicy._toward_centroid: gamma * (point - image centre), one level down/up."""
    fs, prm, side, gamma, _, _, _ = _float_parts(fl)
    level = ist[0]
    g = gamma[level]
    du = g * (u - prm[8])
    dv = g * (v - prm[8])
    dx = du * 1.0 - dv * 0.0
    dy = du * 0.0 + dv * 1.0
    down = -1 if level > 0 else 0
    up = 1 if level < LEVELS else 0
    return _apply(fs, ist, side, prm[6], prm[7], dx, dy, down if prm[9] == 1 else up)


@_njit
def _ours(has: bool, fl: np.ndarray, ist: np.ndarray, pad: np.ndarray, wps: np.ndarray,
          pol: np.ndarray) -> int:
    """SearchPolicy._ours: exhausted blobs, stall detection, deepest point (via Python)."""
    fs, prm, side, gamma, fprob, _, blob = _float_parts(fl)
    n_stall = int(prm[12])
    n_exh = int(prm[4]) + 1
    mem = fl[_N_FIXED:]
    rx, ry = mem[:n_stall], mem[n_stall:2 * n_stall]
    exx = mem[2 * n_stall:2 * n_stall + n_exh]
    exy = mem[2 * n_stall + n_exh:2 * n_stall + 2 * n_exh]
    level = ist[0]
    if has:
        g = gamma[level]
        du = g * (blob[1] - prm[8])
        dv = g * (blob[2] - prm[8])
        cx = fs[0] + (du * 1.0 - dv * 0.0)
        cy = fs[1] + (du * 0.0 + dv * 1.0)
        for k in range(ist[6]):
            ax, ay = cx - exx[k], cy - exy[k]
            if ax * ax + ay * ay <= prm[14]:
                ist[5] = 0
                return _to_explore(fs, ist, wps)
        if level == 0:
            n = ist[5]
            if n == n_stall:  # keep the last n_stall positions, oldest first
                for k in range(n_stall - 1):
                    rx[k], ry[k] = rx[k + 1], ry[k + 1]
                n -= 1
            rx[n], ry[n] = fs[0], fs[1]
            ist[5] = n + 1
            if ist[5] == n_stall:
                mx = 0.0
                my = 0.0
                for k in range(n_stall):
                    mx += rx[k]
                for k in range(n_stall):
                    my += ry[k]
                mx = mx / n_stall
                my = my / n_stall
                stalled = True
                for k in range(n_stall):
                    ax, ay = rx[k] - mx, ry[k] - my
                    if not ax * ax + ay * ay <= prm[13]:
                        stalled = False
                        break
                if stalled:
                    e = ist[6]
                    exx[e], exy[e] = mx, my
                    ist[6] = e + 1
                    ist[5] = 0
                    return _to_explore(fs, ist, wps)
        else:
            ist[5] = 0
        col, row = int(np.rint(blob[1])), int(np.rint(blob[2]))
        if not (0 <= row < pad.shape[0] - 2 and 0 <= col < pad.shape[1] - 2
                and pad[row + 1, col + 1] != 0):
            return _DEEPEST  # a C-shaped blob: the caller finds its deepest pixel
        return _toward(blob[1], blob[2], fl, ist)
    ist[5] = 0
    if level == 0:
        return _to_explore(fs, ist, wps)  # a dive cannot go lower
    hit = pol[ist[4]] < fprob[level]
    ist[4] += 1
    dive = hit if prm[10] == 1 else not hit
    if dive:
        return _apply(fs, ist, side, prm[6], prm[7], 0.0, 0.0, -1)
    return _to_explore(fs, ist, wps)


@_njit
def _explore(dist: float, fl: np.ndarray, it: np.ndarray) -> int:
    """SearchPolicy._explore: at most one footprint toward the waypoint, climbing a level."""
    fs, prm, side, _, _, _, _ = _float_parts(fl)
    ist = it[:_N_IST]
    dx, dy = fs[3], fs[4]
    level = ist[0]
    reach = side[level]
    if dist <= reach:
        ist[1] += 1
    else:
        dx, dy = dx * reach / dist, dy * reach / dist
    return _apply(fs, ist, side, prm[6], prm[7], dx, dy, 1 if level < LEVELS else 0)


@_njit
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


@_njit
def _hypot(a: float, b: float) -> float:
    """Python's math.hypot for two finite values, bit for bit (numba's, libm's, differs in
    the last bit for ~0.5 % of inputs): scale to [0.5, 1), sum the exact squares with
    compensation, take the root and correct it once by the residual."""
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


@_njit
def _episode(mask: np.ndarray, fl: np.ndarray, it: np.ndarray, work: np.ndarray,
             wps: np.ndarray, pol: np.ndarray, raw: np.ndarray, cur: np.ndarray,
             uni: np.ndarray, nu_sd: float,
             base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
             tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
             cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
             fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray) -> int:
    """The whole episode loop (naive, heuristic, ours) until it ends (_DONE), needs the
    deepest pixel of a C-shaped blob (_DEEPEST: the caller steps and calls again) or more
    draws (_REFILL: the caller extends ``raw`` and calls again; the step is redone).

    Per step, as run_episode: the view, then the observation's draws from the observation
    stream's raw 64-bit outputs ``raw`` at ``cur[0]`` (what its Generator would give:
    ``normal(0, nu_sd)``, then ``random((n, n))``); then threshold, decide and move.
    ``cur[1]`` counts the observations made (the first one is the start's), ``cur[2]`` the
    waypoints asked of the pattern by a heuristic or ours (every _EXPLORE; a naive method
    reads one every step).
    """
    while True:
        level = it[0]
        view = _cached_view(mask, fl[0], fl[1], level, crop_k, modes, tab_i, tab_a, tab_lo,
                            cache_keys, cache_slot, store, fill, crop, buf, acc)
        alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
        if math.isnan(alpha):
            return _REFILL
        code = _observe_decide(view, alpha, uni, cur[1] == 1, fl, it, wps, pol, work)
        if code == _EXPLORE:
            cur[2] += 1
            code = _explore(_hypot(fl[3], fl[4]), fl, it)
        if code != _RUNNING:  # _DONE, or _DEEPEST for the caller
            return code


@_njit
def _seek_observe(mask: np.ndarray, fl: np.ndarray, it: np.ndarray, work: np.ndarray,
                  raw: np.ndarray, cur: np.ndarray, uni: np.ndarray, nu_sd: float,
                  base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
                  tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
                  cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
                  fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray,
                  act: np.ndarray) -> int:
    """seek's half of a step (``_fast_seek.seek_episode`` calls it, then seek's decision,
    ``seek.seek_step``, compiled from that module's own source).

    First the pending decision: when ``act[0]`` is set, Episode.step's move by ``act[1:4]``
    (dx, dy, dlevel), which may end the episode out of bounds. Then, still running, the
    observation as ``_episode`` makes it (the view, its draws from ``raw`` at ``cur[0]``,
    the threshold into ``work[0]``) and the found and truncated tests. Returns _DONE,
    _RUNNING (seek decides on ``work[0]``) or _REFILL (extend ``raw`` and call again: the
    move is not made twice)."""
    fs, prm, side, _, _, _, _ = _float_parts(fl)
    ist = it[:_N_IST]
    if act[0] != 0.0:
        act[0] = 0.0
        if _apply(fs, ist, side, prm[6], prm[7], act[1], act[2], int(act[3])) == _DONE:
            return _DONE
    level = ist[0]
    view = _cached_view(mask, fs[0], fs[1], level, crop_k, modes, tab_i, tab_a, tab_lo,
                        cache_keys, cache_slot, store, fill, crop, buf, acc)
    alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
    if math.isnan(alpha):
        return _REFILL
    if _observe_end(view, alpha, uni, cur[1] == 1, prm, ist, work[0]):
        return _DONE
    return _RUNNING


# Their compiled code includes the blob analysis, the views and the draws of those modules.
DEPENDENCIES_STAMPED = stamp_with_callees(globals(), _fast_blob, _fast_view, _fast_draws)
"""Whether this module's compiled functions' caches are stamped with their callees' files."""
