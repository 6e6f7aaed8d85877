"""The clamp is a guarantee for any field shape (issue 7.4): concave fields and holes."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from uav_soil.errors import ConfigError
from uav_soil.field import FieldShape
from uav_soil.mission._mission import Area

# A U opening north: two 20 m arms around a 60 m wide, 80 m deep gap. Its vertex centroid
# lies in the gap, outside the field: the old clamp's fallback.
U_NE = ((-50.0, -50.0), (-50.0, 50.0), (50.0, 50.0), (50.0, 30.0), (-30.0, 30.0),
        (-30.0, -30.0), (50.0, -30.0), (50.0, -50.0))
SQUARE_NE = ((-60.0, -60.0), (-60.0, 60.0), (60.0, 60.0), (60.0, -60.0))
POND_NE = ((-15.0, 10.0), (-15.0, 40.0), (15.0, 40.0), (15.0, 10.0))


def _u_area(margin: float = 2.0) -> Area:
    return Area(north_min_m=-50, north_max_m=50, east_min_m=-50, east_max_m=50,
                polygon_ne=U_NE, geofence_margin_m=margin)


def _pond_area(margin: float = 3.0) -> Area:
    return Area(north_min_m=-60, north_max_m=60, east_min_m=-60, east_max_m=60,
                polygon_ne=SQUARE_NE, holes_ne=(POND_NE,), geofence_margin_m=margin)


def _check_clamped(area: Area, pts: np.ndarray) -> None:
    shape, m = area.shape, area.geofence_margin_m
    for n, e in pts:
        cn, ce = area.clamp(float(n), float(e))
        assert shape.polygon.contains(_pt(cn, ce)), (n, e, cn, ce)
        assert shape.distance_to_edge_m(cn, ce) >= m - 1e-9, (n, e, cn, ce)
        assert area.contains(cn, ce, m)
        if area.contains(float(n), float(e), m):
            assert (cn, ce) == (n, e)


def _pt(n: float, e: float):
    from shapely import Point
    return Point(e, n)


def test_u_field_gap_point_is_clamped_into_an_arm_not_the_gap() -> None:
    area = _u_area()
    # in the gap, nearer the east arm: the nearest point 2 m inside is on the east arm
    n, e = area.clamp(20.0, 20.0)
    assert area.contains(n, e, 2.0)
    assert e == pytest.approx(32.0, abs=1e-3) and n == pytest.approx(20.0, abs=1e-3)
    # the vertex centroid of the U is in the gap: never a clamp result
    cn = sum(p[0] for p in U_NE) / len(U_NE)
    ce = sum(p[1] for p in U_NE) / len(U_NE)
    assert not area.contains(cn, ce)
    assert area.contains(*area.clamp(cn, ce), 2.0)


def test_u_field_every_point_clamps_inside_with_margin() -> None:
    rng = np.random.default_rng(7)
    _check_clamped(_u_area(), rng.uniform(-90, 90, (400, 2)))


def test_hole_point_is_clamped_out_of_the_pond() -> None:
    area = _pond_area()
    n, e = area.clamp(0.0, 14.0)  # in the pond, 4 m from its west shore
    assert area.contains(n, e, 3.0)
    assert (n, e) == pytest.approx((0.0, 7.0), abs=1e-3)
    rng = np.random.default_rng(3)
    _check_clamped(area, rng.uniform(-100, 100, (400, 2)))
    _check_clamped(area, rng.uniform((-15, 10), (15, 40), (200, 2)))  # all in the pond


def test_clamp_is_the_nearest_point_inside() -> None:
    area = _u_area(margin=2.0)
    grid = np.stack(np.meshgrid(np.linspace(-50, 50, 401), np.linspace(-50, 50, 401)),
                    -1).reshape(-1, 2)
    inside = np.array([area.contains(float(n), float(e), 2.0) for n, e in grid])
    ok = grid[inside]
    rng = np.random.default_rng(11)
    for n, e in rng.uniform(-80, 80, (40, 2)):
        cn, ce = area.clamp(float(n), float(e))
        best = float(np.min(np.hypot(ok[:, 0] - n, ok[:, 1] - e)))
        assert math.hypot(cn - n, ce - e) <= best + 1e-5


def test_box_area_keeps_its_behaviour() -> None:
    a = Area(north_min_m=-10, north_max_m=20, east_min_m=-5, east_max_m=5,
             geofence_margin_m=1.0)
    assert a.width_m == 10 and a.height_m == 30 and a.area_m2 == pytest.approx(300)
    assert a.clamp(100.0, -100.0) == pytest.approx((19.0, -4.0))
    assert a.clamp(0.0, 0.0) == (0.0, 0.0)
    assert a.contains(0.0, 4.5) and not a.contains(0.0, 4.5, margin=1.0)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)])
def test_clamp_refuses_non_finite_positions(bad: tuple[float, float]) -> None:
    with pytest.raises(ConfigError, match="non-finite"):
        _u_area().clamp(*bad)


def test_invalid_fields_are_refused_with_the_reason() -> None:
    bowtie = ((0.0, 0.0), (10.0, 10.0), (0.0, 10.0), (10.0, 0.0))
    with pytest.raises(ConfigError, match="Self-intersection"):
        FieldShape.from_rings(bowtie)
    with pytest.raises(ConfigError, match="simple polygon"):
        FieldShape.from_rings(SQUARE_NE, [((100.0, 100.0), (100.0, 110.0), (110.0, 110.0))])


def test_path_goes_around_the_hole_and_inside_the_u() -> None:
    area = _u_area(margin=2.0)
    a, b = area.clamp(40.0, -40.0), area.clamp(40.0, 40.0)  # the tips of the two arms
    path = area.shape.path(a, b, 2.0)
    assert len(path) > 2  # not straight across the gap
    for p, q in itertools.pairwise(path):
        assert area.shape.segment_inside(p, q, 2.0)
    length = sum(math.dist(p, q) for p, q in itertools.pairwise(path))
    assert 200 < length < 212  # down one arm (72 m), along the base (64 m), up the other
    pond = _pond_area()
    a, b = (0.0, 0.0), (0.0, 55.0)
    assert not pond.shape.segment_inside(a, b, 3.0)
    path = pond.shape.path(a, b, 3.0)
    for p, q in itertools.pairwise(path):
        assert pond.shape.segment_inside(p, q, 3.0)
