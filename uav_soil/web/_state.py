"""The mission view's state: built from the agent's event records and telemetry samples.

One model for the live server and the replay: :meth:`ViewState.apply` takes the messages the
page gets (``{"type": "ev", "rec": …}`` for an ``EventLog`` record, ``{"type": "tel", …}`` for a
telemetry sample), so a page that joins late gets :meth:`ViewState.snapshot` and then the same
messages as everyone else. ``GET /api/state`` is :meth:`ViewState.api_state`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uav_soil.agent._mission import Mission

__all__ = ["ViewState", "mission_info"]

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


def mission_info(mission: Mission) -> dict[str, Any]:
    """What the page draws of a mission: the area (box, polygon, holes, cells), the camera
    (for footprints) and the search limits."""
    a = mission.area
    boundary = [[float(n), float(e)] for n, e in a.polygon_ne]
    if len(boundary) < 3:
        boundary = [[a.north_min_m, a.east_min_m], [a.north_max_m, a.east_min_m],
                    [a.north_max_m, a.east_max_m], [a.north_min_m, a.east_max_m]]
    return {
        "name": mission.name, "method": mission.search.spec.name,
        "max_steps": mission.search.max_steps,
        "area": {"north_min_m": a.north_min_m, "north_max_m": a.north_max_m,
                 "east_min_m": a.east_min_m, "east_max_m": a.east_max_m,
                 "boundary": boundary,
                 "holes": _polygons(a, "holes_ne"),
                 "cells": _polygons(a, "cells_ne")},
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

    def apply(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "tel":
            self._tel(msg)
        elif kind == "ev":
            self._event(msg["rec"])

    def _tel(self, msg: dict[str, Any]) -> None:
        self.tel = msg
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
                self.samples.append(Sample(
                    _num(cap.get("north_m")), _num(cap.get("east_m")),
                    _num(rec.get("soil_fraction")), self.step, geo.get("lat"), geo.get("lon")))
        elif kind == "sim_started":
            self.sim = {"pid": rec.get("pid"), "ready": rec.get("ready")}
        elif kind == "end":
            self.status = str(rec.get("status"))
            self.phase = "ended"

    def snapshot(self) -> dict[str, Any]:
        """The whole state, for a page that joins now."""
        return {"mission": self.mission, "mode": self.mode, "tel": self.tel,
                "phase": self.phase, "step": self.step, "status": self.status,
                "scans": self.scans, "track": self.track, "log": list(self.log),
                "samples": [_sample(s) for s in self.samples], "events": self.events}

    def api_state(self) -> dict[str, Any]:
        """``GET /api/state``: the vehicle and search in one flat object."""
        t = self.tel
        return {
            "phase": self.phase, "status": self.status, "step": self.step,
            "max_steps": (self.mission or {}).get("max_steps"),
            "mode": t.get("mode"), "armed": t.get("armed"),
            "north_m": t.get("north_m"), "east_m": t.get("east_m"),
            "height_m": t.get("height_m"), "yaw_deg": t.get("yaw_deg"),
            "lat": t.get("lat"), "lon": t.get("lon"), "battery_pct": t.get("battery_pct"),
            "soil_fraction": self.soil_fraction,
            "samples": [_sample(s) for s in self.samples],
        }


def _sample(s: Sample) -> dict[str, Any]:
    return {"north_m": s.north_m, "east_m": s.east_m, "soil_fraction": s.soil_fraction,
            "step": s.step, "lat": s.lat, "lon": s.lon}
