"""The setpoint streamer's watchdog (MAVSDK-Python #374): it streams only while the decision
loop checks in, stops for good after a stall, and never sends a non-finite setpoint."""

from __future__ import annotations

import asyncio
import math

import pytest

from uav_soil.agent import Setpoint, SetpointStreamer
from uav_soil.errors import VehicleError


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _streamer(clock: FakeClock, sent: list[Setpoint], stops: list[str]) -> SetpointStreamer:
    return SetpointStreamer(sent.append, rate_hz=20.0, stall_timeout_s=1.0,
                            on_stop=stops.append, clock=clock)


def test_streams_while_kicked_and_stops_after_a_stall() -> None:
    clock, sent, stops = FakeClock(), [], []
    s = _streamer(clock, sent, stops)
    assert not s.tick()  # nothing before start
    s.start(Setpoint(1.0, 2.0, -3.0, 0.0))
    for _ in range(40):  # 2 s of a live decision loop
        clock.t += 0.05
        s.kick()
        assert s.tick()
    assert len(sent) == 40
    for _ in range(19):  # 0.95 s without a kick: still streaming
        clock.t += 0.05
        s.tick()
    assert len(sent) == 59 and s.active
    clock.t += 0.1  # now > 1 s
    assert not s.tick()
    assert s.stalled and stops and stops[0].startswith("stall")
    clock.t += 0.05
    s.kick()  # a late kick does not restart a stopped stream
    assert not s.tick()
    assert len(sent) == 59
    with pytest.raises(VehicleError):
        s.start(Setpoint(0.0, 0.0, -3.0, 0.0))


def test_non_finite_setpoint_is_refused_and_stops_the_stream() -> None:
    clock, sent, stops = FakeClock(), [], []
    s = _streamer(clock, sent, stops)
    s.start(Setpoint(1.0, 2.0, -3.0, 0.0))
    with pytest.raises(VehicleError):
        s.set_target(Setpoint(math.nan, 0.0, -3.0, 0.0))
    assert not s.tick() and not sent
    assert stops == ["non-finite setpoint refused"]


def test_rate_below_10_hz_is_refused() -> None:
    with pytest.raises(ValueError):
        SetpointStreamer(lambda sp: None, rate_hz=5.0, stall_timeout_s=1.0)


def test_a_blocked_event_loop_stops_the_stream() -> None:
    """The real clock: a decision loop that blocks the event loop for > 1 s (here: a
    synchronous sleep) makes the stream stop instead of resuming stale setpoints."""
    import time

    sent: list[Setpoint] = []

    async def main() -> None:
        s = SetpointStreamer(sent.append, rate_hz=50.0, stall_timeout_s=0.3)
        task = asyncio.create_task(s.run(), name="streamer")
        s.start(Setpoint(0.0, 0.0, -3.0, 0.0))
        for _ in range(10):
            s.kick()
            await asyncio.sleep(0.02)
        n_alive = len(sent)
        time.sleep(0.5)  # the decision loop "hangs" inside a blocking call
        for _ in range(10):
            await asyncio.sleep(0.02)  # the loop runs again, but nobody kicks
        task.cancel()
        assert n_alive >= 3
        assert s.stalled
        assert len(sent) <= n_alive + 1  # nothing streamed after the stall was noticed

    asyncio.run(main())


@pytest.mark.parametrize("kick_first", [True, False])
def test_a_freeze_is_a_stall_whoever_runs_first(kick_first: bool) -> None:
    """Issue 7.3: after a 2.5 s freeze of the decision loop, its kick used to run before the
    streamer's check and hide the stall. Now both orders stop the stream, and nothing is
    sent after the freeze."""
    clock, sent, stops = FakeClock(), [], []
    s = _streamer(clock, sent, stops)
    s.start(Setpoint(1.0, 2.0, -3.0, 0.0))
    for _ in range(10):
        clock.t += 0.05
        s.kick()
        assert s.tick()
    clock.t += 2.5  # the freeze: neither task ran
    if kick_first:
        s.kick()
        assert not s.tick()
    else:
        assert not s.tick()
        s.kick()
    assert s.stalled and len(stops) == 1
    assert len(sent) == 10


def test_kicks_while_not_streaming_are_never_a_stall() -> None:
    clock, sent, stops = FakeClock(), [], []
    s = _streamer(clock, sent, stops)
    clock.t += 30.0  # a long take-off before the stream starts
    s.kick()
    s.start(Setpoint(0.0, 0.0, -3.0, 0.0))
    clock.t += 0.5
    s.kick()
    assert s.tick() and not stops
