"""``ours``: the heuristic without the paper's indefinite looping.

A centroid that stalls at the lowest level without meeting the found criterion marks that
blob exhausted (remembered in world coordinates; sightings of it are ignored afterwards) and
the pattern resumes; with nothing in view at the lowest level it explores instead of a dive
that cannot go lower; a centroid that falls outside its blob (a C-shaped blob) steps to the
blob's deepest pixel instead.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uav_soil.search._jit import jitable
from uav_soil.search.rules import RuleContext, register
from uav_soil.search.rules._blobrun import BlobRun
from uav_soil.search.rules._common import (
    R_EXHAUSTED,
    R_EXPLORE,
    R_NEED_DEEPEST,
    explore,
    no_sighting,
    toward,
)

__all__ = ["step"]


@jitable
def step(io: Any, cfg: Any, st: Any, image: np.ndarray, wps: np.ndarray,
         recent: np.ndarray, exhausted: np.ndarray) -> int:
    """``recent`` holds the last level-0 positions (``st.n_recent`` rows, oldest first),
    ``exhausted`` the blobs given up (``st.n_exhausted`` rows; room for one more)."""
    level = io.level
    if io.area > 0.0:
        col = int(np.rint(io.cu))
        row = int(np.rint(io.cv))
        inside = (0 <= row < image.shape[0] and 0 <= col < image.shape[1]
                  and image[row, col] != 0)
        if not inside and np.isnan(io.deep_u):
            return R_NEED_DEEPEST  # asked before anything changes
        g = cfg.gamma[level]
        du = g * (io.cu - cfg.centre)
        dv = g * (io.cv - cfg.centre)
        cx = io.x + (du * io.cos_yaw - dv * io.sin_yaw)
        cy = io.y + (du * io.sin_yaw + dv * io.cos_yaw)
        for k in range(st.n_exhausted):
            ax = cx - exhausted[k, 0]
            ay = cy - exhausted[k, 1]
            if ax * ax + ay * ay <= cfg.exhausted_r2:
                st.n_recent = 0
                return explore(io, cfg, st, wps, R_EXHAUSTED)
        if level == 0:
            n_stall = cfg.stall_steps
            n = st.n_recent
            if n == n_stall:  # keep the last n_stall positions
                for k in range(n_stall - 1):
                    recent[k, 0] = recent[k + 1, 0]
                    recent[k, 1] = recent[k + 1, 1]
                n -= 1
            recent[n, 0] = io.x
            recent[n, 1] = io.y
            st.n_recent = n + 1
            if n + 1 == n_stall:
                mx = 0.0
                my = 0.0
                for k in range(n_stall):
                    mx += recent[k, 0]
                for k in range(n_stall):
                    my += recent[k, 1]
                mx = mx / n_stall
                my = my / n_stall
                stalled = True
                for k in range(n_stall):
                    ax = recent[k, 0] - mx
                    ay = recent[k, 1] - my
                    if not ax * ax + ay * ay <= cfg.stall_r2:
                        stalled = False
                        break
                if stalled:
                    e = st.n_exhausted
                    exhausted[e, 0] = mx
                    exhausted[e, 1] = my
                    st.n_exhausted = e + 1
                    st.n_recent = 0
                    return explore(io, cfg, st, wps, R_EXHAUSTED)
        else:
            st.n_recent = 0
        if inside:
            return toward(io, cfg, io.cu, io.cv)
        return toward(io, cfg, io.deep_u, io.deep_v)
    st.n_recent = 0
    if level == 0:
        return explore(io, cfg, st, wps, R_EXPLORE)  # a dive cannot go lower
    return no_sighting(io, cfg, st, wps)


def _make(ctx: RuleContext) -> BlobRun:
    return BlobRun(step, ctx)


register("ours", _make)
