"""The decision rules, one file each, and the registry that finds them.

A rule is a step function written once, over named records (:mod:`._record`), that the
plain path interprets and the campaign's compiled loop compiles (``_fast``): naive,
heuristic and ours decide on the largest blob in view (:mod:`._common`), seek on the image
(:mod:`uav_soil.search.seek`). Each module here registers its kind with :func:`register`:
a new method is a new module in this package (found on first use), runs through
:class:`~uav_soil.search.policy.SearchPolicy` at once, and in the campaign on the plain path
until the compiled loop is taught it (``_fast_run.COMPILED``).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from uav_soil.world.camera import Footprint

__all__ = ["Decider", "RuleContext", "kinds", "register", "rule"]


@dataclass(frozen=True, kw_only=True, eq=False)
class RuleContext:
    """What a rule is made from: one method's search (SearchPolicy's arguments)."""

    footprint: Footprint
    """Camera footprint geometry, world px."""
    heuristic: Any
    """The HeuristicConfig (belief theta, on_sighting, f_means, ours' stall and radii)."""
    seek: Any
    """The SeekConfig of seek."""
    center: tuple[float, float]
    """The start position (the pattern's origin), world px."""
    bounds: tuple[float, float, float, float]
    """The area (x_min, y_min, x_max, y_max), world px."""
    waypoints: np.ndarray
    """The pattern, (n, 2) float64 world px."""
    max_step_px: float
    """The action box: |dx|, |dy| at most this (seek keeps to it)."""


class Decider(Protocol):
    """One episode's decisions of a rule, with its pattern progress and memory."""

    def act(self, obs: Any, rng: np.random.Generator) -> tuple[float, float, int, str]:
        """(dx, dy, dlevel, reason) for an Observation; ``rng`` draws what the rule draws."""

    def reset(self) -> None:
        """Forget progress and memory (a new episode)."""

    @property
    def waypoint_index(self) -> int:
        """The next waypoint of the pattern (not wrapped)."""

    @property
    def exhausted_blobs(self) -> list[tuple[float, float]]:
        """Blobs or spots given up, world px."""

    def remember_exhausted(self, points: tuple[tuple[float, float], ...]) -> None:
        """Carry blobs given up elsewhere into the memory (ignored by rules without one)."""


_RULES: dict[str, Callable[[RuleContext], Decider]] = {}
_loaded = False


def register(kind: str, make: Callable[[RuleContext], Decider]) -> None:
    """Make ``kind`` a method kind (``KIND+PATTERN``); ``make`` builds its Decider."""
    if not kind.isidentifier() or kind in _RULES:
        raise ValueError(f"rule kind {kind!r} is not an identifier or already registered")
    _RULES[kind] = make


def unregister(kind: str) -> None:
    """Remove a registered kind (for tests that add one)."""
    _RULES.pop(kind, None)


def _load() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for m in pkgutil.iter_modules(__path__):
            if not m.name.startswith("_"):
                importlib.import_module(f"{__name__}.{m.name}")


def kinds() -> tuple[str, ...]:
    """Every registered kind: the built-in ones in the paper's order, then the others."""
    _load()
    order = ("naive", "heuristic", "ours", "seek")
    return (*(k for k in order if k in _RULES), *sorted(k for k in _RULES if k not in order))


def rule(kind: str) -> Callable[[RuleContext], Decider]:
    """The Decider factory of ``kind`` (KeyError when none is registered)."""
    _load()
    return _RULES[kind]
