"""``seek``: the coverage-aware search of :mod:`uav_soil.search.seek` (its rule is there,
``seek_step``; this is the plain path's driver of it)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_soil.search.rules import RuleContext, register
from uav_soil.search.seek import (
    I_WP,
    SEEK_CAPACITY,
    SEEK_REASONS,
    SeekState,
    seek_step,
    seek_tables,
)

__all__ = ["SeekDecider"]


class SeekDecider:
    """seek's tables and memory for one policy."""

    def __init__(self, ctx: RuleContext) -> None:
        self.image_px = ctx.footprint.image_px
        self.prm = seek_tables(ctx.seek, theta=ctx.heuristic.theta, footprint=ctx.footprint,
                               bounds=ctx.bounds, max_step_px=ctx.max_step_px)
        self.wps = np.ascontiguousarray(ctx.waypoints, np.float64)
        self.reset()

        self.remembered: list[tuple[float, float]] = []

    def reset(self) -> None:
        self.state = SeekState.new(self.prm, self.image_px, SEEK_CAPACITY)

    @property
    def waypoint_index(self) -> int:
        return int(self.state.ist[I_WP])

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        """What was carried in: seek's own spots stay its own (they mark ground seen from
        one start, not blobs)."""
        return list(self.remembered)

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        self.remembered.extend((float(x), float(y)) for x, y in points)

    def act(self, obs: Any, rng: np.random.Generator) -> tuple[float, float, int, str]:
        st = self.state
        psi = math.radians(obs.yaw_deg)
        code = seek_step(np.asarray(obs.binary), float(obs.x), float(obs.y), int(obs.level),
                         math.cos(psi), math.sin(psi), self.prm, self.wps, st.ist, st.exx,
                         st.exy, st.seen, st.soil, st.out)
        return float(st.out[0]), float(st.out[1]), int(st.out[2]), SEEK_REASONS[code]


register("seek", SeekDecider)
