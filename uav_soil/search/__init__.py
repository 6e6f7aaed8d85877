"""The search: the heuristic, the patterns, the methods and the episode core."""

from uav_soil.search.episode import STATUSES, Episode, EpisodeConfig, EpisodeResult, run_episode
from uav_soil.search.heuristic import Sighting, largest_blob
from uav_soil.search.patterns import (
    PATTERNS,
    PatternConfig,
    expanding_square,
    lawnmower,
    lissajous,
    make_pattern,
)
from uav_soil.search.policy import (
    DEFAULT_METHODS,
    PAPER_METHODS,
    Action,
    HeuristicConfig,
    MethodSpec,
    Observation,
    SearchPolicy,
)

__all__ = [
    "DEFAULT_METHODS",
    "PAPER_METHODS",
    "PATTERNS",
    "STATUSES",
    "Action",
    "Episode",
    "EpisodeConfig",
    "EpisodeResult",
    "HeuristicConfig",
    "MethodSpec",
    "Observation",
    "PatternConfig",
    "SearchPolicy",
    "Sighting",
    "expanding_square",
    "largest_blob",
    "lawnmower",
    "lissajous",
    "make_pattern",
    "run_episode",
]
