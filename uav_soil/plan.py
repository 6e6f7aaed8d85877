"""``uav-soil plan MISSION``: the sampling plan of a mission, for review before any flight.

Writes ``plan.plan`` (QGroundControl), ``plan.geojson``, ``plan.kml``, ``plan.png`` and
``plan.json`` (the summary printed) into ``--out``. Also the bridge from a
:class:`~uav_soil.agent.Mission` to the field package: :func:`sampling_plan` and
:func:`sampling_budget` (the agent's sampling flight uses the same two).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_soil.errors import ConfigError

if TYPE_CHECKING:
    from uav_soil.field.budget import SamplingBudget
    from uav_soil.field.sampling import SamplingPlan
    from uav_soil.frames import LocalFrame
    from uav_soil.mission._mission import Mission

__all__ = ["register", "run", "sampling_budget", "sampling_plan", "worst_step_s"]


def sampling_plan(mission: Mission) -> SamplingPlan:
    """The cells, sample points and tour of a mission's ``[sampling]`` over its area; a
    protocol the field cannot hold is a MissionError naming the file and ``sampling``."""
    from uav_soil.errors import MissionError
    from uav_soil.field.sampling import plan_sampling

    s = mission.sampling
    try:
        return plan_sampling(mission.area.shape, s, margin_m=mission.area.geofence_margin_m,
                             rng=np.random.default_rng(s.seed))
    except MissionError:
        raise
    except ConfigError as exc:
        raise MissionError(mission.path, "sampling", str(exc)) from exc


def worst_step_s(mission: Mission) -> float:
    """Worst case of one search step: one footprint at h_max horizontally, one level
    vertically and a 1 s settle/photo allowance (as the agent's plan_summary counts it)."""
    band, sp = mission.altitude, mission.speeds
    dz = (band.h_max_m - band.h_min_m) / 10.0
    return (mission.camera.model.footprint_m(band.h_max_m) / sp.horizontal_m_s
            + dz / sp.vertical_m_s + 1.0)


def sampling_budget(mission: Mission) -> SamplingBudget:
    """The worst-case times of a sampling flight of this mission."""
    from uav_soil.field.budget import SamplingBudget

    band, v = mission.altitude, mission.speeds.vertical_m_s
    start_m = band.altitude(band.start_level)
    found_m = band.altitude(mission.found.max_level)
    steps = mission.sampling.max_steps_per_sample or mission.search.max_steps
    # on found: land to sample and climb back, or climb back to the start height (hover,
    # mark); then the next leg at the start height
    found_s = ((found_m + start_m) / v if mission.on_found == "land"
               else max(0.0, start_m - found_m) / v) + 1.0
    cores = mission.sampling.cores_per_sample  # each core its own search and landing
    return SamplingBudget(
        takeoff_s=start_m / v, search_s_per_cell=cores * steps * worst_step_s(mission),
        found_s_per_cell=cores * found_s, horizontal_m_s=mission.speeds.horizontal_m_s,
        landing_s=start_m / v,
        usable_s=mission.vehicle.endurance_s * (1.0 - mission.vehicle.reserve_fraction))


def _frame(mission: Mission) -> tuple[LocalFrame, str]:
    from uav_soil.frames import GeoPoint, LocalFrame

    if mission.home is not None:
        return LocalFrame(mission.home), "mission"
    s = mission.sim
    return LocalFrame(GeoPoint(s.home_lat_deg, s.home_lon_deg, s.home_alt_m)), "sim"


def summary(mission: Mission, plan: SamplingPlan) -> dict[str, Any]:
    """What ``plan`` prints: the field, the cells and the endurance check."""
    from uav_soil.field.budget import endurance_check

    shape = mission.area.shape
    check = endurance_check(plan, sampling_budget(mission))
    return {
        "mission": mission.name, "file": mission.path,
        "boundary": mission.area.boundary_path or None,
        "field": {"area_ha": shape.area_m2 / 1e4, "holes": len(shape.holes_ne),
                  "vertices": shape.vertex_count, "bounds_ne_m": list(shape.bounds_ne),
                  "margin_m": plan.margin_m},
        "sampling": {"scheme": plan.spec.scheme, "cell_m": plan.spec.cell_m
                     if plan.spec.scheme == "grid" else None,
                     "count": plan.spec.count if plan.spec.scheme == "zones" else None,
                     "max_steps_per_sample": plan.spec.max_steps_per_sample
                     or mission.search.max_steps},
        "cells": [{"id": c.id, "label": c.label, "north_m": c.north_m, "east_m": c.east_m,
                   "area_m2": c.area_m2, "fraction": c.fraction, "merged": c.merged,
                   "zone": c.zone or None}
                  for c in plan.cells],
        "skipped": [{"label": s.label, "reason": s.reason, "area_m2": float(s.polygon.area)}
                    for s in plan.skipped],
        "endurance": check,
        "limits_max_sorties": mission.vehicle.max_sorties,
        "boundary_notes": list(mission.area.boundary_notes),
    }


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plan", help="write a mission's sampling plan for review (QGroundControl, KML, ...)",
        description="Plan the cells, sample points and tour of a mission's [sampling] over "
        "its field and write plan.plan (QGroundControl), plan.geojson, plan.kml, plan.png and "
        "plan.json into --out. Flies nothing. See docs/sampling.md.")
    p.add_argument("mission", metavar="MISSION",
                   help="mission TOML file, or the name of a shipped one (`uav-soil missions` "
                   "lists them)")
    p.add_argument("--out", type=Path, default=Path("runs/plan"),
                   help="output directory (default runs/plan)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="firmware type written in plan.plan (default px4)")
    p.add_argument("--json", action="store_true", help="print plan.json to stdout")
    p.add_argument("--basemap", default=None, metavar="FILE",
                   help="draw plan.png over this georeferenced image (GeoTIFF, or PNG/JPEG "
                        "with a world file), placed by lat/lon from the mission's home")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_soil.field.figure import plot_plan
    from uav_soil.field.geometry import fence_rings
    from uav_soil.field.writers import plan_geojson, plan_kml, qgc_plan, write_json
    from uav_soil.mission._mission import load_mission
    from uav_soil.shipped import resolve_mission
    from uav_soil.vehicle.flavours import named

    mission = load_mission(resolve_mission(args.mission))
    plan = sampling_plan(mission)
    frame, home_from = _frame(mission)
    limit = named(args.autopilot).fence_vertex_limit
    try:  # the fence the autopilot takes: the field simplified to its vertex limit
        rings = fence_rings(mission.area.shape, margin_m=mission.area.geofence_margin_m,
                            max_vertices=limit)
        fence_doc: dict[str, Any] = {
            "autopilot": args.autopilot, "limit": limit, "vertices": rings.vertex_count,
            "field_vertices": mission.area.shape.vertex_count,
            "simplified": rings.tolerance_m > 0, "tolerance_m": rings.tolerance_m,
            "outside_field_m": rings.outside_field_m}
    except ConfigError as exc:
        rings = None
        fence_doc = {"autopilot": args.autopilot, "limit": limit, "error": str(exc),
                     "field_vertices": mission.area.shape.vertex_count, "simplified": False}
    under = None
    if getattr(args, "basemap", None):
        from uav_soil.field.basemap import load_basemap, place
        under = place(load_basemap(args.basemap), frame)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create it: {exc.strerror or exc}") from exc
    band = mission.altitude
    write_json(out / "plan.plan", qgc_plan(
        plan, frame, height_m=band.altitude(band.start_level),
        hover_speed_m_s=mission.speeds.horizontal_m_s,
        firmware_type=12 if args.autopilot == "px4" else 3, fence=rings))
    write_json(out / "plan.geojson", plan_geojson(plan, frame))
    (out / "plan.kml").write_text(plan_kml(plan, frame, mission.name))
    doc = summary(mission, plan)
    sorties = [s["cells"] for s in doc["endurance"]["sorties"]]
    plot_plan(plan, out / "plan.png", title=f"{mission.name}: {plan.spec.scheme}, "
              f"{len(plan.cells)} cells, {len(plan.skipped)} skipped, {len(sorties)} "
              f"batter{'y' if len(sorties) == 1 else 'ies'}", basemap=under,
              fence=rings if fence_doc["simplified"] else None, sorties=sorties)
    doc["fence"] = fence_doc
    doc["limits"] = _limits(mission, doc["endurance"])
    doc["home"] = {"lat_deg": frame.home.lat_deg, "lon_deg": frame.home.lon_deg,
                   "alt_m": frame.home.alt_m, "from": home_from}
    write_json(out / "plan.json", doc)
    try:
        if args.json:
            print(json.dumps(doc, indent=1))
        else:
            _print(doc, out)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader went away (| head); the files are written
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    if doc["limits"]:
        for why in doc["limits"]:
            print(f"uav-soil plan: cannot be done under the mission's limits: {why}",
                  file=sys.stderr)
        return 2
    return 0


def _limits(mission: Mission, e: dict[str, Any]) -> list[str]:
    """Why the job cannot be flown under the mission's limits ([] when it can)."""
    out = []
    if e["out_of_reach"]:
        cells = e["out_of_reach"]
        out.append(f"{len(cells)} cells ({', '.join(cells[:8])}{' ...' if len(cells) > 8 else ''}"
                   f") cannot be reached and sampled within one battery ({e['usable_s']:.0f} s "
                   "usable): raise [vehicle] endurance_s, lower max_steps_per_sample, or take "
                   "off nearer")
    need, most = e["batteries"], mission.vehicle.max_sorties
    if need > most:
        out.append(f"the tour needs {need} sorties (batteries of {e['usable_s']:.0f} s usable), "
                   f"over [vehicle] max_sorties = {most}")
    return out


def _print(doc: dict[str, Any], out: Path) -> None:
    f, s, e = doc["field"], doc["sampling"], doc["endurance"]
    what = (f"grid of {s['cell_m']:g} m cells" if s["scheme"] == "grid" else
            f"{s['count']} zones" if s["scheme"] == "zones" else "one search")
    fit = ("fits one battery" if e["fits_endurance"] else
           f"over one battery: {e['cells_that_fit']} of {e['cells']} cells fit one")
    lines = [
        f"mission      {doc['mission']}  ({doc['file']})",
        f"field        {f['area_ha']:.2f} ha, {f['vertices']} vertices, {f['holes']} holes, "
        f"margin {f['margin_m']:g} m" + (f"  ({doc['boundary']})" if doc["boundary"] else ""),
        f"home         {doc['home']['lat_deg']:.7f}, {doc['home']['lon_deg']:.7f}, "
        f"{doc['home']['alt_m']:.1f} m"
        + ("" if doc["home"]["from"] == "mission" else
           "  (the mission gives none: the [sim] home places the files)"),
        f"sampling     {what}: {e['cells']} samples, {e['skipped']} skipped; at most "
        f"{s['max_steps_per_sample']} steps per sample",
        f"tour         {e['tour_length_m']:.0f} m inside the field ({e['transit_s']:.0f} s)",
        f"worst case   {e['worst_case_time_s']:.0f} s "
        f"({e['search_s_per_cell']:.0f} s search + {e['found_s_per_cell']:.0f} s on found "
        f"per cell); usable {e['usable_s']:.0f} s -> {fit}",
    ]
    n = e["batteries"]
    lines.append(f"batteries    {n} sortie{'s' if n != 1 else ''}, each from the take-off point "
                 f"and back within the usable endurance; at most {doc['limits_max_sorties']}")
    lines += [f"sortie {so['number']:<5} {len(so['labels'])} cells {so['labels'][0]}"
              + (f"..{so['labels'][-1]}" if len(so["labels"]) > 1 else "")
              + f", {so['length_m']:.0f} m, worst case {so['worst_case_s']:.0f} s"
              for so in e["sorties"]]
    if e["out_of_reach"]:
        lines.append(f"OUT OF REACH {len(e['out_of_reach'])} cells no battery reaches "
                     f"(alone over the usable endurance): {', '.join(e['out_of_reach'])}")
    lines += [f"skipped      {sk['label']}: {sk['reason']} ({sk['area_m2']:.0f} m²)"
              for sk in doc["skipped"]]
    lines += [f"note         {n}" for n in doc["boundary_notes"]]
    fd = doc["fence"]
    label = {"px4": "PX4", "ardupilot": "ArduPilot"}[fd["autopilot"]]
    if "error" in fd:
        lines.append(f"WARNING      the fence cannot be made for {label} (limit {fd['limit']} "
                     f"vertices): {fd['error']}")
    elif fd["simplified"]:
        lines.append(f"WARNING      the field's {fd['field_vertices']} vertices are over "
                     f"{label}'s fence limit of {fd['limit']}: the fence (plan.plan, "
                     f"--upload-fence) is simplified to {fd['vertices']} vertices, up to "
                     f"{fd['outside_field_m']:.1f} m outside the field (dashed in plan.png)")
    lines.append(f"wrote        {out}/plan.plan, plan.geojson, plan.kml, plan.png, plan.json")
    print("\n".join(lines))
