"""The compiled loop's ``seek`` episodes (see :mod:`uav_soil.search._fast`).

The decision is :func:`uav_soil.search.seek.seek_step` compiled from the same source the
plain path interprets. :func:`seek_episode` runs an episode's steps in one compiled call:
``_fast._seek_observe`` (the observation and its tests), the decision, the move
(``_fast._apply``), until the episode ends or needs more draws.

numba checks a cached function only against its own file: ``seek_episode``'s cache is
stamped with the files of the compiled code it calls as well (``_jit.stamp_with_callees``;
``DEPENDENCIES_STAMPED`` says whether it took, and a test fails when it does not).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from uav_soil.search._fast import _DONE, _RUNNING, _apply, _seek_observe
from uav_soil.search._jit import AVAILABLE, njit, stamp_with_callees
from uav_soil.search.seek import (
    SEEK_CAPACITY,
    SEEK_CONSTANTS,
    SEEK_STATE,
    SeekConfig,
    seek_grid,
    seek_step_compiled,
    seek_tables,
)
from uav_soil.world.camera import LEVELS

__all__ = ["DEPENDENCIES_STAMPED", "SeekRun", "seek_episode"]


@functools.lru_cache(maxsize=32)
def _tables(seek: SeekConfig, theta: float, footprint: Any, width: int, height: int
            ) -> tuple[np.ndarray, tuple[int, ...], int]:
    """seek's constants (read-only), its coverage grid's shape and its first operating
    level."""
    bounds = (0.0, 0.0, float(width - 1), float(height - 1))
    tables = seek_tables(seek, theta=theta, footprint=footprint, bounds=bounds,
                         max_step_px=float(footprint.crop_px(LEVELS)))
    constants = SEEK_CONSTANTS.array(**tables)
    constants.flags.writeable = False
    return constants, seek_grid(tables).shape, int(tables["op0"])


class SeekRun:
    """A fresh seek episode's decision state: the constants and its memory."""

    def __init__(self, config: Any, heuristic: Any, seek_cfg: SeekConfig | None, world: Any,
                 waypoints: np.ndarray) -> None:
        self.constants, grid, op0 = _tables(seek_cfg or SeekConfig(), heuristic.theta,
                                            config.footprint, world.width_px, world.height_px)
        self.state = SEEK_STATE.array(op=op0)
        self.wps = np.ascontiguousarray(waypoints, np.float64)
        self.exhausted = np.zeros((SEEK_CAPACITY, 2))
        self.seen = np.zeros(grid, np.uint8)
        n = config.footprint.image_px + 1
        self.soil = np.zeros((n, n), np.int64)


def _seek_episode(mask: np.ndarray, episode: np.ndarray, constants: np.ndarray,
                  step: np.ndarray, work: np.ndarray, raw: np.ndarray, cur: np.ndarray,
                  uni: np.ndarray, nu_sd: float, base_alpha: np.ndarray, crop_k: np.ndarray,
                  modes: np.ndarray, tab_i: np.ndarray, tab_a: np.ndarray,
                  tab_lo: np.ndarray, cache_keys: np.ndarray, cache_slot: np.ndarray,
                  store: np.ndarray, fill: np.ndarray, crop: np.ndarray, buf: np.ndarray,
                  acc: np.ndarray, seek_cfg: np.ndarray, seek_st: np.ndarray,
                  wps: np.ndarray, exhausted: np.ndarray, seen: np.ndarray, soil: np.ndarray
                  ) -> int:
    """Steps until the episode ends (_DONE) or needs more draws (_REFILL: extend ``raw``
    and call again; the observation is redone, the move before it is not)."""
    ep, ec, io = episode[0], constants[0], step[0]
    cfg, st = seek_cfg[0], seek_st[0]
    image = work[0, 1:-1, 1:-1]
    while True:
        code = _seek_observe(mask, ep, ec, work, raw, cur, uni, nu_sd, base_alpha, crop_k,
                             modes, tab_i, tab_a, tab_lo, cache_keys, cache_slot, store, fill,
                             crop, buf, acc)
        if code != _RUNNING:
            return code
        io.x = ep.x
        io.y = ep.y
        io.level = ep.level
        seek_step_compiled(io, cfg, st, image, wps, exhausted, seen, soil)
        if _apply(ep, ec, io.dx, io.dy, io.dlevel) == _DONE:
            return _DONE


seek_episode: Any = None
"""The compiled :func:`_seek_episode` (None without numba)."""
DEPENDENCIES_STAMPED = False
"""Whether ``seek_episode``'s cache is stamped with its callees' files too."""
if AVAILABLE:
    seek_episode = njit(_seek_episode)
    DEPENDENCIES_STAMPED = stamp_with_callees(globals())
