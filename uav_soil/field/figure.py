"""``plan.png``: the field, its holes, the cells, the skipped pieces, the sample points and
the tour (a colour per battery sortie when there are several), east to the right and north
up, in metres from home."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from shapely import Polygon
from shapely.geometry.base import BaseGeometry

from uav_soil.field.geometry import polygon_parts
from uav_soil.field.sampling import SamplingPlan

__all__ = ["plot_plan"]


def _patch(poly: Polygon, **kw: object) -> PathPatch:
    verts, codes = [], []
    for ring in (poly.exterior, *poly.interiors):
        xy = list(ring.coords)
        verts += xy
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(xy) - 2) + [MplPath.CLOSEPOLY]
    return PathPatch(MplPath(verts, codes), **kw)


def _add(ax: Axes, geom: BaseGeometry, **kw: object) -> None:
    for p in polygon_parts(geom):
        ax.add_patch(_patch(p, **kw))


_SORTIE_COLOURS = ("#c0392b", "#1f77b4", "#8e44ad", "#e67e22", "#16a085", "#2c3e50",
                   "#d35400", "#7f8c8d")


def _sortie_path(plan: SamplingPlan, cells: Sequence[int]) -> list[tuple[float, float]]:
    """The in-field polyline of one sortie: take-off point, its cells by the plan's legs
    (or the shortest in-field path where cells were left out between them), and back."""
    pts = [plan.start_ne]
    ends = [plan.start_ne, *[(plan.cells[i - 1].north_m, plan.cells[i - 1].east_m)
                             for i in cells], plan.start_ne]
    prev = 0
    for k, (a, b) in enumerate(itertools.pairwise(ends)):
        i = cells[k] if k < len(cells) else None
        if i is not None and i == prev + 1 and prev > 0:
            pts += list(plan.leg(i)[1:])
        else:
            pts += plan.shape.path(a, b, plan.margin_m)[1:]
        prev = i or 0
    return pts


def plot_plan(plan: SamplingPlan, path: str | Path, *, title: str = "",
              basemap: Any = None, fence: Any = None,
              sorties: Sequence[Sequence[int]] | None = None) -> None:
    """Draw the plan to a PNG, over ``basemap`` (a placed basemap of the mission view:
    ``image_bgra``, ``east_min_m``, ``north_max_m``, ``width_m``, ``height_m``) if given;
    ``fence`` (:class:`~uav_soil.field.geometry.FenceRings`): the simplified fence, dashed.
    With ``sorties`` (cell ids per battery) of more than one, each is drawn in its colour
    from the take-off point and back."""
    fig = Figure(figsize=(8, 8), dpi=110)
    ax = fig.add_subplot()
    if basemap is not None:
        b = basemap
        ax.imshow(b.image_bgra[:, :, [2, 1, 0, 3]], zorder=0, interpolation="bilinear",
                  extent=(b.east_min_m, b.east_min_m + b.width_m,
                          b.north_max_m - b.height_m, b.north_max_m))
    _add(ax, plan.shape.polygon, fc="none" if basemap is not None else "#d8f0d0",
         ec="#2a7a2a", lw=1.5, zorder=1)
    for h in plan.shape.polygon.interiors:
        ax.add_patch(_patch(Polygon(h), fc="#9cc7f0", ec="#1f5fa0", lw=1.0, zorder=2))
    for c in plan.cells:
        _add(ax, c.polygon, fc="none", ec="#b08a00", lw=0.8, zorder=3)
        ax.annotate(c.label, (c.east_m, c.north_m), fontsize=6, ha="left", va="bottom",
                    xytext=(2, 2), textcoords="offset points", zorder=6)
    for s in plan.skipped:
        _add(ax, s.polygon, fc="#bbbbbb", ec="#777777", lw=0.6, hatch="//", zorder=3)
    if fence is not None:
        for k, ring in enumerate((fence.inclusion_ne, *fence.exclusions_ne)):
            ne = [*ring, ring[0]]
            ax.plot([e for _, e in ne], [n for n, _ in ne], "--", color="#6a1b9a", lw=1.0,
                    zorder=4, label=f"fence, {fence.vertex_count} vertices" if k == 0 else None)
    if sorties is not None and len(sorties) > 1:
        for k, ids in enumerate(sorties):
            col = _SORTIE_COLOURS[k % len(_SORTIE_COLOURS)]
            pts = _sortie_path(plan, ids)
            ax.plot([e for _, e in pts], [n for n, _ in pts], "-", color=col, lw=1.0,
                    zorder=4, label=f"sortie {k + 1}: {len(ids)} cells")
            ax.plot([plan.cells[i - 1].east_m for i in ids],
                    [plan.cells[i - 1].north_m for i in ids], "o", color=col, ms=3.5, zorder=5)
            for i in ids:
                _add(ax, plan.cells[i - 1].polygon, fc=col, alpha=0.12, lw=0, zorder=2)
    else:
        pts = [plan.legs[0][0]] + [p for leg in plan.legs for p in leg[1:]]
        ax.plot([e for _, e in pts], [n for n, _ in pts], "-", color="#c0392b", lw=1.0,
                zorder=4, label=f"tour {plan.tour_length_m:.0f} m")
        ax.plot([c.east_m for c in plan.cells], [c.north_m for c in plan.cells], "o",
                color="#c0392b", ms=3.5, zorder=5, label=f"{len(plan.cells)} samples")
    ax.plot([plan.start_ne[1]], [plan.start_ne[0]], "k^", ms=7, zorder=6, label="home")
    n0, n1, e0, e1 = plan.shape.bounds_ne
    pad = 0.04 * max(n1 - n0, e1 - e0)
    ax.set_xlim(e0 - pad, e1 + pad)
    ax.set_ylim(n0 - pad, n1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("east of home (m)")
    ax.set_ylabel("north of home (m)")
    ax.set_title(title or f"{plan.spec.scheme}: {len(plan.cells)} cells, "
                 f"{len(plan.skipped)} skipped, {plan.shape.area_m2 / 1e4:.2f} ha")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    fig.savefig(path)
