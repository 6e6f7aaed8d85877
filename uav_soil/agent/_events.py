"""The flight record: events.jsonl, track.csv, images/, and fan-out of events to other sinks
(MQTT)."""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

__all__ = ["EventLog", "ImageArchive", "TrackWriter"]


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

    def __init__(self, path: str | Path | None) -> None:
        self._fh: TextIO | None = None
        self._w: Any = None
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self._fh = Path(path).open("w", newline="", encoding="utf-8")  # noqa: SIM115
            self._w = csv.writer(self._fh)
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

    def __init__(self, directory: str | Path, *, max_images: int = 2000,
                 max_bytes: int = 256 * 1024 * 1024) -> None:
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
                self._fh = (self.directory / "poses.csv").open(
                    "w", newline="", encoding="utf-8")
                self._poses = csv.writer(self._fh)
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


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.7f}" if math.isfinite(v) else ""
    return "" if v is None else v
