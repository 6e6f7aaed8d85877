"""The compiled episode loop is the plain one, bit for bit (skipped without numba)."""

from __future__ import annotations

import numpy as np
import pytest

from uav_soil.campaign import CampaignConfig, run_trial
from uav_soil.search import _fast
from uav_soil.search.heuristic import largest_blob

pytestmark = pytest.mark.skipif(not _fast.AVAILABLE, reason="numba is not installed")


def _images(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:  # noise of any density: many blobs, holes, nested blobs
            b = rng.random((25, 25)) < rng.uniform(0.01, 0.6)
        elif kind == 1:  # small rectangles: many ties of equal areas
            b = np.zeros((25, 25), bool)
            for _ in range(int(rng.integers(1, 6))):
                r, c = rng.integers(0, 23, 2)
                b[r:r + rng.integers(1, 4), c:c + rng.integers(1, 4)] = True
        elif kind == 2:  # a ring with a blob inside its hole
            b = np.zeros((25, 25), bool)
            b[3:20, 3:20] = True
            b[6:17, 6:17] = False
            b[9:12, 9:11] = rng.random((3, 2)) < 0.8
        else:  # a blob at the border plus the 1.5 % false positives
            b = rng.random((25, 25)) < 0.015
            r, c = rng.integers(0, 25, 2)
            b[max(0, r - 6):r + 6, max(0, c - 6):c + 6] = True
        out.append(b)
    return out


def test_largest_blob_matches_opencv() -> None:
    for b in _images(np.random.default_rng(3), 4000):
        ref = largest_blob(b)
        got = _fast.largest_blob_fast(b)
        if ref is None:
            assert got is None
        else:
            assert got == (ref.area_px, ref.centroid_u, ref.centroid_v)


@pytest.mark.parametrize("kw", [
    {},
    {"on_sighting": "ascend", "max_steps": 60},
    {"f_means": "explore", "max_steps": 60},
    {"visibility": "paper", "thetas": (0.45,)},
    {"lissajous_ratio": "golden", "methods": ("lissajous", "heuristic+lissajous",
                                              "heuristic+lawnmower")},
    {"methods": ("ours+lissajous", "ours+expanding_square", "ours+lawnmower"),
     "thetas": (0.7, 0.2)},
    {"methods": ("seek+lissajous", "seek+expanding_square", "seek+lawnmower"),
     "thetas": (0.7, 0.2), "belief_thetas": (0.2, 0.45, 0.7)},
    {"methods": ("seek+lissajous",), "visibility": "paper", "thetas": (0.45,),
     "lissajous_ratio": "golden", "max_steps": 80},
])
def test_fast_campaign_equals_run_episode(kw: dict) -> None:
    cfg = CampaignConfig(trials=40, seed=17, **kw)
    for t in range(0, 40, 3):
        assert run_trial(cfg, t) == run_trial(cfg, t, use_fast=False)


def test_the_compiled_loop_runs_seek_compiled() -> None:
    """seek's rule in the campaign loop is numba's compilation of the plain source."""
    from uav_soil.search import seek

    assert seek.seek_step_compiled is not None
    assert seek.seek_step_compiled.py_func is seek.seek_step
