"""The flight record: events.jsonl, track.csv, and fan-out of events to other sinks (MQTT)."""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

__all__ = ["EventLog", "TrackWriter"]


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
    """``track.csv``: one row per telemetry sample the agent used."""

    FIELDS = ("t_rel_s", "north_m", "east_m", "down_m", "height_m", "yaw_deg", "lat_deg",
              "lon_deg", "alt_amsl_m", "mode", "step")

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

    def write(self, **row: Any) -> None:
        self.rows.append((float(row.get("north_m", math.nan)), float(row.get("east_m", math.nan)),
                          float(row.get("height_m", math.nan))))
        if self._w is not None:
            self._w.writerow([_fmt(row.get(k)) for k in self.FIELDS])

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.7f}" if math.isfinite(v) else ""
    return "" if v is None else v
