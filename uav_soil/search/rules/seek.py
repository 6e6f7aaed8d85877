"""``seek``: the coverage-aware search of :mod:`uav_soil.search.seek` (its rule is there,
``seek_step``; this is the plain path's driver of it)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_soil.search.rules import RuleContext, register
from uav_soil.search.rules._common import STEP
from uav_soil.search.seek import (
    SEEK_CAPACITY,
    SEEK_CONSTANTS,
    SEEK_REASONS,
    SEEK_STATE,
    seek_grid,
    seek_step,
    seek_tables,
)

__all__ = ["SeekDecider"]


class SeekDecider:
    """seek's records and memory for one policy."""

    def __init__(self, ctx: RuleContext) -> None:
        self.tables = seek_tables(ctx.seek, theta=ctx.heuristic.theta,
                                  footprint=ctx.footprint, bounds=ctx.bounds,
                                  max_step_px=ctx.max_step_px)
        self.cfg = SEEK_CONSTANTS.plain(**self.tables)
        self.wps = np.ascontiguousarray(ctx.waypoints, np.float64)
        self.io = STEP.plain()
        n = ctx.footprint.image_px + 1
        self.soil = np.zeros((n, n), np.int64)  # scratch
        self.reset()

    def reset(self) -> None:
        self.st = SEEK_STATE.plain(op=self.cfg.op0)
        self.exhausted = np.zeros((SEEK_CAPACITY, 2))
        self.seen = seek_grid(self.tables)
        self.remembered: list[tuple[float, float]] = []

    @property
    def waypoint_index(self) -> int:
        return int(self.st.wp)

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        """What was carried in: seek's own spots stay its own (they mark ground seen from
        one start, not blobs)."""
        return list(self.remembered)

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        self.remembered.extend((float(x), float(y)) for x, y in points)

    def act(self, obs: Any, rng: np.random.Generator) -> tuple[float, float, int, str]:
        io = self.io
        io.x, io.y, io.level = float(obs.x), float(obs.y), int(obs.level)
        psi = math.radians(obs.yaw_deg)
        io.cos_yaw, io.sin_yaw = math.cos(psi), math.sin(psi)
        code = seek_step(io, self.cfg, self.st, np.asarray(obs.binary), self.wps,
                         self.exhausted, self.seen, self.soil)
        return float(io.dx), float(io.dy), int(io.dlevel), SEEK_REASONS[code]


register("seek", SeekDecider)
