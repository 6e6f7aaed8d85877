"""A compiled episode loop for the search methods (numba, optional).

Bit-identical to :func:`uav_soil.search.episode.run_episode` for the same Generators: the
random draws are the same numbers in the same order (``normal`` then ``random(25, 25)`` per
observation from the observation stream, read off its raw PCG64 outputs with numpy's own
ziggurat and 53-bit rule: a trial's episodes all start from the same state, so the outputs
are drawn once a trial and shared, ``_fast_run.ObservationDraws``; one ``random()`` per
dive/explore decision from the policy stream, drawn ahead in one call, which yields the same
numbers), the view is OpenCV's INTER_AREA reproduced (``_area_resize``), and every per-level
constant comes from the same Python functions. What the compiled part replaces is the
Python overhead: the blend and threshold, the found test, the largest external contour with
its area and centroid (border following on the binary image, exact in integer arithmetic,
checked against cv2.findContours/contourArea/moments in the tests). The decision rules are
not copied here: the loop calls the rules' own step functions (:mod:`uav_soil.search.rules`,
compiled from the source the plain path interprets) through :func:`_decide`; ours' rare
deepest-pixel request is handed back to the Python driver (OpenCV), seek's loop is in
``_fast_seek``.

Without numba, :func:`uav_soil.search._fast_run.run_fast` returns None and callers use the
plain path.

Its parts: the blob analysis in ``_fast_blob``, the views in ``_fast_view``, the draws in
``_fast_draws``; here the episode's records, the world's side of a step and the loops; the
Python driver in ``_fast_run``, seek's loop in ``_fast_seek``. numba checks a cached
function against its own file only, so this module's compiled functions, whose code
includes those modules' and the rules', have their caches stamped with those files too
(``_jit.stamp_with_callees``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_soil.search._fast_blob import _blob
from uav_soil.search._fast_draws import _draw_observation
from uav_soil.search._fast_view import _cached_view
from uav_soil.search._jit import AVAILABLE, stamp_with_callees
from uav_soil.search._jit import njit as _njit
from uav_soil.search.rules import heuristic as _heuristic
from uav_soil.search.rules import naive as _naive
from uav_soil.search.rules import ours as _ours
from uav_soil.search.rules._common import R_NEED_DEEPEST
from uav_soil.search.rules._record import Record
from uav_soil.world.camera import LEVELS

__all__ = ["AVAILABLE", "EPISODE", "EPISODE_CONSTANTS", "K_HEURISTIC", "K_NAIVE", "K_OURS"]

_RUNNING, _DONE, _DEEPEST, _REFILL = 0, 1, 3, 4
_ST_RUNNING, _ST_FOUND, _ST_TRUNCATED, _ST_OOB = 0, 1, 2, 3
_STATUS_NAMES = ("running", "found", "truncated", "out_of_bounds")
K_NAIVE, K_HEURISTIC, K_OURS = 0, 1, 2
"""The rules :func:`_decide` calls compiled (``_fast_run.COMPILED`` names them)."""

EPISODE = Record("Episode", [
    ("x", np.float64), ("y", np.float64), ("level", np.int64),  # the position
    ("distance", np.float64), ("steps", np.int64), ("status", np.int64),  # _ST_*
])
"""The world's side of an episode (Episode's position, counters and status)."""

EPISODE_CONSTANTS = Record("EpisodeConstants", [
    ("threshold", np.float64), ("noise_fraction", np.float64),  # the visibility's
    ("found_count", np.int64), ("found_max_level", np.int64),  # found: soil pixels, level
    ("max_steps", np.int64), ("x_max", np.float64), ("y_max", np.float64),
    ("side", np.float64, LEVELS + 1),  # per level: the footprint side, world px
])
"""The rules of an episode (EpisodeConfig and the map's size)."""


@_njit
def _apply(ep: Any, ec: Any, dx: float, dy: float, dlevel: int) -> int:
    """Episode.step: count the action, stop out of bounds, else move and add the distance."""
    ep.steps += 1
    nx, ny = ep.x + dx, ep.y + dy
    if not (0.0 <= nx <= ec.x_max and 0.0 <= ny <= ec.y_max):
        ep.status = _ST_OOB
        return _DONE
    level = ep.level
    new_level = min(LEVELS, max(0, level + dlevel))
    dz = ec.side[new_level] - ec.side[level]
    ep.distance += math.sqrt(dx * dx + dy * dy + dz * dz)
    ep.x, ep.y = nx, ny
    ep.level = new_level
    return _RUNNING


@_njit
def _observe_end(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                 ec: Any, ep: Any, pad: np.ndarray) -> bool:
    """Threshold the new view into ``pad`` and test found/truncated (not on the first)."""
    h, w = view.shape
    threshold, frac = ec.threshold, ec.noise_fraction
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
    if not first:
        if ep.level <= ec.found_max_level and count >= ec.found_count:
            ep.status = _ST_FOUND
            return True
        if ep.steps >= ec.max_steps:
            ep.status = _ST_TRUNCATED
            return True
    return False


@_njit
def _decide(kind: int, io: Any, cfg: Any, st: Any, image: np.ndarray, wps: np.ndarray,
            recent: np.ndarray, exhausted: np.ndarray) -> int:
    """The registry's compiled half: the rule of ``kind`` (K_*), its own step function."""
    if kind == K_NAIVE:
        return _naive.step(io, cfg, st, image, wps, recent, exhausted)
    if kind == K_HEURISTIC:
        return _heuristic.step(io, cfg, st, image, wps, recent, exhausted)
    return _ours.step(io, cfg, st, image, wps, recent, exhausted)


@_njit
def _decide_apply(kind: int, ep: Any, ec: Any, io: Any, cfg: Any, st: Any, pad: np.ndarray,
                  wps: np.ndarray, recent: np.ndarray, exhausted: np.ndarray) -> int:
    """Decide on the image in ``pad`` and make the move: _RUNNING, _DONE, or _DEEPEST (the
    caller finds the blob's deepest pixel, sets ``io.deep_u, deep_v`` and resumes)."""
    code = _decide(kind, io, cfg, st, pad[1:-1, 1:-1], wps, recent, exhausted)
    if code == R_NEED_DEEPEST:
        return _DEEPEST
    return _apply(ep, ec, io.dx, io.dy, io.dlevel)


@_njit
def _observe_decide(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool, kind: int,
                    ep: Any, ec: Any, io: Any, cfg: Any, st: Any, wps: np.ndarray,
                    pol: np.ndarray, recent: np.ndarray, exhausted: np.ndarray,
                    work: np.ndarray, queues: np.ndarray, blob: np.ndarray) -> int:
    """Threshold the new view, test found/truncated, reduce the image to its largest blob
    (not for naive, which ignores it), decide and apply the next action."""
    pad = work[0]
    if _observe_end(view, alpha, uni, first, ec, ep, pad):
        return _DONE
    io.x = ep.x
    io.y = ep.y
    io.level = ep.level
    io.area = 0.0
    if kind != K_NAIVE and _blob(pad, work[2], work[1], queues[0], queues[1], blob):
        io.area, io.cu, io.cv = blob[0], blob[1], blob[2]
    io.deep_u = math.nan
    io.deep_v = math.nan
    io.draw = pol[st.draws]  # at most one a step: pol holds max_steps + 1
    return _decide_apply(kind, ep, ec, io, cfg, st, pad, wps, recent, exhausted)


@_njit
def _episode(mask: np.ndarray, kind: int, resume: bool, episode: np.ndarray,
             constants: np.ndarray,
             step: np.ndarray, rule_cfg: np.ndarray, rule_st: np.ndarray,
             work: np.ndarray, queues: np.ndarray, blob: np.ndarray, wps: np.ndarray,
             pol: np.ndarray, recent: np.ndarray, exhausted: np.ndarray, raw: np.ndarray,
             cur: np.ndarray, uni: np.ndarray, nu_sd: float,
             base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
             tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
             cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
             fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray) -> int:
    """The whole episode loop of a rule over the largest blob (``kind``) until it ends
    (_DONE), needs the deepest pixel of a C-shaped blob (_DEEPEST: the caller sets it in
    ``step`` and calls again with ``resume``, which first decides again on the same image)
    or more draws (_REFILL: the caller extends ``raw`` and calls again; the step is
    redone).

    Per step, as run_episode: the view, then the observation's draws from the observation
    stream's raw 64-bit outputs ``raw`` at ``cur[0]`` (what its Generator would give:
    ``normal(0, nu_sd)``, then ``random((n, n))``); then threshold, decide and move.
    ``cur[1]`` counts the observations made (the first one is the start's).
    """
    ep, ec, io = episode[0], constants[0], step[0]
    cfg, st = rule_cfg[0], rule_st[0]
    if resume:
        code = _decide_apply(kind, ep, ec, io, cfg, st, work[0], wps, recent, exhausted)
        if code != _RUNNING:
            return code
    while True:
        level = ep.level
        view = _cached_view(mask, ep.x, ep.y, level, crop_k, modes, tab_i, tab_a, tab_lo,
                            cache_keys, cache_slot, store, fill, crop, buf, acc)
        alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
        if math.isnan(alpha):
            return _REFILL
        code = _observe_decide(view, alpha, uni, cur[1] == 1, kind, ep, ec, io, cfg, st,
                               wps, pol, recent, exhausted, work, queues, blob)
        if code != _RUNNING:  # _DONE, or _DEEPEST for the caller
            return code


@_njit
def _seek_observe(mask: np.ndarray, ep: Any, ec: Any, work: np.ndarray,
                  raw: np.ndarray, cur: np.ndarray, uni: np.ndarray, nu_sd: float,
                  base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
                  tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
                  cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
                  fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray
                  ) -> int:
    """seek's observation (``_fast_seek.seek_episode`` calls it, then seek's decision,
    ``seek.seek_step``, compiled from that module's own source, then :func:`_apply`): the
    view, its draws from ``raw`` at ``cur[0]``, the threshold into ``work[0]``, as
    ``_episode`` makes it, and the found and truncated tests. Returns _DONE, _RUNNING (seek
    decides on ``work[0]``) or _REFILL (extend ``raw`` and call again)."""
    level = ep.level
    view = _cached_view(mask, ep.x, ep.y, level, crop_k, modes, tab_i, tab_a, tab_lo,
                        cache_keys, cache_slot, store, fill, crop, buf, acc)
    alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
    if math.isnan(alpha):
        return _REFILL
    if _observe_end(view, alpha, uni, cur[1] == 1, ec, ep, work[0]):
        return _DONE
    return _RUNNING


# Their compiled code includes the blob analysis, the views, the draws and the rules.
DEPENDENCIES_STAMPED = stamp_with_callees(globals())
"""Whether this module's compiled functions' caches are stamped with their callees' files."""
