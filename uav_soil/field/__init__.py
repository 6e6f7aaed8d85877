"""Fields: boundaries, the geometry inside them, sampling cells, their tour and the plan files.

Pure code (no network, no flight): shapely for every piece of geometry, in one place
(:mod:`uav_soil.field.geometry`), in the local metres of :mod:`uav_soil.frames`. Used alike by
the agent (its ``[area]`` clamp), ``uav-soil plan``, the campaign's sampling protocol and the
simulator's world sizing. See docs/sampling.md.
"""

from uav_soil.field.boundary import GeoBoundary, load_boundary, parse_boundary
from uav_soil.field.budget import SamplingBudget, endurance_check
from uav_soil.field.geometry import QUAD_SEGS, FieldShape, RingNE, polygon_parts
from uav_soil.field.sampling import Cell, SamplingPlan, SamplingSpec, SkippedCell, plan_sampling
from uav_soil.field.world import world_size_px

__all__ = [
    "QUAD_SEGS",
    "Cell",
    "FieldShape",
    "GeoBoundary",
    "RingNE",
    "SamplingBudget",
    "SamplingPlan",
    "SamplingSpec",
    "SkippedCell",
    "endurance_check",
    "load_boundary",
    "parse_boundary",
    "plan_sampling",
    "polygon_parts",
    "world_size_px",
]
