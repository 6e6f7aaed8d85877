"""The agent's interrupt and abort events are given to the Vehicle when it is made (issue 23
item 3: construction, not wiring): each, once set, ends the decision loop's next check."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from tests.agent.conftest import MISSIONS
from uav_soil.agent import load_mission
from uav_soil.records._events import EventLog
from uav_soil.vehicle._link import MavLink
from uav_soil.vehicle._vehicle import AbortRequested, InterruptRequested, Vehicle


@pytest.mark.parametrize(("which", "raised"), [("interrupt", InterruptRequested),
                                               ("abort", AbortRequested)])
def test_events_given_at_construction_end_the_next_check(
        which: str, raised: type[Exception], tmp_path: Path) -> None:
    async def go() -> None:
        events = EventLog(tmp_path / "events.jsonl")
        try:
            async with MavLink("udpin://127.0.0.1:0") as link:
                interrupt, abort = asyncio.Event(), asyncio.Event()
                v = Vehicle(link, load_mission(MISSIONS / "paper-high-visibility.toml").safety,
                            events, interrupt=interrupt, abort=abort)
                v.check()  # neither set: nothing to raise
                (interrupt if which == "interrupt" else abort).set()
                with pytest.raises(raised):
                    v.check()
        finally:
            events.close()
    asyncio.run(asyncio.wait_for(go(), 30))
