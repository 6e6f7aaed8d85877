"""A finished run, replayed in the mission view: its artefacts turned into the page's messages.

``events.jsonl`` gives the ``ev`` messages as they were; ``track.csv`` (5 Hz) gives ``tel``
messages, shifted onto the event clock by the step numbers both record (the track's clock
starts when the flight object is made, the events' when the log is opened). ``summary.json``
names the mission (its area is drawn) and, for a simulated run, the world seed: the true soil
map is regenerated for the background and, when the run folder holds no images
(``images/<index>.png``), the camera views are re-rendered from it and marked as such.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.web._images import png, soilmap_extent, soilmap_png
from uav_soil.web._state import ViewState, mission_info

__all__ = ["Run", "load_run"]


@dataclass(frozen=True)
class Run:
    """A run folder, ready to be replayed."""

    path: Path
    """The run folder."""
    state: ViewState
    """The page's state before the first message (the mission, nothing flown)."""
    timeline: list[dict[str, Any]]
    """Every message, in time order, each with ``t`` (seconds from the first event)."""
    duration_s: float
    """``t`` of the last message."""
    images: str | None
    """"stored" (the run's own images), "rendered" (re-rendered from the true map) or None."""
    mission: Any = None
    """The mission, when its file could still be loaded."""
    world: Any = None
    """The simulator's world, for a simulated run whose mission loaded."""
    skipped_lines: int = 0
    """Lines of events.jsonl or track.csv that could not be read."""

    def image_png(self, index: int, kind: str) -> bytes | None:
        """The PNG of capture ``index`` (``kind`` "image" or its soil "mask")."""
        img = self._image(index)
        if img is None:
            return None
        if kind == "mask":
            n = self.mission.camera.image_px if self.mission is not None else img.shape[0]
            small = cv2.resize(img, (n, n), interpolation=cv2.INTER_AREA) \
                if img.shape[:2] != (n, n) else img
            img = np.asarray(small >= 128, np.uint8) * 255
        return png(img)

    def _image(self, index: int) -> np.ndarray | None:
        for name in (f"{index}.png", f"{index:04d}.png", f"{index:06d}.png"):
            p = self.path / "images" / name
            if p.is_file():
                img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
                return None if img is None else np.asarray(img)
        if self.world is None or self.mission is None:
            return None
        cap = self._captures().get(index)
        if cap is None:
            return None
        from uav_soil.world.view import render_view

        w = self.world
        x, y = w.to_px(cap["north_m"], cap["east_m"])
        side_px = max(1, int(round(self.mission.camera.model.footprint_m(cap["height_m"])
                                   / w.res_m)))
        return render_view(w.soil.mask, x, y, side_px, out_px=self.mission.camera.image_px,
                           yaw_deg=float(cap.get("yaw_deg") or 0.0))

    def _captures(self) -> dict[int, dict[str, float]]:
        out: dict[int, dict[str, float]] = {}
        for m in self.timeline:
            rec = m.get("rec") or {}
            cap = rec.get("capture") if rec.get("event") == "step" else None
            if cap and isinstance(cap.get("index"), int):
                out[cap["index"]] = cap
        return out

    def soilmap(self) -> tuple[bytes, dict[str, float]] | None:
        if self.world is None or self.state.soilmap is None:
            return None
        return soilmap_png(self.world.soil.mask), self.state.soilmap

    def final_state(self) -> ViewState:
        """The state at the end of the run."""
        st = ViewState(self.state.mission, mode="replay")
        for m in self.timeline:
            st.apply(m)
        return st

    def replay_info(self) -> dict[str, Any]:
        """What the page's ``init`` message carries for a replay."""
        return {"run": self.path.name, "timeline": self.timeline,
                "duration": self.duration_s, "images": self.images}


def _read_events(path: Path) -> tuple[list[dict[str, Any]], int]:
    recs: list[dict[str, Any]] = []
    bad = 0
    with path.open(encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if isinstance(rec, dict) and isinstance(rec.get("t_rel_s"), int | float):
                recs.append(rec)
            else:
                bad += 1
    return recs, bad


def _f(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _read_track(path: Path) -> tuple[list[dict[str, Any]], int]:
    rows: list[dict[str, Any]] = []
    bad = 0
    if not path.is_file():
        return rows, bad
    with path.open(newline="", encoding="utf-8", errors="replace") as fh:
        for row in csv.DictReader(fh):
            t = _f(row.get("t_rel_s"))
            if not math.isfinite(t):
                bad += 1
                continue
            try:
                step = int(row.get("step") or 0)
            except ValueError:
                step = 0
            rows.append({"t": t, "north_m": _f(row.get("north_m")),
                         "east_m": _f(row.get("east_m")), "height_m": _f(row.get("height_m")),
                         "yaw_deg": _f(row.get("yaw_deg")), "lat": _f(row.get("lat_deg")),
                         "lon": _f(row.get("lon_deg")), "mode": row.get("mode") or None,
                         "step": step})
    return rows, bad


def _track_offset(track: list[dict[str, Any]], events: list[dict[str, Any]]) -> float:
    """Seconds to add to the track's clock to put it on the events' clock."""
    first_row: dict[int, float] = {}
    for r in track:
        first_row.setdefault(r["step"], r["t"])
    diffs = [float(e["t_rel_s"]) - first_row[int(e["step"])] for e in events
             if e.get("event") == "step" and int(e.get("step") or -1) in first_row]
    if diffs:
        # the row that first shows step k is written up to one period (0.2 s) after it
        return statistics.median(diffs) + 0.1
    starts = [float(e["t_rel_s"]) for e in events if e.get("event") == "sim_started"]
    return starts[0] if starts else 0.0


def _load_mission(summary: dict[str, Any], events: list[dict[str, Any]]) -> Any:
    from uav_soil.agent._mission import load_mission
    from uav_soil.agent.cli import _resolve_mission

    names = [summary.get("mission_file")] + [e.get("file") for e in events
                                             if e.get("event") == "start"]
    for name in names:
        if not name:
            continue
        try:
            return load_mission(_resolve_mission(str(name)))
        except Exception:  # a moved or edited mission file: replay without its area
            continue
    return None


def _world(mission: Any, summary: dict[str, Any]) -> Any:
    sim = summary.get("sim")
    if mission is None or not isinstance(sim, dict) or not isinstance(sim.get("seed"), int):
        return None
    from uav_soil.agent._sim import SimProcess

    try:
        return SimProcess(mission, out_port=0, seed=sim["seed"], speedup=1.0).world()
    except Exception:  # a missing map file: replay without the true soil layer
        return None


def load_run(run_dir: str | Path) -> Run:
    """Read a run folder (``uav-soil fly --out``) for the replay."""
    path = Path(run_dir)
    ev_path = path / "events.jsonl"
    if not ev_path.is_file():
        raise ConfigError(f"{path}: not a run folder (no events.jsonl)")
    events, bad = _read_events(ev_path)
    if not events:
        raise ConfigError(f"{ev_path}: no readable events")
    summary: dict[str, Any] = {}
    with_summary = path / "summary.json"
    if with_summary.is_file():
        try:
            obj = json.loads(with_summary.read_text(encoding="utf-8"))
            summary = obj if isinstance(obj, dict) else {}
        except (ValueError, OSError):
            bad += 1
    track, bad_rows = _read_track(path / "track.csv")
    mission = _load_mission(summary, events)
    world = _world(mission, summary)
    state = ViewState(mission_info(mission) if mission is not None else None, mode="replay")
    if world is not None:
        state.soilmap = soilmap_extent(world)
    t0 = float(events[0]["t_rel_s"])
    found_geo = summary.get("found") if isinstance(summary.get("found"), dict) else None
    timeline: list[dict[str, Any]] = []
    for rec in events:
        if rec.get("event") == "step" and rec.get("found") and found_geo:
            rec = {**rec, "geo": {"lat": found_geo.get("lat_deg"),
                                  "lon": found_geo.get("lon_deg")}}
        timeline.append({"type": "ev", "t": round(float(rec["t_rel_s"]) - t0, 4), "rec": rec})
    timeline.extend(_telemetry(track, events, _track_offset(track, events) - t0))
    timeline.sort(key=lambda m: (m["t"], m["type"] == "ev"))
    images = "stored" if (path / "images").is_dir() else ("rendered" if world else None)
    return Run(path, state, timeline, timeline[-1]["t"] if timeline else 0.0, images,
               mission, world, bad + bad_rows)


def _telemetry(track: list[dict[str, Any]], events: list[dict[str, Any]], offset: float
               ) -> list[dict[str, Any]]:
    """``tel`` messages from the track, with the phase and arming the events tell."""
    marks: list[tuple[float, str, Any]] = []
    for e in events:
        k, t = e.get("event"), float(e["t_rel_s"])
        if "armed" in e:
            marks.append((t, "armed", bool(e["armed"])))
        if k == "step" and e.get("step") == 1:
            marks.append((t, "phase", "searching"))
        elif k in ("paused", "resumed"):
            marks.append((t, "phase", "paused" if k == "paused" else "searching"))
        elif k in ("end_action", "abort_requested", "interrupted"):
            marks.append((t, "phase", "ending"))
        elif k == "end":
            marks.append((t, "phase", "ended"))
    marks.sort(key=lambda m: m[0])
    out: list[dict[str, Any]] = []
    i, armed, phase = 0, False, "takeoff"
    for r in track:
        t = r["t"] + offset
        while i < len(marks) and marks[i][0] <= t:
            if marks[i][1] == "armed":
                armed = marks[i][2]
            else:
                phase = marks[i][2]
            i += 1
        out.append({"type": "tel", **r, "t": round(t, 4), "armed": armed, "phase": phase})
    return out
