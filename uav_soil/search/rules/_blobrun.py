"""The plain path's driver of a rule over the largest blob (naive, heuristic, ours): the
observation reduced to its blob (OpenCV), the rule's step interpreted, its requests (a
uniform draw, the blob's deepest pixel) answered."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from uav_soil.search.heuristic import largest_blob
from uav_soil.search.rules import RuleContext
from uav_soil.search.rules._common import (
    BLOB_CONSTANTS,
    BLOB_STATE,
    R_NEED_DEEPEST,
    R_NEED_DRAW,
    REASONS,
    STEP,
    blob_constants,
)

__all__ = ["BlobRun", "deepest_point"]

Step = Callable[..., int]
"""step(io, cfg, st, image, wps, recent, exhausted) -> reason code."""


class BlobRun:
    """A rule's step with its records, as one policy's Decider."""

    def __init__(self, step: Step, ctx: RuleContext, *, needs_blob: bool = True) -> None:
        self.step = step
        self.needs_blob = needs_blob
        self.cfg = BLOB_CONSTANTS.plain(**blob_constants(ctx.heuristic, ctx.footprint))
        self.wps = np.ascontiguousarray(ctx.waypoints, np.float64)
        self.io = STEP.plain()
        self.reset()

    def reset(self) -> None:
        self.st = BLOB_STATE.plain()
        self.recent = np.zeros((self.cfg.stall_steps, 2))
        self.exhausted = np.zeros((16, 2))

    @property
    def waypoint_index(self) -> int:
        return int(self.st.wp)

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        return [(float(x), float(y)) for x, y in self.exhausted[:self.st.n_exhausted]]

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        for x, y in points:
            self._room()
            self.exhausted[self.st.n_exhausted] = float(x), float(y)
            self.st.n_exhausted += 1

    def _room(self) -> None:
        """At least one free row in ``exhausted`` (a step adds at most one blob)."""
        n = self.exhausted.shape[0]
        if self.st.n_exhausted >= n:
            grown = np.zeros((2 * n, 2))
            grown[:n] = self.exhausted
            self.exhausted = grown

    def act(self, obs: Any, rng: np.random.Generator) -> tuple[float, float, int, str]:
        io = self.io
        io.x, io.y, io.level = obs.x, obs.y, int(obs.level)
        psi = math.radians(obs.yaw_deg)
        io.cos_yaw, io.sin_yaw = math.cos(psi), math.sin(psi)
        sighting = largest_blob(obs.binary) if self.needs_blob else None
        if sighting is None:
            io.area, io.cu, io.cv = 0.0, 0.0, 0.0
        else:
            io.area, io.cu, io.cv = sighting.area_px, sighting.centroid_u, sighting.centroid_v
        io.deep_u = io.deep_v = io.draw = math.nan
        self._room()
        while True:
            code = self.step(io, self.cfg, self.st, obs.binary, self.wps, self.recent,
                             self.exhausted)
            if code == R_NEED_DRAW:
                io.draw = float(rng.random())
            elif code == R_NEED_DEEPEST:
                assert sighting is not None
                io.deep_u, io.deep_v = deepest_point(obs.binary, sighting.contour)
            else:
                return float(io.dx), float(io.dy), int(io.dlevel), REASONS[code]


def deepest_point(binary: np.ndarray, contour: np.ndarray) -> tuple[float, float]:
    """The pixel of a blob (its external contour filled) farthest from its edge (u, v)."""
    blob = np.zeros(binary.shape, np.uint8)
    cv2.drawContours(blob, [contour], -1, 255, thickness=cv2.FILLED)
    dist = cv2.distanceTransform(blob, cv2.DIST_L2, 3)
    row, col = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return float(col), float(row)
