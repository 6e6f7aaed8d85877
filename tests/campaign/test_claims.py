"""Each claim's verdict and sentences follow the numbers: constructed tables for every case."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from uav_soil.campaign.claims import Claim, evaluate_claims
from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import Row

METHODS = ("expanding_square", "lissajous", "heuristic+expanding_square",
           "heuristic+lissajous", "ours+lissajous")
N = 2000


@dataclass(frozen=True)
class Cell:
    """What one method × theta does on every (sparse) map of the constructed table."""

    success: float = 0.99
    """Share of the trials found (the first ones)."""
    steps: float = 20.0
    """Mean steps of successes (± 2 around it)."""
    distance: float = 300.0
    """Mean distance of successes (± 20 px around it)."""
    failure: str = "truncated"
    """Status of the failures."""
    reach: float = 430.0
    """Chebyshev distance from the centre where failures end."""


def _table(cells: dict[tuple[str, float], Cell] | None = None, n: int = N
           ) -> tuple[list[Row], CampaignConfig]:
    cells = cells or {}
    cfg = CampaignConfig(trials=n, methods=METHODS, thetas=(0.7, 0.2))
    rows: list[Row] = []
    for theta in cfg.thetas:
        for m in cfg.method_names:
            c = cells.get((m, theta), Cell())
            k = round(c.success * n)
            for i in range(n):
                ok = i < k
                rows.append({
                    "trial": i, "seed": f"0/{i}", "method": m, "theta": theta,
                    "abundance": 0.1, "target_abundance": 0.1, "map_draws": 1,
                    "status": "found" if ok else c.failure,
                    "steps": c.steps + (i % 5) - 2 if ok else 300,
                    "distance": c.distance + 10 * ((i % 5) - 2) if ok else 900.0,
                    "final_x": 500.0 if ok else 500.0 + c.reach, "final_y": 500.0,
                    "final_level": 0})
    return rows, cfg


def _claim(key: str, cells: dict[tuple[str, float], Cell] | None = None, n: int = N) -> Claim:
    rows, cfg = _table(cells, n)
    return next(c for c in evaluate_claims(rows, cfg) if c.key == key)


H_LI, H_ES = "heuristic+lissajous", "heuristic+expanding_square"


def test_c1_verdicts() -> None:
    assert _claim("C1").verdict == "holds"
    partly = _claim("C1", {(H_LI, 0.7): Cell(success=0.9)})
    assert partly.verdict == "partly"
    assert "lissajous is above 98 %" in partly.reasoning and "truncations" in partly.reasoning
    both = _claim("C1", {(H_LI, 0.7): Cell(success=0.9, failure="out_of_bounds"),
                         ("lissajous", 0.7): Cell(success=0.95)})
    assert both.verdict == "does not hold"
    assert "looping" not in both.reasoning  # its failures are not truncations


def test_c2_verdict_and_reach_come_from_the_data() -> None:
    no = _claim("C2", {("expanding_square", 0.7): Cell(success=0.98, reach=430.0)})
    assert no.verdict == "does not hold" and "about 430 px" in no.reasoning
    other = _claim("C2", {("expanding_square", 0.7): Cell(success=0.98, reach=210.0)})
    assert "about 210 px" in other.reasoning and "430" not in other.reasoning
    assert _claim("C2", {("expanding_square", 0.7): Cell(success=0.85)}).verdict == "holds"
    none_truncated = _claim("C2", {("expanding_square", 0.7): Cell(success=1.0)})
    assert "spiralling" not in none_truncated.reasoning


def test_c3_counts_each_measure() -> None:
    better = {(f"heuristic+{p}", t): Cell(success=1.0, steps=10, distance=100)
              for p in ("expanding_square", "lissajous") for t in (0.7, 0.2)}
    assert _claim("C3", better).verdict == "holds"
    worse = {(f"heuristic+{p}", t): Cell(success=0.9, steps=30, distance=500)
             for p in ("expanding_square", "lissajous") for t in (0.7, 0.2)}
    c = _claim("C3", worse)
    assert c.verdict == "does not hold"
    assert "fewer steps in 0" in c.reasoning and "succeeds more often in 0" in c.reasoning
    cheap = {(f"heuristic+{p}", t): Cell(success=0.9, steps=10, distance=100)
             for p in ("expanding_square", "lissajous") for t in (0.7, 0.2)}
    p = _claim("C3", cheap)
    assert p.verdict == "partly" and "fewer steps in 8" in p.reasoning
    assert "succeeds more often in 0" in p.reasoning and "looping" in p.reasoning
    # the constructed maps are all sparse: the difference is the same there and overall
    assert "in 0 of 4 cases and less in 0" in p.reasoning


@pytest.mark.parametrize("dist, steps, verdict, words", [
    (0.8, 1.0, "holds", ("80 %", "inside the 70 %–90 %", "100 % of its steps")),
    (0.5, 0.5, "does not hold", ("50 %", "less than it; below", "fewer; below")),
    (1.5, 1.5, "does not hold", ("150 %", "more than it; above", "more; above")),
    (0.8, 0.5, "partly", ("inside the 70 %", "fewer; below")),
    (0.5, 1.0, "partly", ("below the 70 %", "inside the 80 %")),
])
def test_c4_direction_and_verdict(dist: float, steps: float, verdict: str,
                                  words: tuple[str, ...]) -> None:
    cells = {(H_ES, t): Cell(steps=40, distance=500) for t in (0.7, 0.2)}
    cells.update({(H_LI, t): Cell(steps=40 * steps, distance=500 * dist) for t in (0.7, 0.2)})
    c = _claim("C4", cells)
    assert c.verdict == verdict, c.reasoning
    for w in words:
        assert w in c.reasoning, (w, c.reasoning)
    assert "much cheaper" not in c.reasoning


@pytest.mark.parametrize("lo_success, lo_steps, verdict, words", [
    # the paper's numbers: both inside
    (0.90 - 0.026, 30.0, "holds", ("10.0 more steps", "~10 is inside", "2.6 is inside")),
    # steps as the paper, no success drop (large n: 0 excludes 2.6)
    (0.90, 30.0, "partly", ("~10 is inside", "2.6 is outside", "no change")),
    # neither: +15 steps, no drop — what the 5,000-trial campaign showed
    (0.90, 35.0, "does not hold", ("15.0 more steps", "~10 is outside", "2.6 is outside")),
    # fewer steps and a rise in success
    (0.95, 15.0, "does not hold", ("5.0 fewer steps", "rises by 5.0 pp")),
])
def test_c5_verdict_follows_the_intervals(lo_success: float, lo_steps: float, verdict: str,
                                          words: tuple[str, ...]) -> None:
    cells = {(H_LI, 0.7): Cell(success=0.90, steps=20.0),
             (H_LI, 0.2): Cell(success=lo_success, steps=lo_steps)}
    c = _claim("C5", cells, n=5000)
    assert c.verdict == verdict, (c.ours, c.reasoning)
    for w in words:
        assert w in c.reasoning, (w, c.reasoning)


def test_c6_verdicts() -> None:
    none = _claim("C6", {(m, t): Cell(success=0.9) for m in (H_ES, H_LI) for t in (0.7, 0.2)})
    assert none.verdict == "does not hold" and "No sparse-map episode" in none.reasoning
    up = {(m, 0.7): Cell(success=0.95, failure="out_of_bounds") for m in (H_ES, H_LI)}
    up.update({(m, 0.2): Cell(success=0.85, failure="out_of_bounds") for m in (H_ES, H_LI)})
    assert _claim("C6", up).verdict == "holds"
    one = dict(up)
    one[(H_ES, 0.2)] = Cell(success=0.95, failure="out_of_bounds")
    c = _claim("C6", one)
    assert c.verdict == "partly" and "for 1 of the 2" in c.reasoning


def test_c7_verdicts() -> None:
    assert _claim("C7").verdict == "holds"
    c = _claim("C7", {("lissajous", 0.2): Cell(success=0.80)})
    assert c.verdict == "does not hold" and "lissajous" in c.reasoning


def test_missing_methods_are_not_evaluated() -> None:
    rows, _ = _table()
    cfg = CampaignConfig(trials=N, methods=("lissajous",), thetas=(0.7,))
    claims = evaluate_claims([r for r in rows if r["method"] == "lissajous"
                              and r["theta"] == 0.7], cfg)
    assert {c.key: c.verdict for c in claims}["C5"] == "not evaluated"
    assert {c.key: c.verdict for c in claims}["C4"] == "not evaluated"
