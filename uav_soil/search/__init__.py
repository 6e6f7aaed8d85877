"""The search: the heuristic, the patterns, the methods, the episode core and the
full-knowledge bound."""

from uav_soil.search.bound import ActionModel, Bound, search_bound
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
    ALL_KINDS,
    DEFAULT_METHODS,
    PAPER_METHODS,
    Action,
    HeuristicConfig,
    MethodSpec,
    Observation,
    SearchPolicy,
)
from uav_soil.search.seek import SeekConfig

__all__ = [
    "ALL_KINDS",
    "DEFAULT_METHODS",
    "PAPER_METHODS",
    "PATTERNS",
    "STATUSES",
    "Action",
    "ActionModel",
    "Bound",
    "Episode",
    "EpisodeConfig",
    "EpisodeResult",
    "HeuristicConfig",
    "MethodSpec",
    "Observation",
    "PatternConfig",
    "SearchPolicy",
    "SeekConfig",
    "Sighting",
    "expanding_square",
    "largest_blob",
    "lawnmower",
    "lissajous",
    "make_pattern",
    "run_episode",
    "search_bound",
]
