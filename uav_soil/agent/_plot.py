"""trajectory.png: the track and the scans over the soil map (simulation) or over the captured
footprints (real flights). Axes are east (x) and north (y) in metres around home."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Polygon

from uav_soil.agent._events import TrackWriter
from uav_soil.agent._mission import Mission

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


def plot_trajectory(path: Path, mission: Mission, track: TrackWriter,
                    captures: list[dict[str, float]], summary: dict[str, Any],
                    sim_context: dict[str, Any] | None) -> None:
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    a = mission.area
    world = (sim_context or {}).get("world")
    if world is not None:
        m = world.soil.mask
        cx, cy = world.soil.center_px
        r = world.res_m
        extent = (-cx * r - r / 2, (m.shape[1] - cx) * r - r / 2,
                  -(m.shape[0] - cy) * r + r / 2, cy * r + r / 2)
        ax.imshow(m, cmap="copper", extent=extent, origin="upper", alpha=0.75,
                  interpolation="nearest")
    if a.polygon_ne:
        ax.add_patch(Polygon([(e, n) for n, e in a.polygon_ne], fill=False, ec="k", lw=1.2,
                             label="area"))
    else:
        ax.add_patch(Polygon([(a.east_min_m, a.north_min_m), (a.east_max_m, a.north_min_m),
                              (a.east_max_m, a.north_max_m), (a.east_min_m, a.north_max_m)],
                             fill=False, ec="k", lw=1.2, label="area"))
    cam = mission.camera.model
    for i, c in enumerate(captures):
        if not all(math.isfinite(c[k]) for k in ("north_m", "east_m", "height_m")):
            continue
        yaw = c["yaw_deg"] if math.isfinite(c["yaw_deg"]) else 0.0
        ax.add_patch(Polygon(_footprint(c["north_m"], c["east_m"],
                                        cam.footprint_m(max(c["height_m"], 0.0)), yaw),
                             fill=world is None, fc="tab:green", alpha=0.25 if world is None
                             else 0.6, ec="tab:cyan", lw=0.6,
                             label="scans" if i == 0 else None))
    rows = [(n, e) for n, e, _ in track.rows if math.isfinite(n) and math.isfinite(e)]
    if rows:
        ax.plot([e for _, e in rows], [n for n, _ in rows], "-", color="tab:blue", lw=1.0,
                label="track")
    ax.plot([0], [0], "k^", ms=8, label="home")
    found = summary.get("found")
    if found:
        ax.plot([found["east_m"]], [found["north_m"]], "r*", ms=16, label="found")
    ax.set_xlabel("east of home [m]")
    ax.set_ylabel("north of home [m]")
    ax.set_aspect("equal")
    pad = 2.0
    ax.set_xlim(a.east_min_m - pad, a.east_max_m + pad)
    ax.set_ylim(a.north_min_m - pad, a.north_max_m + pad)
    ax.set_title(f"{mission.name}: {summary.get('status')} in {summary.get('steps')} steps, "
                 f"{summary.get('distance_m', 0.0):.0f} m", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
