"""Two clocks, kept apart on purpose.

* :class:`SimClock` is the physics clock: an integer step count at a fixed ``dt`` (50 Hz by
  default), so sim time is exact and independent of how fast the host runs.
* The wall clock (:class:`WallClock`, ``time.monotonic`` by default) times what real
  autopilots time in real time: heartbeats (a ground station declares a link dead after 3 s
  of *wall* time) and offboard setpoint loss (at 20x, a 20 Hz setpoint stream looks like 1 Hz
  in sim time, so judging it in sim time would trip the failsafe for no reason).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sim_vehicle.errors import ConfigError

__all__ = ["FakeWallClock", "SimClock", "WallClock"]


@dataclass(kw_only=True)
class SimClock:
    """Fixed-step simulation time."""

    rate_hz: float = 50.0
    """Physics rate, steps per simulated second."""
    steps: int = field(default=0)
    """Steps taken so far."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise ConfigError(f"physics rate must be in [1, 1000] Hz, got {self.rate_hz}")

    @property
    def dt_s(self) -> float:
        """Length of one step, simulated seconds."""
        return 1.0 / self.rate_hz

    @property
    def time_s(self) -> float:
        """Simulated seconds since boot (steps x dt, no accumulated rounding)."""
        return self.steps / self.rate_hz

    @property
    def time_boot_ms(self) -> int:
        """Sim time as MAVLink's ``time_boot_ms`` (wraps at 2**32 like the field)."""
        return int(self.steps * 1000 // self.rate_hz) & 0xFFFFFFFF

    def tick(self) -> float:
        """Advance one step; returns the step length."""
        self.steps += 1
        return self.dt_s


class WallClock:
    """Monotonic wall time in seconds; an object so tests can substitute :class:`FakeWallClock`."""

    def __init__(self, source: Callable[[], float] = time.monotonic) -> None:
        self._source = source

    def now(self) -> float:
        return self._source()


class FakeWallClock(WallClock):
    """A wall clock a test moves by hand."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = start_s
        super().__init__(lambda: self._t)

    def advance(self, dt_s: float) -> None:
        self._t += dt_s
