"""The flight record: events.jsonl, track.csv, images/, the mission's own copy, and fan-out of
events to other sinks (MQTT).

Each file has its writer and, beside it, its reader (:func:`read_events`, :func:`read_track`,
:func:`read_poses`), so what reads a run (the replay) reads what the writer wrote, column by
column, and a column added to a writer is read back without a second list to keep.
:func:`keep_mission` copies the mission file and the files it refers to (the field boundary,
the simulator's map) into the run folder, so a run folder replays from anywhere.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TextIO

if TYPE_CHECKING:
    from uav_soil.mission._mission import Mission

__all__ = ["MISSION_DIR", "EventLog", "ImageArchive", "TrackWriter", "keep_mission",
           "read_events", "read_poses", "read_track"]

MISSION_DIR = "mission"
"""The run folder's copy of the mission and the files it refers to."""


def json_safe(v: Any) -> Any:
    """``v`` with non-finite floats as None and tuples as lists (strict JSON)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    return v


class EventLog:
    """Timestamped events appended to ``events.jsonl`` and handed to subscribers."""

    def __init__(self, path: str | Path | None) -> None:
        self._fh: TextIO | None = None
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self._fh = Path(path).open("a", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._t0 = time.monotonic()
        self._subs: list[Callable[[dict[str, Any]], None]] = []
        self.count = 0

    def subscribe(self, fn: Callable[[dict[str, Any]], None]) -> None:
        self._subs.append(fn)

    def emit(self, kind: str, **data: Any) -> dict[str, Any]:
        rec = {"t_wall": time.time(), "t_rel_s": round(time.monotonic() - self._t0, 4),
               "event": kind, **json_safe(data)}
        self.count += 1
        if self._fh is not None:
            self._fh.write(json.dumps(rec) + "\n")
            self._fh.flush()
        for fn in list(self._subs):
            fn(rec)
        return rec

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class TrackWriter:
    """``track.csv``: one row per position message of the vehicle, timed by the vehicle's
    own clock (``t_vehicle_s`` from its ``time_boot_ms``; ``t_wall_s`` beside it). Rows
    written after :meth:`close` are dropped (the link may still deliver a message)."""

    FIELDS = ("t_vehicle_s", "time_boot_ms", "t_wall_s", "north_m", "east_m", "down_m",
              "height_m", "yaw_deg", "lat_deg", "lon_deg", "alt_amsl_m", "armed", "mode", "step",
              "distance_m")
    TYPES: ClassVar[dict[str, type]] = {"time_boot_ms": int, "armed": bool, "mode": str,
                                        "step": int}
    """How :func:`read_track` reads a column back; any other is a float (empty: NaN)."""

    def __init__(self, path: str | Path | None, *, append: bool = False) -> None:
        self._fh: TextIO | None = None
        self._w: Any = None
        if path is not None:
            p = Path(path)
            p.parent.mkdir(parents=True, exist_ok=True)
            header = not (append and p.is_file() and p.stat().st_size > 0)
            self._fh = p.open("a" if append else "w", newline="",
                              encoding="utf-8")
            self._w = csv.writer(self._fh)
            if header:  # a resumed run's rows follow its earlier ones under one header
                self._w.writerow(self.FIELDS)
        self.rows: list[tuple[float, float, float]] = []
        """(north, east, height) of every row, for the trajectory plot."""
        self.closed = False

    def write(self, **row: Any) -> None:
        if self.closed:
            return
        self.rows.append((float(row.get("north_m", math.nan)), float(row.get("east_m", math.nan)),
                          float(row.get("height_m", math.nan))))
        if self._w is not None:
            self._w.writerow([_fmt(row.get(k)) for k in self.FIELDS])

    def close(self) -> None:
        self.closed = True
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class ImageArchive:
    """``images/``: every captured image as the camera delivered it, and ``poses.csv`` with
    the pose of its capture. Bounded: after ``max_images`` images or ``max_bytes`` bytes
    nothing more is written (counted in :attr:`skipped`), so a long flight cannot fill the
    disk."""

    FIELDS = ("step", "image_index", "file", "time_vehicle_s", "north_m", "east_m",
              "height_m", "yaw_deg", "level", "soil_fraction")
    TYPES: ClassVar[dict[str, type]] = {"step": int, "image_index": int, "file": str, "level": int}
    """How :func:`read_poses` reads a column back; any other is a float."""

    def __init__(self, directory: str | Path, *, max_images: int = 2000,
                 max_bytes: int = 256 * 1024 * 1024, append: bool = False) -> None:
        if max_images < 0 or max_bytes < 0:
            raise ValueError("max_images and max_bytes must be >= 0")
        self.directory = Path(directory)
        self.max_images = max_images
        self.max_bytes = max_bytes
        self.saved = 0
        """Images written."""
        self.bytes = 0
        """Bytes of images written."""
        self.skipped = 0
        """Images not written because a bound was reached (or the write failed)."""
        self._poses: Any = None
        self._fh: TextIO | None = None
        self._append = append
        """A resumed run: poses.csv is continued, not replaced."""

    def save(self, *, step: int, index: int, data: bytes | None, time_s: float,
             north_m: float, east_m: float, height_m: float, yaw_deg: float, level: int,
             soil_fraction: float) -> Path | None:
        """Write one image (``data`` as encoded by the camera) and its pose row; None when
        it was not written."""
        if data is None or self.saved >= self.max_images or \
                self.bytes + len(data) > self.max_bytes:
            self.skipped += 1
            return None
        ext = (".png" if data.startswith(b"\x89PNG") else
               ".jpg" if data.startswith(b"\xff\xd8") else ".bin")
        name = f"step{step:04d}_img{index}{ext}"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            (self.directory / name).write_bytes(data)
            if self._poses is None:
                poses = self.directory / "poses.csv"
                header = not (self._append and poses.is_file() and poses.stat().st_size > 0)
                self._fh = poses.open("a" if self._append else "w", newline="",
                                      encoding="utf-8")
                self._poses = csv.writer(self._fh)
                if header:
                    self._poses.writerow(self.FIELDS)
            self._poses.writerow([step, index, name, _fmt(time_s), _fmt(north_m),
                                  _fmt(east_m), _fmt(height_m), _fmt(yaw_deg), level,
                                  _fmt(soil_fraction)])
            assert self._fh is not None
            self._fh.flush()
        except OSError:
            self.skipped += 1
            return None
        self.saved += 1
        self.bytes += len(data)
        return self.directory / name

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _typed(text: str | None, kind: type) -> Any:
    """One CSV cell as its writer's type; None (int, bool, str) or NaN (float) when empty;
    ValueError when it is not of that type."""
    if text is None or text == "":
        return math.nan if kind is float else None
    if kind is bool:
        return bool(int(text))
    if kind is int:
        return int(text)
    return text if kind is str else float(text)


def _read_csv(path: Path, fields: tuple[str, ...], types: dict[str, type]
              ) -> tuple[list[dict[str, Any]], int]:
    rows: list[dict[str, Any]] = []
    bad = 0
    if not path.is_file():
        return rows, bad
    with path.open(newline="", encoding="utf-8", errors="replace") as fh:
        for raw in csv.DictReader(fh):
            try:
                rows.append({k: _typed(raw.get(k), types.get(k, float)) for k in fields})
            except ValueError:  # a line cut by a crash, or edited by hand
                bad += 1
    return rows, bad


def read_track(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """``track.csv`` as :class:`TrackWriter` wrote it: a dict per row with every column of
    ``TrackWriter.FIELDS`` in its type, and the count of rows that could not be read."""
    rows, bad = _read_csv(Path(path), TrackWriter.FIELDS, TrackWriter.TYPES)
    ok = [r for r in rows if math.isfinite(r["t_vehicle_s"])]
    return ok, bad + len(rows) - len(ok)


def read_poses(directory: str | Path) -> tuple[dict[int, dict[str, Any]], int]:
    """``images/poses.csv`` as :class:`ImageArchive` wrote it, by image index (each row has
    every column of ``ImageArchive.FIELDS``; ``file`` names the image in ``directory``)."""
    rows, bad = _read_csv(Path(directory) / "poses.csv", ImageArchive.FIELDS,
                          ImageArchive.TYPES)
    return {int(r["image_index"]): r for r in rows if r["image_index"] is not None}, bad


def read_events(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """``events.jsonl`` as :class:`EventLog` wrote it: the records (objects with a numeric
    ``t_rel_s`` and an ``event``) and the count of lines that were not."""
    recs: list[dict[str, Any]] = []
    bad = 0
    with Path(path).open(encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if isinstance(rec, dict) and isinstance(rec.get("t_rel_s"), int | float) \
                    and isinstance(rec.get("event"), str):
                recs.append(rec)
            else:
                bad += 1
    return recs, bad


def keep_mission(mission: Mission, run_dir: str | Path) -> dict[str, Any]:
    """Copy the mission file, its field boundary and its simulator map into
    ``run_dir/mission/``; what ``summary.json`` says of them: ``mission_file`` (the copy,
    relative to the run folder, which ``load_mission`` reads as it read the original),
    ``mission_source`` (the file flown) and ``mission_copy_error`` when no copy could be
    made (the flight goes on; the replay then falls back to the original)."""
    out: dict[str, Any] = {"mission_source": mission.path}
    src = Path(mission.path)
    dest = Path(run_dir) / MISSION_DIR
    try:
        text = src.read_text(encoding="utf-8")
        data = tomllib.loads(text)
        dest.mkdir(parents=True, exist_ok=True)
        for section, key in (("area", "boundary"), ("sim", "map")):
            raw = (data.get(section) or {}).get(key)
            if not isinstance(raw, str) or not raw:
                continue
            ref = Path(raw)
            where = ref if ref.is_absolute() else src.parent / ref
            # a relative path inside the mission's folder keeps its place; any other is
            # copied beside the mission and the file's text points to it
            inside = not ref.is_absolute() and ".." not in ref.parts
            rel = ref if inside else Path(ref.name)
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(where, dest / rel)
            if not inside:
                text = _retarget(text, raw, rel.as_posix())
        copy = dest / src.name
        copy.write_text(text, encoding="utf-8")
        out["mission_file"] = f"{MISSION_DIR}/{src.name}"
    except (OSError, ValueError) as exc:  # the record must not stop a flight
        out["mission_file"] = mission.path
        out["mission_copy_error"] = str(exc)
    return out


def _retarget(text: str, old: str, new: str) -> str:
    """The mission text with the string value ``old`` replaced by ``new`` (a basic or a
    literal TOML string); ValueError when ``old`` is not written in either form."""
    for quoted in (json.dumps(old), f"'{old}'"):
        if quoted in text:
            return text.replace(quoted, json.dumps(new))
    raise ValueError(f"cannot point the mission copy at {new}: {old!r} is written "
                     "in a form this copy does not rewrite")


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.7f}" if math.isfinite(v) else ""
    return "" if v is None else v
