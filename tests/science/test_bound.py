"""The full-knowledge limit: the box filter, the closed form against a brute-force search,
and that no method's true find beats it."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from uav_soil.errors import ConfigError
from uav_soil.search import EpisodeConfig, MethodSpec, SearchPolicy, run_episode
from uav_soil.search.bound import ActionModel, found_pixels, search_bound
from uav_soil.search.episode import _geometry
from uav_soil.search.patterns import PATTERNS
from uav_soil.search.policy import ALL_KINDS
from uav_soil.world import SoilMap, VisibilityModel, generate_map
from uav_soil.world.camera import Footprint
from uav_soil.world.view import render_view

FP = Footprint()
MIN_SOIL = _geometry(FP, 0.95).found_min_soil


def test_found_pixels_is_the_found_test_on_the_noise_free_view() -> None:
    world = generate_map(np.random.default_rng(0))
    found = found_pixels(world.mask, 25, MIN_SOIL)
    rng = np.random.default_rng(1)
    pts = [*rng.integers(0, 1000, (1500, 2)), (0, 0), (999, 999), (5, 990), (994, 3)]
    for x, y in pts:
        view = render_view(world.mask, float(x), float(y), 25)
        assert found[y, x] == (np.count_nonzero(view) >= MIN_SOIL)
    assert found.any() and not found.all()


def _bfs(mask: np.ndarray, start: tuple[int, int], fp: Footprint, min_soil: int,
         start_level: int, r: int) -> int | None:
    """Fewest actions over whole-pixel positions and integer moves |dx|, |dy| <= r."""
    found = found_pixels(mask, fp.image_px, min_soil)
    h, w = mask.shape
    seen = {(start[0], start[1], start_level)}
    q = deque([(start[0], start[1], start_level, 0)])
    while q:
        x, y, lv, n = q.popleft()
        for dl in (-1, 0, 1):
            nl = min(10, max(0, lv + dl))
            for dy in range(-r, r + 1):
                for dx in range(-r, r + 1):
                    nx, ny = x + dx, y + dy
                    if not (0 <= nx < w and 0 <= ny < h) or (nx, ny, nl) in seen:
                        continue
                    if nl == 0 and found[ny, nx]:
                        return n + 1
                    seen.add((nx, ny, nl))
                    q.append((nx, ny, nl, n + 1))
    return None


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_equals_brute_force_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    fp = Footprint(base_px=5.0, image_px=5)
    mask = np.zeros((30, 30), np.uint8)
    r0, c0 = rng.integers(0, 24, 2)
    mask[r0:r0 + int(rng.integers(4, 8)), c0:c0 + int(rng.integers(4, 8))] = 255
    start = (int(rng.integers(0, 30)), int(rng.integers(0, 30)))
    level = int(rng.integers(0, 4))
    b = search_bound(mask, (float(start[0]), float(start[1])), footprint=fp,
                     found_min_soil=24, start_level=level, action=ActionModel(max_step_px=3.0))
    assert b.steps == _bfs(mask, start, fp, 24, level, 3)


def test_bound_on_a_known_map() -> None:
    mask = np.zeros((200, 200), np.uint8)
    # A 40 x 40 square: windows x 162..177, y 32..47 lie in it; one row or column out still
    # holds 600 >= 594 soil pixels, a corner out (576) does not.
    mask[20:60, 150:190] = 255
    b = search_bound(mask, (100.0, 100.0), footprint=FP, found_min_soil=MIN_SOIL,
                     start_level=5)
    assert b.steps == 5 and b.target is not None
    assert MIN_SOIL == 594 and b.target is not None and b.target[0] == 161
    # nearest true find (161, 47): 60.5 and 52.5 px after the half-pixel rounding square
    assert b.distance_px == pytest.approx(math.hypot(math.hypot(60.5, 52.5), 31.25))
    near = search_bound(mask, (100.0, 100.0), footprint=FP, found_min_soil=MIN_SOIL,
                        start_level=5, action=ActionModel(max_step_px=10.0))
    assert near.steps == 7  # ceil(60.5 / 10)
    none = search_bound(np.zeros((50, 50), np.uint8), (25.0, 25.0), footprint=FP,
                        found_min_soil=MIN_SOIL, start_level=5)
    assert none.steps is None and math.isnan(none.distance_px)
    far = search_bound(mask, (100.0, 100.0), footprint=FP, found_min_soil=MIN_SOIL,
                       start_level=5, max_steps=4)
    assert far.steps is None


def test_action_model_rejects_bad_values() -> None:
    with pytest.raises(ConfigError):
        ActionModel(max_step_px=0.0)
    with pytest.raises(ConfigError):
        ActionModel(max_dlevel=0)
    assert ActionModel.for_footprint(FP).max_step_px == 88.0


class _Checked(SearchPolicy):
    """Records every action; fails on one outside the action model."""

    model = ActionModel.for_footprint(FP)

    def act(self, obs, rng):  # type: ignore[no-untyped-def]
        a = super().act(obs, rng)
        assert self.model.allows(a.dx, a.dy, a.dlevel), a
        return a


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_every_method_stays_in_the_action_model_and_no_true_find_beats_the_bound(
        kind: str) -> None:
    """Without camera noise every find is a true find, so its steps are >= the bound.

    The one exception, documented in uav_soil.search.bound: the naive lawnmower flies to
    its first corner in one action, outside the action box."""
    vis = VisibilityModel(theta=0.45, noise_fraction=0.0, nu_sd=0.0)
    cfg = EpisodeConfig(visibility=vis, max_steps=150)
    for seed in range(8):
        world: SoilMap = generate_map(np.random.default_rng(100 + seed))
        b = search_bound(world.mask, world.center_px, footprint=FP, found_min_soil=MIN_SOIL,
                         start_level=cfg.start_level)
        for pattern in PATTERNS:
            spec = MethodSpec(kind, pattern)  # type: ignore[arg-type]
            if spec.name == "lawnmower":
                first = SearchPolicy(spec, center=world.center_px,
                                     bounds=(0.0, 0.0, 999.0, 999.0)).waypoints[0]
                assert max(abs(first - 500.0)) > 88.0
                continue
            pol = _Checked(spec, center=world.center_px, bounds=(0.0, 0.0, 999.0, 999.0))
            r = run_episode(world, pol, config=cfg, obs_rng=np.random.default_rng(seed),
                            policy_rng=np.random.default_rng(seed + 1))
            if r.status == "found":
                assert b.steps is not None and r.steps >= b.steps
                assert r.distance_px >= b.distance_px - 1e-9


def test_compiled_window_gives_the_numpy_paths_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """The one-pass compiled window (numba) and the numpy window give the same Bound, to the
    last bit: maps of every abundance, starts at the edge and in a corner, no soil at all."""
    from uav_soil.search import bound as B

    if B._nearest_compiled is None:
        pytest.skip("numba is not installed")
    fp = Footprint()
    rng = np.random.default_rng(8)
    cases = []
    for _ in range(40):
        w = generate_map(rng)
        cases.append((w.mask, w.center_px))
    edge = np.zeros((300, 400), np.uint8)
    edge[280:, 380:] = 255
    cases += [(edge, (2.0, 3.0)), (edge, (399.0, 0.0)), (edge, (150.4, 120.6)),
              (np.zeros((200, 200), np.uint8), (100.0, 100.0))]
    kw = dict(footprint=fp, found_min_soil=594, start_level=5)
    compiled = [B.search_bound(m, s, **kw) for m, s in cases]
    monkeypatch.setattr(B, "_nearest_compiled", None)
    plain = [B.search_bound(m, s, **kw) for m, s in cases]
    assert [(b.steps, b.target) for b in compiled] == [(b.steps, b.target) for b in plain]
    for a, b in zip(compiled, plain, strict=True):
        assert a.distance_px == b.distance_px or (math.isnan(a.distance_px)
                                                  and math.isnan(b.distance_px))
    assert plain[-1].steps is None and any(b.steps is not None for b in plain)
