"""The Gymnasium env: checker, registration, determinism and the policy through it."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uav_soil  # noqa: F401  (registers the env)
from uav_soil.env import ENV_ID, SoilSearchEnv
from uav_soil.errors import ConfigError
from uav_soil.search import MethodSpec, Observation, SearchPolicy
from uav_soil.world import SoilMap


def test_env_passes_the_gymnasium_checker_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID).unwrapped, skip_render_check=False)
        check_env(gym.make(ENV_ID, theta=0.2, render_mode="rgb_array").unwrapped,
                  skip_render_check=False)


def test_registered_id_makes_the_env() -> None:
    env = gym.make(ENV_ID, theta=0.2)
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (25, 25) and obs["position"].tolist() == [500.0, 500.0, 0.5]
    assert info["status"] == "running"
    env.close()


def _rollout(env: SoilSearchEnv, seed: int, method: str = "ours+lissajous"
             ) -> list[tuple[float, ...]]:
    obs, info = env.reset(seed=seed)
    ep = env.episode
    policy = SearchPolicy(MethodSpec.parse(method), center=(ep.x, ep.y),
                          bounds=(0.0, 0.0, 999.0, 999.0))
    rng = np.random.default_rng(seed)
    trace: list[tuple[float, ...]] = []
    for _ in range(400):
        o = Observation(float(obs["position"][0]), float(obs["position"][1]),
                        int(round(float(obs["position"][2]) * 10)), obs["image"].astype(bool))
        obs, reward, terminated, truncated, info = env.step(env.encode_action(policy.act(o, rng)))
        trace.append((*obs["position"].tolist(), float(reward), int(obs["image"].sum())))
        if terminated or truncated:
            break
    trace.append((float(info["steps"]), info["distance_px"]))
    return trace


def test_same_seed_same_episode_and_different_seed_different_episode() -> None:
    env = SoilSearchEnv()
    a, b, c = _rollout(env, 3), _rollout(env, 3), _rollout(env, 4)
    assert a == b
    assert a != c


def test_heuristic_through_the_env_finds_soil_and_is_rewarded() -> None:
    env = SoilSearchEnv()
    found = 0
    for seed in range(8):
        trace = _rollout(env, seed)
        if env.episode.status == "found":
            found += 1
            assert trace[-2][3] == pytest.approx(1.0 - 0.01)  # the last reward
            assert env.episode.world.is_soil(env.episode.x, env.episode.y)
    assert found >= 6


def test_truncation_and_out_of_bounds_flags() -> None:
    env = SoilSearchEnv(world=SoilMap(np.zeros((1000, 1000), np.uint8)),
                        action_units="px")
    env.reset(seed=0)
    # outside the action box: clipped to -88 px, so still on the map
    _, reward, terminated, truncated, info = env.step(np.array([-600.0, 0.0, 0.0], np.float32))
    assert info["status"] == "running" and env.episode.x == pytest.approx(412.0)
    for _ in range(4):
        _, reward, terminated, truncated, info = env.step(np.array([-88.0, 0, 0], np.float32))
        assert not terminated
    _, reward, terminated, truncated, info = env.step(np.array([-88.0, 0, 0], np.float32))
    assert terminated and not truncated and info["status"] == "out_of_bounds"
    assert reward == pytest.approx(-1.01)
    with pytest.raises(AssertionError, match="reset"):
        env.step(np.zeros(3, np.float32))


def test_env_rejects_bad_configuration() -> None:
    with pytest.raises(ConfigError, match="theta"):
        SoilSearchEnv(theta=-1.0)
    with pytest.raises(ConfigError, match="render_mode"):
        SoilSearchEnv(render_mode="human")
    env = SoilSearchEnv()
    with pytest.raises(ConfigError, match="SoilMap"):
        env.reset(seed=0, options={"world": np.zeros((10, 10))})
    with pytest.raises(AssertionError, match="finite"):
        env.reset(seed=0)
        env.step(np.array([np.nan, 0, 0], np.float32))


def test_render_draws_the_track() -> None:
    env = SoilSearchEnv(render_mode="rgb_array")
    env.reset(seed=1)
    env.step(np.array([0.5, 0.0, -1.0], np.float32))
    frame = env.render()
    assert frame is not None and frame.shape == (1000, 1000, 3) and frame.dtype == np.uint8
