"""trajectory.png: the track and the scans over the soil map (simulation) or over the captured
footprints (real flights). Axes are east (x) and north (y) in metres around home; a second
panel zooms on the flown region when it is small against the area. A sampling flight adds
its cells, outlined in the colour of their outcome and labelled, and the samples taken."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon, Rectangle

from uav_soil._style import FOUND, HOME, NOT_SOIL, SCAN, TRACK, soil_cmap, soil_legend_handles
from uav_soil.mission._mission import Mission
from uav_soil.records._events import TrackWriter

TAKEOFF = "#ff9f1c"
"""The vehicle's own take-off point, where it is not the field's planned one."""

__all__ = ["plot_trajectory"]


def _footprint(north: float, east: float, side: float, yaw_deg: float) -> list[tuple[float, float]]:
    """Corners (east, north) of a nadir footprint whose top points along ``yaw_deg``."""
    h = side / 2.0
    psi = math.radians(yaw_deg)
    c, s = math.cos(psi), math.sin(psi)
    pts = []
    for fwd, right in ((h, -h), (h, h), (-h, h), (-h, -h)):
        n = north + fwd * c - right * s
        e = east + fwd * s + right * c
        pts.append((e, n))
    return pts


ZOOM_BELOW = 0.4
"""Zoom panel when the flown region is narrower than this share of the area's side."""
MIN_ZOOM_M = 6.0
"""Smallest side of the zoomed view, metres."""


def _flown_box(points: list[tuple[float, float]], pad: float) -> tuple[float, float, float,
                                                                         float]:
    """A square (east_min, east_max, north_min, north_max) around ``points`` plus ``pad``."""
    es = [e for e, _ in points]
    ns = [n for _, n in points]
    ce, cn = (min(es) + max(es)) / 2, (min(ns) + max(ns)) / 2
    half = max(max(es) - min(es), max(ns) - min(ns), MIN_ZOOM_M) / 2 + pad
    return ce - half, ce + half, cn - half, cn + half


CELL_OUTCOMES = {
    "sampled": ("#009E73", "-", "cell sampled"),
    "found": ("#E69F00", "-", "cell: soil found, sample not taken"),
    "not_found": ("#D55E00", "-", "cell: no soil found"),
    "not_confirmed": ("#CC79A7", "-", "cell: sample not confirmed"),
    "not_visited": ("#bbbbbb", "--", "cell not visited"),
    "skipped": ("#bbbbbb", ":", "piece skipped (too small)"),
}
"""A cell's outline by outcome (SampleLog's status): colour, line style, legend text."""
SAMPLE = "#ffffff"
"""A sample point (a black-edged circle)."""


def _outcome(status: str) -> tuple[str, str, str]:
    return CELL_OUTCOMES.get(status, CELL_OUTCOMES["not_visited"])  # pending: not visited


def _draw_cells(ax: Any, sampling: Any, lw: float, inset_m: float) -> None:
    """The cells (x east, y north), their labels, and the samples taken. Each outline is
    drawn ``inset_m`` inside its cell, so that neighbours' outlines stay apart; the cells
    sampled first, the others over them."""
    from shapely.geometry import Point

    plan = sampling.plan
    pieces = [(c.polygon, c.label, sampling.status.get(c.id, "not_visited"))
              for c in plan.cells]
    pieces += [(s.polygon, s.label, "skipped") for s in plan.skipped]
    pieces.sort(key=lambda piece: piece[2] != "sampled")  # stable: the tour's order within
    for geom, label, status in pieces:
        colour, ls, _ = _outcome(status)
        shown = geom.buffer(-inset_m, join_style="mitre")
        if shown.is_empty:
            shown = geom
        for poly in getattr(shown, "geoms", (shown,)):
            for ring in (poly.exterior, *poly.interiors):
                xs, ys = ring.xy
                ax.plot(xs, ys, ls=ls, color=colour, lw=1.8 * lw, solid_joinstyle="miter")
        # the label in the cell's top left corner, clear of the sample in its middle
        x0, _, _, y1 = shown.bounds
        at = Point(x0 + 6 * inset_m, y1 - 4 * inset_m)
        if not shown.contains(at):
            at = shown.representative_point()
        ax.text(at.x, at.y, label, ha="left", va="top", fontsize=7, color="white",
                bbox={"boxstyle": "round,pad=0.2", "fc": colour, "ec": "none", "alpha": 0.85})
    done = [r for r in sampling.records if r.status == "sampled"]
    if done:
        ax.plot([r.east_m for r in done], [r.north_m for r in done], "o", ms=6, mfc=SAMPLE,
                mec="k", mew=1.2, zorder=5)


def _draw(ax: Any, mission: Mission, world: Any, scans: list[list[tuple[float, float]]],
          rows: list[tuple[float, float]], found: dict[str, float] | None, lw: float,
          sampling: Any = None, takeoff_ne: tuple[float, float] | None = None) -> None:
    a = mission.area
    if world is not None:
        m = world.soil.mask
        cx, cy = world.soil.center_px
        r = world.res_m
        extent = (-cx * r - r / 2, (m.shape[1] - cx) * r - r / 2,
                  -(m.shape[0] - cy) * r + r / 2, cy * r + r / 2)
        ax.imshow(m, cmap=soil_cmap(), vmin=0, vmax=255, extent=extent, origin="upper",
                  interpolation="nearest")
    corners = ([(e, n) for n, e in a.polygon_ne] if a.polygon_ne else
               [(a.east_min_m, a.north_min_m), (a.east_max_m, a.north_min_m),
                (a.east_max_m, a.north_max_m), (a.east_min_m, a.north_max_m)])
    for ring in (corners, *([(e, n) for n, e in hole] for hole in a.holes_ne)):
        ax.add_patch(Polygon(ring, fill=False, ec="k" if world is None else "w", lw=1.2,
                             ls="--"))
    for poly in scans:
        ax.add_patch(Polygon(poly, fill=world is None, fc="tab:green", alpha=0.25 if world
                             is None else 0.9, ec="tab:green" if world is None else SCAN,
                             lw=0.6 * lw))
    if sampling is not None:
        side_m = max(a.east_max_m - a.east_min_m, a.north_max_m - a.north_min_m)
        _draw_cells(ax, sampling, lw, inset_m=0.006 * side_m)
    if rows:
        ax.plot([e for e, _ in rows], [n for _, n in rows], "-", color=TRACK, lw=1.4 * lw)
    ax.plot([0], [0], "^", ms=9, mfc=HOME, mec="k", mew=1.2)
    if takeoff_ne is not None:
        ax.plot([takeoff_ne[1]], [takeoff_ne[0]], "s", ms=8, mfc=TAKEOFF, mec="k", mew=1.2)
    if found:
        ax.plot([found["east_m"]], [found["north_m"]], "*", ms=18, mfc=FOUND, mec="k",
                mew=1.0)
    ax.set_aspect("equal")


def plot_trajectory(path: Path, mission: Mission, track: TrackWriter,
                    captures: list[dict[str, float]], summary: dict[str, Any],
                    sim_context: dict[str, Any] | None, sampling: Any = None) -> None:
    """Write trajectory.png: the whole area, and beside it a zoom on the flown region when
    that is small against the area; soil / not soil in the colours of demo.png.
    ``sampling``: a sampling flight's SampleLog (its plan, each cell's outcome, the
    samples), drawn over the map."""
    a = mission.area
    world = (sim_context or {}).get("world")
    cam = mission.camera.model
    scans = []
    for c in captures:
        if not all(math.isfinite(c[k]) for k in ("north_m", "east_m", "height_m")):
            continue
        yaw = c["yaw_deg"] if math.isfinite(c["yaw_deg"]) else 0.0
        scans.append(_footprint(c["north_m"], c["east_m"],
                                cam.footprint_m(max(c["height_m"], 0.0)), yaw))
    rows = [(e, n) for n, e, _ in track.rows if math.isfinite(n) and math.isfinite(e)]
    found = summary.get("found") or None
    tp = summary.get("takeoff_point") or {}
    takeoff_ne = None  # drawn where the vehicle's home is not the field's planned take-off
    if tp and math.hypot(tp["north_m"], tp["east_m"]) > 1.0:
        takeoff_ne = (float(tp["north_m"]), float(tp["east_m"]))
    points = rows + [p for poly in scans for p in poly] + [(0.0, 0.0)]
    side = max(a.east_max_m - a.east_min_m, a.north_max_m - a.north_min_m)
    box = _flown_box(points, pad=1.0)
    zoom = box[1] - box[0] < ZOOM_BELOW * side
    fig, axes = plt.subplots(1, 2 if zoom else 1, figsize=(12 if zoom else 7, 6.6), dpi=100,
                             squeeze=False)
    full = axes[0][0]
    _draw(full, mission, world, scans, rows, found, lw=0.7 if zoom else 1.0,
          sampling=sampling, takeoff_ne=takeoff_ne)
    pad = 2.0
    tn, te = takeoff_ne or (0.0, 0.0)
    full.set_xlim(min(a.east_min_m, te) - pad, max(a.east_max_m, te) + pad)
    full.set_ylim(min(a.north_min_m, tn) - pad, max(a.north_max_m, tn) + pad)
    full.set_title("whole area" if zoom else "", fontsize=10)
    if zoom:
        e0, e1, n0, n1 = box
        full.add_patch(Rectangle((e0, n0), e1 - e0, n1 - n0, fill=False, ec=FOUND, lw=1.5))
        z = axes[0][1]
        _draw(z, mission, world, scans, rows, found, lw=1.6, sampling=sampling,
              takeoff_ne=takeoff_ne)
        z.set_xlim(e0, e1)
        z.set_ylim(n0, n1)
        z.set_title(f"flown region ({e1 - e0:.0f} m × {n1 - n0:.0f} m, red box)", fontsize=10)
        for sp in z.spines.values():
            sp.set_edgecolor(FOUND)
            sp.set_linewidth(1.5)
    for ax in axes[0]:
        ax.set_xlabel("east of [area] home [m]")
    full.set_ylabel("north of [area] home [m]")
    handles = [
        *(soil_legend_handles() if world is not None else []),
        Line2D([], [], color=TRACK, lw=2, label="track"),
        Patch(fc=NOT_SOIL if world is not None else "tab:green",
              ec=SCAN if world is not None else "tab:green", label="scans (footprints)"),
        Line2D([], [], ls="", marker="^", ms=9, mfc=HOME, mec="k", label="[area] home"),
        *([Line2D([], [], ls="", marker="s", ms=8, mfc=TAKEOFF, mec="k",
                  label="take-off (vehicle home)")] if takeoff_ne is not None else []),
        Patch(fc="none", ec="k" if world is None else "0.5", ls="--",
              label="area (and its holes)" if a.holes_ne else "area"),
    ]
    if found:
        handles.append(Line2D([], [], ls="", marker="*", ms=14, mfc=FOUND, mec="k",
                              label="found"))
    title = (f"{mission.name}: {summary.get('status')} in {summary.get('steps')} steps, "
             f"{summary.get('distance_m', 0.0):.1f} m flown")
    if sampling is not None:
        shown = {_outcome(st) for st in sampling.status.values()}
        if sampling.plan.skipped:
            shown.add(CELL_OUTCOMES["skipped"])
        for colour, ls, text in CELL_OUTCOMES.values():
            if (colour, ls, text) in shown:
                handles.append(Line2D([], [], color=colour, ls=ls, lw=2, label=text))
        if any(r.status == "sampled" for r in sampling.records):
            handles.append(Line2D([], [], ls="", marker="o", ms=6, mfc=SAMPLE, mec="k",
                                  label="sample"))
        n = sampling.counts()
        title = (f"{mission.name}: {n['sampled']} of {n['cells']} cells sampled"
                 + "".join(f", {n[k]} {text}" for k, text in (
                     ("not_found", "without soil found"), ("found_action_not_done",
                                                          "found but not sampled"),
                     ("not_visited", "not visited")) if n[k])
                 + f"; {summary.get('steps')} steps, {summary.get('distance_m', 0.0):.0f} m "
                 "flown")
    # a sampling flight's cell outcomes have longer texts: three columns
    ncol = (3 if sampling is not None
            else len(handles) if zoom else math.ceil(len(handles) / 2))
    legend_rows = math.ceil(len(handles) / ncol)
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, {1: 0.07, 2: 0.1}.get(legend_rows, 0.035 * legend_rows + 0.03),
                           1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
