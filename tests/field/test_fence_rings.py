"""The field as a polygon fence: simplified to a vertex limit, never below the inset field."""

from __future__ import annotations

import math

import pytest
import shapely
from shapely import Point, Polygon

from tests.field.conftest import POND, U
from uav_soil.errors import ConfigError
from uav_soil.field.geometry import FieldShape, fence_rings


def _xy(ring_ne: tuple[tuple[float, float], ...] | list[tuple[float, float]]
        ) -> list[tuple[float, float]]:
    return [(e, n) for n, e in ring_ne]


def _concave_200(holes: bool = True) -> FieldShape:
    """A star-like concave field of 200 vertices with a 40-vertex round pond."""
    ring = []
    for i in range(200):
        a = 2 * math.pi * i / 200
        r = 150 + 40 * math.sin(5 * a) + 10 * math.sin(17 * a)
        ring.append((r * math.cos(a), r * math.sin(a)))
    pond = [(60 + 15 * math.cos(2 * math.pi * i / 40), 15 * math.sin(2 * math.pi * i / 40))
            for i in range(40)]
    return FieldShape.from_rings(ring, [pond] if holes else [])


@pytest.mark.parametrize(("limit", "margin"), [(64, 5.0), (60, 5.0), (40, 12.0)])
def test_simplified_fence_keeps_the_inset_field_and_covers_the_hole(limit: int,
                                                                    margin: float) -> None:
    field = _concave_200()
    assert field.vertex_count == 240
    fr = fence_rings(field, margin_m=margin, max_vertices=limit)
    assert fr.vertex_count <= limit
    assert fr.tolerance_m > 0
    incl = Polygon(_xy(fr.inclusion_ne))
    assert incl.is_valid and len(fr.exclusions_ne) == 1
    excl = Polygon(_xy(fr.exclusions_ne[0]))
    allowed = incl.difference(excl)
    # every point margin_m inside the field is allowed by the fence ...
    assert allowed.covers(field.inset(margin))
    # ... and checked independently on a dense sample of points of the inset field
    x0, y0, x1, y1 = field.polygon.bounds
    pts = [Point(x0 + (x1 - x0) * i / 60, y0 + (y1 - y0) * j / 60)
           for i in range(61) for j in range(61)]
    inside = [p for p in pts if field.contains(p.y, p.x, margin)]  # by distance to the edges
    assert len(inside) > 1000
    assert all(allowed.covers(p) for p in inside)
    # the pond stays excluded: the exclusion polygon covers the whole hole
    assert excl.covers(Polygon(field.polygon.interiors[0]))
    # the fence reaches beyond the field by no more than a few tolerances
    assert fr.outside_field_m <= 4 * fr.tolerance_m + 1e-6


def test_a_field_that_fits_is_uploaded_as_it_is() -> None:
    field = FieldShape.from_rings(U, [POND])
    fr = fence_rings(field, margin_m=2.0, max_vertices=64)
    assert fr.tolerance_m == 0.0 and fr.outside_field_m == 0.0
    assert fr.vertex_count == len(U) + len(POND)
    assert Polygon(_xy(fr.inclusion_ne)).equals(Polygon(field.polygon.exterior))
    assert shapely.is_ccw(Polygon(_xy(fr.inclusion_ne)).exterior)


def test_no_margin_no_room_is_one_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"does not fit in 30 fence vertices.*geofence_margin_m"):
        fence_rings(_concave_200(), margin_m=0.0, max_vertices=30)
    with pytest.raises(ConfigError, match="cannot fit"):
        fence_rings(_concave_200(), margin_m=5.0, max_vertices=5)
