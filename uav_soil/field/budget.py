"""The worst case of a sampling mission against the vehicle's endurance.

Pure arithmetic on a :class:`~uav_soil.field.sampling.SamplingPlan`: take-off, the in-field
legs at cruise speed, per cell the worst-case search (every step used) and the found action,
and the way home. Like the single-search ``plan_summary`` of the agent, the mission is refused
when the worst case does not fit the usable endurance; here the answer also says how many
cells (in tour order) do fit, and splits the tour into sorties (:func:`split_sorties`): runs of
consecutive cells that each start and end at the take-off point and fit one battery; a cell
that no battery reaches alone is out of reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.field.sampling import SamplingPlan

__all__ = ["SamplingBudget", "Sortie", "endurance_check", "split_sorties"]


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
    sorties, unreachable = split_sorties(plan, budget) if n else ((), ())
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
        "sorties": [{"number": so.number, "cells": list(so.cells),
                     "labels": [plan.cells[i - 1].label for i in so.cells],
                     "worst_case_s": so.worst_case_s, "length_m": so.length_m}
                    for so in sorties],
        "batteries": len(sorties),
        "out_of_reach": [plan.cells[i - 1].label for i in unreachable],
        "fits_sorties": bool(n and not unreachable),
    }



@dataclass(frozen=True, kw_only=True)
class Sortie:
    """One battery: a run of cells flown from the take-off point and back to it."""

    number: int
    """1-based, in flying order."""
    cells: tuple[int, ...]
    """The cells' ids (tour positions), in flying order."""
    worst_case_s: float
    """Take-off, the legs, every cell's whole search budget and found action, the way back
    and the landing, seconds."""
    length_m: float
    """The in-field distance flown from the take-off point back to it, metres."""

    def __post_init__(self) -> None:
        if self.number < 1 or not self.cells:
            raise ConfigError(f"a sortie needs a number >= 1 and cells, got {self.number}, "
                              f"{self.cells}")


def _gap_m(plan: SamplingPlan, a: int, b: int) -> float:
    """In-field distance from cell ``a`` to cell ``b`` (ids, ``a < b``) along the tour: the
    legs between them, a path that stays inside the field, so never shorter than the
    shortest one (cells left out between them, by a resume or an early return, are flown
    past)."""
    return float(plan.leg_lengths_m[a:b].sum())


def split_sorties(plan: SamplingPlan, budget: SamplingBudget,
                  cells: tuple[int, ...] | None = None) -> tuple[tuple[Sortie, ...],
                                                                tuple[int, ...]]:
    """The tour (or the ids ``cells``, in tour order) cut greedily into sorties that each fit
    ``usable_s`` in the worst case, the way back from their last cell included. Returns the
    sorties and the cells that no battery reaches (alone they do not fit)."""
    ids = tuple(sorted(cells)) if cells is not None else tuple(c.id for c in plan.cells)
    n = len(plan.cells)
    if any(not 1 <= i <= n for i in ids):
        raise ConfigError(f"cells {ids} are not all in the plan's 1..{n}")
    v = budget.horizontal_m_s
    per_cell = budget.search_s_per_cell + budget.found_s_per_cell
    home = plan.home_dist_m
    out: list[Sortie] = []
    unreachable: list[int] = []
    cur: list[int] = []
    t_s = dist_m = 0.0  # the current sortie's worst case and distance up to its last cell

    def close() -> None:
        last = cur[-1]
        out.append(Sortie(number=len(out) + 1, cells=tuple(cur),
                          worst_case_s=t_s + home[last - 1] / v + budget.landing_s,
                          length_m=dist_m + home[last - 1]))

    for i in ids:
        back_s = home[i - 1] / v + budget.landing_s
        if cur:
            gap = _gap_m(plan, cur[-1], i)
            if t_s + gap / v + per_cell + back_s <= budget.usable_s:
                cur.append(i)
                t_s += gap / v + per_cell
                dist_m += gap
                continue
            close()
            cur = []
        first_s = budget.takeoff_s + home[i - 1] / v + per_cell
        if first_s + back_s > budget.usable_s:
            unreachable.append(i)
            continue
        cur, t_s, dist_m = [i], first_s, home[i - 1]
    if cur:
        close()
    return tuple(out), tuple(unreachable)
