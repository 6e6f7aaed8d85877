"""The compiled episode loop is the plain one, bit for bit (skipped without numba)."""

from __future__ import annotations

import numpy as np
import pytest

from uav_soil.campaign import CampaignConfig, run_trial
from uav_soil.search import _fast, _fast_blob, _fast_draws, _fast_view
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
        got = _fast_blob.largest_blob_fast(b)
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


@pytest.mark.parametrize("dst", [25, 20, 32])
def test_area_resize_is_opencvs_inter_area(dst: int) -> None:
    """Every shrink the loop may meet, on binary masks and on any grey, equals cv2.resize."""
    import cv2

    from uav_soil.search._fast_run import area_table

    rng = np.random.default_rng(dst)
    out = np.zeros((dst, dst), np.uint8)
    buf, acc = np.zeros(dst, np.float32), np.zeros(dst, np.float32)
    modes = set()
    for k in range(dst, 4 * dst + 3):
        mode, di, si, al = area_table(k, dst)
        modes.add(mode if mode < 2 else 2)
        for trial in range(60):
            if trial % 3 == 0:
                src = rng.integers(0, 256, (k + 7, k + 9), dtype=np.uint8)
            else:
                src = np.where(rng.random((k + 7, k + 9)) < rng.random(), 255, 0).astype(
                    np.uint8)
            x0, y0 = int(rng.integers(0, 10)), int(rng.integers(0, 8))
            _fast_view._area_resize(src, x0, y0, mode, di, si, al, out, buf, acc)
            ref = cv2.resize(src[y0:y0 + k, x0:x0 + k], (dst, dst),
                             interpolation=cv2.INTER_AREA)
            assert np.array_equal(out, ref), (k, dst, mode, trial)
    assert modes == {1, 2, -1}  # the copy, the integer and the weighted paths all ran


def test_hypot_is_pythons() -> None:
    """The rules' waypoint distance, compiled, is math.hypot's to the last bit."""
    import math

    import numba

    from uav_soil.search.rules._common import exact_hypot

    @numba.njit
    def compiled(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        out = np.empty(xs.size)
        for i in range(xs.size):
            out[i] = exact_hypot(xs[i], ys[i])
        return out

    rng = np.random.default_rng(11)
    for scale in (1e-3, 1.0, 40.0, 1e3):
        xs = rng.normal(0.0, scale, 50_000)
        ys = rng.normal(0.0, scale, 50_000) * rng.choice([1.0, 1e-4, 0.0], 50_000)
        got = compiled(xs, ys).tolist()
        for x, y, h in zip(xs.tolist(), ys.tolist(), got, strict=True):
            assert h == math.hypot(x, y), (x, y)
    assert compiled(np.array([0.0, -3.0]), np.array([0.0, 4.0])).tolist() == [0.0, 5.0]


def test_a_full_view_cache_changes_nothing() -> None:
    """A map whose episodes see more views than the cache holds gives the same results."""
    from uav_soil.campaign import runner

    cfg = CampaignConfig(trials=6, seed=5)
    ref = [run_trial(cfg, t) for t in range(6)]
    old = runner._VIEWS_PER_MAP
    try:
        runner._VIEWS_PER_MAP = 3
        assert [run_trial(cfg, t) for t in range(6)] == ref
    finally:
        runner._VIEWS_PER_MAP = old


def test_the_raw_stream_gives_numpys_normal_and_uniform_draws() -> None:
    """The loop's own reading of a PCG64 stream's outputs: standard_normal (the ziggurat,
    its rare tail and wedge branches included) and random() as the Generator draws them."""
    from uav_soil.search._fast_run import ObservationDraws

    # numba ships the ziggurat tables in a private module: were they gone, the campaign
    # would quietly take the plain path, three times slower
    assert _fast_draws.RAW_DRAWS, ("numba.np.random._constants is missing: update "
                                    "_fast_draws' import")
    rng = np.random.default_rng(2024)
    before = rng.bit_generator.state
    draws = ObservationDraws(image_px=25).start(rng)
    assert rng.bit_generator.state == before  # drawn from a copy
    while draws.raw.size < 400_000:
        draws.extend()
    ref = np.random.default_rng(2024)
    cur = np.zeros(1, np.int64)
    wanted = ref.standard_normal(200_000)
    got = np.array([_fast_draws._standard_normal(draws.raw, cur) for _ in range(200_000)])
    assert np.array_equal(got, wanted)
    assert int(cur[0]) > 200_000  # some draws took the slow branches (more outputs)
    assert np.abs(wanted).max() > 3.6541528853610087  # the tail branch (idx 0) ran
    n = int(cur[0])
    uniforms = (draws.raw[n:n + 1000] >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    assert np.array_equal(uniforms, ref.random(1000))
    # out of outputs: NaN, and the cursor stays for the caller to refill and redo
    cur[0] = draws.raw.size
    assert np.isnan(_fast_draws._standard_normal(draws.raw, cur)) and cur[0] == draws.raw.size


def test_episodes_refilling_their_draws_mid_step_are_unchanged() -> None:
    """Draws a step's worth at a time (every refill path, the normal's included) and alone
    (no shared draws) give run_episode's results, and leave obs_rng where it leaves it."""
    from uav_soil.campaign import runner
    from uav_soil.search import _fast_run
    from uav_soil.search.episode import EpisodeConfig, run_episode
    from uav_soil.search.patterns import PatternConfig, make_pattern
    from uav_soil.search.policy import HeuristicConfig, MethodSpec
    from uav_soil.world import generate_map

    cfg = CampaignConfig(trials=8, seed=3, thetas=(0.2,))  # the default methods, seek's too
    ref = [run_trial(cfg, t, use_fast=False) for t in range(8)]
    old = _fast_run.ObservationDraws.CHUNK
    try:
        _fast_run.ObservationDraws.CHUNK = 627  # one step and one spare output
        runner._SETUPS.clear()
        assert [run_trial(cfg, t) for t in range(8)] == ref
    finally:
        _fast_run.ObservationDraws.CHUNK = old
        runner._SETUPS.clear()
    world = generate_map(np.random.default_rng(8))
    ec, hc = EpisodeConfig(), HeuristicConfig()
    for method in ("heuristic+lissajous", "expanding_square", "ours+lissajous",
                   "seek+lissajous"):
        spec = MethodSpec.parse(method)
        a_obs, a_pol = np.random.default_rng(4), np.random.default_rng(5)
        b_obs, b_pol = np.random.default_rng(4), np.random.default_rng(5)
        r = run_episode(world, spec, config=ec, obs_rng=a_obs, policy_rng=a_pol,
                        heuristic=hc)
        wps = make_pattern(spec.pattern, PatternConfig(), world.center_px,
                           (0.0, 0.0, world.width_px - 1.0, world.height_px - 1.0))
        fast = _fast_run.run_fast(world, spec, ec, hc, wps, b_obs, b_pol)
        assert fast == (r.status, r.steps, r.distance_px, r.final_x, r.final_y,
                        r.final_level), method
        assert b_obs.bit_generator.state == a_obs.bit_generator.state, method
    # another bit generator: not this path (the plain one then runs)
    mt = np.random.Generator(np.random.MT19937(1))
    assert _fast_run.run_fast(world, MethodSpec.parse("lissajous"), ec, hc, wps, mt,
                              np.random.default_rng(2)) is None
