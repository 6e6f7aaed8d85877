"""The compiled episode loop's Python driver: per-level constants, views, noise draws, and
the dispatch to the compiled steps of :mod:`uav_soil.search._fast` (see its docstring for
why the results are bit-identical to :func:`uav_soil.search.episode.run_episode`)."""

from __future__ import annotations

import functools
import math
from typing import Any

import cv2
import numpy as np

from uav_soil.search._fast import (
    _DEEPEST,
    _DONE,
    _EXPLORE,
    _N_FIXED,
    _N_FS,
    _N_IST,
    _N_LV,
    _STATUS_NAMES,
    AVAILABLE,
    _explore,
    _observe_decide,
    _toward,
)
from uav_soil.search.heuristic import largest_blob
from uav_soil.search.policy import _deepest_point
from uav_soil.world.camera import LEVELS
from uav_soil.world.view import render_view

__all__ = ["run_fast"]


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
