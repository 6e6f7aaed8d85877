"""The worst case of a sampling mission against the vehicle's endurance.

Pure arithmetic on a :class:`~uav_soil.field.sampling.SamplingPlan`: take-off, the in-field
legs at cruise speed, per cell the worst-case search (every step used) and the found action,
and the way home. Like the single-search ``plan_summary`` of the agent, the mission is refused
when the worst case does not fit the usable endurance; here the answer also says how many
cells (in tour order) do fit, how many batteries the whole worst case needs
(``ceil(worst case / usable)``, an estimate until the tour is split into sorties) and which
cells no single battery can reach and sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.field.sampling import SamplingPlan

__all__ = ["SamplingBudget", "endurance_check"]


@dataclass(frozen=True, kw_only=True)
class SamplingBudget:
    """Worst-case times of the parts of a sampling flight, seconds, and the cruise speed."""

    takeoff_s: float
    """Arming to the start height."""
    search_s_per_cell: float
    """One cell's search using every step of its budget."""
    found_s_per_cell: float
    """The found action and the climb back (land to sample and take off again, a hover...)."""
    horizontal_m_s: float
    """Cruise speed along the legs, m/s."""
    landing_s: float
    """The descent at home after the last leg."""
    usable_s: float
    """The endurance less the reserve."""

    def __post_init__(self) -> None:
        for name in ("takeoff_s", "search_s_per_cell", "found_s_per_cell", "landing_s",
                     "usable_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.horizontal_m_s) and self.horizontal_m_s > 0):
            raise ConfigError(f"horizontal_m_s must be > 0, got {self.horizontal_m_s}")


def endurance_check(plan: SamplingPlan, budget: SamplingBudget) -> dict[str, Any]:
    """The worst case of the whole plan and of its first k cells; ``cells_that_fit`` is the
    largest k whose worst case, return home included, fits ``usable_s``."""
    legs = plan.leg_lengths_m
    n = len(plan.cells)
    per_cell = budget.search_s_per_cell + budget.found_s_per_cell
    # worst case after cell k and straight back home from it (k = 1..n)
    to_cell = np.cumsum(legs[:n]) / budget.horizontal_m_s
    back = np.asarray(plan.home_dist_m, dtype=np.float64) / budget.horizontal_m_s
    cum = budget.takeoff_s + to_cell + per_cell * np.arange(1, n + 1) + back + budget.landing_s
    fits = cum <= budget.usable_s
    k_fit = int(np.argmin(fits)) if not fits.all() else n
    worst = float(cum[-1]) if n else budget.takeoff_s + budget.landing_s
    # a cell alone, flown from home and back on a full battery: past usable_s no split of the
    # tour into sorties can sample it
    alone = (budget.takeoff_s + 2.0 * back + per_cell + budget.landing_s) if n else back
    unreachable = [plan.cells[i].label for i in np.flatnonzero(alone > budget.usable_s)]
    # the estimate the sortie splitter will replace: each battery flies the worst case's share
    batteries = math.ceil(worst / budget.usable_s) if budget.usable_s > 0 else 0
    return {
        "cells": n,
        "skipped": len(plan.skipped),
        "tour_length_m": plan.tour_length_m,
        "transit_s": plan.tour_length_m / budget.horizontal_m_s,
        "search_s_per_cell": budget.search_s_per_cell,
        "found_s_per_cell": budget.found_s_per_cell,
        "worst_case_time_s": worst,
        "usable_s": budget.usable_s,
        "fits_endurance": bool(n and fits.all()),
        "cells_that_fit": k_fit,
        "batteries_needed": batteries,
        "unreachable_cells": unreachable,
    }

