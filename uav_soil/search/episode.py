"""One search episode on a soil map: the pure core under the env and the campaign.

Termination is checked on the observation after each action (docs/paper-notes.md,
"Termination and distance"):
``found`` when zh < 0.1 and the binary scan has more than 95 % soil; ``out_of_bounds`` when
the commanded position leaves the map (the step counts, the agent does not move);
``truncated`` after 300 actions. Distance is the 3-D path length with height expressed as the
footprint side in pixels (one level = 6.25 px).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.search.patterns import PatternConfig, PatternName, make_pattern
from uav_soil.search.policy import Action, MethodSpec, Observation, SearchPolicy
from uav_soil.world.camera import LEVELS, Footprint
from uav_soil.world.soilmap import SoilMap
from uav_soil.world.view import render_view
from uav_soil.world.visibility import VisibilityModel

__all__ = ["STATUSES", "Episode", "EpisodeConfig", "EpisodeResult", "Status", "run_episode"]

Status = Literal["running", "found", "truncated", "out_of_bounds"]
STATUSES: tuple[Status, ...] = ("found", "truncated", "out_of_bounds")


@dataclass(frozen=True, kw_only=True)
class EpisodeConfig:
    """The rules of one episode."""

    max_steps: int = 300
    """Actions before the episode is truncated."""
    found_soil_fraction: float = 0.95
    """Found needs strictly more than this soil fraction in the binary scan..."""
    found_max_level: int = 0
    """...at a level no higher than this (level 0 is zh < 0.1)."""
    start_level: int = 5
    """Start height level (zh = 0.5)."""
    footprint: Footprint = field(default_factory=Footprint)
    """Camera footprint geometry in map pixels."""
    visibility: VisibilityModel = field(default_factory=VisibilityModel)
    """How the true view becomes the binary image."""

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ConfigError(f"max_steps must be >= 1, got {self.max_steps}")
        if not 0.0 <= self.found_soil_fraction < 1.0:
            raise ConfigError(f"found_soil_fraction must be in [0, 1), got "
                              f"{self.found_soil_fraction}")
        if not 0 <= self.found_max_level <= LEVELS:
            raise ConfigError(f"found_max_level must be in 0..{LEVELS}")
        if not 0 <= self.start_level <= LEVELS:
            raise ConfigError(f"start_level must be in 0..{LEVELS}, got {self.start_level}")

    def naive_outcome_equals(self, other: EpisodeConfig) -> bool:
        """Whether a naive method's episode ends exactly alike under this config and
        ``other``, on any map and from any streams.

        A naive method flies its pattern whatever it sees: its path, step count, distance,
        truncation and the draws each observation takes do not depend on the visibility.
        Only the found test reads an observation, and only at levels up to
        ``found_max_level``, where the noise weight is ``base_alpha(level)``. So configs
        that differ in the visibility's theta alone give the same episode when their
        ``base_alpha`` agrees at those levels: at level 0 it is sigmoid(0) = 0.5 for every
        theta, so the paper's two visibilities give their naive methods the same episode.
        Any other difference (a field of either dataclass, added later too) answers False.
        """
        mine, theirs = self.visibility, other.visibility
        if dataclasses.replace(self, visibility=theirs) != other:
            return False
        if dataclasses.replace(mine, theta=theirs.theta) != theirs:
            return False
        return all(mine.base_alpha(lv) == theirs.base_alpha(lv)
                   for lv in range(self.found_max_level + 1))


@dataclass(frozen=True, slots=True)
class EpisodeResult:
    """How an episode ended."""

    status: Status
    steps: int
    distance_px: float
    final_x: float
    final_y: float
    final_level: int
    track: np.ndarray | None = None
    """(steps + 1, 3) array of x, y, level when recorded (the start is row 0)."""


@dataclass(frozen=True)
class _Geometry:
    """Per-level constants of a footprint, computed once instead of every step."""

    crop: tuple[int, ...]
    side: tuple[float, ...]
    image_px: int
    found_min_soil: int
    """The smallest soil pixel count k of an image with k / size > found_soil_fraction."""


@functools.lru_cache(maxsize=64)
def _found_count(fraction: float, size: int) -> int:
    # the same float division as binary.mean() > fraction, so the count test is exact
    return next((k for k in range(size + 1) if k / size > fraction), size + 1)


@functools.lru_cache(maxsize=64)
def _geometry(fp: Footprint, found_fraction: float) -> _Geometry:
    levels = range(LEVELS + 1)
    return _Geometry(tuple(fp.crop_px(lv) for lv in levels), tuple(fp.side_px(lv) for lv in levels),
                     fp.image_px, _found_count(found_fraction, fp.image_px * fp.image_px))


@functools.lru_cache(maxsize=64)
def _waypoints(pattern: PatternName, cfg: PatternConfig, center: tuple[float, float],
               bounds: tuple[float, float, float, float]) -> np.ndarray:
    wp = make_pattern(pattern, cfg, center, bounds)
    wp.flags.writeable = False
    return wp


class Episode:
    """The world side of an episode: position, height, counters and observations.

    ``rng`` draws the observation noise only; the policy gets its own stream.
    """

    def __init__(self, world: SoilMap, config: EpisodeConfig, rng: np.random.Generator, *,
                 start: tuple[float, float] | None = None) -> None:
        self.world = world
        self.config = config
        self.rng = rng
        self._geo = _geometry(config.footprint, config.found_soil_fraction)
        self._x_max, self._y_max = world.width_px - 1, world.height_px - 1
        self.x, self.y = start if start is not None else world.center_px
        self.level = config.start_level
        self.steps = 0
        self.distance_px = 0.0
        self.status: Status = "running"
        self.last_observation = self.observe()

    def observe(self) -> Observation:
        view = render_view(self.world.mask, self.x, self.y, self._geo.crop[self.level],
                           out_px=self._geo.image_px)
        binary = self.config.visibility.observe(view, self.level, self.rng)
        return Observation(self.x, self.y, self.level, binary)

    def step(self, action: Action) -> Observation:
        """Apply one action and return the next observation (status updated)."""
        if self.status != "running":
            raise RuntimeError(f"step() on an episode that is already {self.status}; "
                               "call reset/start a new Episode")
        if not (math.isfinite(action.dx) and math.isfinite(action.dy)):
            raise ConfigError(f"non-finite action ({action.dx}, {action.dy})")
        self.steps += 1
        nx, ny = self.x + action.dx, self.y + action.dy
        if not (0.0 <= nx <= self._x_max and 0.0 <= ny <= self._y_max):  # SoilMap.contains
            self.status = "out_of_bounds"
            return self.last_observation
        new_level = min(LEVELS, max(0, self.level + int(action.dlevel)))
        side = self._geo.side
        dz = side[new_level] - side[self.level]
        self.distance_px += math.sqrt(action.dx * action.dx + action.dy * action.dy + dz * dz)
        self.x, self.y, self.level = nx, ny, new_level
        obs = self.observe()
        self.last_observation = obs
        cfg = self.config
        if (obs.level <= cfg.found_max_level
                and np.count_nonzero(obs.binary) >= self._geo.found_min_soil):
            self.status = "found"
        elif self.steps >= cfg.max_steps:
            self.status = "truncated"
        return obs

    def result(self, track: np.ndarray | None = None) -> EpisodeResult:
        return EpisodeResult(self.status, self.steps, self.distance_px, self.x, self.y,
                             self.level, track)


def run_episode(world: SoilMap, method: MethodSpec | SearchPolicy, *,
                config: EpisodeConfig | None = None, obs_rng: np.random.Generator,
                policy_rng: np.random.Generator, record: bool = False,
                **policy_kw: object) -> EpisodeResult:
    """Run one method on one map until it ends. ``policy_kw`` goes to :class:`SearchPolicy`."""
    cfg = config or EpisodeConfig()
    ep = Episode(world, cfg, obs_rng)
    if isinstance(method, SearchPolicy):
        policy = method
        policy.reset()
    else:
        bounds = (0.0, 0.0, float(world.width_px - 1), float(world.height_px - 1))
        if policy_kw.get("waypoints") is None:
            # Building a pattern costs ~1 ms (the expanding square): share it between episodes.
            patterns = policy_kw.pop("patterns", None) or PatternConfig()
            if not isinstance(patterns, PatternConfig):
                raise ConfigError(f"patterns must be a PatternConfig, got {patterns!r}")
            policy_kw["waypoints"] = _waypoints(method.pattern, patterns, (ep.x, ep.y), bounds)
        policy = SearchPolicy(method, center=(ep.x, ep.y), bounds=bounds,
                              footprint=cfg.footprint, **policy_kw)  # type: ignore[arg-type]
    track = [(ep.x, ep.y, float(ep.level))] if record else None
    obs = ep.last_observation
    while ep.status == "running":
        obs = ep.step(policy.act(obs, policy_rng))
        if track is not None:
            track.append((ep.x, ep.y, float(ep.level)))
    return ep.result(np.asarray(track) if track is not None else None)
