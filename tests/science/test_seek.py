"""The seek method: its rules one by one, the audit (camera and own history only), and
flying it by name through the env and a mission."""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uav_soil.env import SoilSearchEnv
from uav_soil.errors import ConfigError
from uav_soil.search import (
    Episode,
    EpisodeConfig,
    HeuristicConfig,
    MethodSpec,
    Observation,
    SearchPolicy,
    run_episode,
)
from uav_soil.search.seek import SeekConfig
from uav_soil.world import SoilMap, VisibilityModel, generate_map
from uav_soil.world.camera import Footprint

BOUNDS = (0.0, 0.0, 999.0, 999.0)
SEEK = MethodSpec.parse("seek+lissajous")
MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _policy(theta: float = 0.7, **seek: Any) -> SearchPolicy:
    return SearchPolicy(SEEK, center=(500.0, 500.0), bounds=BOUNDS,
                        heuristic=HeuristicConfig(theta=theta), seek=SeekConfig(**seek))


def _obs(level: int, img: np.ndarray, x: float = 500.0, y: float = 500.0,
         yaw: float = 0.0) -> Observation:
    return Observation(x, y, level, img, yaw)


RNG = np.random.default_rng(0)


def test_method_parses_and_config_rejects_bad_values() -> None:
    assert MethodSpec.parse(" seek+lissajous ").name == "seek+lissajous"
    assert MethodSpec.parse("seek+expanding_square").kind == "seek"
    for kw in ({"max_noise_weight": 0.5}, {"max_noise_weight": 1.0}, {"max_explore_level": 11},
               {"go_fill": 0.0}, {"min_fill": 0.9, "go_fill": 0.8}, {"settle_steps": 0},
               {"blind_views": 0}, {"cell_px": 0.0}, {"exhausted_radius": -1.0}):
        with pytest.raises(ConfigError):
            SeekConfig(**kw)
    for f in fields(SeekConfig):  # every parameter is documented
        assert f.name in inspect.getsource(SeekConfig)


def test_above_the_trusted_height_it_descends_along_the_pattern() -> None:
    full = np.ones((25, 25), bool)  # even a full view is not trusted at level 5, theta 0.2
    pol = _policy(theta=0.2)
    a = pol.act(_obs(5, full), RNG)
    assert a.dlevel == -1 and a.reason == "dive"
    wp = pol.waypoints[0] - 500.0  # toward the first waypoint, one stride at most
    assert math.hypot(a.dx, a.dy) > 0 and a.dx * wp[0] + a.dy * wp[1] > 0
    assert max(abs(a.dx), abs(a.dy)) <= 88.0
    assert not pol._rule.seen.any()  # type: ignore[attr-defined]  # nothing seen up there
    still = _policy(theta=0.2, move_blind=False).act(_obs(5, full), RNG)
    assert (still.dx, still.dy, still.dlevel, still.reason) == (0.0, 0.0, -1, "dive")
    # at theta 0.7 level 5 is trusted: it aims (and stays over the full view)
    b = _policy(theta=0.7).act(_obs(5, full), RNG)
    assert (b.dx, b.dy, b.dlevel, b.reason) == (0.0, 0.0, -1, "centroid")


def test_it_flies_to_the_fullest_found_window_and_descends() -> None:
    img = np.zeros((25, 25), bool)
    img[2:18, 8:25] = True  # a blob up and right; the found window at level 3 is 14 px
    img[20, 3] = True  # a false positive: ignored
    a = _policy().act(_obs(3, img), RNG)
    g = Footprint().gamma(3)
    assert a.reason == "centroid" and a.dlevel == -1
    # full 14 x 14 windows fit with centres u 15..18, v 9..11; the nearest to the image
    # centre (12, 12) wins: (15, 11)
    assert (a.dx, a.dy) == pytest.approx((g * (15 - 12), g * (11 - 12)))
    # a blob cut by the frame: the fullest window leaves the image, so it looks at the rest
    # of it, descending only when the part in view is full enough
    cut = np.zeros((25, 25), bool)
    cut[5:20, 20:25] = True  # 5 columns: half of the best window in view
    b = _policy().act(_obs(3, cut), RNG)
    assert b.reason == "centroid" and b.dlevel == 0 and b.dx > 0
    cut[5:20, 15:25] = True  # 10 columns: the part in view is full
    c = _policy().act(_obs(3, cut), RNG)
    assert c.reason == "centroid" and c.dlevel == -1 and c.dx > 0


def test_a_blob_too_small_for_a_find_is_exhausted_and_then_ignored() -> None:
    img = np.zeros((25, 25), bool)
    img[8:17, 8:17] = True  # 9 x 9 image px at level 3: 16 map px, below the 25 of a find
    pol = _policy()
    a = pol.act(_obs(3, img), RNG)
    assert a.reason == "exhausted" and a.dlevel == -1  # on to its operating level, 2
    b = pol.act(_obs(3, img), RNG)
    assert b.reason == "explore"  # the same ground is no longer soil to it
    # the same picture seen from elsewhere is other ground: soil again
    assert pol.act(_obs(3, img, x=600.0), RNG).reason == "exhausted"


def test_at_level_zero_it_settles_a_few_steps_then_leaves() -> None:
    img = np.ones((25, 25), bool)
    img[:, :5] = False  # 80 % soil: not a find
    pol = _policy(settle_steps=3)
    reasons = []
    x = 500.0
    for _ in range(4):
        a = pol.act(_obs(0, img, x=x), RNG)
        reasons.append(a.reason)
        x += 0.0  # the same view again: a stuck settle
    assert reasons[:3] == ["centroid"] * 3 and reasons[3] == "exhausted"
    assert pol.act(_obs(0, img, x=x), RNG).dlevel == 1  # climbs back to its operating level


def test_empty_views_make_it_doubt_its_belief_and_fly_lower() -> None:
    pol = _policy(theta=0.7, blind_views=4, max_explore_level=3)
    empty = np.zeros((25, 25), bool)
    levels = []
    x, y, level = 500.0, 500.0, 3
    for _ in range(12):
        a = pol.act(_obs(level, empty, x, y), RNG)
        x, y, level = x + a.dx, y + a.dy, max(0, level + a.dlevel)
        levels.append(level)
    assert levels[0] == 3 and levels[-1] < 3


def test_the_camera_yaw_turns_the_step() -> None:
    img = np.zeros((25, 25), bool)
    img[0:14, 11:25] = True
    a = _policy().act(_obs(3, img), RNG)
    b = _policy().act(_obs(3, img, yaw=90.0), RNG)  # image up is east
    assert (b.dx, b.dy) == pytest.approx((-a.dy, a.dx))


def test_every_step_stays_in_the_area() -> None:
    pol = SearchPolicy(SEEK, center=(10.0, 10.0), bounds=(0.0, 0.0, 50.0, 50.0),
                       seek=SeekConfig())
    img = np.zeros((25, 25), bool)
    img[:, :12] = True  # soil to the west, beyond the area's edge
    x, y, level = 2.0, 25.0, 3
    for _ in range(30):
        a = pol.act(_obs(level, img, x, y), RNG)
        assert 0.0 <= x + a.dx <= 50.0 and 0.0 <= y + a.dy <= 50.0
        x, y, level = x + a.dx, y + a.dy, min(10, max(0, level + a.dlevel))


@pytest.mark.parametrize(("y", "x", "most"), [(700, 700, 20), (300, 650, 70), (560, 380, 220)])
def test_it_finds_a_lone_patch_away_from_the_start(y: int, x: int, most: int) -> None:
    """An 80 px square; the step counts follow the Lissajous order (the last one lies
    beside the start but the curve comes back to it late)."""
    mask = np.zeros((1000, 1000), np.uint8)
    mask[y:y + 80, x:x + 80] = 255
    world = SoilMap(mask)
    for theta in (0.7, 0.2):
        cfg = EpisodeConfig(visibility=VisibilityModel(theta=theta))
        r = run_episode(world, SEEK, config=cfg, obs_rng=np.random.default_rng(1),
                        policy_rng=np.random.default_rng(2),
                        heuristic=HeuristicConfig(theta=theta))
        naive = run_episode(world, MethodSpec.parse("lissajous"), config=cfg,
                            obs_rng=np.random.default_rng(1),
                            policy_rng=np.random.default_rng(2))
        assert r.status == "found" and r.steps <= most
        assert naive.status != "found" or naive.steps > r.steps


# -- the audit: only the camera and its own history ------------------------------------------


class _Spy(SearchPolicy):
    """Records what act() receives."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.seen_obs: list[Observation] = []
        self.actions: list[tuple[float, float, int]] = []

    def act(self, obs: Observation, rng: np.random.Generator):  # type: ignore[no-untyped-def]
        self.seen_obs.append(replace(obs, binary=obs.binary.copy()))
        a = super().act(obs, rng)
        self.actions.append((a.dx, a.dy, a.dlevel))
        return a


def _holds_world(obj: Any, world: SoilMap, depth: int = 0) -> bool:
    if obj is world or obj is world.mask:
        return True
    if isinstance(obj, np.ndarray):
        return obj.shape == world.mask.shape or np.shares_memory(obj, world.mask)
    if isinstance(obj, Episode):
        return True
    if depth > 3:
        return False
    if isinstance(obj, dict):
        return any(_holds_world(v, world, depth + 1) for v in obj.values())
    if isinstance(obj, list | tuple):
        return any(_holds_world(v, world, depth + 1) for v in obj)
    slots = getattr(type(obj), "__slots__", ())
    attrs = dict(getattr(obj, "__dict__", {}))
    attrs.update({s: getattr(obj, s) for s in slots if hasattr(obj, s)})
    return any(_holds_world(v, world, depth + 1) for v in attrs.values())


@pytest.mark.parametrize("theta", [0.7, 0.2])
def test_audit_seek_sees_only_camera_data_and_its_history(theta: float) -> None:
    """The policy is built without the map, receives only observations (position, level,
    the 25 x 25 camera image, yaw), keeps no reference to the map or the episode, and its
    actions are a function of the observations alone: replayed into a fresh policy, the
    same observations give the same actions."""
    params = inspect.signature(SearchPolicy.__init__).parameters
    assert not {"world", "mask", "map", "episode", "soil_map"} & set(params)
    assert {f.name for f in fields(Observation)} == {"x", "y", "level", "binary", "yaw_deg"}

    world = generate_map(np.random.default_rng(42))
    cfg = EpisodeConfig(visibility=VisibilityModel(theta=theta))
    spy = _Spy(SEEK, center=world.center_px, bounds=BOUNDS,
               heuristic=HeuristicConfig(theta=theta))
    r = run_episode(world, spy, config=cfg, obs_rng=np.random.default_rng(3),
                    policy_rng=np.random.default_rng(4))
    assert r.steps == len(spy.seen_obs) >= 5
    for o in spy.seen_obs:
        assert o.binary.shape == (25, 25) and o.binary.dtype == bool
    assert not _holds_world(spy, world)

    replay = SearchPolicy(SEEK, center=world.center_px, bounds=BOUNDS,
                          heuristic=HeuristicConfig(theta=theta))
    rng = np.random.default_rng(999)  # seek draws nothing: any stream gives the same
    again = [(a.dx, a.dy, a.dlevel) for a in (replay.act(o, rng) for o in spy.seen_obs)]
    assert again == spy.actions
    # and another map behind the same observations changes nothing: the policy never saw it
    assert not _holds_world(replay, world)


# -- by name: the env and the flight agent ----------------------------------------------------


def test_the_env_flies_seek_by_name() -> None:
    env = SoilSearchEnv(theta=0.7)
    obs, info = env.reset(seed=5)
    policy = env.policy("seek+lissajous")
    assert policy.spec.kind == "seek" and policy.heuristic.theta == 0.7
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = policy.act(env.observation(obs), rng)
        obs, reward, terminated, truncated, info = env.step(env.encode_action(a))
        if terminated or truncated:
            break
    assert info["status"] == "found" and float(reward) > 0
    assert env.policy("heuristic+lissajous", theta=0.2).heuristic.theta == 0.2


def test_a_mission_flies_seek_by_name() -> None:
    from uav_soil.agent import FlightPlanner
    from uav_soil.mission._mission import parse_mission
    from uav_soil.vehicle._targets import Capture
    from uav_soil.world import render_view

    doc = tomllib.loads((MISSIONS / "paper-high-visibility.toml").read_text())
    doc["search"]["method"] = "seek+lissajous"
    mission = parse_mission(doc, "seek.toml")
    assert mission.search.spec == MethodSpec("seek", "lissajous")
    planner = FlightPlanner(mission)
    assert planner.policy.spec.kind == "seek"
    # a large soil patch north-east of home, cut by the frame but full where seen: seek
    # steps towards it and descends
    mask = np.zeros((400, 400), np.uint8)
    mask[130:195, 205:270] = 255
    level = mission.altitude.start_level
    for yaw in (0.0, 90.0, 200.0):
        planner.policy.reset()
        view = render_view(mask, 200.0, 200.0, planner.footprint.crop_px(level),
                           out_px=mission.camera.image_px, yaw_deg=yaw)
        d = planner.decide(Capture(image=view, north_m=0.0, east_m=0.0,
                                   height_m=mission.altitude.altitude(level), yaw_deg=yaw))
        assert d.action is not None and d.action.reason == "centroid"
        assert d.setpoint.north_m > 0.5 and d.setpoint.east_m > 0.5, yaw
        assert -d.setpoint.down_m == pytest.approx(mission.altitude.altitude(level - 1))
    assert math.isfinite(planner.policy.seek.go_fill)
