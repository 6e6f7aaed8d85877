"""The mission view's state: built from the agent's event records and telemetry samples.

One model for the live server and the replay: :meth:`ViewState.apply` takes the messages the
page gets (``{"type": "ev", "rec": …}`` for an ``EventLog`` record, ``{"type": "tel", …}`` for a
telemetry sample), so a page that joins late gets :meth:`ViewState.snapshot` and then the same
messages as everyone else. ``GET /api/state`` is :meth:`ViewState.api_state`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uav_soil.mission._mission import Mission

__all__ = ["CELL_STATUSES", "ViewState", "cells_info", "mission_info"]

CELL_STATUSES = ("pending", "flying", "found", "sampled", "not_found", "not_visited",
                 "skipped")
"""A cell's status on the page: the sampling record's (``cells.geojson``) and ``flying``
while the vehicle is on its way to or searching the cell."""

_TRACK_MAX = 20_000
"""Track points kept for late joiners (then every other point is dropped)."""
_LOG_MAX = 300
"""Event records kept for late joiners."""
_QUIET = frozenset({"clamped"})
"""Events too frequent to be worth a log line of their own (they still count)."""


def _polygons(area: Any, name: str) -> list[list[list[float]]]:
    """``area.<name>`` as a list of polygons of [north, east] (absent fields: none)."""
    raw = getattr(area, name, ()) or ()
    out: list[list[list[float]]] = []
    for poly in raw:
        pts = [[float(p[0]), float(p[1])] for p in poly]
        if len(pts) >= 3:
            out.append(pts)
    return out


def _rings(geom: Any) -> list[list[list[float]]]:
    """The exterior ring(s) of a shapely (Multi)Polygon (x east, y north) as [north, east]."""
    parts = getattr(geom, "geoms", None) or [geom]
    return [[[round(float(y), 3), round(float(x), 3)] for x, y in p.exterior.coords]
            for p in parts if not p.is_empty]


def cells_info(plan: Any) -> list[dict[str, Any]]:
    """A sampling plan's cells (in tour order) and skipped pieces, as the page draws them:
    ``rings`` in [north, east] of the plan's own frame, the sample point, the status."""
    out = [{"id": c.id, "label": c.label, "north_m": c.north_m, "east_m": c.east_m,
            "rings": _rings(c.polygon), "status": "pending"} for c in plan.cells]
    out += [{"id": None, "label": s.label, "rings": _rings(s.polygon), "status": "skipped",
             "reason": s.reason} for s in plan.skipped]
    return out


def mission_info(mission: Mission) -> dict[str, Any]:
    """What the page draws of a mission: the area (box, polygon, holes), the camera (for
    footprints) and the search limits. A sampling flight's cells come with the plan the
    agent flies (``ViewState.cells``)."""
    a = mission.area
    boundary = [[float(n), float(e)] for n, e in a.polygon_ne]
    if len(boundary) < 3:
        boundary = [[a.north_min_m, a.east_min_m], [a.north_max_m, a.east_min_m],
                    [a.north_max_m, a.east_max_m], [a.north_min_m, a.east_max_m]]
    return {
        "name": mission.name, "method": mission.search.spec.name,
        "max_steps": mission.search.max_steps,
        "scheme": mission.sampling.scheme,
        "max_steps_per_sample": mission.sampling.max_steps_per_sample
        or mission.search.max_steps,
        "area": {"north_min_m": a.north_min_m, "north_max_m": a.north_max_m,
                 "east_min_m": a.east_min_m, "east_max_m": a.east_max_m,
                 "boundary": boundary,
                 "holes": _polygons(a, "holes_ne")},
        "hfov_deg": mission.camera.hfov_deg,
        "h_min_m": mission.altitude.h_min_m, "h_max_m": mission.altitude.h_max_m,
        "found_soil_fraction": mission.found.soil_fraction,
        "on_found": mission.on_found,
    }


@dataclass(frozen=True, slots=True)
class Sample:
    """A found soil sample."""

    north_m: float
    """Metres north of home."""
    east_m: float
    """Metres east of home."""
    soil_fraction: float
    """Share of soil in the image that found it."""
    step: int
    """The step that found it."""
    lat: float | None = None
    """Latitude, degrees (when home is known)."""
    lon: float | None = None
    """Longitude, degrees (when home is known)."""
    label: str = ""
    """Its id in the records: the cell's label (``G002``) on a sampling flight, else
    ``S1``, ``S2``..."""
    cell: int | None = None
    """The cell's position in the tour (a sampling flight)."""


def _num(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


class ViewState:
    """Everything the page shows, kept up to date by :meth:`apply`."""

    def __init__(self, mission: dict[str, Any] | None, *, mode: str = "live") -> None:
        self.mission = mission
        self.mode = mode
        self.tel: dict[str, Any] = {}
        self.phase = "connecting"
        self.step = 0
        self.soil_fraction: float | None = None
        self.status: str | None = None
        """How the flight ended (the ``end`` event), None while it flies."""
        self.scans: list[list[Any]] = []
        """[north, east, height, yaw, soil_fraction, step, found, image index] per step."""
        self.samples: list[Sample] = []
        self.track: list[list[float]] = []
        self.log: deque[dict[str, Any]] = deque(maxlen=_LOG_MAX)
        self.events = 0
        self.sim: dict[str, Any] | None = None
        self.soilmap: dict[str, Any] | None = None
        """Where the true soil map image lies (simulation only)."""
        self.basemap: dict[str, Any] | None = None
        """Where the operator's basemap image lies (``--basemap``)."""
        self.cells: list[dict[str, Any]] = []
        """A sampling flight's cells (:func:`cells_info`), their status kept up to date."""
        self.cell: dict[str, Any] | None = None
        """The cell being flown to or searched (None between cells and on a single search)."""
        self.cell_step0 = 0
        """The step count when the current cell started (its steps are counted from it)."""
        self.sortie = 1
        """The battery sortie (1 until a flight reports another)."""
        self.exit_code: int | None = None
        """The agent's exit code (the ``end`` event)."""
        self.home: dict[str, Any] | None = None
        """The vehicle's home (the ``home`` event): the local frame's geodetic origin."""

    def apply(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if isinstance(msg.get("cells"), list):
            self.cells = [dict(c) for c in msg["cells"]]
        if isinstance(msg.get("basemap"), dict):
            self.basemap = msg["basemap"]
        if kind == "tel":
            self._tel(msg)
        elif kind == "ev":
            self._event(msg["rec"])

    def _cell(self, cell_id: Any) -> dict[str, Any] | None:
        return next((c for c in self.cells if c["id"] is not None and c["id"] == cell_id),
                    None)

    def _tel(self, msg: dict[str, Any]) -> None:
        self.tel = msg
        if self.status is None:  # the last samples after the end keep its phase
            self.phase = str(msg.get("phase", self.phase))
        n, e = _num(msg.get("north_m")), _num(msg.get("east_m"))
        if math.isfinite(n) and math.isfinite(e):
            last = self.track[-1] if self.track else None
            if last is None or math.hypot(n - last[1], e - last[2]) > 0.05:
                self.track.append([_num(msg.get("t")), round(n, 3), round(e, 3)])
                if len(self.track) > _TRACK_MAX:
                    self.track = self.track[::2]

    def _event(self, rec: dict[str, Any]) -> None:
        self.events += 1
        kind = rec.get("event")
        if kind not in _QUIET:
            self.log.append(rec)
        if kind == "step":
            cap = rec.get("capture") or {}
            self.step = int(rec.get("step") or self.step)
            self.soil_fraction = rec.get("soil_fraction")
            scan = [cap.get("north_m"), cap.get("east_m"), cap.get("height_m"),
                    cap.get("yaw_deg"), rec.get("soil_fraction"), self.step,
                    bool(rec.get("found")), cap.get("index", -1)]
            self.scans.append(scan)
            if rec.get("found"):
                geo = rec.get("geo") or {}
                c = self.cell
                if c is not None:  # soil found, the on_found action under way (as recorded)
                    c["status"] = "found"
                self.samples.append(Sample(
                    _num(cap.get("north_m")), _num(cap.get("east_m")),
                    _num(rec.get("soil_fraction")), self.step, geo.get("lat"), geo.get("lon"),
                    label=c["label"] if c else f"S{len(self.samples) + 1}",
                    cell=c["id"] if c else None))
        elif kind == "cell_start":
            self.cell = self._cell(rec.get("id")) or {"id": rec.get("id"),
                                                       "label": rec.get("cell")}
            self.cell["status"] = "flying"
            self.cell_step0 = self.step
            if isinstance(rec.get("sortie"), int):
                self.sortie = rec["sortie"]
        elif kind == "cell_end":
            c = self._cell(rec.get("id"))
            if c is not None and rec.get("status") in CELL_STATUSES:
                c["status"] = rec["status"]
            for i, sm in enumerate(self.samples):  # the record's own position of the sample
                if sm.cell is not None and sm.cell == rec.get("id") and \
                        isinstance(rec.get("lat"), float) and isinstance(rec.get("lon"), float):
                    self.samples[i] = replace(sm, lat=rec["lat"], lon=rec["lon"])
            self.cell = None
        elif kind == "home":
            self.home = {k: rec.get(k) for k in ("lat_deg", "lon_deg", "alt_m")}
        elif kind == "sim_started":
            self.sim = {"pid": rec.get("pid"), "ready": rec.get("ready")}
        elif kind == "end":
            self.status = str(rec.get("status"))
            code = rec.get("exit_code")
            self.exit_code = code if isinstance(code, int) else None
            self.phase = "ended"
            self.cell = None
            for c in self.cells:  # as the sampling record closes: never reached
                if c["status"] in ("pending", "flying"):
                    c["status"] = "not_visited"

    def cell_progress(self) -> dict[str, Any] | None:
        """The current cell, its place in the tour and its steps against its budget."""
        c = self.cell
        if c is None:
            return None
        budget = (self.mission or {}).get("max_steps_per_sample")
        return {"id": c.get("id"), "label": c.get("label"),
                "of": sum(1 for x in self.cells if x["id"] is not None) or None,
                "step": self.step - self.cell_step0, "max_steps": budget}

    def snapshot(self) -> dict[str, Any]:
        """The whole state, for a page that joins now."""
        return {"mission": self.mission, "mode": self.mode, "tel": self.tel,
                "phase": self.phase, "step": self.step, "status": self.status,
                "scans": self.scans, "track": self.track, "log": list(self.log),
                "samples": [_sample(s) for s in self.samples], "events": self.events,
                "cells": self.cells, "cell": self.cell_progress(),
                "cell_step0": self.cell_step0, "sortie": self.sortie,
                "exit_code": self.exit_code, "basemap": self.basemap, "home": self.home}

    def api_state(self) -> dict[str, Any]:
        """``GET /api/state``: the vehicle and search in one flat object."""
        t = self.tel
        return {
            "phase": self.phase, "status": self.status, "exit_code": self.exit_code,
            "step": self.step, "max_steps": (self.mission or {}).get("max_steps"),
            "cell": self.cell_progress(), "sortie": self.sortie,
            "cells": {st: n for st in CELL_STATUSES
                      if (n := sum(1 for c in self.cells if c["status"] == st))},
            "mode": t.get("mode"), "armed": t.get("armed"),
            "north_m": t.get("north_m"), "east_m": t.get("east_m"),
            "height_m": t.get("height_m"), "yaw_deg": t.get("yaw_deg"),
            "lat": t.get("lat"), "lon": t.get("lon"), "battery_pct": t.get("battery_pct"),
            "soil_fraction": self.soil_fraction,
            "samples": [_sample(s) for s in self.samples],
        }


def _sample(s: Sample) -> dict[str, Any]:
    return {"id": s.label, "cell": s.cell, "north_m": s.north_m, "east_m": s.east_m,
            "soil_fraction": s.soil_fraction, "step": s.step, "lat": s.lat, "lon": s.lon}
