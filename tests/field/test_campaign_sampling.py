"""``experiment --scheme grid``: the sampling protocol in the pure core."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.sampling import _cell_world, field_plan, run_sampling, summarize_sampling
from uav_soil.cli import main
from uav_soil.world.soilmap import generate_map

CFG = CampaignConfig(trials=2, seed=5, methods=("heuristic+lissajous", "ours+lissajous"),
                     thetas=(0.7,), max_steps=40)


def test_field_cells_cover_a_concave_field_on_the_map() -> None:
    world = generate_map(np.random.default_rng(0))
    plan = field_plan(world, np.random.default_rng(1), 200)
    assert 8 <= len(plan.cells) <= 25
    assert plan.shape.area_m2 < 0.7 * world.width_px * world.height_px
    assert len(plan.shape.holes_ne) == 1
    # a clipped cell's map keeps soil only inside the cell
    clipped = [c for c in plan.cells if c.merged == 0 and c.fraction < 0.95]
    assert clipped
    for cell in clipped:
        cworld, (c0, r0), local = _cell_world(world, cell.polygon)
        assert cworld.mask.shape[0] <= 202 and cworld.mask.shape[1] <= 202
        full = world.mask[r0:r0 + cworld.height_px, c0:c0 + cworld.width_px]
        assert not np.any(cworld.mask & ~full)
        rows, cols = np.nonzero(cworld.mask)
        assert shapely.contains_xy(local.buffer(1.5), cols, rows).all()


def test_sampling_rows_are_reproducible_and_summarised() -> None:
    a = run_sampling(CFG, 250)
    b = run_sampling(CFG, 250, workers=2)  # the same rows in processes
    assert a == b
    methods = {r["method"] for r in a}
    assert methods == {"heuristic+lissajous", "ours+lissajous"}
    assert {r["status"] for r in a} <= {"found", "truncated", "out_of_bounds"}
    assert all(1 <= r["steps"] <= 40 for r in a)
    s = summarize_sampling(a)
    for g in s["groups"]:
        assert g["fields"] == 2 and 0.0 <= g["share_sampled"] <= 1.0
        lo, hi = g["share_sampled_ci95"]
        assert lo <= g["share_sampled"] <= hi
    (pr,) = s["paired"]
    assert pr["other"] == "heuristic+lissajous" and pr["fields"] == 2
    found = {(r["method"], r["trial"], r["cell"]): r["status"] == "found" for r in a}
    per_field = [np.mean([found[("ours+lissajous", t, c)] - found[("heuristic+lissajous", t, c)]
                          for (m, tt, c) in found if m == "ours+lissajous" and tt == t])
                 for t in (0, 1)]
    assert pr["diff_share_sampled"] == pytest.approx(np.mean(per_field))
    lo, hi = pr["diff_ci95"]
    assert lo <= pr["diff_share_sampled"] <= hi
    with pytest.raises(Exception, match="cell-px"):
        run_sampling(CFG, 10)


def test_experiment_scheme_grid_writes_its_files(tmp_path: Path) -> None:
    code = main(["experiment", "--scheme", "grid", "--cell-px", "300", "--trials", "1",
                 "--methods", "ours+lissajous", "--thetas", "0.7", "--max-steps", "30",
                 "--out", str(tmp_path), "--quiet"])
    assert code == 0
    doc = json.loads((tmp_path / "sampling.json").read_text())
    assert doc["cell_px"] == 300 and doc["groups"][0]["method"] == "ours+lissajous"
    assert (tmp_path / "sampling.csv").read_text().startswith("trial,seed,method")
    assert "| ours+lissajous |" in (tmp_path / "sampling.md").read_text()
