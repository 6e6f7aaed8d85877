"""``uav-soil plan``: the files it writes, QGroundControl's format (JSON schema round trip)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import jsonschema
import pytest
import shapely

from tests.field.conftest import FIELDS, HOME, lonlat_ring
from uav_soil.cli import main
from uav_soil.field import load_boundary
from uav_soil.field.boundary import load_polygons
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
    # the KML's field is the field, and its cells unite to it
    polys = dict(load_polygons(grid_out / "plan.kml"))
    a = polys.pop("field")
    b = load_boundary(FIELDS / "demo-farm.kml").polygon
    assert a.symmetric_difference(b).area < 1e-5 * b.area
    cells = shapely.union_all([p for k, p in polys.items() if k.startswith("G")])
    # cell vertices on the field's edges were rounded to 1e-8 degrees: sub-millimetre slivers
    assert cells.symmetric_difference(b).area < 1e-4 * b.area


def test_zone_mission_plans_from_kml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(MISSIONS / "zone-sampling.toml"), "--out", str(tmp_path),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sampling"]["scheme"] == "zones" and len(doc["cells"]) == 5
    assert doc["boundary"].endswith("demo-farm.kml")


def _short(tmp_path: Path, endurance_s: float, extra: str = "") -> Path:
    text = (MISSIONS / "grid-sampling.toml").read_text().replace(
        "endurance_s = 3000.0", f"endurance_s = {endurance_s}{extra}").replace(
        'boundary = "fields/demo-farm.geojson"', f'boundary = "{FIELDS / "demo-farm.geojson"}"')
    m = tmp_path / "short.toml"
    m.write_text(text)
    return m


def test_plan_says_how_many_cells_fit_and_splits_the_sorties(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = _short(tmp_path, 900.0)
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


def test_a_plan_over_max_sorties_is_exit_2_with_the_sorties_it_needs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # issue 19: `plan` exited 0 when the job could not be done under the mission's limits
    m = _short(tmp_path, 900.0, "\nmax_sorties = 1")
    assert main(["plan", str(m), "--out", str(tmp_path / "o")]) == 2
    cap = capsys.readouterr()
    assert "over one battery" in cap.out and "cells fit one" in cap.out
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())  # the files are written
    n = doc["endurance"]["batteries"]
    assert n >= 2 and f"needs {n} sorties" in cap.err and "max_sorties = 1" in cap.err
    assert len(cap.err.strip().splitlines()) == 1
    # the same job allowed that many batteries can be done
    m = _short(tmp_path, 900.0, f"\nmax_sorties = {n}")
    assert main(["plan", str(m), "--out", str(tmp_path / "p")]) == 0
    assert f"batteries    {n} sorties" in capsys.readouterr().out


def test_a_cell_no_battery_can_reach_is_exit_2_naming_it(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    m = _short(tmp_path, 200.0, "\nmax_sorties = 1000")
    assert main(["plan", str(m), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())
    far = doc["endurance"]["out_of_reach"]
    assert far and f"{len(far)} cells ({far[0]}" in err and "within one battery" in err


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


@pytest.mark.parametrize(("autopilot", "limit"), [("px4", 64), ("ardupilot", 60)])
def test_plan_warns_when_the_fence_is_simplified_and_writes_the_simplified_fence(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], autopilot: str, limit: int
        ) -> None:
    # issue 19: a 3,200-vertex fence went into plan.plan without a word
    ring = [(150.0 * math.sin(2 * math.pi * k / 3200) * (1 + 0.02 * math.sin(k)),
             150.0 * math.cos(2 * math.pi * k / 3200)) for k in range(3200)]
    (tmp_path / "round.geojson").write_text(json.dumps(
        {"type": "Feature", "properties": {}, "geometry": {
            "type": "Polygon", "coordinates": [lonlat_ring(ring)]}}))
    text = (MISSIONS / "grid-sampling.toml").read_text().replace(
        'boundary = "fields/demo-farm.geojson"', 'boundary = "round.geojson"')
    m = tmp_path / "round.toml"
    m.write_text(text)
    out = tmp_path / "o"
    assert main(["plan", str(m), "--out", str(out), "--autopilot", autopilot]) == 0
    printed = capsys.readouterr().out
    assert "WARNING" in printed and "3200 vertices" in printed and f"limit of {limit}" in printed
    fence = json.loads((out / "plan.json").read_text())["fence"]
    assert fence["simplified"] and fence["vertices"] <= limit
    polys = json.loads((out / "plan.plan").read_text())["geoFence"]["polygons"]
    assert sum(len(p["polygon"]) for p in polys) == fence["vertices"] <= limit
    # the demo farm fits as it is: no warning, the fence is the field
    assert main(["plan", "grid-sampling", "--out", str(tmp_path / "d")]) == 0
    assert "WARNING" not in capsys.readouterr().out


@pytest.mark.parametrize("name", ["grid-sampling", "zone-sampling"])
def test_missions_copy_brings_the_field_files_so_the_next_command_works(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        name: str) -> None:
    # issue 19: `missions --copy grid-sampling` wrote the mission without its field file
    monkeypatch.chdir(tmp_path)
    (tmp_path / "work").mkdir()
    assert main(["missions", "--copy", name, "--to", "work"]) == 0
    copied = tmp_path / "work" / f"{name}.toml"
    field = next((tmp_path / "work" / "fields").iterdir())
    assert field.read_bytes() == (FIELDS / field.name).read_bytes()
    assert "fields/" in capsys.readouterr().out
    assert main(["plan", str(copied), "--out", str(tmp_path / "p")]) == 0
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert Path(doc["boundary"]).resolve() == field.resolve()
    # an edited field file is never overwritten without --force
    field.write_text(field.read_text().replace("8.54", "8.55", 1))
    assert main(["missions", "--copy", name, "--to", "work", "--force"]) == 0
    assert field.read_bytes() == (FIELDS / field.name).read_bytes()
    field.write_text("edited")
    (tmp_path / "work" / f"{name}.toml").unlink()
    assert main(["missions", "--copy", name, "--to", "work"]) == 2
    assert "differs" in capsys.readouterr().err and field.read_text() == "edited"
