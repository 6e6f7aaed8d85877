"""``uav_soil/SoilSearch-v0``: the paper's search as a Gymnasium env.

A thin adapter over :class:`uav_soil.search.Episode`: the env owns seeding, spaces and reward;
the episode owns the world, the camera and termination.

Observation: ``{"position": [x_px, y_px, zh] (float32), "image": 25x25 uint8 in {0, 1}}``.
Action: ``[dx, dy, dz]`` (float32) in [-1, 1]; dx and dy are scaled by the largest footprint
(88 px) and ``dz`` is rounded to a level change of -1, 0 or +1. With ``action_units="px"`` dx
and dy are map pixels instead. Actions outside the box are clipped to it.
:meth:`SoilSearchEnv.encode_action` turns a policy's :class:`~uav_soil.search.Action` into an
env action, and :meth:`SoilSearchEnv.policy` builds any method by name (``"seek+lissajous"``,
``"heuristic+lissajous"`` ...) for the running episode; :meth:`SoilSearchEnv.observation`
turns an env observation back into the policy's.
Reward: ``found_reward`` on success, ``out_of_bounds_reward`` when leaving the map, and
``step_reward`` on every step. ``terminated`` on found or out of bounds, ``truncated`` after
``max_steps`` actions.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Literal, SupportsFloat, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uav_soil._gym_hook import ENV_ID, register_in
from uav_soil.errors import ConfigError
from uav_soil.search.episode import Episode, EpisodeConfig
from uav_soil.search.policy import Action, HeuristicConfig, MethodSpec, Observation, SearchPolicy
from uav_soil.world.camera import LEVELS, level_to_zh
from uav_soil.world.soilmap import MapConfig, SoilMap, generate_map
from uav_soil.world.visibility import VisibilityModel

__all__ = ["ENV_ID", "SoilSearchEnv", "register_envs"]


ObsType = dict[str, np.ndarray]


class SoilSearchEnv(gym.Env[ObsType, np.ndarray]):
    """Search a soil map for the centre of a soil region (Yang & Dudash)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012 (gym's API)

    def __init__(self, *, theta: float = 0.7,
                 visibility: Literal["calibrated", "paper"] = "calibrated",
                 map_config: MapConfig | None = None,
                 episode_config: EpisodeConfig | None = None,
                 world: SoilMap | None = None,
                 found_reward: float = 1.0, out_of_bounds_reward: float = -1.0,
                 step_reward: float = -0.01,
                 action_units: Literal["normalized", "px"] = "normalized",
                 render_mode: str | None = None) -> None:
        if action_units not in ("normalized", "px"):
            raise ConfigError(f"action_units must be 'normalized' or 'px', got {action_units!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        for name, v in (("found_reward", found_reward), ("out_of_bounds_reward",
                        out_of_bounds_reward), ("step_reward", step_reward)):
            if not math.isfinite(v):
                raise ConfigError(f"{name} must be finite, got {v}")
        self.map_config = map_config or MapConfig()
        base = episode_config or EpisodeConfig()
        self.episode_config = replace(base, visibility=VisibilityModel.preset(visibility, theta))
        self.fixed_world = world
        self.found_reward = float(found_reward)
        self.out_of_bounds_reward = float(out_of_bounds_reward)
        self.step_reward = float(step_reward)
        self.render_mode = render_mode

        size = world.mask.shape if world is not None else (self.map_config.size_px,) * 2
        fp = self.episode_config.footprint
        max_step = float(fp.crop_px(LEVELS))
        self.action_units = action_units
        self._action_scale = max_step if action_units == "normalized" else 1.0
        lim = 1.0 if action_units == "normalized" else max_step
        self.observation_space = cast(spaces.Space[ObsType], spaces.Dict({
            "position": spaces.Box(low=np.array([0.0, 0.0, 0.0], np.float32),
                                   high=np.array([size[1] - 1, size[0] - 1, 1.0], np.float32),
                                   dtype=np.float32),
            "image": spaces.Box(0, 1, (fp.image_px, fp.image_px), np.uint8),
        }))
        self._box = spaces.Box(low=np.array([-lim, -lim, -1.0], np.float32),
                               high=np.array([lim, lim, 1.0], np.float32), dtype=np.float32)
        self.action_space = self._box
        self._episode: Episode | None = None
        self._track: list[tuple[float, float, int]] = []
        if world is None:
            from uav_soil.world._upsample import prefer_compiled

            prefer_compiled()  # a map a reset: the compiled upsample (1 ms, not 16)

    @property
    def episode(self) -> Episode:
        """The running episode (the pure core), e.g. to drive a SearchPolicy."""
        assert self._episode is not None, "call reset() before using the env"
        return self._episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[ObsType, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        world = options.get("world", self.fixed_world)
        if world is None:
            world = generate_map(self.np_random, config=self.map_config,
                                 abundance=options.get("abundance"))
        elif not isinstance(world, SoilMap):
            raise ConfigError(f"options['world'] must be a SoilMap, got {type(world).__name__}")
        self._episode = Episode(world, self.episode_config, self.np_random)
        self._track = [(self._episode.x, self._episode.y, self._episode.level)]
        return self._obs(self._episode.last_observation), self._info()

    def step(self, action: np.ndarray) -> tuple[ObsType, SupportsFloat, bool, bool,
                                                dict[str, Any]]:
        ep = self.episode
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        assert a.shape == (3,), f"action must be (dx, dy, dz), got shape {a.shape}"
        assert np.all(np.isfinite(a)), f"action must be finite, got {a}"
        assert ep.status == "running", (
            f"step() after the episode ended ({ep.status}); call reset() first")
        # out-of-box actions are clipped to the box, as most RL libraries expect
        a = np.clip(a, self._box.low, self._box.high)
        dlevel = int(np.rint(a[2]))
        scale = self._action_scale
        obs = ep.step(Action(float(a[0]) * scale, float(a[1]) * scale, dlevel, "pattern"))
        self._track.append((ep.x, ep.y, ep.level))
        reward = self.step_reward
        if ep.status == "found":
            reward += self.found_reward
        elif ep.status == "out_of_bounds":
            reward += self.out_of_bounds_reward
        terminated = ep.status in ("found", "out_of_bounds")
        truncated = ep.status == "truncated"
        return self._obs(obs), reward, terminated, truncated, self._info()

    def policy(self, method: str | MethodSpec, *, theta: float | None = None,
               **policy_kw: Any) -> SearchPolicy:
        """A search method by name for the running episode: its pattern around the start,
        the map as its area, the env's footprint, and ``theta`` (default: the env's) as the
        method's belief. ``policy_kw`` goes to :class:`SearchPolicy` (e.g. ``seek=``)."""
        ep = self.episode
        spec = method if isinstance(method, MethodSpec) else MethodSpec.parse(method)
        belief = self.episode_config.visibility.theta if theta is None else theta
        policy_kw.setdefault("heuristic", HeuristicConfig(theta=belief))
        bounds = (0.0, 0.0, float(ep.world.width_px - 1), float(ep.world.height_px - 1))
        return SearchPolicy(spec, center=(ep.x, ep.y), bounds=bounds,
                            footprint=self.episode_config.footprint, **policy_kw)

    @staticmethod
    def observation(obs: ObsType) -> Observation:
        """The policy's view of an env observation (position, level and binary image)."""
        x, y, zh = (float(v) for v in obs["position"])
        return Observation(x, y, int(round(zh * LEVELS)), obs["image"].astype(bool))

    def encode_action(self, action: Action) -> np.ndarray:
        """A policy's action as an env action (clipped to the action space)."""
        a = np.array([action.dx / self._action_scale, action.dy / self._action_scale,
                      float(action.dlevel)], np.float32)
        return np.clip(a, self._box.low, self._box.high)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        import cv2

        ep = self.episode
        rgb = np.where(ep.world.mask[..., None] > 0, np.array([70, 110, 140], np.uint8),
                       np.array([215, 225, 200], np.uint8)).astype(np.uint8)
        pts = np.array([(x, y) for x, y, _ in self._track], np.int32).reshape(-1, 1, 2)
        cv2.polylines(rgb, [pts], False, (200, 30, 30), 2)
        fp = self.episode_config.footprint
        half = fp.crop_px(ep.level) // 2
        x, y = int(round(ep.x)), int(round(ep.y))
        cv2.rectangle(rgb, (x - half, y - half), (x + half, y + half), (30, 30, 200), 2)
        return rgb

    def _obs(self, o: Observation) -> ObsType:
        return {
            "position": np.array([o.x, o.y, level_to_zh(o.level)], np.float32),
            "image": o.binary.astype(np.uint8),
        }

    def _info(self) -> dict[str, Any]:
        ep = self.episode
        return {"status": ep.status, "steps": ep.steps, "distance_px": ep.distance_px,
                "level": ep.level, "abundance": ep.world.abundance}


def register_envs() -> None:
    """Register ``uav_soil/SoilSearch-v0`` with Gymnasium (idempotent)."""
    register_in(gym)


register_envs()
