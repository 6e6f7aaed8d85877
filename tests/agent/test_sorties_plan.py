"""The tour split into battery sorties: each from the take-off point and back, within one
battery in the worst case; every cell in exactly one, in tour order."""

from __future__ import annotations

import itertools

import pytest

from tests.field.conftest import POND, U
from uav_soil.field import FieldShape
from uav_soil.field.budget import SamplingBudget, endurance_check, split_sorties
from uav_soil.field.sampling import SamplingSpec, plan_sampling

U_POND = FieldShape.from_rings(U, [POND])
PLAN = plan_sampling(U_POND, SamplingSpec(scheme="grid", cell_m=20.0), margin_m=1.0,
                     home_ne=(-40.0, 40.0))


def _budget(usable: float) -> SamplingBudget:
    return SamplingBudget(takeoff_s=5, search_s_per_cell=100, found_s_per_cell=10,
                          horizontal_m_s=5, landing_s=5, usable_s=usable)


def _worst(cells: tuple[int, ...]) -> float:
    """The worst case of flying ``cells`` in one battery, from first principles."""
    home, legs = PLAN.home_dist_m, PLAN.leg_lengths_m
    d = home[cells[0] - 1] + home[cells[-1] - 1]
    d += sum(float(legs[a:b].sum()) for a, b in itertools.pairwise(cells))
    return 5 + 5 + 110 * len(cells) + d / 5


@pytest.mark.parametrize("usable", [300.0, 500.0, 1000.0])
def test_every_cell_once_each_sortie_fits_and_is_maximal(usable: float) -> None:
    n = len(PLAN.cells)
    sorties, unreachable = split_sorties(PLAN, _budget(usable))
    assert not unreachable
    flown = [i for so in sorties for i in so.cells]
    assert flown == list(range(1, n + 1))  # each once, in tour order
    assert [so.number for so in sorties] == list(range(1, len(sorties) + 1))
    for k, so in enumerate(sorties):
        assert so.worst_case_s == pytest.approx(_worst(so.cells))
        assert so.worst_case_s <= usable
        if k + 1 < len(sorties):  # greedy: the next cell would not have fitted
            assert _worst((*so.cells, sorties[k + 1].cells[0])) > usable
    assert len(sorties) >= 2


def test_one_battery_when_it_fits_and_the_check_reports_sorties() -> None:
    check = endurance_check(PLAN, _budget(1e6))
    assert check["batteries"] == 1 and check["fits_sorties"] and check["out_of_reach"] == []
    assert check["sorties"][0]["cells"] == [c.id for c in PLAN.cells]
    tight = endurance_check(PLAN, _budget(400.0))
    assert not tight["fits_endurance"] and tight["fits_sorties"] and tight["batteries"] >= 3
    assert sum(len(s["labels"]) for s in tight["sorties"]) == len(PLAN.cells)


def test_a_cell_no_battery_reaches_is_named() -> None:
    # 120 s covers a cell near home (5 + 110 + 5 + a few metres) but not a far one
    sorties, unreachable = split_sorties(PLAN, _budget(130.0))
    assert unreachable and all(_worst((i,)) > 130.0 for i in unreachable)
    assert all(_worst(so.cells) <= 130.0 for so in sorties)
    check = endurance_check(PLAN, _budget(100.0))
    assert not check["fits_sorties"] and len(check["out_of_reach"]) == len(PLAN.cells)


def test_a_subset_flies_past_the_cells_left_out() -> None:
    n = len(PLAN.cells)
    left = tuple(range(2, n + 1, 2))
    sorties, _ = split_sorties(PLAN, _budget(500.0), left)
    assert [i for so in sorties for i in so.cells] == list(left)
    for so in sorties:
        assert so.worst_case_s == pytest.approx(_worst(so.cells)) and so.worst_case_s <= 500
