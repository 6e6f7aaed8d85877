"""The fast map generator has the literal one's statistics (abundance, blob sizes), and the
search does not notice it: the same success rates and the same distribution of steps."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from uav_soil.world import MapConfig, generate_map

N = 16


def _full_views(mask: np.ndarray) -> float:
    """Share of 25 x 25 views (on a 5 px grid) with > 95 % soil: what `found` needs."""
    ii = cv2.integral(mask // 255)
    s = ii[25::5, 25::5] - ii[:-25:5, 25::5] - ii[25::5, :-25:5] + ii[:-25:5, :-25:5]
    return float((s > 0.95 * 625).mean())


def _stats(generator: str, a: float, sigma: float = 25.0
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    cfg = MapConfig(generator=generator, sigma_px=sigma)  # type: ignore[arg-type]
    errs, counts, areas, full = [], [], [], []
    for i in range(N):
        m = generate_map(np.random.default_rng([29, int(a * 100), i]), config=cfg, abundance=a)
        assert m.mask[500, 500] == 0
        errs.append(m.abundance - a)
        k, _, st, _ = cv2.connectedComponentsWithStats(m.mask, connectivity=8)
        counts.append(k - 1)
        full.append(_full_views(m.mask))
        areas.extend(st[1:, cv2.CC_STAT_AREA].tolist())
    return (np.array(errs), np.array(counts), np.log(np.array(areas, float)),
            np.array(full))


def _z(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sample z statistic of the means."""
    se = np.sqrt(x.var(ddof=1) / x.size + y.var(ddof=1) / y.size)
    return float(abs(x.mean() - y.mean()) / se)


@pytest.mark.parametrize("a", [0.1, 0.3])
def test_fast_matches_literal(a: float) -> None:
    fe, fc, fa, ff = _stats("fast", a)
    le, lc, la, lf = _stats("literal", a)
    # Abundance after closing: within half a percentage point of the target for both.
    assert np.abs(fe).max() < 0.005 and np.abs(le).max() < 0.005
    # Blob counts per map and the log blob-size distribution agree (|z| < 4: a false alarm
    # has probability ~1e-4), and the quartiles of the blob sizes within 40 %.
    assert _z(fc, lc) < 4.0, (fc.mean(), lc.mean())
    assert _z(fa, la) < 4.0, (fa.mean(), la.mean())
    assert _z(ff, lf) < 4.0, (ff.mean(), lf.mean())
    for q in (25, 50, 75):
        f, lq = np.percentile(fa, q), np.percentile(la, q)
        assert abs(np.exp(f - lq) - 1) < 0.4, (q, np.exp(f), np.exp(lq))
    # The same statistics do see a wrong correlation length (half the sigma).
    _, hc, ha, hf = _stats("fast", a, sigma=12.5)
    assert _z(hc, lc) > 4.0 and _z(ha, la) > 4.0 and _z(hf, lf) > 4.0


# Sample size of the success-rate comparison. The score of a map is its success rate over the
# 10 episodes of the default campaign (5 methods x 2 thetas); over maps it has mean ~0.96 and
# variance ~0.0099 (1,000-trial campaign, seed 0). To detect a 3-point difference between the
# generators' mean scores with a two-sided 1 % test and 80 % power, each generator needs
#   n = (z_0.995 + z_0.80)^2 * 2 * 0.0099 / 0.03^2 = (2.576 + 0.842)^2 * 22.0 = 257 maps.
# The maps of this seed score a little noisier (260 maps could detect 3.1 points), so 290 are
# drawn (2.9 points). The test also recomputes the detectable difference from the variances it
# observes, so it fails rather than passes vacuously if the scores are noisier than that.
SUCCESS_MAPS = 290
Z_ALPHA, Z_POWER = 2.576, 0.842


@pytest.fixture(scope="module")
def campaigns() -> dict[str, list[dict[str, Any]]]:
    """The default campaign's rows on SUCCESS_MAPS fast and as many literal maps (seed 31)."""
    from uav_soil.campaign import CampaignConfig, run_campaign
    from uav_soil.campaign.runner import default_workers

    return {gen: run_campaign(CampaignConfig(trials=SUCCESS_MAPS, seed=31,
                                             generator=gen),  # type: ignore[arg-type]
                              workers=default_workers())
            for gen in ("fast", "literal")}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fast_and_literal_maps_give_the_same_success_rates(
        campaigns: dict[str, list[dict[str, Any]]]) -> None:
    """The search does not notice the generator: the per-map success rates of the default
    methods on fast and on literal maps agree, with the power to see a 3-point difference."""
    scores = {}
    for gen, rows in campaigns.items():
        per_map: dict[int, list[bool]] = {}
        for r in rows:
            per_map.setdefault(r["trial"], []).append(r["status"] == "found")
        scores[gen] = np.array([np.mean(v) for v in per_map.values()])
    f, lit = scores["fast"], scores["literal"]
    assert f.size == lit.size == SUCCESS_MAPS
    se = np.sqrt(f.var(ddof=1) / f.size + lit.var(ddof=1) / lit.size)
    detectable = (Z_ALPHA + Z_POWER) * se
    assert detectable <= 0.03, f"only a {100 * detectable:.1f}-point difference is detectable"
    assert abs(f.mean() - lit.mean()) / se < Z_ALPHA, (f.mean(), lit.mean())


# The steps of every (method, theta) cell compared as distributions, not means: a two-sample
# permutation test of the largest Kolmogorov-Smirnov distance over the cells (no scipy here).
# The maps are the exchangeable unit, so a permutation swaps whole maps (all of a map's cells
# at once) between the two samples; the largest distance over the cells takes care of testing
# twelve cells at once, and the ties of integer steps are exact under permutation. The two
# samples share the seed (the same target abundances and observation streams), which makes
# them positively correlated and this unpaired test conservative. A p-value below 1e-3 fails:
# a false alarm at most once in a thousand seeds; with 9,999 permutations the smallest
# possible p-value is 1e-4.
PERMUTATIONS = 9_999
ALPHA = 1e-3


def steps_by_map(rows: list[dict[str, Any]]) -> tuple[list[tuple[str, float]], np.ndarray]:
    """(cells, steps): steps[i, j] of map i in cell j = (method, theta)."""
    cells = sorted({(r["method"], r["theta"]) for r in rows})
    col = {c: j for j, c in enumerate(cells)}
    trials = sorted({r["trial"] for r in rows})
    row = {t: i for i, t in enumerate(trials)}
    steps = np.full((len(trials), len(cells)), -1, np.int64)
    for r in rows:
        steps[row[r["trial"]], col[(r["method"], r["theta"])]] = r["steps"]
    assert (steps >= 0).all()
    return cells, steps


def max_ks(a: np.ndarray, b: np.ndarray) -> float:
    """Largest two-sample KS distance over the columns of two (maps, cells) integer arrays."""
    top = int(max(a.max(), b.max())) + 1
    offsets = np.arange(a.shape[1]) * top

    def cdf(x: np.ndarray) -> np.ndarray:
        counts = np.bincount((x + offsets).ravel(), minlength=a.shape[1] * top)
        return counts.reshape(a.shape[1], top).cumsum(axis=1) / x.shape[0]

    return float(np.abs(cdf(a) - cdf(b)).max())


def permutation_p(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                  permutations: int = PERMUTATIONS) -> tuple[float, float]:
    """(largest KS distance, its permutation p-value) of samples ``a`` and ``b``."""
    observed = max_ks(a, b)
    pool = np.concatenate([a, b])
    n = a.shape[0]
    as_large = 0
    for _ in range(permutations):
        order = rng.permutation(pool.shape[0])
        as_large += max_ks(pool[order[:n]], pool[order[n:]]) >= observed
    return observed, (1 + as_large) / (1 + permutations)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fast_and_literal_maps_give_the_same_distribution_of_steps(
        campaigns: dict[str, list[dict[str, Any]]]) -> None:
    """The steps of each method at each theta have one distribution on fast and on literal
    maps; the same test tells a generator with half the correlation length apart."""
    from uav_soil.campaign import CampaignConfig, runner

    cells, fast = steps_by_map(campaigns["fast"])
    cells_l, literal = steps_by_map(campaigns["literal"])
    assert cells == cells_l and fast.shape == literal.shape == (SUCCESS_MAPS, len(cells))
    assert len(cells) >= 10  # every default method at both thetas
    d, p = permutation_p(fast, literal, np.random.default_rng(7))
    assert p >= ALPHA, (d, p)

    # A generator that differs (sigma 12.5 px instead of 25: smaller, more blobs) on the same
    # seeds, in this process: the test must see it.
    cfg = CampaignConfig(trials=SUCCESS_MAPS, seed=31)
    real = runner.MapConfig
    runner.MapConfig = lambda generator: real(generator=generator, sigma_px=12.5)  # type: ignore[assignment,misc]
    runner._SETUPS.clear()
    try:
        biased = [r for t in range(SUCCESS_MAPS) for r in runner.run_trial(cfg, t)]
    finally:
        runner.MapConfig = real  # type: ignore[misc]
        runner._SETUPS.clear()
    _, wrong = steps_by_map(biased)
    d_wrong, p_wrong = permutation_p(wrong, literal, np.random.default_rng(7))
    assert p_wrong < ALPHA, (d_wrong, p_wrong)
    assert d_wrong > d
