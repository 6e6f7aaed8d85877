"""Sampling protocol: grid cells clipped by holes and bays, zones, the tour, the endurance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely

from tests.field.conftest import POND, U
from uav_soil.errors import ConfigError
from uav_soil.field import FieldShape
from uav_soil.field.budget import SamplingBudget, endurance_check
from uav_soil.field.sampling import SamplingPlan, SamplingSpec, plan_sampling
from uav_soil.field.synthetic import make_field
from uav_soil.field.tour import nearest_neighbour_tour, tour_length, two_opt

U_POND = FieldShape.from_rings(U, [POND])


def _check_plan(plan: SamplingPlan) -> None:
    shape, m = plan.shape, plan.margin_m
    assert [c.id for c in plan.cells] == list(range(1, len(plan.cells) + 1))
    for c in plan.cells:
        assert shape.contains(c.north_m, c.east_m, m)
        assert c.polygon.buffer(1e-6).covers(shapely.Point(c.east_m, c.north_m))
    for a, b in itertools.combinations(plan.cells, 2):
        assert a.polygon.intersection(b.polygon).area < 1e-6
    covered = shapely.union_all([c.polygon for c in plan.cells]
                                + [s.polygon for s in plan.skipped])
    assert covered.symmetric_difference(shape.polygon).area < 1e-3
    assert len(plan.legs) == len(plan.cells) + 1
    for leg in plan.legs:
        for p, q in itertools.pairwise(leg):
            assert shape.segment_inside(p, q, m)
    ends = [plan.start_ne] + [(c.north_m, c.east_m) for c in plan.cells] + [plan.start_ne]
    np.testing.assert_allclose([leg[0] for leg in plan.legs], ends[:-1], atol=1e-9)
    np.testing.assert_allclose([leg[-1] for leg in plan.legs], ends[1:], atol=1e-9)


def test_grid_cells_are_clipped_by_the_bay_and_the_pond() -> None:
    spec = SamplingSpec(scheme="grid", cell_m=20.0, min_cell_fraction=0.3)
    plan = plan_sampling(U_POND, spec, margin_m=1.0, home_ne=(-40.0, 40.0))
    _check_plan(plan)
    # the pond (10 m × 20 m) cuts its 20 m cell into two 5 m slivers (25 % of a cell), each
    # merged into the neighbour it shares an edge with
    assert sum(c.merged for c in plan.cells) == 2 and not plan.skipped
    assert len(plan.cells) == 12  # 5000 m² = 12 full cells + the two 100 m² slivers
    assert not any(c.polygon.intersects(shapely.Point(0.0, -40.0)) for c in plan.cells)
    # no cell and no sample point in the U's gap
    gap = shapely.box(-29.0, -29.0, 29.0, 49.0)
    assert all(c.polygon.intersection(gap).area < 1e-6 for c in plan.cells)
    # the tour goes around the gap, not across it
    assert plan.tour_length_m > 0


def test_small_pieces_are_merged_or_skipped_with_a_reason() -> None:
    # 30 m cells over a 100 m U: the last column/row are 10 m slivers (1/3 of a cell)
    merge = plan_sampling(U_POND, SamplingSpec(scheme="grid", cell_m=30.0,
                                               min_cell_fraction=0.5), margin_m=1.0,
                          home_ne=(-40.0, 40.0))
    skip = plan_sampling(U_POND, SamplingSpec(scheme="grid", cell_m=30.0, min_cell_fraction=0.5,
                                              small_cells="skip"), margin_m=1.0,
                         home_ne=(-40.0, 40.0))
    _check_plan(merge)
    _check_plan(skip)
    assert sum(c.merged for c in merge.cells) > 0
    assert len(skip.skipped) > 0 and all("smaller than 50 %" in s.reason for s in skip.skipped)
    assert all(c.fraction >= 0.5 for c in skip.cells)
    assert len(merge.cells) == len(skip.cells)


def test_zones_are_spread_apart_and_reproducible() -> None:
    field = make_field(np.random.default_rng(4), area_m2=12e4, vertices=80, holes=1)
    spec = SamplingSpec(scheme="zones", count=6, min_separation_m=60.0, seed=3)
    a = plan_sampling(field, spec, margin_m=3.0, rng=np.random.default_rng(3))
    b = plan_sampling(field, spec, margin_m=3.0, rng=np.random.default_rng(3))
    c = plan_sampling(field, spec, margin_m=3.0, rng=np.random.default_rng(4))
    _check_plan(a)
    assert len(a.cells) == 6
    pts = [(x.north_m, x.east_m) for x in a.cells]
    assert pts == [(x.north_m, x.east_m) for x in b.cells]
    assert pts != [(x.north_m, x.east_m) for x in c.cells]
    assert min(math.dist(p, q) for p, q in itertools.combinations(pts, 2)) >= 60.0
    areas = [x.area_m2 for x in a.cells]
    assert max(areas) < 2.0 * min(areas)  # about equal zones
    with pytest.raises(ConfigError, match="min_separation_m"):
        plan_sampling(field, SamplingSpec(scheme="zones", count=6, min_separation_m=400.0),
                      margin_m=3.0, rng=np.random.default_rng(0))


def test_single_is_one_search_from_home_over_the_field() -> None:
    plan = plan_sampling(U_POND, SamplingSpec(), margin_m=1.0, home_ne=(-40.0, 40.0))
    assert len(plan.cells) == 1 and plan.cells[0].polygon.equals(U_POND.polygon)
    assert (plan.cells[0].north_m, plan.cells[0].east_m) == (-40.0, 40.0)
    assert plan.tour_length_m == 0


def test_cell_bounds_in_virtual_pixels_fit_the_search_patterns() -> None:
    from uav_soil.search.patterns import PatternConfig, make_pattern

    plan = plan_sampling(U_POND, SamplingSpec(scheme="grid", cell_m=25.0), margin_m=1.0,
                         home_ne=(-40.0, 40.0))
    res = 0.5
    for c in plan.cells:
        x0, y0, x1, y1 = c.bounds_px(res)
        cx, cy = c.center_px(res)
        assert x0 <= cx <= x1 and y0 <= cy <= y1
        wp = make_pattern("lawnmower", PatternConfig(spacing=10.0), (cx, cy), (x0, y0, x1, y1))
        assert (wp[:, 0] >= x0).all() and (wp[:, 0] <= x1).all()
        assert (wp[:, 1] >= y0).all() and (wp[:, 1] <= y1).all()


def test_two_opt_never_lengthens_the_nearest_neighbour_tour() -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        xy = rng.uniform(0, 100, (30, 2))
        d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
        nn = nearest_neighbour_tour(d)
        opt = two_opt(d, nn)
        assert opt[0] == 0 and sorted(opt) == list(range(30))
        assert tour_length(d, opt) <= tour_length(d, nn) + 1e-9
    # a square's corners visited crosswise get uncrossed
    sq = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    d = np.hypot(*(sq[:, None] - sq[None]).transpose(2, 0, 1))
    assert tour_length(d, two_opt(d, np.array([0, 1, 2, 3]))) == pytest.approx(4.0)


def test_endurance_refuses_and_says_how_many_cells_fit() -> None:
    plan = plan_sampling(U_POND, SamplingSpec(scheme="grid", cell_m=20.0), margin_m=1.0,
                         home_ne=(-40.0, 40.0))
    n = len(plan.cells)

    def budget(usable: float) -> SamplingBudget:
        return SamplingBudget(takeoff_s=5, search_s_per_cell=100, found_s_per_cell=10,
                              horizontal_m_s=5, landing_s=5, usable_s=usable)
    roomy = endurance_check(plan, budget(1e6))
    assert roomy["fits_endurance"] and roomy["cells_that_fit"] == n
    worst = roomy["worst_case_time_s"]
    assert worst == pytest.approx(10 + 110 * n + plan.tour_length_m / 5)
    tight = endurance_check(plan, budget(worst / 2))
    assert not tight["fits_endurance"]
    k = tight["cells_that_fit"]
    assert 0 < k < n
    # k cells fit with the way home from the k-th; k + 1 do not
    to_k = plan.leg_lengths_m[:k].sum() / 5 + plan.home_dist_m[k - 1] / 5
    assert 10 + 110 * k + to_k <= worst / 2
    to_k1 = plan.leg_lengths_m[:k + 1].sum() / 5 + plan.home_dist_m[k] / 5
    assert 10 + 110 * (k + 1) + to_k1 > worst / 2


@pytest.mark.parametrize(("kw", "msg"), [
    ({"scheme": "hexagons"}, "scheme"), ({"cell_m": 0.0}, "cell_m"),
    ({"min_cell_fraction": 1.0}, "min_cell_fraction"), ({"count": 0}, "count"),
    ({"small_cells": "drop"}, "small_cells"), ({"min_separation_m": -1.0}, "min_separation"),
])
def test_spec_rejects_bad_values(kw: dict[str, object], msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        SamplingSpec(**kw)  # type: ignore[arg-type]


def test_a_cell_behind_a_passage_the_margin_closes_is_skipped_with_its_reason() -> None:
    # two 40 m squares joined by a 4 m wide corridor: a 3 m margin closes it
    dumbbell = FieldShape.from_rings([(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (22.0, 40.0),
                                      (22.0, 60.0), (40.0, 60.0), (40.0, 100.0), (0.0, 100.0),
                                      (0.0, 60.0), (18.0, 60.0), (18.0, 40.0), (0.0, 40.0)])
    plan = plan_sampling(dumbbell, SamplingSpec(scheme="grid", cell_m=50.0,
                                                min_cell_fraction=0.1),
                         margin_m=3.0, home_ne=(20.0, 20.0))
    assert len(plan.cells) == 1 and plan.cells[0].east_m < 50
    assert [s.reason for s in plan.skipped] == [
        "not reachable from home 3.0 m inside the field (a passage narrower than twice the "
        "margin)"]
    _check_plan(plan)
