"""The compiled loop's ``seek`` step (see :mod:`uav_soil.search._fast`).

The decision is :func:`uav_soil.search.seek.seek_step` compiled from the same source the
plain path interprets; this module only feeds it the thresholded image the loop already
has and applies its action as ``Episode.step`` does.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from uav_soil.search._fast import _DONE, _N_IST, _apply, _float_parts, _njit, _observe_end
from uav_soil.search.seek import (
    SEEK_CAPACITY,
    SeekConfig,
    SeekState,
    seek_step_compiled,
    seek_tables,
)
from uav_soil.world.camera import LEVELS

__all__ = ["seek_runner"]


@_njit
def _observe_seek(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                  fl: np.ndarray, it: np.ndarray, wps: np.ndarray, work: np.ndarray,
                  sprm: np.ndarray, sist: np.ndarray, ex: np.ndarray, seen: np.ndarray,
                  soil: np.ndarray, out: np.ndarray) -> int:
    """Threshold the view, test found/truncated, decide (seek) and apply the action."""
    fs, prm, side, _, _, _, _ = _float_parts(fl)
    ist = it[:_N_IST]
    pad = work[0]
    if _observe_end(view, alpha, uni, first, prm, ist, pad):
        return _DONE
    n = pad.shape[0] - 2
    # yaw 0, as SearchPolicy computes it: cos(radians(0)) = 1.0, sin = 0.0
    seek_step_compiled(pad[1:n + 1, 1:n + 1], fs[0], fs[1], ist[0], 1.0, 0.0, sprm, wps, sist,
                       ex[0], ex[1], seen, soil, out)
    return _apply(fs, ist, side, prm[6], prm[7], out[0], out[1], int(out[2]))


@functools.lru_cache(maxsize=32)
def _tables(seek: SeekConfig, theta: float, footprint: Any, width: int, height: int
            ) -> np.ndarray:
    bounds = (0.0, 0.0, float(width - 1), float(height - 1))
    return seek_tables(seek, theta=theta, footprint=footprint, bounds=bounds,
                       max_step_px=float(footprint.crop_px(LEVELS)))


def seek_runner(config: Any, heuristic: Any, seek: SeekConfig | None, world: Any,
                waypoints: np.ndarray) -> Callable[..., int]:
    """A fresh episode's step: ``call(view, alpha, uni, first, fl, it, work) -> code``."""
    sprm = _tables(seek or SeekConfig(), heuristic.theta, config.footprint, world.width_px,
                   world.height_px)
    st = SeekState.new(sprm, config.footprint.image_px, SEEK_CAPACITY)
    ex = np.stack((st.exx, st.exy))
    wps = np.ascontiguousarray(waypoints, np.float64)

    def call(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool, fl: np.ndarray,
             it: np.ndarray, work: np.ndarray) -> int:
        return int(_observe_seek(view, alpha, uni, first, fl, it, wps, work, sprm, st.ist, ex,
                                 st.seen, st.soil, st.out))

    return call
