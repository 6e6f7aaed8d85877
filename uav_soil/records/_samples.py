"""The record of a sampling flight: one row per cell of the plan (one bag), always on disk.

:class:`SampleLog` is rewritten after every cell, each file replaced atomically, so a crash or
a Ctrl-C keeps every sample taken so far: ``samples.csv``, ``samples.geojson``,
``samples.kml``, ``samples.gpx`` (the planned and the sampled points) and ``cells.geojson``
(every cell with its status: ``pending``, ``sampled``, ``not_found``, ``not_confirmed`` (the
sampler's command or confirmation said no or timed out), ``found`` (the flight ended during
the on_found action; the record is written before it), ``not_visited`` after an
interruption, and the plan's ``skipped`` pieces). :func:`load_records` reads a run folder's
records back, for a resume that continues them (the columns: docs/sampling.md).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uav_soil.errors import ConfigError
from uav_soil.field.sampling import Cell, SamplingPlan
from uav_soil.field.writers import (
    GpxWaypoint,
    PointRecord,
    geometry_lonlat,
    points_kml,
    waypoints_gpx,
)
from uav_soil.frames import GeoPoint, LocalFrame

if TYPE_CHECKING:
    from uav_soil.mission._mission import Mission
    from uav_soil.mission._sim_world import SimWorld

__all__ = ["COLUMNS", "FILES", "TAKEN", "SampleLog", "SampleRecord", "job_date_of",
           "load_records", "sample_id"]

COLUMNS = ("sample_id", "field", "farm", "crop", "operator", "date", "cell", "zone", "id",
           "status", "planned_lat", "planned_lon", "lat", "lon", "offset_m", "depth_cm",
           "cores", "core_points", "sortie", "time_utc", "steps", "soil_fraction",
           "camera_height_m", "in_soil", "planned_north_m", "planned_east_m", "north_m", "east_m",
           "notes")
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
    """``sampled``, ``not_found``, ``found`` (soil found, the on_found action not
    completed: the flight ended during it), or ``not_confirmed`` (the sampler's command or
    confirmation said no or timed out; flown again on resume)."""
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
    """Soil cores in the bag (``[sampling] cores_per_sample`` landings make one composite;
    0 when no sample was taken)."""
    core_points: str = ""
    """Where each core was taken, ``lat lon`` (degrees) separated by ``; ``."""
    sortie: int = 1
    """The battery sortie that visited the cell (numbering goes on across resumes)."""


TAKEN = ("sampled", "found", "not_confirmed")
"""The statuses of a cell where soil was found and sampling began: the record keeps where."""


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
        raise ConfigError(f"{run_dir}: samples.geojson cannot be read ({exc})") from exc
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
        """Every record, in the order first written; a resumed run's come first, as they
        were."""
        self.sorties: list[dict[str, Any]] | None = None
        """Each sortie flown: its cells, its battery at the end and the swap after it."""
        self.battery: dict[str, Any] | None = None
        """The battery over the flight: lowest charge read while armed, the reserve."""
        self.status: dict[int, str] = {c.id: "pending" for c in plan.cells}
        self.status.update({r.id: r.status for r in records})
        self.write()

    def add(self, rec: SampleRecord) -> SampleRecord:
        """Record a visited cell (completed, see :meth:`complete`); returns what was written.
        A cell recorded before (its on_found action never ended, then flown again on
        resume, or a composite's next core) keeps its place: one row per cell."""
        rec = self.complete(rec)
        at = next((k for k, r in enumerate(self.records) if r.id == rec.id), None)
        if at is None:
            self.records.append(rec)
        else:
            self.records[at] = rec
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
        taken = rec.status in TAKEN and rec.lat is not None and rec.lon is not None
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
            cores=(rec.cores or 1) if rec.status in TAKEN else 0,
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
                "not_confirmed": sts.count("not_confirmed"),
                "found_action_not_done": sts.count("found"),
                "not_visited": sts.count("not_visited") + sts.count("pending"),
                "skipped": len(self.plan.skipped),
                "samples_in_soil": sum(1 for r in self.records
                                       if r.status == "sampled" and r.in_soil),
                "sorties": self.sorties, "battery": self.battery,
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
        if r.status not in (*TAKEN, "not_found"):  # never visited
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
