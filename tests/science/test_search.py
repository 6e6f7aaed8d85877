"""The heuristic, the patterns, the methods and the episode core."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uav_soil.errors import ConfigError
from uav_soil.search import (
    DEFAULT_METHODS,
    PAPER_METHODS,
    Action,
    Episode,
    EpisodeConfig,
    HeuristicConfig,
    MethodSpec,
    Observation,
    PatternConfig,
    SearchPolicy,
    expanding_square,
    largest_blob,
    lawnmower,
    lissajous,
    run_episode,
)
from uav_soil.world import SoilMap, VisibilityModel, generate_map, sigmoid

BOUNDS = (0.0, 0.0, 999.0, 999.0)


def _blank(shape: tuple[int, int] = (25, 25)) -> np.ndarray:
    return np.zeros(shape, bool)


def test_a_lone_pixel_is_not_a_sighting_but_a_blob_is() -> None:
    img = _blank()
    img[3, 4] = True
    assert largest_blob(img) is None
    img[10:15, 18:23] = True
    s = largest_blob(img)
    assert s is not None
    assert s.area_px == pytest.approx(16.0)  # contour through pixel centres
    assert (s.centroid_u, s.centroid_v) == pytest.approx((20.0, 12.0))


def test_largest_of_two_blobs_wins() -> None:
    img = _blank()
    img[0:3, 0:3] = True
    img[15:24, 15:24] = True
    s = largest_blob(img)
    assert s is not None and s.centroid_u == pytest.approx(19.0)


def test_expanding_square_legs_grow_by_one_every_two_turns() -> None:
    pts = expanding_square((0.0, 0.0), 1.0, reach=3.0)
    assert pts[:9].tolist() == [[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1],
                                [1, -1], [2, -1]]
    assert np.max(np.abs(pts)) >= 3.0


def test_lissajous_defaults_match_the_notes() -> None:
    pts = lissajous((500.0, 500.0), 480.0)
    assert pts.shape == (408, 2)
    assert pts[-1] == pytest.approx([500.0, 500.0])  # closes on the centre
    spacing = np.hypot(*np.diff(np.vstack([[500.0, 500.0], pts]), axis=0).T)
    assert spacing.mean() == pytest.approx(25.0, rel=0.1)
    assert pts.min() >= 20.0 and pts.max() <= 980.0
    irr = PatternConfig.irrational()
    assert irr.lissajous_a / irr.lissajous_b == pytest.approx(0.809, abs=1e-3)


def test_lawnmower_covers_the_area_in_rows() -> None:
    pts = lawnmower((0.0, 0.0, 100.0, 50.0), 25.0)
    assert len(pts) == 4 * 2
    assert pts[0].tolist() == [12.5, 12.5] and pts[3].tolist() == [87.5, 12.5]
    assert pts[4].tolist() == [87.5, 37.5]  # the second row comes back


def test_method_names_parse_and_bad_ones_are_refused() -> None:
    assert [MethodSpec.parse(m).name for m in DEFAULT_METHODS] == list(DEFAULT_METHODS)
    assert MethodSpec.parse("expanding-square").name == "expanding_square"
    assert MethodSpec.parse("heuristic+lawnmower").kind == "heuristic"
    assert len(PAPER_METHODS) == 4
    for bad in ("zigzag", "magic+lissajous", "heuristic+"):
        with pytest.raises(ConfigError, match="unknown method"):
            MethodSpec.parse(bad)


def _policy(name: str, **kw: object) -> SearchPolicy:
    return SearchPolicy(MethodSpec.parse(name), center=(500.0, 500.0), bounds=BOUNDS,
                        heuristic=HeuristicConfig(**kw))  # type: ignore[arg-type]


def test_sighting_steps_toward_the_centroid_and_descends() -> None:
    img = _blank()
    img[0:6, 19:25] = True  # north-east corner of the view
    rng = np.random.default_rng(0)
    a = _policy("heuristic+lissajous").act(Observation(500, 500, 4, img), rng)
    assert a.reason == "centroid" and a.dlevel == -1
    gamma = 50 / 25
    assert a.dx == pytest.approx(gamma * (21.5 - 12)) and a.dy == pytest.approx(gamma * (2.5 - 12))
    literal = _policy("heuristic+lissajous", on_sighting="ascend").act(
        Observation(500, 500, 4, img), rng)
    assert literal.dlevel == +1


def test_the_same_blob_seen_by_a_yawed_camera_gives_the_same_map_step() -> None:
    img = _blank()
    img[0:6, 19:25] = True
    p = _policy("heuristic+lissajous")
    a0 = p.act(Observation(500, 500, 0, img), np.random.default_rng(0))
    # yawed 90 degrees clockwise: what was up-right in the image is now to the south-east
    rotated = np.rot90(img, k=1)  # the camera turns right, so the scene turns left
    a90 = p.act(Observation(500, 500, 0, rotated.copy(), yaw_deg=90.0), np.random.default_rng(0))
    assert (a90.dx, a90.dy) == pytest.approx((a0.dx, a0.dy), abs=1e-6)


@pytest.mark.parametrize("f_means", ["dive", "explore"])
def test_nothing_in_view_dives_with_probability_f(f_means: str) -> None:
    theta, level = 0.2, 3
    p = _policy("heuristic+expanding_square", theta=theta, f_means=f_means)
    rng = np.random.default_rng(11)
    n = 4000
    dives = sum(p.act(Observation(500, 500, level, _blank()), rng).reason == "dive"
                for _ in range(n))
    f = sigmoid(level / 10 / theta)
    expected = f if f_means == "dive" else 1 - f
    assert dives / n == pytest.approx(expected, abs=0.03)


def test_explore_moves_at_most_one_footprint_toward_the_waypoint_and_climbs() -> None:
    p = SearchPolicy(MethodSpec.parse("heuristic+lissajous"), center=(500.0, 500.0),
                     bounds=BOUNDS, waypoints=np.array([[900.0, 500.0], [900.0, 900.0]]),
                     heuristic=HeuristicConfig(f_means="explore", theta=1e9))
    # theta huge: f = 0.5 everywhere; draw until an explore happens
    rng = np.random.default_rng(0)
    a = next(a for a in (p.act(Observation(500, 500, 2, _blank()), rng) for _ in range(50))
             if a.reason == "explore")
    assert a.dx == pytest.approx(25 * 1.5) and a.dy == 0.0 and a.dlevel == 1
    assert p.waypoint_index == 0  # not reached yet: the pattern resumes here


def test_naive_follows_the_pattern_and_descends_to_the_lowest_level() -> None:
    p = _policy("expanding_square")
    obs = Observation(500, 500, 5, _blank())
    a = p.act(obs, np.random.default_rng(0))
    assert (a.dx, a.dy, a.dlevel) == (25.0, 0.0, -1)
    a = p.act(Observation(525, 500, 0, _blank()), np.random.default_rng(0))
    assert (a.dx, a.dy, a.dlevel) == (0.0, 25.0, 0)


def _small_blob_world() -> SoilMap:
    mask = np.zeros((1000, 1000), np.uint8)
    mask[510:524, 535:549] = 255  # 14 x 14 px, smaller than the smallest view
    mask[700:850, 700:850] = 255  # a large region further along the Lissajous pattern
    return SoilMap(mask)


def test_the_paper_heuristic_loops_on_a_small_blob_and_ours_does_not() -> None:
    world = _small_blob_world()
    cfg = EpisodeConfig(visibility=VisibilityModel(theta=0.7))
    heur = run_episode(world, MethodSpec.parse("heuristic+lissajous"), config=cfg,
                       obs_rng=np.random.default_rng(1), policy_rng=np.random.default_rng(2),
                       record=True)
    assert heur.status == "truncated"
    assert heur.track is not None
    assert np.hypot(heur.track[-1, 0] - 541, heur.track[-1, 1] - 516) < 15  # stuck on it
    ours_policy = SearchPolicy(MethodSpec.parse("ours+lissajous"), center=(500.0, 500.0),
                               bounds=BOUNDS)
    ours = run_episode(world, ours_policy, config=cfg, obs_rng=np.random.default_rng(1),
                       policy_rng=np.random.default_rng(2))
    assert ours_policy.exhausted_blobs, "ours should mark the small blob exhausted"
    assert ours.status == "found"
    assert world.is_soil(ours.final_x, ours.final_y) and ours.final_x > 650


def test_episode_terminates_as_the_notes_say() -> None:
    world = SoilMap(np.zeros((1000, 1000), np.uint8))
    cfg = EpisodeConfig(max_steps=7)
    ep = Episode(world, cfg, np.random.default_rng(0))
    for _ in range(6):
        ep.step(Action(1.0, 0.0, 0, "pattern"))
        assert ep.status == "running"
    ep.step(Action(1.0, 0.0, 0, "pattern"))
    assert ep.status == "truncated" and ep.steps == 7
    ep = Episode(world, cfg, np.random.default_rng(0))
    ep.step(Action(600.0, 0.0, -1, "pattern"))
    assert ep.status == "out_of_bounds" and ep.steps == 1
    assert (ep.x, ep.y, ep.level) == (500.0, 500.0, 5)  # did not move
    with pytest.raises(RuntimeError, match="already out_of_bounds"):
        ep.step(Action(0.0, 0.0, 0, "pattern"))


def test_found_needs_the_lowest_level_and_over_95_percent_soil() -> None:
    mask = np.zeros((1000, 1000), np.uint8)
    mask[:, 600:] = 255
    world = SoilMap(mask)
    ep = Episode(world, EpisodeConfig(), np.random.default_rng(0))
    ep.step(Action(200.0, 0.0, -1, "pattern"))  # over soil, level 4
    assert ep.status == "running"
    for _ in range(4):
        ep.step(Action(0.0, 0.0, -1, "dive"))
    assert ep.status == "found" and ep.level == 0 and ep.steps == 5


def test_distance_counts_height_as_footprint_side() -> None:
    ep = Episode(SoilMap(np.zeros((1000, 1000), np.uint8)), EpisodeConfig(),
                 np.random.default_rng(0))
    ep.step(Action(3.0, 4.0, 0, "pattern"))
    ep.step(Action(0.0, 0.0, -1, "dive"))
    assert ep.distance_px == pytest.approx(5.0 + 6.25)
    with pytest.raises(ConfigError, match="non-finite"):
        ep.step(Action(float("nan"), 0.0, 0, "pattern"))


@pytest.mark.parametrize("method", DEFAULT_METHODS)
def test_same_seeds_same_episode(method: str) -> None:
    world = generate_map(np.random.default_rng(5), abundance=0.2)
    spec = MethodSpec.parse(method)
    runs = [run_episode(world, spec, obs_rng=np.random.default_rng(9),
                        policy_rng=np.random.default_rng(10), record=True) for _ in range(2)]
    assert runs[0].status == runs[1].status and runs[0].steps == runs[1].steps
    assert runs[0].track is not None and runs[1].track is not None
    assert np.array_equal(runs[0].track, runs[1].track)
    assert math.isfinite(runs[0].distance_px)


def test_methods_find_soil_on_most_maps() -> None:
    # a small smoke statistic: every method finds soil on most of 20 mid-abundance maps
    found = dict.fromkeys(DEFAULT_METHODS, 0)
    for trial in range(20):
        m_s, o_s, p_s = np.random.SeedSequence([99, trial]).spawn(3)
        world = generate_map(np.random.default_rng(m_s), abundance=0.3)
        for method in DEFAULT_METHODS:
            r = run_episode(world, MethodSpec.parse(method), obs_rng=np.random.default_rng(o_s),
                            policy_rng=np.random.default_rng(p_s))
            found[method] += r.status == "found"
    assert all(v >= 14 for v in found.values()), found
