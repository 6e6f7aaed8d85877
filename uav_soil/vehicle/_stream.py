"""The setpoint stream's watchdog, sans-IO but for :meth:`SetpointStreamer.run`.

SET_POSITION_TARGET_LOCAL_NED goes out at ``rate_hz`` only while the decision loop keeps
checking in (:meth:`SetpointStreamer.kick`). The stall decision does not depend on which task
runs first after a freeze: a tick that finds the last kick too old stops the stream, and so does
a kick that finds the previous kick too old (the decision loop was silent that long even if it
is back now). A stall, :meth:`SetpointStreamer.stop` or a non-finite target ends streaming for
good: the autopilot's offboard-loss failsafe decides then (MAVSDK-Python #374).
:meth:`SetpointStreamer.pause` is not a fault: nothing goes out until the next
:meth:`SetpointStreamer.start` (a take-off wants no target streaming).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from uav_soil.errors import VehicleError
from uav_soil.vehicle._targets import Setpoint

__all__ = ["SetpointStreamer"]


class SetpointStreamer:
    """Streams the current setpoint while the decision loop is alive."""

    def __init__(self, send: Callable[[Setpoint], None], *, rate_hz: float,
                 stall_timeout_s: float, on_stop: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz >= 10.0:
            raise ValueError("the setpoint stream must run at >= 10 Hz")
        if not stall_timeout_s > 0:
            raise ValueError(f"stall_timeout_s must be > 0, got {stall_timeout_s}")
        self._send = send
        self.period_s = 1.0 / rate_hz
        self.stall_timeout_s = stall_timeout_s
        self._clock = clock
        self._on_stop = on_stop
        self.target: Setpoint | None = None
        self.last_kick = clock()
        self.active = False
        self.stopped_reason: str | None = None
        self.sent = 0

    def start(self, target: Setpoint) -> None:
        if self.stopped_reason is not None:
            raise VehicleError(f"setpoint stream already stopped ({self.stopped_reason})")
        self.set_target(target)
        self.last_kick = self._clock()
        self.active = True

    def pause(self) -> bool:
        """Stop sending until :meth:`start` (not a stop for good); True if it was streaming."""
        was, self.active = self.active, False
        return was

    def set_target(self, target: Setpoint) -> None:
        if not target.is_finite():
            self.stop("non-finite setpoint refused")
            raise VehicleError(f"refusing a non-finite setpoint {target}")
        self.target = target

    def kick(self) -> None:
        """The decision loop is alive. A kick after a silence longer than the stall timeout
        is a stall all the same (the streamer may not have run during the silence)."""
        now = self._clock()
        self._check_stall(now)
        self.last_kick = now

    def _check_stall(self, now: float) -> bool:
        silent = now - self.last_kick
        if self.active and silent > self.stall_timeout_s:
            self.stop(f"stall: decision loop silent for {silent:.1f} s "
                      f"(> {self.stall_timeout_s:.1f} s)")
            return True
        return False

    def stop(self, reason: str) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = reason
            self.active = False
            if self._on_stop is not None:
                self._on_stop(reason)

    @property
    def stalled(self) -> bool:
        return self.stopped_reason is not None and self.stopped_reason.startswith("stall")

    def tick(self) -> bool:
        """One streaming period: send if alive; returns whether something was sent."""
        if not self.active or self.target is None:
            return False
        if self._check_stall(self._clock()):
            return False
        self._send(self.target)
        self.sent += 1
        return True

    async def run(self) -> None:
        next_t = self._clock()
        while True:
            try:
                self.tick()
            except VehicleError as exc:  # a send failure ends the stream, never the task
                self.stop(f"send failed: {exc}")
            next_t += self.period_s
            await asyncio.sleep(max(0.0, next_t - self._clock()))
            if self._clock() - next_t > 1.0:  # fell far behind (loop blocked): resync
                next_t = self._clock()
