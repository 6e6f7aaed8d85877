"""The vehicle's clock, and pacing a lockstep simulator (``sim-vehicle --lockstep``).

:class:`Pacer` keeps the newest vehicle time heard (any message's ``time_boot_ms``), wakes
the waits on the next sample, and says which permit (``sim_until``) to send: one stream
period past the newest sample, so the simulator stops on the next one and the decision that
sample brings is taken with the vehicle's time standing still. Sans-IO but for the future
it hands out; :class:`~._vehicle_io.VehicleLink` sends what it says.
"""

from __future__ import annotations

import asyncio
import math
import time

__all__ = ["PACE_AHEAD_MS", "Pacer"]

PACE_AHEAD_MS = 100
"""How far past the newest sample the simulator may run while the decision loop waits on
the vehicle (one period of the 10 Hz position stream: it stops on the next sample)."""
_CLOCK_ASK_S = 0.2
"""Wall seconds between requests for the vehicle's clock before the first sample."""


class Pacer:
    """The vehicle's clock as heard, and the permits that pace a lockstep simulator."""

    def __init__(self) -> None:
        self.lockstep = False
        """Whether a lockstep simulator is paced (``fly --sim``); never a real vehicle."""
        self.speedup = 1.0
        """The paced simulator's speed-up (sim seconds per wall second, at most)."""
        self.sample_ms = -1
        """The newest ``time_boot_ms`` heard (-1: none yet)."""
        self._sample: asyncio.Future[None] | None = None
        self._clock_asked = -math.inf
        self._paced_at = -1
        self._paced_until = -1
        self._paced_wall = 0.0

    @property
    def vehicle_s(self) -> float:
        """The vehicle's clock, seconds; NaN before its first message with a time."""
        return self.sample_ms / 1000.0 if self.sample_ms >= 0 else math.nan

    def heard(self, time_boot_ms: object) -> None:
        """A message of the vehicle: a newer time wakes the waits on the next sample."""
        if isinstance(time_boot_ms, int) and time_boot_ms > self.sample_ms:
            self.sample_ms = time_boot_ms
            if self._sample is not None and not self._sample.done():
                self._sample.set_result(None)
            self._sample = None

    def next_sample(self) -> asyncio.Future[None]:
        """A future done at the next newer vehicle time."""
        if self._sample is None or self._sample.done():
            self._sample = asyncio.get_running_loop().create_future()
        return self._sample

    def ask_clock(self, now_s: float) -> bool:
        """Before the first sample: whether to ask the vehicle for its clock now (the
        simulator holds at boot for the first permit, and its first samples may have come
        before we listened)."""
        if not self.lockstep or self.sample_ms >= 0 or now_s - self._clock_asked <= _CLOCK_ASK_S:
            return False
        self._clock_asked = now_s
        return True

    def permit(self, now_s: float | None = None) -> int | None:
        """The ``sim_until`` to send now, or None (not paced, or no sample yet)."""
        if not self.lockstep or self.sample_ms < 0:
            return None
        now = time.monotonic() if now_s is None else now_s
        ms = self.sample_ms
        until = ms + PACE_AHEAD_MS
        if ms == self._paced_at:
            until = self._paced_until
            # No sample for three periods of wall time since the permit (lost, on a lossy
            # link): let it run on to the next, or it would wait for a permit we never send.
            if now - self._paced_wall > 3.0 * PACE_AHEAD_MS / 1000.0 / self.speedup:
                until += PACE_AHEAD_MS
                self._paced_wall = now
        else:
            self._paced_wall = now
        self._paced_at, self._paced_until = ms, until
        return until
