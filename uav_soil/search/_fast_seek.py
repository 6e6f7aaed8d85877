"""The compiled loop's ``seek`` step (see :mod:`uav_soil.search._fast`).

The decision is :func:`uav_soil.search.seek.seek_step` compiled from the same source the
plain path interprets. A step is two compiled calls from Python: ``_fast._seek_observe``
(the previous decision's move, then the observation and its tests) and this decision
(see ``decide``). Not one compiled caller: numba's cache does not track a callee in
another module, so a caller cached here could run a stale ``seek_step``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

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
                waypoints: np.ndarray, work: np.ndarray
                ) -> tuple[Callable[[np.ndarray, np.ndarray], None], np.ndarray]:
    """A fresh episode's decision ``decide(fl, it)`` on the thresholded image in ``work[0]``,
    and the ``act`` array it fills for ``_fast._seek_observe``: pending flag, dx, dy,
    dlevel."""
    sprm = _tables(seek or SeekConfig(), heuristic.theta, config.footprint, world.width_px,
                   world.height_px)
    st = SeekState.new(sprm, config.footprint.image_px, SEEK_CAPACITY)
    ex = np.stack((st.exx, st.exy))
    wps = np.ascontiguousarray(waypoints, np.float64)
    act = np.zeros(4)
    ist_s, seen, soil, out = st.ist, st.seen, st.soil, act[1:]
    exx, exy = ex[0], ex[1]
    image = work[0, 1:-1, 1:-1]

    def decide(fl: np.ndarray, it: np.ndarray) -> None:
        # yaw 0, as SearchPolicy computes it: cos(radians(0)) = 1.0, sin = 0.0
        seek_step_compiled(image, fl[0], fl[1], int(it[0]), 1.0, 0.0, sprm, wps, ist_s, exx,
                           exy, seen, soil, out)
        act[0] = 1.0

    return decide, act
