"""The search methods: naive patterns, the paper's heuristic, and our improved heuristic.

One implementation, used by the Gymnasium env, the campaign and the flight agent. A policy
works in the planar unit of its world ("world pixels": map pixels in simulation, virtual
pixels of ``footprint_m(h_min) / 25`` metres in flight) with the map's axes (x east, y south).

Defaults follow docs/paper-notes.md, "The heuristic"; the paper-literal readings stay selectable:

* on a sighting move ``gamma * (centroid - image centre)`` and **descend** one level
  (``on_sighting="ascend"`` is Algorithm 1's literal "ascend");
* with nothing in view, **dive** with probability ``f = sigmoid(zh / theta)``, else explore
  (``f_means="explore"`` is Eq. 4's literal reading).

``ours`` removes the paper's indefinite looping: a centroid that stalls at the lowest level
without meeting the found criterion marks that blob exhausted (remembered in world
coordinates, sightings of it are ignored afterwards) and the pattern resumes; with nothing in
view at the lowest level it explores instead of a dive that cannot go lower; a centroid that
falls outside its blob (a C-shaped blob) steps to the blob's deepest pixel instead.

``seek`` (:mod:`uav_soil.search.seek`) descends at once to where the believed visibility
shows soil, aims at the fullest found window in view instead of the centroid, and remembers
the ground it has seen and the spots it has exhausted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.search.heuristic import Sighting, largest_blob
from uav_soil.search.patterns import PATTERNS, PatternConfig, PatternName, make_pattern
from uav_soil.search.seek import (
    SEEK_CAPACITY,
    SEEK_REASONS,
    SeekConfig,
    SeekState,
    seek_step,
    seek_tables,
)
from uav_soil.world.camera import LEVELS, Footprint, level_to_zh
from uav_soil.world.view import image_to_map_offset
from uav_soil.world.visibility import sigmoid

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

PolicyKind = Literal["naive", "heuristic", "ours", "seek"]
ALL_KINDS: tuple[PolicyKind, ...] = ("naive", "heuristic", "ours", "seek")
"""Every decision rule: the paper's naive and heuristic, ours and seek."""
_KINDS = ALL_KINDS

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
        if kind_s not in _KINDS or pattern_s not in PATTERNS:
            raise ConfigError(
                f"unknown method {text!r}: use PATTERN or KIND+PATTERN with KIND in "
                f"{', '.join(_KINDS[1:])} and PATTERN in {', '.join(PATTERNS)} "
                f"(the paper's: {', '.join(PAPER_METHODS)})"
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


@dataclass(slots=True)
class _Memory:
    waypoint_index: int = 0
    recent: list[tuple[float, float]] = field(default_factory=list)
    exhausted: list[tuple[float, float]] = field(default_factory=list)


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
        self._image_center = (self.footprint.image_px - 1) / 2.0
        self._mem = _Memory()
        self.seek = seek or SeekConfig()
        self._seek_prm: np.ndarray | None = None
        self._seek_state: SeekState | None = None
        if spec.kind == "seek":
            step = (float(self.footprint.crop_px(LEVELS)) if max_step_px is None
                    else float(max_step_px))
            self._seek_prm = seek_tables(self.seek, theta=self.heuristic.theta,
                                         footprint=self.footprint, bounds=bounds,
                                         max_step_px=step)
            self.waypoints = np.ascontiguousarray(self.waypoints, np.float64)
            self._seek_state = SeekState.new(self._seek_prm, self.footprint.image_px,
                                             SEEK_CAPACITY)

    def reset(self) -> None:
        """Forget pattern progress and memory (a new episode)."""
        self._mem = _Memory()
        if self._seek_prm is not None:
            self._seek_state = SeekState.new(self._seek_prm, self.footprint.image_px,
                                             SEEK_CAPACITY)

    @property
    def waypoint_index(self) -> int:
        return self._mem.waypoint_index

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        return list(self._mem.exhausted)

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        """Carry blobs given up (or already sampled) elsewhere into this policy's memory,
        world px; ``ours`` ignores sightings of them (a sampling flight's next cell)."""
        self._mem.exhausted.extend((float(x), float(y)) for x, y in points)

    def act(self, obs: Observation, rng: np.random.Generator) -> Action:
        """The next action for an observation; ``rng`` draws the dive/explore decision."""
        if self.spec.kind == "naive":
            return self._naive(obs)
        if self.spec.kind == "seek":
            return self._seek(obs)
        sighting = largest_blob(obs.binary)
        if self.spec.kind == "ours":
            return self._ours(obs, sighting, rng)
        if sighting is not None:
            return self._toward_centroid(obs, sighting, sighting.centroid_u, sighting.centroid_v)
        return self._no_sighting(obs, rng)

    # -- the pieces -----------------------------------------------------------------------

    def _seek(self, obs: Observation) -> Action:
        st, prm = self._seek_state, self._seek_prm
        assert st is not None and prm is not None
        psi = math.radians(obs.yaw_deg)
        code = seek_step(np.asarray(obs.binary), float(obs.x), float(obs.y), int(obs.level),
                         math.cos(psi), math.sin(psi), prm, self.waypoints, st.ist, st.exx,
                         st.exy, st.seen, st.soil, st.out)
        return Action(float(st.out[0]), float(st.out[1]), int(st.out[2]), SEEK_REASONS[code])

    def _next_waypoint(self) -> tuple[float, float]:
        i = self._mem.waypoint_index % len(self.waypoints)
        wx, wy = self.waypoints[i]
        return float(wx), float(wy)

    def _naive(self, obs: Observation) -> Action:
        wx, wy = self._next_waypoint()
        self._mem.waypoint_index += 1
        return Action(wx - obs.x, wy - obs.y, -1 if obs.level > 0 else 0, "pattern")

    def _explore(self, obs: Observation, reason: Literal["explore", "exhausted"] = "explore"
                 ) -> Action:
        wx, wy = self._next_waypoint()
        dx, dy = wx - obs.x, wy - obs.y
        dist = math.hypot(dx, dy)
        reach = self.footprint.side_px(obs.level)
        if dist <= reach:
            self._mem.waypoint_index += 1
        else:
            dx, dy = dx * reach / dist, dy * reach / dist
        return Action(dx, dy, 1 if obs.level < LEVELS else 0, reason)

    def _no_sighting(self, obs: Observation, rng: np.random.Generator) -> Action:
        f = sigmoid(level_to_zh(obs.level) / self.heuristic.theta)
        hit = bool(rng.random() < f)
        dive = hit if self.heuristic.f_means == "dive" else not hit
        if dive:
            return Action(0.0, 0.0, -1 if obs.level > 0 else 0, "dive")
        return self._explore(obs)

    def _step_from_image(self, obs: Observation, u: float, v: float) -> tuple[float, float]:
        gamma = self.footprint.gamma(obs.level)
        du, dv = gamma * (u - self._image_center), gamma * (v - self._image_center)
        return image_to_map_offset(du, dv, obs.yaw_deg)

    def _toward_centroid(self, obs: Observation, sighting: Sighting, u: float, v: float
                         ) -> Action:
        dx, dy = self._step_from_image(obs, u, v)
        if self.heuristic.on_sighting == "descend":
            dlevel = -1 if obs.level > 0 else 0
        else:
            dlevel = 1 if obs.level < LEVELS else 0
        return Action(dx, dy, dlevel, "centroid")

    def _ours(self, obs: Observation, sighting: Sighting | None, rng: np.random.Generator
              ) -> Action:
        mem = self._mem
        if sighting is not None:
            dx, dy = self._step_from_image(obs, sighting.centroid_u, sighting.centroid_v)
            cx, cy = obs.x + dx, obs.y + dy
            r2 = self.heuristic.exhausted_radius ** 2
            if any((cx - ex) ** 2 + (cy - ey) ** 2 <= r2 for ex, ey in mem.exhausted):
                mem.recent.clear()
                return self._explore(obs, "exhausted")
            if obs.level == 0:
                mem.recent.append((obs.x, obs.y))
                del mem.recent[: -self.heuristic.stall_steps]
                if self._stalled():
                    mx = sum(p[0] for p in mem.recent) / len(mem.recent)
                    my = sum(p[1] for p in mem.recent) / len(mem.recent)
                    mem.exhausted.append((mx, my))
                    mem.recent.clear()
                    return self._explore(obs, "exhausted")
            else:
                mem.recent.clear()
            u, v = sighting.centroid_u, sighting.centroid_v
            if not _inside(obs.binary, u, v):
                u, v = _deepest_point(obs.binary, sighting.contour)
            return self._toward_centroid(obs, sighting, u, v)
        mem.recent.clear()
        if obs.level == 0:
            return self._explore(obs)  # a dive cannot go lower
        return self._no_sighting(obs, rng)

    def _stalled(self) -> bool:
        pts = self._mem.recent
        if len(pts) < self.heuristic.stall_steps:
            return False
        mx = sum(p[0] for p in pts) / len(pts)
        my = sum(p[1] for p in pts) / len(pts)
        r2 = self.heuristic.stall_radius ** 2
        return all((x - mx) ** 2 + (y - my) ** 2 <= r2 for x, y in pts)


def _inside(binary: np.ndarray, u: float, v: float) -> bool:
    col, row = int(round(u)), int(round(v))
    h, w = binary.shape
    return 0 <= row < h and 0 <= col < w and bool(binary[row, col])


def _deepest_point(binary: np.ndarray, contour: np.ndarray) -> tuple[float, float]:
    blob = np.zeros(binary.shape, np.uint8)
    cv2.drawContours(blob, [contour], -1, 255, thickness=cv2.FILLED)
    dist = cv2.distanceTransform(blob, cv2.DIST_L2, 3)
    row, col = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return float(col), float(row)
