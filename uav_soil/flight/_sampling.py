"""The sampling flight: a mission's ``[sampling]`` plan flown cell by cell, every sample recorded.

After the take-off (the single search's, :meth:`_Flight.take_off`) the agent visits the
:class:`~uav_soil.field.SamplingPlan`'s cells in tour order. Per cell: climb to the transit
height (the search's start height), fly the in-field path to the cell's sample point
(:meth:`~uav_soil.field.FieldShape.path`, the same visibility graph that made the plan's legs,
from wherever the last search ended), then search the cell with the mission's method, its
pattern fitted to the cell and setpoints kept inside it (:class:`FlightPlanner` with a
``cell``), at most ``max_steps_per_sample`` images, with the one search loop
(:meth:`_Flight.search`) and the one ``move_to``. Blobs sampled or given up are remembered
across cells in world pixels. On found the mission's ``on_found``: ``hover`` holds over the
sample for :data:`HOVER_S` (vehicle clock), ``rtl`` only marks it (a return home would end the
tour), ``land`` lands on it (:meth:`Vehicle.land_to_sample`: the disarm on the ground is
expected, any foreign mode still ends everything) and takes off again with the vehicle's own
phases.
A cell without soil within its budget is recorded ``not_found`` with the reason and the flight
goes on; after the last cell the agent's end action is RTL.

The cells are flown in battery sorties (:func:`~uav_soil.field.budget.split_sorties`, the
battery read in flight by :class:`~._sortie.BatteryGuard`), the sampler's time at each found
point by :mod:`._sampler`. The record (:class:`~uav_soil.records._samples.SampleLog`) is
rewritten after every cell, so a crash or a Ctrl-C keeps every sample taken so far.
"""


from __future__ import annotations

import datetime as dt
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.field.sampling import Cell, SamplingPlan
from uav_soil.flight._planner import FlightPlanner
from uav_soil.flight._route import in_field_path, split_path
from uav_soil.flight._sampler import (
    EndJob,
    hold,
    land_here,
    next_core,
    no_dwell,
    sampler_time,
    take_off_again,
    vehicle_latlon,
)
from uav_soil.flight._sortie import BatteryGuard, BatteryLow, ResumeState, SwapTimeout, wait_swap
from uav_soil.records._samples import SampleLog, SampleRecord
from uav_soil.vehicle._targets import Setpoint

if TYPE_CHECKING:
    from uav_soil.flight._flight import _Flight
    from uav_soil.mission._sim_world import SimWorld

__all__ = ["HOVER_S", "fly_sampling"]

HOVER_S = 3.0
"""``on_found = "hover"``: vehicle-clock seconds held over a sample before the next cell."""


def _utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


# -- the flight ----------------------------------------------------------------------------

async def _transit(flight: _Flight, field_pl: FlightPlanner, target_ne: tuple[float, float],
                   height_m: float) -> None:
    """Climb where the vehicle is, then fly the in-field path to ``target_ne`` at
    ``height_m``, in pieces short enough for one ``move_to`` each."""
    m, tel = flight.m, flight.v.tel
    flight.pl = field_pl  # transit is clamped to the field, not to a cell
    yaw = m.search.yaw_deg
    here = field_pl.clamp(Setpoint(tel.north_m, tel.east_m, -height_m, yaw))[0]
    await flight.move_to(here)
    path = in_field_path(m.area, (here.north_m, here.east_m), target_ne, flight.events.emit)
    for n, e in split_path(path, flight.piece_m):
        await flight.move_to(Setpoint(n, e, -height_m, yaw))


async def _search_cell(flight: _Flight, cell: Cell, budget: int, rng: np.random.Generator,
                       remembered: list[tuple[float, float]], height_m: float) -> bool:
    """One cell's search from its sample point; remembered blobs grow with this cell's."""
    m = flight.m
    pl = FlightPlanner(m, cell=cell, rng=rng, remembered_px=tuple(remembered))
    flight.pl = pl
    await flight.move_to(Setpoint(cell.north_m, cell.east_m, -height_m, m.search.yaw_deg))
    found = await flight.search(budget)
    known = set(remembered)
    remembered.extend(p for p in pl.policy.exhausted_blobs if p not in known)
    cap = flight.stats.last_capture
    if found and cap is not None:
        remembered.append(pl.grid.to_px(cap.north_m, cap.east_m))
    return found


def _not_found_record(flight: _Flight, cell: Cell, caps: list[dict[str, float]],
                      _world: SimWorld | None, height_m: float) -> SampleRecord:
    """A cell whose budget ran out: where its best image was, and why there is no sample."""
    m = flight.m
    best = max(caps, key=lambda c: c["soil_fraction"], default=None)
    text = (f"truncated: no image with > {100 * m.found.soil_fraction:.0f} % soil at level "
            f"<= {m.found.max_level} in {len(caps)} steps (sampling.max_steps_per_sample)")
    if best is not None:
        text += (f"; best {100 * best['soil_fraction']:.0f} % soil at level "
                 f"{best['level']:.0f}, {best['north_m']:.1f} m N {best['east_m']:.1f} m E")
    # no sample was taken: no sampled position (the record keeps the planned point only)
    return SampleRecord(
        id=cell.id, cell=cell.label, status="not_found", lat=None, lon=None,
        time_utc=_utc_now(), height_m=round(best["height_m"], 3) if best else height_m,
        soil_fraction=round(best["soil_fraction"], 4) if best else 0.0, steps=len(caps),
        in_soil=None, north_m=None, east_m=None, reason=text)


@dataclass
class _Job:
    """What a sampling flight carries from cell to cell and sortie to sortie."""

    log: SampleLog
    guard: BatteryGuard
    transit_h: float
    budget_steps: int
    rng: np.random.Generator
    remembered: list[tuple[float, float]]
    world: SimWorld | None
    sortie: int = 1
    sorties: list[dict[str, Any]] = field(default_factory=list)


async def _fly_cell(flight: _Flight, job: _Job, cell: Cell, field_pl: FlightPlanner) -> None:
    """Transit to a cell, search it, record it (and land on its sample); with
    ``cores_per_sample`` > 1 search again for each further core, at least
    ``core_spacing_m`` from the cores taken, one composite record. BatteryLow from a search
    leaves the cell without a final record."""
    m, log, world = flight.m, job.log, job.world
    flight.phase = f"to {cell.label}"
    flight.events.emit("cell_start", id=cell.id, cell=cell.label, north_m=cell.north_m,
                       east_m=cell.east_m, sortie=job.sortie)
    await _transit(flight, field_pl, (cell.north_m, cell.east_m), job.transit_h)
    first = len(flight.stats.captures)
    want = m.sampling.cores_per_sample
    action = {"hover": "hovered", "land": "landed", "rtl": "marked"}[m.on_found]
    taken: list[tuple[float, float]] = []  # the cores' found points, field frame
    points: list[str] = []  # and where each was taken, "lat lon"
    rec: SampleRecord | None = None
    why: str | None = None
    core_h = job.transit_h
    while len(taken) < want and why is None:
        flight.phase = f"cell {cell.label}" + (f" core {len(taken) + 1}" if want > 1 else "")
        job.guard.cell_id = cell.id
        try:
            if not taken:
                found = await _search_cell(flight, cell, job.budget_steps, job.rng,
                                           job.remembered, job.transit_h)
            else:
                found = await next_core(flight, cell, tuple(taken), core_h, job.budget_steps,
                                        job.rng, job.remembered)
        finally:
            job.guard.cell_id = 0
        cap, d = flight.stats.last_capture, flight.stats.last_decision
        if not (found and cap is not None and d is not None):
            break
        # The vehicle's own GLOBAL_POSITION_INT over the found point, not a conversion
        # through a frame that could differ from the autopilot's.
        lat, lon = vehicle_latlon(flight, cap.north_m, cap.east_m)
        core = SampleRecord(
            id=cell.id, cell=cell.label, status="found", lat=lat,
            lon=lon, time_utc=_utc_now(), height_m=round(cap.height_m, 3),
            soil_fraction=round(d.soil_fraction, 4),
            steps=len(flight.stats.captures) - first,
            in_soil=world.is_soil_ne(cap.north_m, cap.east_m) if world else None,
            north_m=round(cap.north_m, 3), east_m=round(cap.east_m, 3),
            reason=f"found; {m.on_found} started", sortie=job.sortie,
            cores=len(taken) + 1, core_points="; ".join(points))
        rec = core if rec is None else replace(rec, status="found", cores=core.cores,
                                               steps=core.steps, reason=core.reason)
        rec = log.add(rec)  # on disk before the on_found action: never lost
        if m.on_found == "hover":
            await hold(flight, m.sampler.dwell_s or HOVER_S)
            why = await sampler_time(flight, rec, no_dwell)
        elif m.on_found == "land":
            touchdown = await land_here(flight)
            lat, lon = touchdown
            if not taken:  # the composite's position is its first core's
                rec = replace(rec, lat=lat, lon=lon)
            why = await sampler_time(flight, rec, hold)
            await take_off_again(flight, job.transit_h)
        if not taken:
            core_h = cap.height_m
        taken.append((cap.north_m, cap.east_m))
        points.append(f"{lat:.7f} {lon:.7f}")
        rec = replace(rec, core_points="; ".join(points))
        flight.events.emit("core", cell=cell.label, core=len(taken), lat=lat, lon=lon,
                           north_m=cap.north_m, east_m=cap.east_m)
    if rec is None:
        rec = replace(_not_found_record(flight, cell, flight.stats.captures[first:], world,
                                        job.transit_h), sortie=job.sortie)
        rec = log.add(rec)
    else:
        of = (f"; {len(taken)} of {want} cores" + (
            "" if len(taken) == want or why else
            f" (no other soil spot {m.sampling.core_spacing_m:g} m from them within the "
            "budget)")) if want > 1 else ""
        if why is None:
            rec = replace(rec, status="sampled", reason=f"found; {action}{of}")
        else:
            rec = replace(rec, status="not_confirmed", reason=f"found; {action}{of}; {why}")
        rec = log.add(rec)
        if why is not None and m.sampler.on_timeout == "rtl":
            flight.events.emit("cell_end", **asdict(rec))
            raise EndJob(why)
    flight.events.emit("cell_end", **asdict(rec))


async def _fly_sortie(flight: _Flight, job: _Job, plan: SamplingPlan, ids: tuple[int, ...],
                      field_pl: FlightPlanner) -> list[int]:
    """The cells ``ids`` of one battery, in order, until the battery says go back; returns
    the cells recorded."""
    done: list[int] = []
    for cid in ids:
        cell = plan.cells[cid - 1]
        fits, left, need = job.guard.covers_cell(cid)
        if not fits:
            job.guard.early_returns += 1
            flight.events.emit("battery_return", sortie=job.sortie, before=cell.label,
                               left_s=left, needed_s=need,
                               battery_pct=flight.v.tel.battery_pct)
            break
        try:
            await _fly_cell(flight, job, cell, field_pl)
        except BatteryLow as exc:
            job.guard.early_returns += 1
            flight.events.emit("battery_return", sortie=job.sortie, during=cell.label,
                               reason=str(exc), battery_pct=flight.v.tel.battery_pct)
            break
        done.append(cid)
    return done


async def fly_sampling(flight: _Flight, plan: SamplingPlan, run_dir: Path,
                       world: SimWorld | None, *, resume: ResumeState | None = None,
                       confirm_swap: bool = True) -> str:
    """Fly the cells of ``plan`` (on resume, those without a final record) in battery
    sorties; ``sampled`` when at least one sample was taken, else ``not_found``;
    ``swap_timeout`` when a battery swap did not come. One battery: the vehicle is left
    at the last cell for the agent's RTL; several: each sortie, the last too, ends landed at
    the take-off point (``flight.landed``)."""
    from uav_soil.field.budget import split_sorties
    from uav_soil.plan import sampling_budget, worst_step_s

    m = flight.m
    field_pl = flight.pl
    budget = sampling_budget(m)
    done = resume.done if resume is not None else frozenset()
    todo = [c.id for c in plan.cells if c.id not in done]
    planned, unreachable = split_sorties(plan, budget, tuple(todo)) if todo else ((), ())
    if unreachable:  # refused before the flight; a resumed mission copy is checked again
        raise ConfigError(f"cells {[plan.cells[i - 1].label for i in unreachable]} cannot be "
                          "reached within one battery")
    multi = len(planned) > 1 or resume is not None
    await flight.take_off()
    v = flight.v
    assert v.frame is not None
    log = SampleLog(run_dir, plan, v.frame, world, mission=m,
                    records=resume.records if resume is not None else ())
    flight.sampling = log
    band = m.altitude
    job = _Job(log=log, guard=BatteryGuard(flight, plan, budget, worst_step_s(m)),
               transit_h=band.altitude(band.start_level),
               budget_steps=m.sampling.max_steps_per_sample or m.search.max_steps,
               rng=np.random.default_rng(m.search.seed),  # one stream for the whole flight
               remembered=[], world=world,
               sortie=(resume.last_sortie + 1) if resume is not None else 1)
    log.sorties = job.sorties
    v.link.add_listener(job.guard.on_message)
    flight.between_steps = job.guard.check_step
    status = ""
    try:
        first = True
        while todo:
            so, _ = split_sorties(plan, budget, tuple(todo))
            ids = so[0].cells
            if not first:
                flight.phase = "battery swap"
                swap = await wait_swap(flight, confirm=confirm_swap, sortie=job.sortie - 1)
                job.sorties[-1]["swap"] = swap
                await take_off_again(flight, job.transit_h)
            first = False
            flight.events.emit("sortie_start", sortie=job.sortie, cells=list(ids),
                               labels=[plan.cells[i - 1].label for i in ids],
                               worst_case_s=so[0].worst_case_s,
                               battery_pct=v.tel.battery_pct)
            flown = await _fly_sortie(flight, job, plan, ids, field_pl)
            todo = [i for i in todo if i not in flown]
            rec = {"sortie": job.sortie, "cells": flown, "planned": list(ids),
                   "battery_end_pct": None}
            job.sorties.append(rec)
            if not flown:  # a fresh battery that covers no cell: nothing more to gain
                flight.events.emit("sortie_empty", sortie=job.sortie,
                                   battery_pct=v.tel.battery_pct)
                todo = []
            if multi or todo:
                await _transit(flight, field_pl, plan.start_ne, job.transit_h)
                await land_here(flight)
                flight.landed = True
            rec["battery_end_pct"] = v.tel.battery_pct
            job.guard.left_s()
            flight.events.emit("sortie_end", **rec, battery_min_pct=job.guard.min_pct)
            job.sortie += 1
            if todo:
                flight.landed = None
    except EndJob as exc:
        flight.events.emit("job_ended", reason=str(exc))
    except SwapTimeout as exc:
        flight.events.emit("battery_swap_timeout", error=str(exc))
        flight.landed = True
        status = "swap_timeout"
    finally:
        flight.between_steps = None
        flight.pl = field_pl
        log.battery = {"min_pct": job.guard.min_pct if math.isfinite(job.guard.min_pct)
                       else None, "reserve_pct": 100.0 * m.vehicle.reserve_fraction,
                       "early_returns": job.guard.early_returns}
        log.close()
    if status:
        return status
    return "sampled" if any(r.status == "sampled" for r in log.records) else "not_found"
