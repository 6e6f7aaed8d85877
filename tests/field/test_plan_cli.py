"""``uav-soil plan``: the files it writes, QGroundControl's format (JSON schema round trip)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import pytest

from tests.field.conftest import FIELDS, HOME
from uav_soil.cli import main
from uav_soil.field import load_boundary
from uav_soil.field.writers import MAV_CMD_NAV_WAYPOINT, plan_schema
from uav_soil.frames import LocalFrame

MISSIONS = FIELDS.parent


@pytest.fixture(scope="module")
def grid_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan")
    assert main(["plan", str(MISSIONS / "grid-sampling.toml"), "--out", str(out)]) == 0
    return out


def test_plan_writes_every_file(grid_out: Path) -> None:
    for name in ("plan.plan", "plan.geojson", "plan.kml", "plan.png", "plan.json"):
        assert (grid_out / name).stat().st_size > 100, name
    assert (grid_out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((grid_out / "plan.json").read_text())
    assert summary["sampling"]["scheme"] == "grid"
    assert summary["endurance"]["cells"] == len(summary["cells"]) >= 8
    assert summary["field"]["holes"] == 1


def test_qgc_plan_validates_against_the_schema_and_round_trips(grid_out: Path) -> None:
    doc = json.loads((grid_out / "plan.plan").read_text())
    schema = plan_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(doc, schema, cls=jsonschema.Draft202012Validator)
    polys = doc["geoFence"]["polygons"]
    assert [p["inclusion"] for p in polys] == [True, False]  # the field, then the pond
    assert doc["mission"]["plannedHomePosition"][:2] == pytest.approx(
        [HOME.lat_deg, HOME.lon_deg])
    # read back with the boundary reader: the same field as the GeoJSON it came from
    frame = LocalFrame(HOME)
    back = load_boundary(grid_out / "plan.plan")
    assert back.home is not None and back.home.alt_m == pytest.approx(HOME.alt_m)
    a = back.to_local(frame).polygon
    b = load_boundary(FIELDS / "demo-farm.geojson").to_local(frame).polygon
    assert a.symmetric_difference(b).area < 0.01
    # every sample point is a waypoint
    summary = json.loads((grid_out / "plan.json").read_text())
    wps = [it["params"][4:6] for it in doc["mission"]["items"]
           if it["command"] == MAV_CMD_NAV_WAYPOINT]
    assert len(wps) >= len(summary["cells"])


@pytest.mark.parametrize("mutate", [
    lambda d: d.update(fileType="Mission"),
    lambda d: d.pop("geoFence"),
    lambda d: d["mission"]["items"][0]["params"].pop(),
    lambda d: d["geoFence"]["polygons"][0]["polygon"].__setitem__(slice(2, None), []),
    lambda d: d["geoFence"]["polygons"][0].update(inclusion="yes"),
    lambda d: d["mission"].update(plannedHomePosition=[47.4, 8.5]),
    lambda d: d["mission"].update(items=[]),
])
def test_the_schema_rejects_what_qgroundcontrol_would(grid_out: Path, mutate) -> None:
    doc = copy.deepcopy(json.loads((grid_out / "plan.plan").read_text()))
    mutate(doc)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, plan_schema(), cls=jsonschema.Draft202012Validator)


def test_plan_geojson_and_kml_hold_the_field_cells_samples_and_tour(grid_out: Path) -> None:
    gj = json.loads((grid_out / "plan.geojson").read_text())
    roles = [f["properties"]["role"] for f in gj["features"]]
    n = roles.count("cell")
    assert roles.count("field") == 1 and roles.count("sample") == n and roles.count("tour") == 1
    field = gj["features"][0]["geometry"]
    assert field["type"] == "Polygon" and len(field["coordinates"]) == 2  # exterior + pond
    assert field["coordinates"][0][0] == field["coordinates"][0][-1]
    # the KML's polygons (field and cells) unite to the field again
    frame = LocalFrame(HOME)
    a = load_boundary(grid_out / "plan.kml").to_local(frame).polygon
    b = load_boundary(FIELDS / "demo-farm.kml").to_local(frame).polygon
    # cell vertices on the field's edges were rounded to 1e-8 degrees: sub-millimetre slivers
    assert a.symmetric_difference(b).area < 1e-5 * b.area


def test_zone_mission_plans_from_kml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(MISSIONS / "zone-sampling.toml"), "--out", str(tmp_path),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sampling"]["scheme"] == "zones" and len(doc["cells"]) == 5
    assert doc["boundary"].endswith("demo-farm.kml")


def test_plan_says_how_many_cells_fit_and_splits_the_sorties(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (MISSIONS / "grid-sampling.toml").read_text().replace(
        "endurance_s = 3000.0", "endurance_s = 900.0").replace(
        'boundary = "fields/demo-farm.geojson"', f'boundary = "{FIELDS / "demo-farm.geojson"}"')
    m = tmp_path / "short.toml"
    m.write_text(text)
    assert main(["plan", str(m), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "over one battery" in out and "cells fit one" in out
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())["endurance"]
    n = doc["batteries"]
    assert n >= 2 and f"batteries    {n} sorties" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("sortie ")]
    assert len(lines) == n and all("worst case" in ln for ln in lines)
    assert sum(len(s["cells"]) for s in doc["sorties"]) == doc["cells"]
    assert all(s["worst_case_s"] <= doc["usable_s"] for s in doc["sorties"])


def test_a_protocol_the_field_cannot_hold_is_exit_2_naming_the_mission(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (MISSIONS / "zone-sampling.toml").read_text().replace(
        "min_separation_m = 80.0", "min_separation_m = 300.0").replace(
        'boundary = "fields/demo-farm.kml"', f'boundary = "{FIELDS / "demo-farm.kml"}"')
    m = tmp_path / "crowded.toml"
    m.write_text(text)
    assert main(["plan", str(m), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{m}: sampling:" in err[0] and "min_separation_m" in err[0]


def test_plan_takes_a_shipped_missions_name_as_fly_does(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    """Seen: `uav-soil fly --mission grid-sampling` flies, `uav-soil plan grid-sampling`
    answered "cannot read"."""
    assert main(["plan", "grid-sampling", "--out", str(tmp_path / "p")]) == 0
    assert json.loads((tmp_path / "p" / "plan.json").read_text())["sampling"]["scheme"] == \
        "grid"
    capsys.readouterr()
    assert main(["plan", "no-such-mission", "--out", str(tmp_path / "q")]) == 2
    err = capsys.readouterr().err
    assert "no-such-mission" in err and "uav-soil missions" in err
