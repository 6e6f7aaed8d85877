"""Fields: boundaries, the geometry inside them, sampling cells, their tour and the plan files.

Pure code (no network, no flight): shapely for every piece of geometry, in one place
(:mod:`uav_soil.field.geometry`), in the local metres of :mod:`uav_soil.frames`. Used alike by
the agent (its ``[area]`` clamp), ``uav-soil plan``, the campaign's sampling protocol and the
simulator's world sizing. See docs/sampling.md.
"""

from uav_soil.field.boundary import GeoBoundary, load_boundary, parse_boundary
from uav_soil.field.geometry import QUAD_SEGS, FieldShape, RingNE, polygon_parts

__all__ = [
    "QUAD_SEGS",
    "FieldShape",
    "GeoBoundary",
    "RingNE",
    "load_boundary",
    "parse_boundary",
    "polygon_parts",
]
