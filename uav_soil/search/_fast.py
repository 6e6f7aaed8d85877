"""A compiled episode loop for the search methods (numba, optional).

Bit-identical to :func:`uav_soil.search.episode.run_episode` for the same Generators: the
random draws are the same calls in the same order (``normal`` then ``random(25, 25)`` per
observation from the observation stream; one ``random()`` per dive/explore decision from the
policy stream, drawn ahead in one call, which yields the same numbers), the view is still
rendered by :func:`render_view` (OpenCV's INTER_AREA), every per-level constant comes from
the same Python functions, and the distance to a waypoint is computed with Python's
``math.hypot`` (numba's differs in the last bit). What the compiled part replaces is the
Python overhead: the blend and threshold, the found test, the largest external contour with
its area and centroid (border following on the binary image, exact in integer arithmetic,
checked against cv2.findContours/contourArea/moments in the tests) and the decision rules
(naive, heuristic, ours; ours' rare deepest-pixel step is handed back to the policy's own
OpenCV code; seek's rule is its own source compiled, see ``_fast_seek``).

Without numba, :func:`run_fast` returns None and callers use the plain path.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import cv2
import numpy as np

from uav_soil.search._fast_blob import AVAILABLE, _blob, _njit, largest_blob_fast
from uav_soil.search.heuristic import largest_blob
from uav_soil.search.policy import _deepest_point
from uav_soil.world.camera import LEVELS
from uav_soil.world.view import render_view

__all__ = ["AVAILABLE", "largest_blob_fast", "run_fast"]

_RUNNING, _DONE, _EXPLORE, _DEEPEST = 0, 1, 2, 3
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
def _int_parts(it: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    n = side * side
    lab = it[_N_IST:_N_IST + n].reshape((side, side))
    return it[:_N_IST], lab, it[_N_IST + n:_N_IST + 2 * n], it[_N_IST + 2 * n:_N_IST + 3 * n]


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
    ist, lab, qr, qc = _int_parts(it, work.shape[1])
    pad, ext = work[0], work[1]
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


@functools.lru_cache(maxsize=32)
def _template(config: Any, heuristic: Any, kind: int, width: int, height: int
              ) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """The packed float state with every per-level constant (from the same Python functions
    the plain path calls), the per-level noise weight and the crop sides."""
    from uav_soil.search.episode import _found_count
    from uav_soil.world.visibility import sigmoid

    fp, vis = config.footprint, config.visibility
    n_img = fp.image_px
    levels = range(_N_LV)
    prm = [vis.threshold, vis.noise_fraction,
           _found_count(config.found_soil_fraction, n_img * n_img),
           config.found_max_level, config.max_steps, kind, width - 1, height - 1,
           (n_img - 1) / 2.0, 1 if heuristic.on_sighting == "descend" else 0,
           1 if heuristic.f_means == "dive" else 0, vis.nu_sd, heuristic.stall_steps,
           heuristic.stall_radius ** 2, heuristic.exhausted_radius ** 2]
    fl = np.concatenate((np.zeros(_N_FS), np.array(prm, np.float64),
                         [fp.side_px(lv) for lv in levels], [fp.gamma(lv) for lv in levels],
                         [sigmoid(lv / LEVELS / heuristic.theta) for lv in levels],
                         [vis.base_alpha(lv) for lv in levels], np.zeros(3),
                         # ours: the last positions and the exhausted blobs
                         np.zeros(2 * heuristic.stall_steps + 2 * (config.max_steps + 1))))
    assert fl.size == _N_FIXED + 2 * heuristic.stall_steps + 2 * (config.max_steps + 1)
    alpha = np.array([vis.base_alpha(lv) for lv in levels], np.float64)
    fl.flags.writeable = False
    alpha.flags.writeable = False
    return fl, alpha, tuple(fp.crop_px(lv) for lv in levels)


def run_fast(world: Any, spec: Any, config: Any, heuristic: Any, waypoints: np.ndarray,
             obs_rng: np.random.Generator, policy_rng: np.random.Generator,
             views: dict[tuple[int, int, int], np.ndarray] | None = None,
             seek: Any = None) -> tuple[str, int, float, float, float, int] | None:
    """(status, steps, distance, x, y, level) of one episode, or None when this path does not
    cover the case (numba missing).

    ``views`` caches resized views by (crop side, x0, y0) between the episodes of one map
    (INTER_AREA at a non-integer scale costs up to ~16 µs); pass a fresh dict per map.
    ``seek`` is the SeekConfig of the ``seek`` methods (default: its defaults)."""
    if not AVAILABLE:
        return None
    kind = {"naive": 0, "heuristic": 1, "ours": 2, "seek": 3}[spec.kind]
    seek_call = None
    if kind == 3:
        from uav_soil.search._fast_seek import seek_runner

        seek_call = seek_runner(config, heuristic, seek, world, waypoints)
    template, base_alpha, crop = _template(config, heuristic, kind, world.width_px,
                                           world.height_px)
    n_img = config.footprint.image_px
    side = n_img + 2
    fl = template.copy()
    fl[0], fl[1] = world.center_px
    it = np.zeros(_N_IST + 3 * side * side, np.int64)
    it[0] = config.start_level
    work = np.zeros((2, side, side), np.uint8)
    # At most one decision draw per step; random(n) yields what n random() calls would.
    pol = policy_rng.random(config.max_steps + 1) if kind in (1, 2) else _NO_DRAWS
    mask = world.mask
    nu_sd = config.visibility.nu_sd
    normal, uniform = obs_rng.normal, obs_rng.random
    shape = (n_img, n_img)
    uni = np.empty(shape)
    first = True
    h_px, w_px = mask.shape
    while True:
        level = int(it[0])
        k = crop[level]
        # render_view's interior case inline (round() as there); the rest goes through it.
        x0, y0 = round(float(fl[0])) - k // 2, round(float(fl[1])) - k // 2
        if x0 >= 0 and y0 >= 0 and x0 + k <= w_px and y0 + k <= h_px:
            if k == n_img:
                view = mask[y0:y0 + k, x0:x0 + k]
            elif views is None:
                view = cv2.resize(mask[y0:y0 + k, x0:x0 + k], shape,
                                  interpolation=cv2.INTER_AREA)
            else:
                key = (k, x0, y0)
                view = views.get(key)
                if view is None:
                    view = views[key] = cv2.resize(mask[y0:y0 + k, x0:x0 + k], shape,
                                                   interpolation=cv2.INTER_AREA)
        else:
            view = render_view(mask, float(fl[0]), float(fl[1]), k, out_px=n_img)
        # VisibilityModel.observe's draws: nu, then the noise uniforms.
        alpha = min(1.0, max(0.0, base_alpha[level] + float(normal(0.0, nu_sd))))
        uniform(out=uni)  # fills in place: the same numbers as random(shape)
        if seek_call is None:
            code = _observe_decide(view, alpha, uni, first, fl, it, waypoints, pol, work)
        else:
            code = seek_call(view, alpha, uni, first, fl, it, work)
        first = False
        if code == _EXPLORE:
            code = _explore(math.hypot(float(fl[3]), float(fl[4])), fl, it)
        elif code == _DEEPEST:
            binary = work[0, 1:-1, 1:-1] != 0
            sighting = largest_blob(binary)
            assert sighting is not None
            u, v = _deepest_point(binary, sighting.contour)
            code = _toward(u, v, fl, it)
        if code == _DONE:
            break
    return (_STATUS_NAMES[int(it[3])], int(it[2]), float(fl[2]), float(fl[0]), float(fl[1]),
            int(it[0]))


_NO_DRAWS = np.zeros(1)
