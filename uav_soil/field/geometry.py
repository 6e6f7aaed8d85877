"""The field in local metres around home: the one place of the project that does geometry.

Everything here is shapely 2 in the local frame of :mod:`uav_soil.frames` with **x = east_m,
y = north_m** (so a plot with east to the right and north up is the shapely picture). Polygons
are normalised with ``shapely.orient_polygons`` (exterior counter-clockwise, holes clockwise).

The guarantees the agent relies on (tests/field/test_geometry.py checks them on a U-shaped
field and on one with a hole):

* :meth:`FieldShape.clamp` returns a point **inside** the field at least ``margin_m`` from
  every edge, exterior and holes alike, and the nearest such point (up to the buffer's arc
  approximation, which is compensated so it errs inwards);
* :meth:`FieldShape.path` joins two such points by a polyline that stays in the same inset
  region (straight when it can, else the shortest path around concave corners and holes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely import Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from uav_soil.errors import ConfigError

__all__ = ["QUAD_SEGS", "FenceRings", "FieldShape", "PolygonMeasures", "RingNE", "bounds_ne",
           "fence_rings", "polygon_parts", "trace_path"]

RingNE = tuple[tuple[float, float], ...]
"""A ring as (north_m, east_m) vertices, not repeated at the end."""

QUAD_SEGS = 16
"""Segments per quarter circle of the round joins of insets."""
# An inset's arc around a reflex corner is drawn by chords, which come closer to the corner
# than the buffer distance by the factor cos(half the chord angle): inset by that much more.
_ARC_FACTOR = 1.0 / math.cos(math.pi / (4 * QUAD_SEGS))
_EPS_M = 1e-6


def polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    """The non-empty polygons of a Polygon, MultiPolygon or collection."""
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    parts: list[Polygon] = []
    for g in getattr(geom, "geoms", ()):
        parts.extend(polygon_parts(g))
    return parts


def bounds_ne(geom: BaseGeometry) -> tuple[float, float, float, float]:
    """(north_min_m, north_max_m, east_min_m, east_max_m) of a local geometry's bounding box."""
    x0, y0, x1, y1 = geom.bounds
    return float(y0), float(y1), float(x0), float(x1)


class PolygonMeasures:
    """``area_m2`` and ``bounds_ne`` of a class's local ``polygon`` (a field, a cell)."""

    polygon: BaseGeometry

    @property
    def area_m2(self) -> float:
        """Area without the holes, square metres."""
        return float(self.polygon.area)

    @property
    def bounds_ne(self) -> tuple[float, float, float, float]:
        """(north_min_m, north_max_m, east_min_m, east_max_m) of the bounding box."""
        return bounds_ne(self.polygon)


def _ring_xy(ring_ne: Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    return [(float(p[1]), float(p[0])) for p in ring_ne]


def _ring_ne(coords: object) -> RingNE:
    pts = list(coords)  # type: ignore[call-overload]
    return tuple((float(y), float(x)) for x, y in pts[:-1])


@dataclass(frozen=True, eq=False)
class FieldShape(PolygonMeasures):
    """A field: one polygon, possibly concave, possibly with holes, in local metres."""

    polygon: Polygon
    """The field (x = east_m, y = north_m), valid, oriented, non-empty."""
    _cache: dict[object, object] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.polygon
        if not isinstance(p, Polygon) or p.is_empty:
            raise ConfigError(f"a field must be one non-empty polygon, got {p.geom_type}")
        if not p.is_valid:
            raise ConfigError(f"the field is not a valid polygon: {shapely.is_valid_reason(p)}")
        object.__setattr__(self, "polygon", shapely.orient_polygons(p))
        shapely.prepare(self.polygon)

    # -- construction --------------------------------------------------------------------

    @classmethod
    def from_rings(cls, exterior_ne: Sequence[Sequence[float]],
                   holes_ne: Sequence[Sequence[Sequence[float]]] = ()) -> FieldShape:
        """A field from an exterior ring and holes as (north_m, east_m) vertices. The rings
        must be simple (not self-intersecting) and the holes inside the exterior without
        crossing it or each other; the message says what is wrong and where."""
        if len(exterior_ne) < 3:
            raise ConfigError(f"a field needs at least 3 vertices, got {len(exterior_ne)}")
        for i, h in enumerate(holes_ne):
            if len(h) < 3:
                raise ConfigError(f"hole {i + 1} needs at least 3 vertices, got {len(h)}")
        coords = [_ring_xy(exterior_ne), *(_ring_xy(h) for h in holes_ne)]
        if not all(math.isfinite(c) for ring in coords for pt in ring for c in pt):
            raise ConfigError("a field vertex is not a finite number")
        poly = Polygon(coords[0], coords[1:])
        if not poly.is_valid:
            raise ConfigError(f"the field is not a simple polygon with holes inside it: "
                              f"{shapely.is_valid_reason(poly)}")
        if poly.area <= 0:
            raise ConfigError("the field encloses no area")
        return cls(poly)

    @classmethod
    def box(cls, *, north_min_m: float, north_max_m: float, east_min_m: float,
            east_max_m: float) -> FieldShape:
        """An axis-aligned rectangle."""
        if not (north_max_m > north_min_m and east_max_m > east_min_m):
            raise ConfigError(f"empty box: north {north_min_m}..{north_max_m}, "
                              f"east {east_min_m}..{east_max_m}")
        return cls(shapely.box(east_min_m, north_min_m, east_max_m, north_max_m))

    # -- what it is ----------------------------------------------------------------------

    @property
    def exterior_ne(self) -> RingNE:
        """The exterior ring, (north_m, east_m), counter-clockwise seen from above."""
        return _ring_ne(self.polygon.exterior.coords)

    @property
    def holes_ne(self) -> tuple[RingNE, ...]:
        """The holes' rings, (north_m, east_m)."""
        return tuple(_ring_ne(r.coords) for r in self.polygon.interiors)

    @property
    def vertex_count(self) -> int:
        """Vertices of all rings (closing points not counted)."""
        return len(self.exterior_ne) + sum(len(h) for h in self.holes_ne)

    # -- insets, containment, clamping -----------------------------------------------------

    @property
    def edges(self) -> BaseGeometry:
        """The exterior and hole rings as one (Multi)LineString, built once."""
        g = self._cache.get("edges")
        if not isinstance(g, BaseGeometry):
            g = self.polygon.boundary
            self._cache["edges"] = g
        return g

    def inset(self, margin_m: float, *, exact: bool = False) -> BaseGeometry:
        """The points at least ``margin_m`` inside (a Polygon, a MultiPolygon when a narrow
        neck splits the field, or empty). Its arcs around reflex corners are chords; by
        default they are drawn far enough in that every point of the inset really is
        ``margin_m`` inside (0.2 % more inset); ``exact`` insets by ``margin_m`` itself."""
        if not (math.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"margin must be a finite number >= 0 m, got {margin_m}")
        key = ("inset", margin_m, exact)
        g = self._cache.get(key)
        if not isinstance(g, BaseGeometry):
            d = margin_m * (1.0 if exact else _ARC_FACTOR) + _EPS_M
            g = self.polygon.buffer(-d, quad_segs=QUAD_SEGS)
            shapely.prepare(g)
            self._cache[key] = g
        return g

    def contains(self, north_m: float, east_m: float, margin_m: float = 0.0) -> bool:
        """Whether a point lies in the field (on its edge counts for margin 0) and, with a
        margin, at least that far from every edge."""
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            return False
        pt = Point(east_m, north_m)
        if margin_m <= 0:
            return bool(self.polygon.covers(pt))
        return bool(self.polygon.contains(pt)) and self.edges.distance(pt) >= margin_m

    def distance_to_edge_m(self, north_m: float, east_m: float) -> float:
        """Distance to the nearest edge (exterior or hole), metres, inside or outside."""
        return float(self.edges.distance(Point(east_m, north_m)))

    def clamp(self, north_m: float, east_m: float, margin_m: float) -> tuple[float, float]:
        """The nearest point at least ``margin_m`` inside the field: the point itself when it
        already is. Non-finite input is refused (an unknown position is never a target)."""
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            raise ConfigError(f"cannot clamp a non-finite position (north {north_m}, east "
                              f"{east_m}): an unknown position never becomes a target")
        if self.contains(north_m, east_m, margin_m):
            return north_m, east_m
        n, e = self.nearest_in(self.inset(margin_m, exact=True), north_m, east_m)
        if self.contains(n, e, margin_m):
            return n, e
        return self.nearest_in(self.inset(margin_m), north_m, east_m)  # on an arc's chord

    @staticmethod
    def nearest_in(region: BaseGeometry, north_m: float, east_m: float) -> tuple[float, float]:
        """The point of ``region`` nearest to a point."""
        if region.is_empty:
            raise ConfigError("no room: the region is empty")
        p = nearest_points(region, Point(east_m, north_m))[0]
        return float(p.y), float(p.x)

    def clip(self, shape: BaseGeometry) -> list[Polygon]:
        """The pieces of ``shape`` that lie in the field (each a polygon)."""
        return polygon_parts(self.polygon.intersection(shape))

    # -- paths inside ----------------------------------------------------------------------

    def segment_inside(self, a_ne: tuple[float, float], b_ne: tuple[float, float],
                       margin_m: float) -> bool:
        """Whether the straight segment a → b stays ``margin_m`` inside."""
        line = shapely.linestrings([[a_ne[1], a_ne[0]], [b_ne[1], b_ne[0]]])
        return bool(shapely.covers(self.inset(margin_m), line))

    def path_graph(self, points_ne: Sequence[tuple[float, float]], margin_m: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shortest in-field distances between points (all ``margin_m`` inside).

        Returns ``(dist, nxt, nodes_xy)``: ``dist[i, j]`` for the points (the first
        ``len(points_ne)`` nodes), ``nxt`` the next node on the shortest path (Floyd-Warshall
        successor matrix), and the node coordinates (the points, then the reflex corners of
        the inset region, which are the only places a shortest path can turn). ``inf`` where
        no path exists (the inset region is split)."""
        region = self.inset(margin_m)
        pts = np.asarray([(e, n) for n, e in points_ne], dtype=np.float64).reshape(-1, 2)
        corners = self._turn_points(margin_m)
        nodes = np.vstack([pts, corners]) if len(corners) else pts
        k = len(nodes)
        ii, jj = np.triu_indices(k, 1)
        segs = np.stack([nodes[ii], nodes[jj]], axis=1)
        ok = np.zeros(len(ii), bool)
        if len(ii):
            ok = shapely.covers(region, shapely.linestrings(segs))
        dist = np.full((k, k), np.inf)
        np.fill_diagonal(dist, 0.0)
        length = np.hypot(*(nodes[jj] - nodes[ii]).T)
        ok |= length < 1e-9  # coincident points (home in the first cell's centre)
        dist[ii[ok], jj[ok]] = length[ok]
        dist[jj[ok], ii[ok]] = length[ok]
        nxt = np.where(np.isfinite(dist), np.arange(k)[None, :], -1)
        # Floyd-Warshall through the corners only: a shortest path turns only there
        for m in range(len(pts), k):
            alt = dist[:, m:m + 1] + dist[m:m + 1, :]
            better = alt < dist
            np.copyto(dist, alt, where=better)
            np.copyto(nxt, np.broadcast_to(nxt[:, m:m + 1], nxt.shape), where=better)
        n = len(pts)
        return dist[:n, :n], nxt, nodes

    def _turn_points(self, margin_m: float) -> np.ndarray:
        """Reflex corners of a slightly smaller, simplified inset (x, y): strictly inside the
        ``margin_m`` inset, so segments between them can be tested against it."""
        key = ("turns", margin_m)
        cached = self._cache.get(key)
        if isinstance(cached, np.ndarray):
            return cached
        tol = max(0.05, 1e-3 * math.sqrt(self.area_m2))
        nav = self.inset(margin_m).buffer(-tol, quad_segs=4).simplify(tol / 2.0)
        out: list[tuple[float, float]] = []
        for part in polygon_parts(shapely.orient_polygons(nav)):
            for ring in (part.exterior, *part.interiors):
                c = np.asarray(ring.coords)[:-1]
                if len(c) < 3:
                    continue
                prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
                a, b = c - prev, nxt - c
                cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
                # free space is on the left of every oriented ring: a right turn is reflex
                out.extend(map(tuple, c[cross < 0]))
        arr = np.asarray(out, dtype=np.float64).reshape(-1, 2)
        arr.flags.writeable = False
        self._cache[key] = arr
        return arr

    def path(self, a_ne: tuple[float, float], b_ne: tuple[float, float], margin_m: float
             ) -> list[tuple[float, float]]:
        """The shortest polyline a → b that stays ``margin_m`` inside, as (north_m, east_m)
        points from a to b. Both ends must already be that far inside."""
        for p in (a_ne, b_ne):
            if not self.inset(margin_m).covers(Point(p[1], p[0])):
                raise ConfigError(f"path end (N {p[0]:.2f}, E {p[1]:.2f}) is not "
                                  f"{margin_m} m inside the field")
        if self.segment_inside(a_ne, b_ne, margin_m):
            return [a_ne, b_ne]
        dist, nxt, nodes = self.path_graph([a_ne, b_ne], margin_m)
        if not math.isfinite(dist[0, 1]):
            raise ConfigError(f"no path inside the field from (N {a_ne[0]:.1f}, E "
                              f"{a_ne[1]:.1f}) to (N {b_ne[0]:.1f}, E {b_ne[1]:.1f})")
        return trace_path(nxt, nodes, 0, 1)


def trace_path(nxt: np.ndarray, nodes_xy: np.ndarray, i: int, j: int
               ) -> list[tuple[float, float]]:
    """The (north_m, east_m) points of the path i → j of a successor matrix."""
    out = [(float(nodes_xy[i, 1]), float(nodes_xy[i, 0]))]
    while i != j:
        i = int(nxt[i, j])
        if i < 0:
            raise ConfigError("no path between these points")
        out.append((float(nodes_xy[i, 1]), float(nodes_xy[i, 0])))
    return out


@dataclass(frozen=True, kw_only=True)
class FenceRings:
    """A field as an autopilot's polygon fence: one inclusion ring and the exclusion rings."""

    inclusion_ne: RingNE
    """The inclusion polygon, (north_m, east_m), counter-clockwise, not closed."""
    exclusions_ne: tuple[RingNE, ...]
    """One exclusion polygon per hole, (north_m, east_m), not closed."""
    tolerance_m: float
    """The simplification tolerance that was needed (0 when the field fitted as it is)."""
    outside_field_m: float
    """An upper bound of how far the inclusion polygon reaches beyond the field's exterior:
    their Hausdorff distance, metres (a few tolerances at most; 0 when unsimplified)."""

    def __post_init__(self) -> None:
        if len(self.inclusion_ne) < 3 or any(len(r) < 3 for r in self.exclusions_ne):
            raise ConfigError("a fence polygon needs at least 3 vertices")
        if not (math.isfinite(self.tolerance_m) and self.tolerance_m >= 0):
            raise ConfigError(f"tolerance must be a finite number >= 0 m, got "
                              f"{self.tolerance_m}")

    @property
    def vertex_count(self) -> int:
        """Vertices of all polygons: one fence item each."""
        return len(self.inclusion_ne) + sum(len(r) for r in self.exclusions_ne)


def _simple_ring(ring: Polygon, grow_m: float, tol_m: float) -> Polygon:
    """``ring`` grown by ``grow_m`` (round joins, few segments) then Douglas-Peucker
    simplified by ``tol_m``, topology kept; the largest part if it splits."""
    g = ring.buffer(grow_m, quad_segs=2) if grow_m > 0 else ring
    g = g.simplify(tol_m, preserve_topology=True) if tol_m > 0 else g
    parts = polygon_parts(g)
    if not parts:
        return Polygon()
    best = max(parts, key=lambda q: q.area)
    return shapely.orient_polygons(Polygon(best.exterior))


def fence_rings(shape: FieldShape, *, margin_m: float, max_vertices: int) -> FenceRings:
    """The field as at most ``max_vertices`` fence vertices, never smaller than the field
    inset by ``margin_m``.

    The exterior becomes the inclusion polygon and each hole an exclusion polygon. When the
    rings have too many vertices, each is grown by a tolerance t and simplified by t
    (Douglas-Peucker); the smallest t that fits is searched. Whatever t, the result is
    *checked* exactly (not trusted to the algorithm): the region the fence allows (inclusion
    minus exclusions) covers every point ``margin_m`` inside the field, and every exclusion
    covers its hole. A field that cannot be so simplified is one ConfigError saying what to
    change (a larger margin allows a coarser fence)."""
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise ConfigError(f"margin must be a finite number >= 0 m, got {margin_m}")
    if max_vertices < 3:
        raise ConfigError(f"a fence needs at least 3 vertices, the limit is {max_vertices}")
    shell = shapely.orient_polygons(Polygon(shape.polygon.exterior))
    holes = [shapely.orient_polygons(Polygon(r)) for r in shape.polygon.interiors]
    if 3 * (1 + len(holes)) > max_vertices:
        raise ConfigError(f"the field has {len(holes)} holes: {1 + len(holes)} polygons of "
                          f"3 vertices or more cannot fit in {max_vertices} fence vertices")
    # the exact inset's arcs are chords inside the true arcs: it holds every point margin_m
    # inside (and a hair more), so covering it covers all of them
    inset = shape.inset(margin_m, exact=True)

    def attempt(t: float) -> FenceRings | None:
        incl = _simple_ring(shell, t, t)
        excl = [_simple_ring(h, t, t) for h in holes]
        if incl.is_empty or not incl.is_valid or any(x.is_empty or not x.is_valid
                                                     for x in excl):
            return None
        n = len(incl.exterior.coords) - 1 + sum(len(x.exterior.coords) - 1 for x in excl)
        if n > max_vertices:
            return None
        allowed = incl.difference(shapely.union_all(excl)) if excl else incl
        if not inset.is_empty and not allowed.covers(inset):
            return None
        if not all(x.covers(h) for x, h in zip(excl, holes, strict=True)):
            return None
        beyond = float(incl.hausdorff_distance(shell)) if t > 0 else 0.0
        return FenceRings(inclusion_ne=_ring_ne(incl.exterior.coords),
                          exclusions_ne=tuple(_ring_ne(x.exterior.coords) for x in excl),
                          tolerance_m=t, outside_field_m=beyond)

    exact = attempt(0.0)
    if exact is not None:
        return exact
    # the smallest tolerance that fits: grow geometrically, then bisect (each try checked)
    x0, y0, x1, y1 = shell.bounds
    diag = math.hypot(x1 - x0, y1 - y0)
    lo, hi, best = 0.0, diag * 1e-4, None
    while hi <= max(margin_m, diag * 1e-4) * 4 + 1e-9 and best is None:
        best = attempt(hi)
        if best is None:
            lo, hi = hi, hi * 1.5
    if best is None:
        raise ConfigError(
            f"the field ({shape.vertex_count} vertices, {len(holes)} holes) does not fit in "
            f"{max_vertices} fence vertices without the fence cutting into the field's "
            f"{margin_m:g} m inset: raise [area] geofence_margin_m or simplify the boundary")
    for _ in range(12):
        mid = (lo + hi) / 2.0
        got = attempt(mid)
        if got is None:
            lo = mid
        else:
            hi, best = mid, got
    return best
