"""The compiled loop's ``seek`` step (see :mod:`uav_soil.search._fast`).

The decision is :func:`uav_soil.search.seek.seek_step` compiled from the same source the
plain path interprets; this module only feeds it the thresholded image the loop already
has and applies its action as ``Episode.step`` does, from Python (see ``call``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from uav_soil.search._fast import _DONE, _N_FS, _N_IST, _N_LV, _N_PRM, _apply, _observe_end
from uav_soil.search.seek import (
    SEEK_CAPACITY,
    SeekConfig,
    SeekState,
    seek_step_compiled,
    seek_tables,
)
from uav_soil.world.camera import LEVELS

__all__ = ["seek_runner"]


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

    ist_s, seen, soil, out = st.ist, st.seen, st.soil, st.out
    exx, exy = ex[0], ex[1]

    def call(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool, fl: np.ndarray,
             it: np.ndarray, work: np.ndarray) -> int:
        # Three compiled calls rather than one compiled caller: numba's cache does not track
        # a callee in another module, so a caller cached here could run a stale seek_step.
        # the views _fast._float_parts takes, without a compiled call per step
        fs, prm = fl[:_N_FS], fl[_N_FS:_N_FS + _N_PRM]
        side = fl[_N_FS + _N_PRM:_N_FS + _N_PRM + _N_LV]
        ist = it[:_N_IST]
        pad = work[0]
        if _observe_end(view, alpha, uni, first, prm, ist, pad):
            return _DONE
        # yaw 0, as SearchPolicy computes it: cos(radians(0)) = 1.0, sin = 0.0
        seek_step_compiled(pad[1:-1, 1:-1], fs[0], fs[1], int(ist[0]), 1.0, 0.0, sprm, wps,
                           ist_s, exx, exy, seen, soil, out)
        return int(_apply(fs, ist, side, prm[6], prm[7], out[0], out[1], int(out[2])))

    return call
