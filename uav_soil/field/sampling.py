"""The sampling protocol: where the samples of a field are taken, and in which order.

* ``single``: one sample, searched from home over the whole field (the paper's mission);
* ``grid``: square cells of ``cell_m`` aligned to the field's south-west corner, clipped to
  the field (holes cut out, a cell cut in two by a hole or a bay is two pieces); a piece under
  ``min_cell_fraction`` of a full cell is merged into the neighbour it shares the longest edge
  with (``small_cells = "merge"``) or skipped (``"skip"``); one sample per cell;
* ``zones``: ``count`` zones of equal area (the field turned by an angle the caller's
  Generator draws, then cut in two by a straight line at the share of area each side needs,
  across its longer side, and each part again; within 1 % of equal, checked against
  :data:`ZONE_AREA_TOLERANCE`), none over ``max_zone_ha`` or the plan says why not; or the
  management zones of a file (``zone_polygons``, one polygon per zone with its name, clipped
  to the field); one sample per zone, samples at least ``min_separation_m`` apart.

Each cell's sample point (where its search starts) lies ``margin`` inside the field and inside
the cell; the cells are visited from home in a nearest-neighbour + 2-opt order over in-field
path lengths, and :class:`SamplingPlan` holds the legs as polylines that stay inside.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import shapely
import shapely.affinity
from shapely import Point, Polygon
from shapely.geometry.base import BaseGeometry

from uav_soil.errors import ConfigError
from uav_soil.field.geometry import FieldShape, PolygonMeasures, polygon_parts, trace_path
from uav_soil.field.tour import nearest_neighbour_tour, two_opt

__all__ = ["SAMPLE_ID_FIELDS", "SCHEMES", "ZONE_AREA_TOLERANCE", "Cell", "SamplingPlan",
           "SamplingSpec", "Scheme", "SkippedCell", "check_sample_id", "plan_sampling"]

Scheme = Literal["single", "grid", "zones"]
SCHEMES: tuple[Scheme, ...] = ("single", "grid", "zones")
MAX_CELLS = 5000
"""Most cells or zones a plan may have."""
ZONE_AREA_TOLERANCE = 0.15
"""Generated zones are within this share of the equal area (the docs' promise)."""
SAMPLE_ID_FIELDS = ("field", "farm", "date", "cell", "zone")
"""The names a ``sample_id`` pattern may use (``{field}-{date}-{cell}``)."""


@dataclass(frozen=True, kw_only=True)
class SamplingSpec:
    """The ``[sampling]`` section of a mission."""

    scheme: Scheme = "single"
    """``single`` (one search over the whole field), ``grid`` or ``zones``."""
    cell_m: float = 100.0
    """Side of a grid cell, metres (100 m = 1 ha)."""
    min_cell_fraction: float = 0.25
    """A clipped grid piece smaller than this share of a full cell is merged or skipped."""
    small_cells: Literal["merge", "skip"] = "merge"
    """What becomes of a small piece: merged into its neighbour, or skipped (recorded)."""
    count: int = 5
    """Zones: how many samples."""
    min_separation_m: float = 0.0
    """Zones: the samples are at least this far apart, metres."""
    max_steps_per_sample: int = 0
    """Search steps per sample before the cell counts as not found; 0 = the mission's
    ``search.max_steps``."""
    seed: int = 0
    """Seed of the Generator that draws the zones (grids are deterministic)."""
    max_zone_ha: float = 0.0
    """Generated zones: none may be larger, hectares (0 = no limit); a field that would need
    larger zones is refused, saying the count that would do."""
    zones_file: str = ""
    """Zones: the file the management zones came from ("" = zones generated from the
    outline)."""
    zone_polygons: tuple[tuple[str, BaseGeometry], ...] = field(default=(), compare=False)
    """Zones read from ``zones_file``: (name, polygon in local metres, x = east_m,
    y = north_m), in the file's order."""
    depth_cm: float | None = None
    """Sampling depth written in the record, centimetres (None = not given)."""
    max_offset_m: float = 0.0
    """The search may go at most this far from a cell's planned point, metres (0 = the whole
    cell): the cell's search room is the cell intersected with a disc of this radius."""
    sample_id: str = "{field}-{date}-{cell}"
    """The pattern of a bag's id, with the names of :data:`SAMPLE_ID_FIELDS`; it must hold
    ``{cell}`` (or ``{zone}``) so that two cells of one job never share an id."""
    cores_per_sample: int = 1
    """Landings on distinct soil spots per cell, recorded as one composite sample."""
    core_spacing_m: float = 5.0
    """The cores of a composite are at least this far apart, metres."""

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ConfigError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        if not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ConfigError(f"cell_m must be a number > 0, got {self.cell_m}")
        if not 0.0 <= self.min_cell_fraction < 1.0:
            raise ConfigError(f"min_cell_fraction must be in [0, 1), got "
                              f"{self.min_cell_fraction}")
        if self.small_cells not in ("merge", "skip"):
            raise ConfigError(f"small_cells must be merge or skip, got {self.small_cells!r}")
        if not 1 <= self.cores_per_sample <= 50:
            raise ConfigError(f"cores_per_sample must be in 1..50, got {self.cores_per_sample}")
        if not (math.isfinite(self.core_spacing_m) and self.core_spacing_m >= 0):
            raise ConfigError(f"core_spacing_m must be >= 0, got {self.core_spacing_m}")
        if not 1 <= self.count <= MAX_CELLS:
            raise ConfigError(f"count must be in 1..{MAX_CELLS}, got {self.count}")
        if not (math.isfinite(self.min_separation_m) and self.min_separation_m >= 0):
            raise ConfigError(f"min_separation_m must be >= 0, got {self.min_separation_m}")
        if self.max_steps_per_sample < 0:
            raise ConfigError(f"max_steps_per_sample must be >= 0, got "
                              f"{self.max_steps_per_sample}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
        if not (math.isfinite(self.max_zone_ha) and self.max_zone_ha >= 0):
            raise ConfigError(f"max_zone_ha must be >= 0, got {self.max_zone_ha}")
        if not (math.isfinite(self.max_offset_m) and self.max_offset_m >= 0):
            raise ConfigError(f"max_offset_m must be >= 0, got {self.max_offset_m}")
        if self.depth_cm is not None and not (math.isfinite(self.depth_cm)
                                              and 0 < self.depth_cm <= 500):
            raise ConfigError(f"depth_cm must be in (0, 500], got {self.depth_cm}")
        check_sample_id(self.sample_id)


def check_sample_id(pattern: str) -> None:
    """A ConfigError unless ``pattern`` formats with :data:`SAMPLE_ID_FIELDS` only and holds
    the cell (the part that makes two samples of one job differ)."""
    import string
    try:
        names = [f for _, f, _, _ in string.Formatter().parse(pattern) if f is not None]
    except ValueError as exc:
        raise ConfigError(f"sample_id {pattern!r}: {exc}") from exc
    bad = [n for n in names if n not in SAMPLE_ID_FIELDS]
    if bad:
        raise ConfigError(f"sample_id {pattern!r}: unknown {{{bad[0]}}}; use "
                          + ", ".join(f"{{{n}}}" for n in SAMPLE_ID_FIELDS))
    if "cell" not in names and "zone" not in names:
        raise ConfigError(f"sample_id {pattern!r} must hold {{cell}}: without it two samples "
                          "of a job share an id")

@dataclass(frozen=True, kw_only=True)
class Cell(PolygonMeasures):
    """One cell (or zone) to sample, in visiting order (``area_m2``, ``bounds_ne`` of its
    polygon as a field's)."""

    id: int
    """1-based position in the tour (sample 1 is taken first)."""
    label: str
    """A stable name for records and the lab: ``G003`` (grid), ``Z03`` (zones), ``S1``."""
    north_m: float
    """Sample point (where the search starts), metres north of home."""
    east_m: float
    """Sample point, metres east of home."""
    polygon: BaseGeometry
    """The cell as clipped to the field (x = east_m, y = north_m): a Polygon, or for a zone
    that a hole splits, a MultiPolygon."""
    fraction: float
    """Its area over a full cell's (grid) or over the field's share per zone (zones)."""
    merged: int = 0
    """How many small pieces were merged into it."""
    zone: str = ""
    """The management zone's name from a zones file ("" otherwise)."""

    def search_room(self, max_offset_m: float) -> BaseGeometry:
        """Where this cell's search may go: the cell, and with ``max_offset_m`` > 0 only
        within that distance of the planned point (x = east_m, y = north_m)."""
        if max_offset_m <= 0:
            return self.polygon
        disc = Point(self.east_m, self.north_m).buffer(max_offset_m, quad_segs=16)
        return self.polygon.intersection(disc)

    def bounds_px(self, res_m: float) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` in the agent's virtual pixels of ``res_m`` metres
        with home at pixel (0, 0) (x east, y south), as the search patterns take them."""
        n0, n1, e0, e1 = self.bounds_ne
        return e0 / res_m, -n1 / res_m, e1 / res_m, -n0 / res_m

    def center_px(self, res_m: float) -> tuple[float, float]:
        """The sample point in virtual pixels (x east, y south)."""
        return self.east_m / res_m, -self.north_m / res_m


@dataclass(frozen=True, kw_only=True)
class SkippedCell:
    """A piece of the field that gets no sample, and why."""

    label: str
    """``X01``, ``X02``... in the order they were found."""
    polygon: BaseGeometry
    """The piece (x = east_m, y = north_m)."""
    reason: str
    """Why: too small (``small_cells = "skip"``), isolated, no room inside the margin."""


@dataclass(frozen=True, kw_only=True, eq=False)
class SamplingPlan:
    """Cells in visiting order with the in-field legs between them."""

    spec: SamplingSpec
    """The protocol."""
    shape: FieldShape
    """The field."""
    margin_m: float
    """Every sample point and leg is this far inside."""
    start_ne: tuple[float, float]
    """Where the tour starts and ends: home, clamped inside."""
    cells: tuple[Cell, ...]
    """The cells in visiting order (``cells[i].id == i + 1``)."""
    skipped: tuple[SkippedCell, ...] = ()
    """Pieces without a sample."""
    legs: tuple[tuple[tuple[float, float], ...], ...] = ()
    """``len(cells) + 1`` polylines (north_m, east_m): start → cell 1, ..., cell N → start."""
    full_cell_m2: float = 0.0
    """Area of a full cell (grid) or the field's area per zone."""
    home_dist_m: tuple[float, ...] = ()
    """In-field distance from each cell (in tour order) back to the start, metres."""
    _leg_lengths: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lengths = np.asarray([sum(math.dist(p, q) for p, q in itertools.pairwise(leg))
                              for leg in self.legs], dtype=np.float64)
        object.__setattr__(self, "_leg_lengths", lengths)

    @property
    def leg_lengths_m(self) -> np.ndarray:
        """Length of each leg, metres (start → cell 1 first, last cell → start last)."""
        return self._leg_lengths

    @property
    def tour_length_m(self) -> float:
        """The whole tour from the start back to it, metres."""
        return float(self._leg_lengths.sum())

    def leg(self, i: int) -> tuple[tuple[float, float], ...]:
        """The polyline flown to cell ``i`` (1-based id); ``len(cells) + 1`` is the return."""
        if not 1 <= i <= len(self.cells) + 1:
            raise ConfigError(f"no leg {i}: the plan has {len(self.cells)} cells")
        return self.legs[i - 1]


# -- cells -------------------------------------------------------------------------------------

def _sample_point(cell: BaseGeometry, region: BaseGeometry) -> tuple[float, float] | None:
    """A point of cell ∩ region: the cell's centroid when it is there, else the nearest."""
    c = cell.centroid
    if region.covers(c) and cell.covers(c):
        return float(c.y), float(c.x)
    room = cell.intersection(region)
    if room.is_empty or room.area <= 0:
        return None
    return FieldShape.nearest_in(room, float(c.y), float(c.x))


def _grid_pieces(shape: FieldShape, cell_m: float) -> list[Polygon]:
    n0, n1, e0, e1 = shape.bounds_ne
    nx, ny = max(1, math.ceil((e1 - e0) / cell_m - 1e-9)), max(1, math.ceil((n1 - n0) / cell_m
                                                                           - 1e-9))
    if nx * ny > 20 * MAX_CELLS:
        raise ConfigError(f"cell_m {cell_m} m makes {nx * ny} cells over the field's bounding "
                          f"box; at most {MAX_CELLS} cells are planned")
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x0 = e0 + ix.ravel() * cell_m
    y0 = n0 + iy.ravel() * cell_m
    boxes = shapely.box(x0, y0, x0 + cell_m, y0 + cell_m)
    clipped = shapely.intersection(boxes, shape.polygon)
    pieces: list[Polygon] = []
    for g in clipped:
        pieces.extend(p for p in polygon_parts(g) if p.area > 1e-6)
    return pieces


def _merge_small(pieces: list[Polygon], full_m2: float, spec: SamplingSpec
                 ) -> tuple[list[tuple[BaseGeometry, int]], list[tuple[BaseGeometry, str]]]:
    """(cells with their merge count, skipped pieces with reasons)."""
    lim = spec.min_cell_fraction * full_m2
    big: list[tuple[BaseGeometry, int]] = [(p, 0) for p in pieces if p.area >= lim]
    small = sorted((p for p in pieces if p.area < lim), key=lambda p: -p.area)
    skipped: list[tuple[BaseGeometry, str]] = []
    pct = f"{100 * spec.min_cell_fraction:.0f} %"
    if spec.small_cells == "skip":
        return big, [(p, f"smaller than {pct} of a cell") for p in small]
    for p in small:
        best, best_len = -1, 1e-6
        for k, (q, _) in enumerate(big):
            if not p.intersects(q):
                continue
            shared = p.boundary.intersection(q.boundary).length
            if shared > best_len:
                best, best_len = k, shared
        if best < 0:
            skipped.append((p, f"smaller than {pct} of a cell with no neighbour to merge into"))
            continue
        q, n = big[best]
        merged = shapely.union(q, p)
        big[best] = (merged if len(polygon_parts(merged)) == 1 else q, n + 1)
        if len(polygon_parts(merged)) != 1:
            skipped.append((p, f"smaller than {pct} of a cell; touches its neighbour only at "
                               "a corner"))
    return big, skipped


def _zones(shape: FieldShape, spec: SamplingSpec, rng: np.random.Generator
           ) -> list[BaseGeometry]:
    """``count`` zones of equal area: the field turned by a drawn angle, cut recursively across
    its longer side at the area share each side needs (bisection on the cut's position)."""
    k = spec.count
    ha = shape.area_m2 / k / 1e4
    if spec.max_zone_ha > 0 and ha > spec.max_zone_ha:
        need = math.ceil(shape.area_m2 / 1e4 / spec.max_zone_ha)
        raise ConfigError(f"{k} equal zones of this {shape.area_m2 / 1e4:.2f} ha field are "
                          f"{ha:.2f} ha each, over max_zone_ha {spec.max_zone_ha:g} ha: "
                          f"count = {need} or more keeps every zone within it")
    if k == 1:
        return [shape.polygon]
    angle = float(rng.uniform(0.0, 180.0))
    c = shape.polygon.centroid

    def areal(g: BaseGeometry) -> BaseGeometry:  # the polygons of an overlay, lines dropped
        parts = polygon_parts(g)
        return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)

    def cut(poly: BaseGeometry, n: int) -> list[BaseGeometry]:
        if n == 1:
            return [poly]
        n1 = n // 2
        want = poly.area * n1 / n
        x0, y0, x1, y1 = shapely.affinity.rotate(poly, angle, origin=c).bounds
        across_x = (x1 - x0) >= (y1 - y0)
        lo, hi = (x0, x1) if across_x else (y0, y1)

        def side(t: float) -> BaseGeometry:  # the half-plane below t, in the turned frame
            box = (shapely.box(x0 - 1, y0 - 1, t, y1 + 1) if across_x
                   else shapely.box(x0 - 1, y0 - 1, x1 + 1, t))
            return shapely.affinity.rotate(box, -angle, origin=c)

        for _ in range(50):
            mid = (lo + hi) / 2.0
            if poly.intersection(side(mid)).area < want:
                lo = mid
            else:
                hi = mid
        half = side((lo + hi) / 2.0)
        return (cut(areal(poly.intersection(half)), n1)
                + cut(areal(poly.difference(half)), n - n1))

    out = cut(shape.polygon, k)
    full = shape.area_m2 / k
    worst = max(abs(z.area - full) / full for z in out)
    if worst > ZONE_AREA_TOLERANCE:  # a cut through a narrow neck can still miss it
        raise ConfigError(f"{k} zones of this field could not be made equal: one is "
                          f"{100 * worst:.0f} % off the equal {full / 1e4:.2f} ha (at most "
                          f"{100 * ZONE_AREA_TOLERANCE:.0f} %); change count or seed")
    return out


def _file_zones(shape: FieldShape, spec: SamplingSpec
                ) -> tuple[list[tuple[BaseGeometry, str]], list[tuple[BaseGeometry, str]]]:
    """The zones of ``spec.zone_polygons`` clipped to the field, and those left without
    field; two zones that overlap are an error naming both."""
    zs = spec.zone_polygons
    for (na, a), (nb, b) in itertools.combinations(zs, 2):
        shared = a.intersection(b).area
        if shared > 1e-3 * min(a.area, b.area):
            raise ConfigError(f"{spec.zones_file}: zones {na!r} and {nb!r} overlap "
                              f"({shared:.0f} m²): each spot of the field is in one zone")
    out, skipped = [], []
    for name, z in zs:
        piece = z.intersection(shape.polygon)
        if piece.is_empty or piece.area < 1.0:
            skipped.append((z, f"zone {name!r} lies outside the field"))
        else:
            out.append((piece, name))
    return out, skipped


# -- the plan ----------------------------------------------------------------------------------

def plan_sampling(shape: FieldShape, spec: SamplingSpec, *, margin_m: float,
                  home_ne: tuple[float, float] = (0.0, 0.0),
                  rng: np.random.Generator | None = None) -> SamplingPlan:
    """Cells, sample points and the tour of a field. ``rng`` draws the zones (required for
    ``zones``; the mission's ``sampling.seed`` makes one)."""
    region = shape.inset(margin_m)
    if region.is_empty:
        raise ConfigError(f"a margin of {margin_m} m leaves no room in the field")
    start = shape.clamp(*home_ne, margin_m)
    label_fmt = {"single": "S{}", "grid": "G{:03d}", "zones": "Z{:02d}"}[spec.scheme]
    polys: list[tuple[BaseGeometry, int, float]] = []  # polygon, merged count, fraction
    skipped_raw: list[tuple[BaseGeometry, str]] = []
    names: dict[int, str] = {}  # id() of a zone polygon -> its name in the zones file
    if spec.scheme == "single":
        full = shape.area_m2
        polys.append((shape.polygon, 0, 1.0))
    elif spec.scheme == "grid":
        full = spec.cell_m * spec.cell_m
        cells, skipped_raw = _merge_small(_grid_pieces(shape, spec.cell_m), full, spec)
        polys = [(p, n, p.area / full) for p, n in cells]
    elif spec.zone_polygons:
        zones, skipped_raw = _file_zones(shape, spec)
        if not zones:
            raise ConfigError(f"{spec.zones_file}: no zone overlaps the field")
        full = shape.area_m2 / len(zones)
        polys = [(p, 0, p.area / full) for p, _ in zones]
        names = {id(p): n for p, n in zones}
    else:
        if rng is None:
            raise ConfigError("zones need a numpy Generator (sampling.seed)")
        full = shape.area_m2 / spec.count
        polys = [(p, 0, p.area / full) for p in _zones(shape, spec, rng)]
    if len(polys) > MAX_CELLS:
        raise ConfigError(f"{len(polys)} cells; at most {MAX_CELLS} are planned (raise cell_m)")
    found: list[tuple[BaseGeometry, int, float, tuple[float, float]]] = []
    # sample points in the piece of the inset home is in: another piece (cut off by a
    # passage narrower than twice the margin) could not be flown to
    home_pt = Point(start[1], start[0])
    main = min(polygon_parts(region), key=lambda q: q.distance(home_pt), default=region)
    if spec.scheme == "zones":
        # a zone's point on the inset's very edge can fail the path's covers test by a
        # rounding and be skipped as unreachable: take it a little deeper. (Grid points keep
        # today's placement: the flown tracks near the margin were measured with it.)
        deep = main.buffer(-0.25)
        main = deep if not deep.is_empty else main
    for p, n, frac in polys:
        pt = start if spec.scheme == "single" else (_sample_point(p, main)
                                                    or _sample_point(p, region))
        if pt is None:
            skipped_raw.append((p, f"no point {margin_m} m inside the field"))
        else:
            found.append((p, n, frac, pt))
    if not found:
        raise ConfigError("no cell of the field has room for a sample inside the margin")
    if spec.scheme == "zones" and spec.min_separation_m > 0 and len(found) > 1:
        xy = np.asarray([pt for *_, pt in found])
        dd = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(dd, np.inf)
        if dd.min() < spec.min_separation_m:
            raise ConfigError(f"{spec.count} zones in this field put two samples "
                              f"{dd.min():.1f} m apart, under min_separation_m "
                              f"{spec.min_separation_m} m: lower count or min_separation_m")
    pts = [start] + [pt for *_, pt in found]
    dist, nxt, nodes = shape.path_graph(pts, margin_m)
    reach = np.flatnonzero(np.isfinite(dist[0]))  # nodes the tour can fly to
    for i in np.flatnonzero(~np.isfinite(dist[0])):  # the margin closes a narrow passage
        skipped_raw.append((found[int(i) - 1][0], f"not reachable from home {margin_m} m "
                            "inside the field (a passage narrower than twice the margin)"))
    if len(reach) < 2:
        raise ConfigError("no cell can be reached from home inside the margin")
    dist_r = dist[np.ix_(reach, reach)]
    if spec.scheme == "single":
        order = np.asarray([0, 1], dtype=np.intp)
    else:
        order = reach[two_opt(dist_r, nearest_neighbour_tour(dist_r))]
    cells_out = []
    for rank, idx in enumerate(order[1:], start=1):
        p, n, frac, (cn, ce) = found[int(idx) - 1]
        cells_out.append(Cell(id=rank, label=label_fmt.format(rank), north_m=cn, east_m=ce,
                              polygon=p, fraction=float(frac), merged=n,
                              zone=names.get(id(p), "")))
    seq = [int(i) for i in order] + [0]
    legs = tuple(tuple(trace_path(nxt, nodes, a, b)) if a != b else (pts[a], pts[b])
                 for a, b in itertools.pairwise(seq))
    skipped = tuple(SkippedCell(label=f"X{i:02d}", polygon=p, reason=r)
                    for i, (p, r) in enumerate(skipped_raw, start=1))
    home_dist = tuple(float(dist[int(i), 0]) for i in order[1:])
    return SamplingPlan(spec=spec, shape=shape, margin_m=margin_m, start_ne=start,
                        cells=tuple(cells_out), skipped=skipped, legs=legs, full_cell_m2=full,
                        home_dist_m=home_dist)
