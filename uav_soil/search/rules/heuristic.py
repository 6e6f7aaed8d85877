"""``heuristic``: the paper's rule. On a sighting, move ``gamma * (centroid - image centre)``
and descend one level (``on_sighting="ascend"``: Algorithm 1's literal ascend); with nothing
in view dive with probability ``f = sigmoid(zh / theta)``, else explore the pattern
(``f_means="explore"``: Eq. 4's literal reading)."""

from __future__ import annotations

from typing import Any

import numpy as np

from uav_soil.search._jit import jitable
from uav_soil.search.rules import RuleContext, register
from uav_soil.search.rules._blobrun import BlobRun
from uav_soil.search.rules._common import no_sighting, toward

__all__ = ["step"]


@jitable
def step(io: Any, cfg: Any, st: Any, image: np.ndarray, wps: np.ndarray,
         recent: np.ndarray, exhausted: np.ndarray) -> int:
    """Toward the largest blob's centroid, or dive/explore with nothing in view."""
    if io.area > 0.0:
        return toward(io, cfg, io.cu, io.cv)
    return no_sighting(io, cfg, st, wps)


def _make(ctx: RuleContext) -> BlobRun:
    return BlobRun(step, ctx)


register("heuristic", _make)
