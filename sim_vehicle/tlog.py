"""Telemetry logs in the .tlog format pymavlink reads: each record is an 8-byte big-endian
timestamp (µs since the Unix epoch) followed by the raw MAVLink bytes."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

from sim_vehicle.errors import ConfigError

__all__ = ["TlogWriter"]

_TS = struct.Struct(">Q")


class TlogWriter:
    """Appends records to a .tlog; :meth:`close` flushes it."""

    def __init__(self, path: str | Path) -> None:
        try:
            self._f: BinaryIO | None = open(path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise ConfigError(f"cannot write log {path}: {exc.strerror or exc}") from exc
        self.records = 0

    def write(self, data: bytes, t_unix_s: float | None = None) -> None:
        if self._f is None or not data:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        self._f.write(_TS.pack(int(t * 1e6)) + data)
        self.records += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
