"""``naive``: the pattern's next waypoint every step, descending to the lowest height."""

from __future__ import annotations

from typing import Any

import numpy as np

from uav_soil.search._jit import jitable
from uav_soil.search.rules import RuleContext, register
from uav_soil.search.rules._blobrun import BlobRun
from uav_soil.search.rules._common import R_PATTERN

__all__ = ["step"]


@jitable
def step(io: Any, cfg: Any, st: Any, image: np.ndarray, wps: np.ndarray,
         recent: np.ndarray, exhausted: np.ndarray) -> int:
    """Whatever is in view: straight to the next waypoint, one level down."""
    i = st.wp % wps.shape[0]
    st.wp += 1
    st.reads += 1
    io.dx = wps[i, 0] - io.x
    io.dy = wps[i, 1] - io.y
    io.dlevel = -1 if io.level > 0 else 0
    return R_PATTERN


def _make(ctx: RuleContext) -> BlobRun:
    return BlobRun(step, ctx, needs_blob=False)


register("naive", _make)
