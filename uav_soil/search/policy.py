"""The search methods: naive patterns, the paper's heuristic, our improved heuristic and seek.

One implementation, used by the Gymnasium env, the campaign and the flight agent. A policy
works in the planar unit of its world ("world pixels": map pixels in simulation, virtual
pixels of ``footprint_m(h_min) / 25`` metres in flight) with the map's axes (x east, y south).

The decision rules are in :mod:`uav_soil.search.rules`, one module each (naive, heuristic,
ours, seek), each a step function that the campaign's compiled loop runs too. Defaults
follow docs/paper-notes.md, "The heuristic"; the paper-literal readings stay selectable:

* on a sighting move ``gamma * (centroid - image centre)`` and **descend** one level
  (``on_sighting="ascend"`` is Algorithm 1's literal "ascend");
* with nothing in view, **dive** with probability ``f = sigmoid(zh / theta)``, else explore
  (``f_means="explore"`` is Eq. 4's literal reading).

``ours`` (:mod:`uav_soil.search.rules.ours`) removes the paper's indefinite looping;
``seek`` (:mod:`uav_soil.search.seek`) descends at once to where the believed visibility
shows soil, aims at the fullest found window in view, and remembers the ground it has seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.search import rules
from uav_soil.search.patterns import PATTERNS, PatternConfig, PatternName, make_pattern
from uav_soil.search.seek import SeekConfig
from uav_soil.world.camera import LEVELS, Footprint

__all__ = [
    "ALL_KINDS",
    "DEFAULT_METHODS",
    "PAPER_METHODS",
    "Action",
    "HeuristicConfig",
    "MethodSpec",
    "Observation",
    "PolicyKind",
    "SearchPolicy",
]

PolicyKind = str
"""A registered rule's kind (:func:`uav_soil.search.rules.kinds`)."""
ALL_KINDS: tuple[PolicyKind, ...] = ("naive", "heuristic", "ours", "seek")
"""The built-in decision rules: the paper's naive and heuristic, ours and seek."""

PAPER_METHODS = (
    "expanding_square",
    "lissajous",
    "heuristic+expanding_square",
    "heuristic+lissajous",
)
"""The four methods of the paper, in its order."""
DEFAULT_METHODS = (*PAPER_METHODS, "ours+lissajous", "seek+lissajous")
"""The paper's four, ours and seek: the campaign's default."""


@dataclass(frozen=True, slots=True)
class MethodSpec:
    """A search method: how it decides (``kind``) over which offline pattern."""

    kind: PolicyKind
    """``naive`` follows the pattern at the lowest height; ``heuristic`` is the paper's;
    ``ours`` the improved heuristic; ``seek`` the coverage-aware search."""
    pattern: PatternName
    """The pattern explored when nothing is in view."""

    @property
    def name(self) -> str:
        return self.pattern if self.kind == "naive" else f"{self.kind}+{self.pattern}"

    @classmethod
    def parse(cls, text: str) -> MethodSpec:
        """``lissajous`` (naive), ``heuristic+lissajous``, ``ours+expanding_square`` ..."""
        kind_s, sep, pattern_s = text.strip().partition("+")
        if not sep:
            kind_s, pattern_s = "naive", kind_s
        kind_s = kind_s.replace("-", "_")
        pattern_s = pattern_s.replace("-", "_")
        known = rules.kinds()
        if kind_s not in known or pattern_s not in PATTERNS:
            raise ConfigError(
                f"unknown method {text!r}: use PATTERN or KIND+PATTERN with KIND in "
                f"{', '.join(k for k in known if k != 'naive')} and PATTERN in "
                f"{', '.join(PATTERNS)} (the paper's: {', '.join(PAPER_METHODS)})"
            )
        return cls(kind_s, pattern_s)  # type: ignore[arg-type, unused-ignore]


@dataclass(frozen=True, kw_only=True)
class HeuristicConfig:
    """Parameters of the heuristic decision rule."""

    theta: float = 0.7
    """The agent's belief about visibility, used in f(zh, theta) and by seek to pick the
    heights it trusts."""
    on_sighting: Literal["descend", "ascend"] = "descend"
    """Height change on a sighting: the text's "lower its height" (default) or Algorithm 1's
    literal "ascend" (0 % success, since found needs zh < 0.1)."""
    f_means: Literal["dive", "explore"] = "dive"
    """Which action has probability f with nothing in view: ``dive`` (Algorithm 1, default)
    or ``explore`` (Eq. 4, 0 % success at theta 0.2)."""
    stall_steps: int = 4
    """ours: consecutive lowest-level centroid steps that make a stall."""
    stall_radius: float = 6.0
    """ours: a stall is ``stall_steps`` positions within this radius (world px; one level is
    6.25 px of footprint)."""
    exhausted_radius: float = 25.0
    """ours: sightings whose centroid lies this close to an exhausted blob are ignored."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.theta) and self.theta > 0):
            raise ConfigError(f"theta must be a number > 0, got {self.theta}")
        if self.on_sighting not in ("descend", "ascend"):
            raise ConfigError(
                f"on_sighting must be 'descend' or 'ascend', got {self.on_sighting!r}")
        if self.f_means not in ("dive", "explore"):
            raise ConfigError(f"f_means must be 'dive' or 'explore', got {self.f_means!r}")
        if self.stall_steps < 2:
            raise ConfigError(f"stall_steps must be >= 2, got {self.stall_steps}")
        if not self.stall_radius > 0 or not self.exhausted_radius >= 0:
            raise ConfigError("stall_radius must be > 0 and exhausted_radius >= 0")


@dataclass(slots=True)
class Observation:
    """What the policy receives each step."""

    x: float
    """Position east, world px (the image centre)."""
    y: float
    """Position south, world px."""
    level: int
    """Height level 0..10 (zh = level / 10)."""
    binary: np.ndarray
    """The thresholded image (bool, image_px square), u right, v down."""
    yaw_deg: float = 0.0
    """Camera yaw at capture, clockwise from north; 0 = image top is north."""


@dataclass(frozen=True, slots=True)
class Action:
    """A step (Δx, Δy, Δz) in world px and levels, and why it was taken."""

    dx: float
    dy: float
    dlevel: int
    reason: Literal["pattern", "centroid", "dive", "explore", "exhausted"]


class SearchPolicy:
    """One method's decision rule with its pattern progress and memory.

    ``center`` is the start position (the pattern's origin) and ``bounds`` the area
    ``(x_min, y_min, x_max, y_max)`` in world px. ``seek`` configures the seek methods and
    ``max_step_px`` their action box (default: the footprint crop at the highest level, the
    env's 88 px).
    """

    def __init__(self, spec: MethodSpec, *, center: tuple[float, float],
                 bounds: tuple[float, float, float, float],
                 footprint: Footprint | None = None, patterns: PatternConfig | None = None,
                 heuristic: HeuristicConfig | None = None,
                 waypoints: np.ndarray | None = None, seek: SeekConfig | None = None,
                 max_step_px: float | None = None) -> None:
        self.spec = spec
        self.footprint = footprint or Footprint()
        self.heuristic = heuristic or HeuristicConfig()
        self.center = center
        self.bounds = bounds
        self.waypoints = (waypoints if waypoints is not None else
                          make_pattern(spec.pattern, patterns or PatternConfig(), center, bounds))
        if self.waypoints.ndim != 2 or self.waypoints.shape[1] != 2 or len(self.waypoints) == 0:
            raise ConfigError("a pattern needs at least one (x, y) waypoint")
        self.seek = seek or SeekConfig()
        try:
            make = rules.rule(spec.kind)
        except KeyError:
            raise ConfigError(f"no decision rule {spec.kind!r} (registered: "
                              f"{', '.join(rules.kinds())})") from None
        step = (float(self.footprint.crop_px(LEVELS)) if max_step_px is None
                else float(max_step_px))
        self._rule = make(rules.RuleContext(
            footprint=self.footprint, heuristic=self.heuristic, seek=self.seek,
            center=center, bounds=bounds, waypoints=self.waypoints, max_step_px=step))

    def reset(self) -> None:
        """Forget pattern progress and memory (a new episode)."""
        self._rule.reset()

    @property
    def waypoint_index(self) -> int:
        return self._rule.waypoint_index

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        return self._rule.exhausted_blobs

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        """Carry blobs given up (or already sampled) elsewhere into this policy's memory,
        world px; ``ours`` ignores sightings of them (a sampling flight's next cell)."""
        self._rule.remember_exhausted(points)

    def act(self, obs: Observation, rng: np.random.Generator) -> Action:
        """The next action for an observation; ``rng`` draws the dive/explore decision."""
        dx, dy, dlevel, reason = self._rule.act(obs, rng)
        return Action(dx, dy, dlevel, reason)  # type: ignore[arg-type]
