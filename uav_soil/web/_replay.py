"""A finished run, replayed in the mission view: its artefacts turned into the page's messages.

Every file is read through the reader beside its writer (:mod:`uav_soil.records._events`).
``events.jsonl`` gives the ``ev`` messages as they were; ``track.csv`` (a row per position
message) gives ``tel`` messages, shifted onto the event clock by the step numbers both record
(both are wall clocks, started at different moments). ``summary.json`` names the run's own
copy of the mission (``mission/``, so a run folder replays from anywhere; older runs fall back
to the file flown): its area is drawn and, for a sampling flight, its plan's cells, with the
status the events give them. For a simulated run the world seed regenerates the true soil map
for the background; the camera images are the run's own (``images/poses.csv`` names them),
or, when it stored none, re-rendered from that map and marked as such.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.records._events import read_events, read_poses, read_track
from uav_soil.web._images import png, soilmap_extent, soilmap_png
from uav_soil.web._state import ViewState, cells_info, mission_info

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
    """Lines of events.jsonl, track.csv or images/poses.csv that could not be read."""
    poses: dict[int, dict[str, Any]] | None = None
    """The stored images by capture index (``images/poses.csv``)."""
    basemap: Any = None
    """The operator's basemap (``view --basemap``), once placed."""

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
        pose = (self.poses or {}).get(index)
        if pose is not None and pose.get("file"):
            p = self.path / "images" / Path(str(pose["file"])).name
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
        """The state at the end of the run (the same messages the page plays)."""
        return self.state_at(self.duration_s)

    def state_at(self, t: float) -> ViewState:
        """The state after every message up to ``t`` (seconds from the first event)."""
        st = ViewState(self.state.mission, mode="replay")
        st.cells = [dict(c) for c in self.state.cells]
        st.soilmap, st.basemap = self.state.soilmap, self.state.basemap
        for m in self.timeline:
            if m["t"] > t:
                break
            st.apply(m)
        return st

    def replay_info(self) -> dict[str, Any]:
        """What the page's ``init`` message carries for a replay."""
        return {"run": self.path.name, "timeline": self.timeline,
                "duration": self.duration_s, "images": self.images}


def _track_offset(track: list[dict[str, Any]], events: list[dict[str, Any]]) -> float:
    """Seconds to add to the track's clock to put it on the events' clock."""
    first_row: dict[int, float] = {}
    for r in track:
        if r["step"] is not None:
            first_row.setdefault(r["step"], r["t"])
    diffs = [float(e["t_rel_s"]) - first_row[int(e["step"])] for e in events
             if e.get("event") == "step" and isinstance(e.get("step"), int)
             and e["step"] in first_row]
    if diffs:
        # the row that first shows step k is the next position message after it
        return statistics.median(diffs)
    starts = [float(e["t_rel_s"]) for e in events if e.get("event") == "sim_started"]
    return starts[0] if starts else 0.0


def _load_mission(path: Path, summary: dict[str, Any], events: list[dict[str, Any]]) -> Any:
    """The run's copy of its mission (relative to the run folder), else the file flown."""
    from uav_soil.mission._mission import load_mission
    from uav_soil.shipped import resolve_mission

    starts = [e for e in events if e.get("event") == "start"]
    copies = [summary.get("mission_file")] + [e.get("copy") for e in starts]
    for name in copies:
        if isinstance(name, str) and name and (path / name).is_file():
            try:
                return load_mission(path / name)
            except Exception:  # a damaged copy: try the original
                break
    for name in [summary.get("mission_source"), summary.get("mission_file")] + \
            [e.get("file") for e in starts]:
        if not isinstance(name, str) or not name:
            continue
        try:
            return load_mission(resolve_mission(name))
        except Exception:  # a moved or edited mission file: replay without its area
            continue
    return None


def _cells(mission: Any) -> list[dict[str, Any]]:
    """A sampling mission's cells, planned as the agent plans them."""
    if mission is None or mission.sampling.scheme == "single":
        return []
    from uav_soil.plan import sampling_plan

    try:
        return cells_info(sampling_plan(mission))
    except Exception:  # a plan that no longer fits: replay without the cells
        return []


def _world(mission: Any, summary: dict[str, Any]) -> Any:
    sim = summary.get("sim")
    if mission is None or not isinstance(sim, dict) or not isinstance(sim.get("seed"), int):
        return None
    from uav_soil.mission._sim_world import sim_world

    try:
        return sim_world(mission, int(sim["seed"]))
    except Exception:  # a missing map file: replay without the true soil layer
        return None


def _home_frame(events: list[dict[str, Any]], mission: Any) -> Any:
    """The frame the run was flown in: the field frame its ``home`` event reports (the
    vehicle's home in runs before the field frame), else the mission's (as ``plan`` takes
    it)."""
    from uav_soil.field.basemap import frame_of_home_event

    for e in events:
        if e.get("event") == "home":
            try:
                return frame_of_home_event(e)
            except (ConfigError, KeyError, TypeError, ValueError):
                break
    if mission is None:
        raise ConfigError("--basemap: this run records no home and its mission could not "
                          "be read: nowhere to place the map")
    from uav_soil.plan import _frame
    return _frame(mission)[0]


def load_run(run_dir: str | Path, *, basemap: str | Path | None = None) -> Run:
    """Read a run folder (``uav-soil fly --out``) for the replay, over ``basemap`` (a
    georeferenced image file) when given."""
    path = Path(run_dir)
    ev_path = path / "events.jsonl"
    if not ev_path.is_file():
        raise ConfigError(f"{path}: not a run folder (no events.jsonl)")
    events, bad = read_events(ev_path)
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
    rows, bad_rows = read_track(path / "track.csv")
    track = [_tel_row(r) for r in rows]
    poses, bad_poses = read_poses(path / "images")
    mission = _load_mission(path, summary, events)
    world = _world(mission, summary)
    state = ViewState(mission_info(mission) if mission is not None else None, mode="replay")
    state.cells = _cells(mission)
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
    images = "stored" if poses else ("rendered" if world else None)
    placed = None
    if basemap is not None:
        from uav_soil.field.basemap import load_basemap, place
        placed = place(load_basemap(basemap), _home_frame(events, mission))
        state.basemap = placed.extent()
    return Run(path, state, timeline, timeline[-1]["t"] if timeline else 0.0, images,
               mission, world, bad + bad_rows + bad_poses, poses, placed)


def _tel_row(r: dict[str, Any]) -> dict[str, Any]:
    """A track row as the page's telemetry (every column kept; the page's names beside)."""
    return {**r, "t": r["t_wall_s"], "lat": r["lat_deg"], "lon": r["lon_deg"],
            "armed": bool(r["armed"])}


def _telemetry(track: list[dict[str, Any]], events: list[dict[str, Any]], offset: float
               ) -> list[dict[str, Any]]:
    """``tel`` messages from the track (arming as the vehicle reported it in each row), with
    the agent's phase as the events tell it: a pause returns to the phase it interrupted."""
    marks: list[tuple[float, str]] = []
    phase = "takeoff"
    for e in events:
        k, t = e.get("event"), float(e["t_rel_s"])
        if k == "step" and e.get("step") == 1 and phase == "takeoff":
            phase = "searching"
        elif k == "cell_start":
            phase = f"to {e.get('cell')}"
        elif k == "step" and phase.startswith("to "):
            phase = f"cell {phase[3:]}"
        elif k == "paused":
            phase = "paused"
        elif k == "resumed":
            before = [m for m in marks if m[1] != "paused"]
            phase = before[-1][1] if before else "searching"
        elif k in ("end_action", "abort_requested", "interrupted"):
            phase = "ending"
        elif k == "end":
            phase = "ended"
        else:
            continue
        marks.append((t, phase))
    out: list[dict[str, Any]] = []
    i, phase = 0, "takeoff"
    for r in track:
        t = r["t"] + offset
        while i < len(marks) and marks[i][0] <= t:
            phase = marks[i][1]
            i += 1
        out.append({"type": "tel", **r, "t": round(t, 4), "phase": phase})
    return out
