"""Reading a mission's TOML tables: typed, bounded values, or a MissionError naming the
file and the field."""

from __future__ import annotations

import math
from typing import Any

from uav_soil.errors import MissionError

__all__ = ["_Reader"]


class _Reader:
    def __init__(self, path: str, data: dict[str, Any]) -> None:
        self.path = path
        self.data = data

    def fail(self, where: str, msg: str) -> MissionError:
        return MissionError(self.path, where, msg)

    def section(self, name: str, required: bool = False) -> dict[str, Any]:
        sec = self.data.get(name)
        if sec is None:
            if required:
                raise self.fail(name, "missing section")
            return {}
        if not isinstance(sec, dict):
            raise self.fail(name, f"must be a table, got {type(sec).__name__}")
        return sec

    def check_keys(self, name: str, sec: dict[str, Any], allowed: tuple[str, ...]) -> None:
        for key in sec:
            if key not in allowed:
                raise self.fail(f"{name}.{key}", f"unknown key (allowed: {', '.join(allowed)})")

    def num(self, name: str, sec: dict[str, Any], key: str, default: float | None, *,
            lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
        where = f"{name}.{key}"
        if key not in sec:
            if default is None:
                raise self.fail(where, "missing (required)")
            return default
        v = sec[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(where, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(where, f"must be finite, got {v}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.fail(where, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.fail(where, f"must be <= {hi}, got {v}")
        return v

    def int_(self, name: str, sec: dict[str, Any], key: str, default: int, *,
             lo: int | None = None, hi: int | None = None) -> int:
        where = f"{name}.{key}"
        if key not in sec:
            return default
        v = sec[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"must be an integer, got {v!r}")
        if lo is not None and v < lo:
            raise self.fail(where, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.fail(where, f"must be <= {hi}, got {v}")
        return v

    def str_(self, name: str, sec: dict[str, Any], key: str, default: str,
             choices: tuple[str, ...] | None = None) -> str:
        where = f"{name}.{key}"
        if key not in sec:
            return default
        v = sec[key]
        if not isinstance(v, str):
            raise self.fail(where, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(where, f"must be one of {', '.join(choices)}, got {v!r}")
        return v
