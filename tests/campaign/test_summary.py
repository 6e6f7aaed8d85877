"""Summary maths: Wilson intervals, abundance bins, per-cell rates."""

from __future__ import annotations

import math

import pytest

from uav_soil.campaign import CampaignConfig, summarize, wilson
from uav_soil.campaign.summary import (
    Z95,
    abundance_bin,
    bound_markdown,
    find_cell,
    mean_ci,
    mismatch_markdown,
    ratio_ci,
)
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


def test_mean_and_ratio_intervals() -> None:
    m, lo, hi = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and hi - m == pytest.approx(Z95 * math.sqrt((5.0 / 3.0) / 4))
    assert lo == pytest.approx(2 * m - hi)
    assert all(math.isnan(v) for v in mean_ci([]))
    r, rlo, rhi = ratio_ci([10.0, 12.0, 8.0], [5.0, 5.0, 5.0])
    assert r == 2.0  # sum 30 / sum 15
    # constant denominators: the interval of the mean of num, divided by 5
    _, nlo, nhi = mean_ci([10.0, 12.0, 8.0])
    assert (rlo, rhi) == pytest.approx((nlo / 5.0, nhi / 5.0))
    assert math.isnan(ratio_ci([1.0], [1.0])[0])


def _brow(trial: int, method: str, status: str, steps: int, bound: int | None,
          theta: float = 0.7, belief: float | None = None, a: float = 0.1) -> dict:
    return {"trial": trial, "method": method, "theta": theta,
            "belief_theta": theta if belief is None else belief, "abundance": a,
            "status": status, "steps": steps, "distance": 3.0 * steps,
            "bound_steps": bound, "bound_distance": None if bound is None else 40.0 + trial}


def test_gap_to_the_bound_and_below_bound_counts() -> None:
    cfg = CampaignConfig(trials=4, methods=("seek+lissajous",), thetas=(0.7,))
    rows = [_brow(0, "seek+lissajous", "found", 10, 5),
            _brow(1, "seek+lissajous", "found", 4, 5),  # a noise-assisted find
            _brow(2, "seek+lissajous", "truncated", 300, 6),
            _brow(3, "seek+lissajous", "found", 9, None)]  # no true find on this map
    s = summarize(rows, cfg)
    c = find_cell(s, "seek+lissajous", 0.7)
    assert c["gap_ratio"] == pytest.approx(14 / 10)
    assert c["mean_bound_steps_found"] == 5.0 and c["below_bound"] == 1
    b = s["bound"][0]
    assert (b["bin"], b["trials"], b["reachable"]) == ("all", 4, 3)
    assert b["mean_steps"] == pytest.approx(16 / 3)
    assert b["mean_distance"] == pytest.approx((40 + 41 + 42) / 3)
    md = bound_markdown(s)
    assert "full-knowledge limit" in md and "| seek+lissajous | 0.7 | 7.7 | 5.0 | 1.40 |" in md


def test_mismatch_grid_and_matched_cells() -> None:
    cfg = CampaignConfig(trials=2, methods=("seek+lissajous",), thetas=(0.2, 0.7),
                         belief_thetas=(0.2, 0.7))
    rows = []
    for t in range(2):
        for theta in (0.2, 0.7):
            for belief in (0.2, 0.7):
                ok = not (theta == 0.2 and belief == 0.7 and t == 0)
                rows.append(_brow(t, "seek+lissajous", "found" if ok else "truncated",
                                  10 if belief == theta else 20, 5, theta, belief))
    s = summarize(rows, cfg)
    # the method x theta cells use belief = truth only
    assert find_cell(s, "seek+lissajous", 0.2)["n"] == 2
    assert find_cell(s, "seek+lissajous", 0.2)["mean_steps_found"] == 10.0
    grid = {(c["belief"], c["theta"]): c for c in s["mismatch"] if c["bin"] == "all"}
    assert set(grid) == {(0.2, 0.2), (0.2, 0.7), (0.7, 0.2), (0.7, 0.7)}
    assert grid[(0.7, 0.2)]["success_rate"] == 0.5
    assert grid[(0.2, 0.7)]["mean_steps_found"] == 20.0
    md = mismatch_markdown(s)
    assert "| seek+lissajous | 0.7 | 0.2 | 50.0 |" in md
    assert mismatch_markdown(summarize(rows, CampaignConfig(trials=2))) == ""
