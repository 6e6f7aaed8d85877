"""Summary maths: Wilson intervals, abundance bins, per-cell rates."""

from __future__ import annotations

import math

import pytest

from uav_soil.campaign import CampaignConfig, summarize, wilson
from uav_soil.campaign.summary import abundance_bin, find_cell
from uav_soil.errors import ConfigError


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [
    # Reference values of the Wilson score interval (z = 1.96).
    (5, 10, 0.2366, 0.7634),
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (81, 263, 0.2553, 0.3662),
    (1, 1, 0.2065, 1.0),
])
def test_wilson_known_values(k: int, n: int, lo: float, hi: float) -> None:
    got = wilson(k, n)
    assert got[0] == pytest.approx(lo, abs=1e-4)
    assert got[1] == pytest.approx(hi, abs=1e-4)


def test_wilson_edge_cases() -> None:
    assert all(math.isnan(v) for v in wilson(0, 0))
    with pytest.raises(ConfigError):
        wilson(3, 2)
    lo, hi = wilson(50, 100)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_abundance_bins() -> None:
    assert abundance_bin(0.05) == "<15%"
    assert abundance_bin(0.1499) == "<15%"
    assert abundance_bin(0.15) == "15-30%"
    assert abundance_bin(0.30) == ">=30%"
    assert abundance_bin(0.5) == ">=30%"


def _row(trial: int, method: str, status: str, a: float, steps: int = 10) -> dict:
    return {"trial": trial, "method": method, "theta": 0.7, "abundance": a, "status": status,
            "steps": steps, "distance": 2.0 * steps}


def test_summarize_cells() -> None:
    cfg = CampaignConfig(trials=4, methods=("lissajous",), thetas=(0.7,))
    rows = [_row(0, "lissajous", "found", 0.1, 10), _row(1, "lissajous", "truncated", 0.1, 300),
            _row(2, "lissajous", "found", 0.4, 20), _row(3, "lissajous", "out_of_bounds", 0.2)]
    s = summarize(rows, cfg)
    allc = find_cell(s, "lissajous", 0.7)
    assert (allc["n"], allc["found"]) == (4, 2)
    assert allc["success_rate"] == 0.5
    assert allc["success_ci95"] == list(wilson(2, 4))
    assert allc["mean_steps_found"] == 15.0
    assert allc["mean_distance_found"] == 30.0
    assert allc["truncated_share"] == 0.25 and allc["out_of_bounds_share"] == 0.25
    sparse = find_cell(s, "lissajous", 0.7, "<15%")
    assert (sparse["n"], sparse["found"], sparse["truncated_share"]) == (2, 1, 0.5)
    mid = find_cell(s, "lissajous", 0.7, "15-30%")
    assert mid["found"] == 0 and math.isnan(mid["mean_steps_found"])
