"""The fast map generator has the literal one's statistics (abundance, blob sizes)."""

from __future__ import annotations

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


@pytest.mark.timeout(600)
def test_fast_and_literal_maps_give_the_same_success_rates() -> None:
    """The search does not notice the generator: the per-map success rates of the default
    methods on fast and on literal maps agree, with the power to see a 3-point difference."""
    from uav_soil.campaign import CampaignConfig, run_campaign
    from uav_soil.campaign.runner import default_workers

    scores = {}
    for gen in ("fast", "literal"):
        cfg = CampaignConfig(trials=SUCCESS_MAPS, seed=31, generator=gen)  # type: ignore[arg-type]
        rows = run_campaign(cfg, workers=default_workers())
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
