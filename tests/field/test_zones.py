"""Management zones (issue 19): generated zones keep the docs' promise (within 15 % of equal
area, none over max_zone_ha) or the plan says why; zones read from a file, named in the plan."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from tests.field.conftest import FIELDS, lonlat_ring
from uav_soil.cli import main
from uav_soil.errors import MissionError
from uav_soil.field.sampling import ZONE_AREA_TOLERANCE, SamplingSpec, plan_sampling
from uav_soil.field.synthetic import make_field
from uav_soil.mission._mission import load_mission
from uav_soil.plan import sampling_plan

MISSIONS = FIELDS.parent


def test_the_shipped_zone_mission_has_equal_zones_of_at_most_2_ha() -> None:
    # issue 19: they were 1.35-2.40 ha for count = 5 where the docs promise ~equal, <= ~2 ha
    m = load_mission(MISSIONS / "zone-sampling.toml")
    plan = sampling_plan(m)
    areas = [c.area_m2 / 1e4 for c in plan.cells]
    assert len(areas) == 5 and not plan.skipped
    equal = m.area.shape.area_m2 / 1e4 / 5
    assert all(abs(a - equal) <= ZONE_AREA_TOLERANCE * equal for a in areas), areas
    assert max(areas) <= 2.0


@pytest.mark.parametrize("seed", range(6))
def test_generated_zones_are_equal_on_concave_fields_with_holes(seed: int) -> None:
    field = make_field(np.random.default_rng(seed), area_m2=20e4, vertices=60, holes=2)
    spec = SamplingSpec(scheme="zones", count=7, seed=seed)
    plan = plan_sampling(field, spec, margin_m=3.0, rng=np.random.default_rng(seed))
    full = field.area_m2 / 7
    got = [c.area_m2 for c in plan.cells] + [float(s.polygon.area) for s in plan.skipped]
    assert len(got) == 7
    assert max(abs(a - full) / full for a in got) <= ZONE_AREA_TOLERANCE


def test_zones_over_max_zone_ha_are_refused_saying_the_count_that_fits(tmp_path: Path) -> None:
    text = (MISSIONS / "zone-sampling.toml").read_text().replace(
        "count = 5", "count = 4").replace(
        'boundary = "fields/demo-farm.kml"', f'boundary = "{FIELDS / "demo-farm.kml"}"')
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(MissionError, match=r"over max_zone_ha 2 ha: count = 5"):
        sampling_plan(load_mission(p))


def _zones_file(tmp_path: Path, cuts: tuple[float, float] = (-60.0, 60.0)) -> Path:
    """Three management zones over the west, middle and east of the demo farm (bands of
    east_m), one of them reaching outside the field, and one wholly outside it."""
    def band(e0: float, e1: float) -> list[tuple[float, float]]:
        return [(-400.0, e0), (-400.0, e1), (400.0, e1), (400.0, e0)]
    feats = [{"type": "Feature", "properties": {"name": name},
              "geometry": {"type": "Polygon", "coordinates": [lonlat_ring(r)]}}
             for name, r in (("low EC", band(-400, cuts[0])), ("mid EC", band(*cuts)),
                             ("high EC", band(cuts[1], 400)), ("neighbour", band(2000, 2100)))]
    p = tmp_path / "zones.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return p


def _zone_mission(tmp_path: Path, zones_line: str) -> Path:
    text = (MISSIONS / "zone-sampling.toml").read_text().replace(
        "count = 5\nmax_zone_ha = 2.0", zones_line).replace(
        "min_separation_m = 80.0", "min_separation_m = 0.0").replace(
        'boundary = "fields/demo-farm.kml"', f'boundary = "{FIELDS / "demo-farm.kml"}"')
    p = tmp_path / "zones.toml"
    p.write_text(text)
    return p


# (-80, 40) and (-50, 70) put a zone's sample point on the inset's edge, where a rounding
# made it "not reachable"
@pytest.mark.parametrize("cuts", [(-60.0, 60.0), (-80.0, 40.0), (-50.0, 70.0)])
def test_zones_from_a_file_get_one_sample_each_with_the_zone_name(
        tmp_path: Path, capsys, cuts: tuple[float, float]) -> None:
    _zones_file(tmp_path, cuts)
    m = load_mission(_zone_mission(tmp_path, 'zones = "zones.geojson"'))
    plan = sampling_plan(m)
    names = sorted(c.zone for c in plan.cells)
    assert names == sorted(["low EC", "mid EC", "high EC"])
    assert len(plan.skipped) == 1 and "outside the field" in plan.skipped[0].reason
    total = sum(c.area_m2 for c in plan.cells)
    assert total == pytest.approx(m.area.shape.area_m2, rel=1e-6)
    for c in plan.cells:  # each sample in its own zone
        assert c.polygon.buffer(1e-6).contains(shapely.Point(c.east_m, c.north_m))
    out = tmp_path / "o"
    assert main(["plan", str(tmp_path / "zones.toml"), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {c["zone"] for c in doc["cells"]} == set(names)


def test_overlapping_zones_and_a_missing_file_are_one_error(tmp_path: Path) -> None:
    z = _zones_file(tmp_path)
    doc = json.loads(z.read_text())
    doc["features"][1]["geometry"]["coordinates"][0] = lonlat_ring(
        [(-400.0, -100.0), (-400.0, 60.0), (400.0, 60.0), (400.0, -100.0)])
    z.write_text(json.dumps(doc))
    with pytest.raises(MissionError, match=r"'low EC'.*'mid EC'.*overlap"):
        sampling_plan(load_mission(_zone_mission(tmp_path, 'zones = "zones.geojson"')))
    with pytest.raises(MissionError, match=r"sampling\.zones"):
        load_mission(_zone_mission(tmp_path, 'zones = "nope.geojson"'))
    with pytest.raises(MissionError, match="count and max_zone_ha"):
        load_mission(_zone_mission(tmp_path, 'zones = "zones.geojson"\ncount = 3'))
