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

The record (:class:`SampleLog`) is rewritten after every cell, each file replaced atomically,
so a crash or a Ctrl-C keeps every sample taken so far: ``samples.geojson``, ``samples.csv``,
``samples.kml`` (one point per visited cell) and ``cells.geojson`` (every cell with its
status: ``pending``, ``sampled``, ``not_found``, ``found`` (the flight ended during the on_found
action; the record is written before it), ``not_visited`` after an interruption, and the
plan's ``skipped`` pieces).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import json
import math
import os
import re
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.field.sampling import Cell, SamplingPlan
from uav_soil.field.writers import (
    GpxWaypoint,
    PointRecord,
    geometry_lonlat,
    points_kml,
    waypoints_gpx,
)
from uav_soil.flight._planner import FlightPlanner
from uav_soil.flight._route import in_field_path, split_path
from uav_soil.frames import LocalFrame
from uav_soil.vehicle._targets import Setpoint

if TYPE_CHECKING:
    from uav_soil.flight._flight import _Flight
    from uav_soil.mission._sim_world import SimWorld
from uav_soil.frames import GeoPoint

if TYPE_CHECKING:
    from uav_soil.flight._flight import _Flight
    from uav_soil.mission._mission import Mission
    from uav_soil.mission._sim_world import SimWorld

__all__ = ["COLUMNS", "FILES", "HOVER_S", "SampleLog", "SampleRecord", "fly_sampling",
           "job_date_of", "load_records", "sample_id"]

HOVER_S = 3.0
"""``on_found = "hover"``: vehicle-clock seconds held over a sample before the next cell."""
_HOVER_WALL_S = 60.0
"""Upper bound of that hold in wall seconds (a vehicle clock that does not advance)."""
COLUMNS = ("sample_id", "field", "farm", "crop", "operator", "date", "cell", "zone", "id",
           "status", "planned_lat", "planned_lon", "lat", "lon", "offset_m", "depth_cm",
           "cores", "time_utc", "steps", "soil_fraction", "camera_height_m", "in_soil",
           "planned_north_m", "planned_east_m", "north_m", "east_m", "notes")
"""The columns of ``samples.csv`` (and the properties of ``samples.geojson``), in order: one
row per cell of the plan (one bag), documented in docs/sampling.md. ``lat``/``lon`` (and
``north_m``/``east_m``, ``offset_m``) are the *sampled* point: empty for a cell whose sample
was not taken, which keeps only its planned point."""
FILES = ("samples.csv", "samples.geojson", "samples.kml", "samples.gpx", "cells.geojson")
"""The record's files in the run folder, each replaced atomically after every change."""


@dataclass(frozen=True, kw_only=True)
class SampleRecord:
    """One visited cell: where its sample was taken, or why none was. The flight fills in
    what it measured; :meth:`SampleLog.add` completes the rest from the plan and the mission
    (the id, the planned point, the offset, who and where)."""

    id: int
    """The cell's position in the tour (1-based)."""
    cell: str
    """The cell's label (``G003``, ``Z02``)."""
    status: str
    """``sampled``, ``not_found``, or ``found`` (soil found, the on_found action not
    completed: the flight ended during it)."""
    lat: float | None
    """WGS84 latitude of the sample, degrees: the vehicle's own GLOBAL_POSITION_INT over the
    found point (at touchdown for a landing); None when no sample was taken."""
    lon: float | None
    """WGS84 longitude, degrees; None when no sample was taken."""
    time_utc: str
    """When the record was made, ISO 8601 UTC."""
    height_m: float
    """Height above home of the camera at the capture, metres (not a depth: the column is
    ``camera_height_m``)."""
    soil_fraction: float
    """Soil share of the image (``not_found``: the best image of the cell)."""
    steps: int
    """Images taken in this cell."""
    in_soil: bool | None
    """Simulation only: the simulator's truth under the point (None on a real flight)."""
    north_m: float | None
    """Local position of the sample, metres north of home (None: not taken)."""
    east_m: float | None
    """Local position of the sample, metres east of home (None: not taken)."""
    reason: str
    """``found`` (with the on_found action), or why the cell has no sample (the ``notes``
    column)."""
    sample_id: str = ""
    """The bag's id, ``[sampling] sample_id`` filled in (``demo-farm-20261222-G003``)."""
    field: str = ""
    """``[mission] field``."""
    farm: str = ""
    """``[mission] farm``."""
    crop: str = ""
    """``[mission] crop``."""
    operator: str = ""
    """``[mission] operator`` or ``fly --operator``."""
    date: str = ""
    """The job's date (UTC, ISO ``2026-12-22``): the day it started, kept by a resume."""
    zone: str = ""
    """The management zone's name (a ``[sampling] zones`` file), else ''."""
    planned_lat: float | None = None
    """WGS84 latitude of the cell's planned point (where its search starts), degrees."""
    planned_lon: float | None = None
    """WGS84 longitude of the planned point, degrees."""
    planned_north_m: float | None = None
    """The planned point, metres north of home."""
    planned_east_m: float | None = None
    """The planned point, metres east of home."""
    offset_m: float | None = None
    """Horizontal distance from the planned point to the sampled one, metres (None: not
    taken)."""
    depth_cm: float | None = None
    """``[sampling] depth_cm``."""
    cores: int = 0
    """Soil cores in the bag (0 when no sample was taken)."""


def sample_id(pattern: str, *, field: str, farm: str, date: str, cell: str, zone: str) -> str:
    """A bag's id from the ``[sampling] sample_id`` pattern; each part is reduced to letters,
    digits, ``.``, ``_`` and ``-`` (a label, a file name and a LIMS field all take it) and the
    date is ``YYYYMMDD``."""
    def slug(text: str) -> str:
        out = re.sub(r"[^A-Za-z0-9._-]+", "-", text.strip()).strip("-")
        return out or "x"
    return pattern.format(field=slug(field), farm=slug(farm), date=date.replace("-", ""),
                          cell=slug(cell), zone=slug(zone or cell))


def job_date_of(run_dir: Path) -> str | None:
    """The job date a run folder's ``samples.csv`` holds (what a resume continues with),
    None when there is none."""
    try:
        with (run_dir / "samples.csv").open(newline="") as fh:
            for row in csv.DictReader(fh):
                if re.fullmatch(r"\d{4}-\d{2}-\d{2}", row.get("date") or ""):
                    return str(row["date"])
    except (OSError, csv.Error, UnicodeDecodeError):
        return None
    return None


def load_records(run_dir: Path) -> list[SampleRecord]:
    """The visited cells' records of a run folder's ``samples.geojson``, as written (what a
    resumed job continues with: pass them to :class:`SampleLog` as ``records``)."""
    try:
        feats = json.loads((run_dir / "samples.geojson").read_text())["features"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{run_dir}: no readable samples.geojson ({exc})") from exc
    names = {f.name for f in dataclasses.fields(SampleRecord)}
    out = []
    for f in feats:
        p = dict(f.get("properties") or {})
        if p.get("status") in ("pending", "not_visited", None):
            continue
        p["height_m"] = p.pop("camera_height_m", math.nan)
        p["reason"] = p.pop("notes", "")
        p.setdefault("in_soil", None)
        for k in ("height_m", "soil_fraction"):
            p[k] = math.nan if p.get(k) is None else p[k]
        try:
            out.append(SampleRecord(**{k: v for k, v in p.items() if k in names}))
        except TypeError as exc:
            raise ConfigError(f"{run_dir}/samples.geojson: a record without {exc}") from exc
    return out


class SampleLog:
    """The record of a sampling flight, on disk after every change. ``records``: those of
    the job so far (:func:`load_records`, a resume), kept as they are; ``job_date`` defaults
    to the run folder's, else today (UTC)."""

    def __init__(self, run_dir: Path, plan: SamplingPlan, frame: LocalFrame,
                 world: SimWorld | None, *, mission: Mission | None = None,
                 job_date: str | None = None, records: Sequence[SampleRecord] = ()) -> None:
        self.run_dir = run_dir
        self.plan = plan
        self.frame = frame
        self.world = world
        self.mission = mission
        self.job_date = job_date or job_date_of(run_dir) or dt.datetime.now(dt.UTC).date(
            ).isoformat()
        self._cells = {c.id: c for c in plan.cells}
        unknown = [r.cell for r in records if r.id not in self._cells]
        if unknown:
            raise ConfigError(f"records of cells the plan does not have: {unknown}")
        self.records: list[SampleRecord] = list(records)
        self.status: dict[int, str] = {c.id: "pending" for c in plan.cells}
        self.status.update({r.id: r.status for r in records})
        self.write()

    def add(self, rec: SampleRecord) -> SampleRecord:
        """Record a visited cell (completed, see :meth:`complete`); returns what was written."""
        rec = self.complete(rec)
        self.records.append(rec)
        self.status[rec.id] = rec.status
        self.write()
        return rec

    def replace_last(self, rec: SampleRecord) -> SampleRecord:
        """The last record, completed (its on_found action done)."""
        rec = self.complete(rec)
        self.records[-1] = rec
        self.status[rec.id] = rec.status
        self.write()
        return rec

    def close(self) -> None:
        """The flight is over: cells never reached are ``not_visited``."""
        for k, st in self.status.items():
            if st == "pending":
                self.status[k] = "not_visited"
        self.write()

    def complete(self, rec: SampleRecord) -> SampleRecord:
        """``rec`` with the id, the mission's names, the planned point and the offset; the
        sampled position is dropped when no sample was taken (``not_found``)."""
        base = self._row(self._cells[rec.id], rec.status)
        taken = rec.status in ("sampled", "found") and rec.lat is not None \
            and rec.lon is not None
        offset = None
        if taken:
            assert rec.lat is not None and rec.lon is not None
            n, e, _ = self.frame.to_ned(GeoPoint(rec.lat, rec.lon, self.frame.home.alt_m))
            offset = round(math.hypot(n - base.planned_north_m, e - base.planned_east_m), 2)
        return replace(
            rec, sample_id=base.sample_id, field=base.field, farm=base.farm, crop=base.crop,
            operator=base.operator, date=base.date, zone=base.zone,
            planned_lat=base.planned_lat, planned_lon=base.planned_lon,
            planned_north_m=base.planned_north_m, planned_east_m=base.planned_east_m,
            depth_cm=base.depth_cm, offset_m=offset,
            cores=(rec.cores or 1) if rec.status == "sampled" else 0,
            lat=rec.lat if taken else None, lon=rec.lon if taken else None,
            north_m=rec.north_m if taken else None, east_m=rec.east_m if taken else None)

    def _row(self, c: Cell, status: str) -> Any:
        """A record of cell ``c`` with only what the plan and the mission say."""
        m = self.mission
        name = (m.field_name or m.name) if m is not None else "field"
        pattern = m.sampling.sample_id if m is not None else "{field}-{date}-{cell}"
        g = self.frame.to_geodetic(c.north_m, c.east_m)
        return SampleRecord(
            id=c.id, cell=c.label, status=status, lat=None, lon=None, time_utc="",
            height_m=math.nan, soil_fraction=math.nan, steps=0, in_soil=None, north_m=None,
            east_m=None, reason="", zone=c.zone, date=self.job_date,
            sample_id=sample_id(pattern, field=name, farm=m.farm if m else "",
                                date=self.job_date, cell=c.label, zone=c.zone),
            field=name, farm=m.farm if m else "", crop=m.crop if m else "",
            operator=m.operator if m else "", planned_lat=round(g.lat_deg, 8),
            planned_lon=round(g.lon_deg, 8), planned_north_m=round(c.north_m, 3) + 0.0,
            planned_east_m=round(c.east_m, 3) + 0.0,  # + 0.0: never "-0.0" in the file
            depth_cm=m.sampling.depth_cm if m is not None else None)

    def counts(self) -> dict[str, Any]:
        """For ``summary.json``."""
        sts = list(self.status.values())
        return {"scheme": self.plan.spec.scheme, "cells": len(self.plan.cells),
                "sampled": sts.count("sampled"), "not_found": sts.count("not_found"),
                "found_action_not_done": sts.count("found"),
                "not_visited": sts.count("not_visited") + sts.count("pending"),
                "skipped": len(self.plan.skipped),
                "samples_in_soil": sum(1 for r in self.records
                                       if r.status == "sampled" and r.in_soil),
                "job_date": self.job_date, "files": list(FILES)}

    # -- files ---------------------------------------------------------------------------

    def rows(self) -> list[SampleRecord]:
        """One record per cell of the plan in tour order: the visited cells' records, the
        others with their planned point and status only."""
        by_id = {r.id: r for r in self.records}
        return [by_id.get(c.id) or self._row(c, self.status[c.id]) for c in self.plan.cells]

    def _columns(self) -> list[str]:
        return [c for c in COLUMNS if c != "in_soil" or self.world is not None]

    def _props(self, r: SampleRecord) -> dict[str, Any]:
        d = asdict(r)
        d["camera_height_m"] = d.pop("height_m")
        d["notes"] = d.pop("reason")
        if r.status not in ("sampled", "found", "not_found"):  # never visited
            d["time_utc"] = d["steps"] = d["soil_fraction"] = d["camera_height_m"] = None
        return {k: (None if isinstance(d.get(k), float) and not math.isfinite(d[k])
                    else d.get(k)) for k in self._columns()}

    def _samples_geojson(self) -> dict[str, Any]:
        feats = []
        for r in self.rows():
            geom = ({"type": "Point", "coordinates": [r.lon, r.lat]}
                    if r.lat is not None and r.lon is not None else None)  # not taken: none
            feats.append({"type": "Feature", "geometry": geom, "properties": self._props(r)})
        return {"type": "FeatureCollection", "features": feats}

    def _cells_geojson(self) -> dict[str, Any]:
        feats = []
        by_id = {r.id: r for r in self.records}
        for c in self.plan.cells:
            g = json.loads(_geojson(geometry_lonlat(c.polygon, self.frame)))
            r = by_id.get(c.id)
            feats.append({"type": "Feature", "geometry": g, "properties": {
                "id": c.id, "cell": c.label, "zone": c.zone or None,
                "status": self.status[c.id], "area_m2": round(c.area_m2, 1),
                "reason": r.reason if r else None,
                "sample_id": r.sample_id if r else None}})
        for s in self.plan.skipped:
            g = json.loads(_geojson(geometry_lonlat(s.polygon, self.frame)))
            feats.append({"type": "Feature", "geometry": g, "properties": {
                "id": None, "cell": s.label, "status": "skipped",
                "area_m2": round(float(s.polygon.area), 1), "reason": s.reason}})
        return {"type": "FeatureCollection", "features": feats}

    def _gpx(self) -> str:
        wpts = []
        for r in self.rows():
            assert r.planned_lat is not None and r.planned_lon is not None
            wpts.append(GpxWaypoint(lat_deg=r.planned_lat, lon_deg=r.planned_lon,
                                    name=f"{r.sample_id} planned", kind="planned",
                                    description=f"cell {r.cell}: {r.status}"))
            if r.lat is not None and r.lon is not None:
                wpts.append(GpxWaypoint(
                    lat_deg=r.lat, lon_deg=r.lon, name=r.sample_id, kind="sampled",
                    time_utc=r.time_utc, description=f"cell {r.cell}: {r.status}, "
                    f"{r.offset_m} m from the planned point"))
        return waypoints_gpx(wpts, name=f"samples {self.job_date}")

    def write(self) -> None:
        rows = self.rows()
        cols = self._columns()
        pts = [PointRecord(lat_deg=r.lat, lon_deg=r.lon, properties={
            "label": r.sample_id, **self._props(r)}) for r in rows
            if r.lat is not None and r.lon is not None]

        def csv_file(p: Path) -> None:
            with p.open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(cols)
                for r in rows:
                    props = self._props(r)
                    w.writerow(["" if props[c] is None else props[c] for c in cols])

        _atomic(self.run_dir / "samples.csv", csv_file)
        _atomic(self.run_dir / "samples.geojson", lambda p: p.write_text(
            json.dumps(self._samples_geojson(), indent=1) + "\n"))
        _atomic(self.run_dir / "samples.kml",
                lambda p: p.write_text(points_kml(pts, "samples", label="label")))
        _atomic(self.run_dir / "samples.gpx", lambda p: p.write_text(self._gpx()))
        _atomic(self.run_dir / "cells.geojson",
                lambda p: p.write_text(json.dumps(self._cells_geojson(), indent=1) + "\n"))


def _geojson(geom: Any) -> str:
    import shapely
    return str(shapely.to_geojson(shapely.orient_polygons(geom)))


def _atomic(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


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


async def _hold(flight: _Flight, seconds: float) -> None:
    """Hold the current target for ``seconds`` of the vehicle's clock (bounded in wall)."""
    tel, v = flight.v.tel, flight.v
    t0 = tel.time_boot_ms
    end = time.monotonic() + _HOVER_WALL_S
    while (tel.time_boot_ms - t0) & 0xFFFFFFFF < seconds * 1000.0 and time.monotonic() < end:
        await v.sleep(0.05)  # its guard raises on Ctrl-C, an abort or a takeover


def _vehicle_latlon(flight: _Flight, north_m: float, east_m: float) -> tuple[float, float]:
    """The vehicle's last GLOBAL_POSITION_INT; the field-frame point converted only when the
    vehicle has sent none (it always has once ready)."""
    tel = flight.v.tel
    if math.isfinite(tel.lat_deg) and math.isfinite(tel.lon_deg):
        return tel.lat_deg, tel.lon_deg
    frame = flight.v.frame
    assert frame is not None
    g = frame.to_geodetic(north_m, east_m)
    return g.lat_deg, g.lon_deg


async def _land_and_take_off(flight: _Flight, height_m: float) -> tuple[float, float]:
    """Land on the sample, then take off again to ``height_m`` with the vehicle's own
    phases (the authority's rules hold on the ground too). Returns the vehicle's lat/lon at
    touchdown (its GLOBAL_POSITION_INT once disarmed): where the sample was taken."""
    v, tel, timeout_s = flight.v, flight.v.tel, flight.m.vehicle.takeoff_timeout_s
    flight.phase = "landing"
    await v.land_to_sample(timeout_s)
    touchdown = _vehicle_latlon(flight, tel.north_m, tel.east_m)
    flight.phase = "takeoff"
    # As the first take-off: no target streams until airborne (arm_and_takeoff pauses the
    # stream; ArduCopter drops a GUIDED take-off for a target that arrives on the ground).
    here = flight.pl.clamp(Setpoint(tel.north_m, tel.east_m, -height_m,
                                    flight.m.search.yaw_deg))[0]
    await v.arm_and_takeoff(height_m, timeout_s)
    await v.start_setpoints(here)
    return touchdown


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


async def fly_sampling(flight: _Flight, plan: SamplingPlan, run_dir: Path,
                       world: SimWorld | None) -> str:
    """Fly every cell of ``plan``; ``sampled`` when at least one sample was taken, else
    ``not_found``. The vehicle is left at the last cell for the agent's RTL."""
    m = flight.m
    field_pl = flight.pl
    await flight.take_off()
    v = flight.v
    assert v.frame is not None
    log = SampleLog(run_dir, plan, v.frame, world, mission=m)
    flight.sampling = log
    band = m.altitude
    transit_h = band.altitude(band.start_level)
    budget = m.sampling.max_steps_per_sample or m.search.max_steps
    rng = np.random.default_rng(m.search.seed)  # one stream for the whole flight
    remembered: list[tuple[float, float]] = []
    try:
        for cell in plan.cells:
            flight.phase = f"to {cell.label}"
            flight.events.emit("cell_start", id=cell.id, cell=cell.label,
                               north_m=cell.north_m, east_m=cell.east_m)
            await _transit(flight, field_pl, (cell.north_m, cell.east_m), transit_h)
            flight.phase = f"cell {cell.label}"
            first = len(flight.stats.captures)
            found = await _search_cell(flight, cell, budget, rng, remembered, transit_h)
            caps = flight.stats.captures[first:]
            cap = flight.stats.last_capture
            if found and cap is not None:
                d = flight.stats.last_decision
                assert d is not None and d.found
                action = {"hover": "hovered", "land": "landed", "rtl": "marked"}[m.on_found]
                # The vehicle's own GLOBAL_POSITION_INT over the found point, not a conversion
                # through a frame that could differ from the autopilot's.
                lat, lon = _vehicle_latlon(flight, cap.north_m, cap.east_m)
                rec = SampleRecord(
                    id=cell.id, cell=cell.label, status="found", lat=lat,
                    lon=lon, time_utc=_utc_now(), height_m=round(cap.height_m, 3),
                    soil_fraction=round(d.soil_fraction, 4),
                    steps=len(caps),
                    in_soil=world.is_soil_ne(cap.north_m, cap.east_m) if world else None,
                    north_m=round(cap.north_m, 3), east_m=round(cap.east_m, 3),
                    reason=f"found; {m.on_found} started")
                log.add(rec)  # on disk before the on_found action: never lost
                if m.on_found == "hover":
                    await _hold(flight, HOVER_S)
                elif m.on_found == "land":
                    touchdown = await _land_and_take_off(flight, transit_h)
                    rec = replace(rec, lat=touchdown[0], lon=touchdown[1])
                rec = replace(rec, status="sampled", reason=f"found; {action}")
                log.replace_last(rec)
            else:
                rec = _not_found_record(flight, cell, caps, world, transit_h)
                log.add(rec)
            flight.events.emit("cell_end", **asdict(rec))
    finally:
        flight.pl = field_pl
        log.close()
    return "sampled" if any(r.status == "sampled" for r in log.records) else "not_found"
