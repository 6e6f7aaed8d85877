"""The sampling protocol in the pure core: ``uav-soil experiment --scheme grid --cell-px N``.

Per trial, a *field*: the trial's soil map (the campaign's generator and map stream) and a
concave field with a pond drawn on it (:func:`uav_soil.field.synthetic.make_field`, about 60 %
of the map, from a child of the map stream). The field is cut into a grid of ``N`` px cells
(:func:`uav_soil.field.plan_sampling`: clipped, small pieces merged, the in-field tour), and in
every cell each method × theta runs one search from the cell's sample point, with its
pattern fitted to the cell, on the map masked to that cell (soil outside the cell is not a
sample of it; leaving the cell's box ends the search as out of bounds), with at most
``--max-steps`` steps. Every episode of a cell uses the same observation and policy streams
(common random numbers), spawned per cell from the trial's.

Per method × theta the summary gives the share of cells sampled (found) with a Wilson 95 %
interval, the mean steps and search distance per sample, and the tour (transit) per cell.
Distances are map pixels; height counts as the footprint side, as in the campaign.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import shapely

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import trial_streams
from uav_soil.campaign.summary import Z95, wilson
from uav_soil.errors import ConfigError
from uav_soil.field import FieldShape, polygon_parts
from uav_soil.field.cellsearch import cell_waypoints, fitted_patterns
from uav_soil.field.sampling import SamplingPlan, SamplingSpec, plan_sampling
from uav_soil.field.synthetic import make_field
from uav_soil.search.episode import Episode, EpisodeConfig
from uav_soil.search.policy import HeuristicConfig, MethodSpec, SearchPolicy
from uav_soil.world.soilmap import MapConfig, SoilMap, generate_map
from uav_soil.world.visibility import VisibilityModel

__all__ = ["SAMPLING_COLUMNS", "field_plan", "run_sampling", "run_sampling_cli",
           "summarize_sampling", "write_sampling"]

SAMPLING_COLUMNS = ("trial", "seed", "method", "theta", "cell", "cell_fraction", "status",
                    "steps", "distance", "transit")
Row = dict[str, Any]


def field_plan(world: SoilMap, rng: np.random.Generator, cell_px: int) -> SamplingPlan:
    """The trial's field on its map (north = up the rows, east = along the columns, in px,
    home at the map's centre pixel) and its grid of ``cell_px`` cells."""
    cx, cy = world.center_px
    w, h = world.width_px, world.height_px
    shape = make_field(rng, area_m2=0.6 * w * h, vertices=60, holes=1, hole_fraction=0.03)
    box = shapely.box(-cx + 1, -(h - 1 - cy) + 1, (w - 1 - cx) - 1, cy - 1)
    parts = polygon_parts(shape.polygon.intersection(box))
    field = FieldShape(max(parts, key=lambda p: p.area))
    if not field.contains(0.0, 0.0):
        raise ConfigError("the synthetic field does not contain the map centre")
    return plan_sampling(field, SamplingSpec(scheme="grid", cell_m=float(cell_px),
                                             min_cell_fraction=0.25), margin_m=1.0)


def _cell_world(world: SoilMap, cell_poly: Any) -> tuple[SoilMap, tuple[int, int], Any]:
    """The map cropped to the cell's box with soil outside the cell removed; the crop's
    origin (col, row); the cell polygon in crop pixels (x col, y row)."""
    cx, cy = world.center_px
    px = shapely.transform(cell_poly, lambda xy: np.c_[cx + xy[:, 0], cy - xy[:, 1]])
    x0, y0, x1, y1 = px.bounds
    c0, r0 = max(0, int(math.floor(x0))), max(0, int(math.floor(y0)))
    c1, r1 = min(world.width_px, int(math.ceil(x1)) + 1), min(world.height_px,
                                                              int(math.ceil(y1)) + 1)
    local = shapely.affinity.translate(px, -c0, -r0)
    keep = np.zeros((r1 - r0, c1 - c0), np.uint8)
    for p in polygon_parts(local):
        cv2.fillPoly(keep, [np.round(np.asarray(p.exterior.coords)).astype(np.int32)], 255)
        for hole in p.interiors:
            cv2.fillPoly(keep, [np.round(np.asarray(hole.coords)).astype(np.int32)], 0)
    mask = cv2.bitwise_and(np.ascontiguousarray(world.mask[r0:r1, c0:c1]), keep)
    return SoilMap(mask, world.resolution_m_px), (c0, r0), local


def _search(world: SoilMap, spec: MethodSpec, cfg: EpisodeConfig, heuristic: HeuristicConfig,
            start: tuple[float, float], cell_px_poly: Any, obs_rng: np.random.Generator,
            policy_rng: np.random.Generator) -> tuple[str, int, float]:
    bounds = (0.0, 0.0, float(world.width_px - 1), float(world.height_px - 1))
    fitted = fitted_patterns(start, bounds, spacing=float(cfg.footprint.image_px))
    wps = cell_waypoints(spec.pattern, fitted, start, bounds, cell_px_poly)
    policy = SearchPolicy(spec, center=start, bounds=bounds, footprint=cfg.footprint,
                          heuristic=heuristic, waypoints=wps)
    ep = Episode(world, cfg, obs_rng, start=start)
    obs = ep.last_observation
    while ep.status == "running":
        obs = ep.step(policy.act(obs, policy_rng))
    return ep.status, ep.steps, ep.distance_px


def run_field(cfg: CampaignConfig, trial: int, cell_px: int) -> list[Row]:
    """Every cell × method × theta of one trial's field."""
    streams = trial_streams(cfg.seed, trial)
    world = generate_map(np.random.default_rng(streams.map),
                         config=MapConfig(generator=cfg.generator))
    plan = field_plan(world, np.random.default_rng(streams.map.spawn(1)[0]), cell_px)
    transit = plan.tour_length_m / max(1, len(plan.cells))
    specs = [MethodSpec.parse(m) for m in cfg.methods]
    obs_seeds = streams.observation.spawn(len(plan.cells))
    pol_seeds = streams.policy.spawn(len(plan.cells))
    rows: list[Row] = []
    for k, cell in enumerate(plan.cells):
        cworld, (c0, r0), local = _cell_world(world, cell.polygon)
        cx, cy = world.center_px
        start = (cx + cell.east_m - c0, cy - cell.north_m - r0)
        for theta in cfg.thetas:
            ecfg = EpisodeConfig(max_steps=cfg.max_steps,
                                 visibility=VisibilityModel.preset(cfg.visibility, theta))
            heur = HeuristicConfig(theta=theta, on_sighting=cfg.on_sighting,
                                   f_means=cfg.f_means)
            for spec in specs:
                status, steps, dist = _search(
                    cworld, spec, ecfg, heur, start, local,
                    np.random.default_rng(obs_seeds[k]), np.random.default_rng(pol_seeds[k]))
                rows.append({"trial": trial, "seed": f"{cfg.seed}/{trial}", "method": spec.name,
                             "theta": theta, "cell": cell.label,
                             "cell_fraction": round(cell.fraction, 4), "status": status,
                             "steps": steps, "distance": dist, "transit": transit})
    return rows


def _run_field_json(cfg_json: dict[str, Any], trial: int, cell_px: int) -> list[Row]:
    return run_field(CampaignConfig.from_json(cfg_json), trial, cell_px)


def run_sampling(cfg: CampaignConfig, cell_px: int, *, workers: int = 1,
                 progress: Callable[[int], object] | None = None) -> list[Row]:
    """All trials' fields, in trial order whatever the worker count (a field is the unit
    of work; ``workers`` > 1 runs them in forkserver processes)."""
    if cell_px < 25:
        raise ConfigError(f"--cell-px must be >= 25 (one image footprint), got {cell_px}")
    trials = cfg.trial_indices
    results: list[list[Row]] = []
    if workers <= 1 or len(trials) <= 1:
        for t in trials:
            results.append(run_field(cfg, t, cell_px))
            if progress is not None:
                progress(1)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = multiprocessing.get_context("forkserver")  # see runner: no fork after OpenCV
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futs = [pool.submit(_run_field_json, cfg.to_json(), t, cell_px) for t in trials]
            for f in futs:
                results.append(f.result())
                if progress is not None:
                    progress(1)
    return [r for rs in results for r in rs]


def summarize_sampling(rows: list[Row]) -> dict[str, Any]:
    """Per method × theta: cells, share sampled (Wilson 95 %), steps and distance per sample,
    transit per cell, and the mean over fields of each field's share sampled."""
    groups: dict[tuple[str, float], list[Row]] = {}
    for r in rows:
        groups.setdefault((r["method"], r["theta"]), []).append(r)
    out = []
    for (method, theta), rs in groups.items():
        found = [r for r in rs if r["status"] == "found"]
        lo, hi = wilson(len(found), len(rs))
        per_field: dict[int, list[bool]] = {}
        for r in rs:
            per_field.setdefault(r["trial"], []).append(r["status"] == "found")
        out.append({
            "method": method, "theta": theta, "fields": len(per_field), "cells": len(rs),
            "sampled": len(found), "share_sampled": len(found) / len(rs),
            "share_sampled_ci95": [lo, hi],
            "mean_field_share": float(np.mean([np.mean(v) for v in per_field.values()])),
            "steps_per_sample": float(np.mean([r["steps"] for r in found])) if found else None,
            "distance_per_sample_px": (float(np.mean([r["distance"] for r in found]))
                                       if found else None),
            "steps_per_cell": float(np.mean([r["steps"] for r in rs])),
            "transit_per_cell_px": float(np.mean([r["transit"] for r in rs])),
        })
    return {"groups": out, "paired": _paired(rows)}


def _paired(rows: list[Row], ours: str = "ours+lissajous") -> list[dict[str, Any]]:
    """Ours against every other method on the same cells: the difference in the share of
    cells sampled, with a 95 % interval over fields (each field's difference is one value,
    so cells of a field are not taken as independent)."""
    by: dict[tuple[str, float, int, str], bool] = {
        (r["method"], r["theta"], r["trial"], r["cell"]): r["status"] == "found" for r in rows}
    methods = sorted({r["method"] for r in rows})
    thetas = sorted({r["theta"] for r in rows}, reverse=True)
    out: list[dict[str, Any]] = []
    if ours not in methods:
        return out
    for theta in thetas:
        for other in (m for m in methods if m != ours):
            per_field: dict[int, list[float]] = {}
            for (m, t, trial, cell), found in by.items():
                if m == ours and t == theta and (other, t, trial, cell) in by:
                    per_field.setdefault(trial, []).append(
                        float(found) - float(by[(other, t, trial, cell)]))
            diffs = np.asarray([np.mean(v) for v in per_field.values()])
            if len(diffs) == 0:
                continue
            d = float(diffs.mean())
            half = (Z95 * float(diffs.std(ddof=1)) / math.sqrt(len(diffs))
                    if len(diffs) > 1 else math.nan)
            out.append({"theta": theta, "ours": ours, "other": other, "fields": len(diffs),
                        "diff_share_sampled": d, "diff_ci95": [d - half, d + half]})
    return out


def write_sampling(out: Path, rows: list[Row], summary: dict[str, Any], cell_px: int) -> None:
    """``sampling.csv``, ``sampling.json`` and ``sampling.md`` in ``out``."""
    with (out / "sampling.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=SAMPLING_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    (out / "sampling.json").write_text(json.dumps({"cell_px": cell_px, **summary}, indent=1)
                                       + "\n")
    lines = [f"# Grid sampling, {cell_px} px cells", "",
             "| method | θ | fields | cells | sampled | 95 % CI | steps/sample | "
             "distance/sample (px) | transit/cell (px) |", "|---|---|---|---|---|---|---|---|---|"]
    for g in summary["groups"]:
        lo, hi = g["share_sampled_ci95"]
        fmt = (lambda v: "–" if v is None else f"{v:.1f}")  # noqa: E731
        lines.append(f"| {g['method']} | {g['theta']} | {g['fields']} | {g['cells']} | "
                     f"{100 * g['share_sampled']:.1f} % | {100 * lo:.1f}–{100 * hi:.1f} % | "
                     f"{fmt(g['steps_per_sample'])} | {fmt(g['distance_per_sample_px'])} | "
                     f"{g['transit_per_cell_px']:.0f} |")
    if summary.get("paired"):
        lines += ["", "Ours against each method on the same cells (difference in cells sampled, "
                  "95 % interval over fields):", "", "| θ | against | fields | difference | "
                  "95 % CI |", "|---|---|---|---|---|"]
        for pr in summary["paired"]:
            lo, hi = pr["diff_ci95"]
            lines.append(f"| {pr['theta']} | {pr['other']} | {pr['fields']} | "
                         f"{100 * pr['diff_share_sampled']:+.1f} pp | "
                         f"{100 * lo:+.1f} to {100 * hi:+.1f} pp |")
    (out / "sampling.md").write_text("\n".join(lines) + "\n")


def run_sampling_cli(cfg: CampaignConfig, cell_px: int, out: Path, *, quiet: bool,
                     workers: int = 1) -> int:
    """``experiment --scheme grid``: run, write the files, print the table."""
    import sys
    import time

    t0 = time.perf_counter()
    rows = run_sampling(cfg, cell_px, workers=workers)
    summary = summarize_sampling(rows)
    summary["wall_s"] = time.perf_counter() - t0
    write_sampling(out, rows, summary, cell_px)
    if not quiet:
        print((out / "sampling.md").read_text(), end="")
        print(f"{len(rows)} cell searches over {len(cfg.trial_indices)} fields in "
              f"{summary['wall_s']:.1f} s ({workers} workers) -> {out}", file=sys.stderr)
    return 0
