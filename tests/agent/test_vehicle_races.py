"""The asyncio shell against a scripted autopilot on real loopback UDP: a foreign mode at the
worst moment of each ending path (in the same datagram as the agent's own mode, before the
ACK, during the landing), and the agent's own .tlog shows nothing sent after it. Also the
watchdog after a freeze, PX4's Hold before arming and the arming refusal's reason."""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.agent.conftest import MISSIONS
from tests.agent.fake_autopilot import HOLD, LAND, POSCTL, RTL, FakePx4, M
from uav_soil.agent import Setpoint, Vehicle, load_mission
from uav_soil.errors import CommandError, PilotOverrideError, StallError, VehicleError
from uav_soil.records._events import EventLog
from uav_soil.vehicle._link import MavLink

PAPER = MISSIONS / "paper-high-visibility.toml"
_COMMANDS = (M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
             M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_COMPONENT_ARM_DISARM,
             M.MAV_CMD_DO_REPOSITION)


@asynccontextmanager
async def flying(tmp: Path, *, start_mode: int = HOLD, airborne: bool = True,
                 **safety: float) -> AsyncIterator[tuple[Vehicle, FakePx4]]:
    m = load_mission(PAPER)
    spec = dataclasses.replace(m.safety, connect_timeout_s=10.0, **safety)
    events = EventLog(tmp / "events.jsonl")
    try:
        async with MavLink("udpin://127.0.0.1:0", tlog=tmp / "flight.tlog") as link:
            fake = await FakePx4(link.local_port, mode=start_mode).start()
            try:
                async with Vehicle(link, spec, events, started_by_us=True) as v:
                    await asyncio.wait_for(v.connect(), 10)
                    await asyncio.wait_for(v.wait_ready(), 10)
                    if airborne:
                        await asyncio.wait_for(v.arm_and_takeoff(3.0, 10.0), 20)
                        await asyncio.wait_for(v.start_setpoints(Setpoint(0.0, 0.0, -3.0, 0.0)),
                                               10)
                        await v.sleep(0.3)
                    yield v, fake
            finally:
                await fake.stop()
    finally:
        events.close()


def sent_after_foreign(tlog: Path, foreign: int) -> list[str]:
    """The agent's setpoints and commands after the first heartbeat reporting ``foreign``,
    in the order the agent logged them (received before its listeners ran, sent as sent)."""
    log = mavutil.mavlink_connection(str(tlog))
    seen = False
    after: list[str] = []
    for _ in range(200_000):
        m = log.recv_match()
        if m is None:
            break
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcSystem() == 1 and m.custom_mode == foreign:
            seen = True
        elif seen and m.get_srcSystem() == 255:
            if t == "SET_POSITION_TARGET_LOCAL_NED":
                after.append(t)
            elif t == "COMMAND_LONG" and m.command in _COMMANDS:
                after.append(f"{t} {m.command} {m.param2:.0f}/{m.param3:.0f}")
    assert seen, "the foreign heartbeat is not in the tlog"
    return after


def _run(coro: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(coro(), 60))


def _on(fake: FakePx4, mode: int, reply: Callable[[int], None]) -> None:
    """When the agent asks for ``mode``, answer with ``reply`` instead of obeying."""
    def hook(want: int) -> bool:
        if want != mode:
            return True
        reply(want)
        return False
    fake.on_set_mode = hook


def _obey_then_pilot(fake: FakePx4, cmd: int = M.MAV_CMD_DO_SET_MODE) -> Callable[[int], None]:
    """Obey, and a pilot's switch to Position in the same datagram as the new mode."""
    def reply(want: int) -> None:
        fake.mode = want
        ack, hb = fake.ack_msg(cmd, M.MAV_RESULT_ACCEPTED), fake.heartbeat_msg()
        fake.mode = POSCTL
        fake.send(ack, hb, fake.heartbeat_msg())
    return reply


def _pilot_before_ack(fake: FakePx4) -> Callable[[int], None]:
    def reply(want: int) -> None:
        fake.mode = POSCTL
        fake.send(fake.heartbeat_msg(), fake.ack_msg(M.MAV_CMD_DO_SET_MODE,
                                                     M.MAV_RESULT_ACCEPTED))
    return reply


@pytest.mark.parametrize("when", ["before_ack", "with_the_new_mode"])
@pytest.mark.parametrize("action,mode", [("rtl", RTL), ("hover", HOLD), ("land", LAND)])
def test_end_action_race(tmp_path: Path, action: str, mode: int, when: str) -> None:
    async def main() -> None:
        async with flying(tmp_path) as (v, fake):
            _on(fake, mode, _pilot_before_ack(fake) if when == "before_ack"
                else _obey_then_pilot(fake))
            with pytest.raises(PilotOverrideError) as exc:
                await asyncio.wait_for(v.end(action), 20)
            assert f"end action {action}" in str(exc.value)
            await asyncio.sleep(0.3)
    _run(main)
    assert sent_after_foreign(tmp_path / "flight.tlog", POSCTL) == []


@pytest.mark.parametrize("when", ["before_ack", "with_the_new_mode"])
def test_ctrl_c_hold_then_rtl_race(tmp_path: Path, when: str) -> None:
    """The observed race: after Ctrl-C the agent held, a ground station took over, and the
    agent still sent RTL."""
    async def main() -> None:
        async with flying(tmp_path) as (v, fake):
            _on(fake, HOLD, _pilot_before_ack(fake) if when == "before_ack"
                else _obey_then_pilot(fake))
            with pytest.raises(PilotOverrideError) as exc:
                await asyncio.wait_for(v.hold_then_rtl(), 20)
            assert "never sent: rtl" in str(exc.value)
            assert v.end_failures == []
            await asyncio.sleep(0.3)
    _run(main)
    assert sent_after_foreign(tmp_path / "flight.tlog", POSCTL) == []


def test_a_takeover_while_waiting_for_the_landing_ends_it(tmp_path: Path) -> None:
    async def main() -> None:
        async with flying(tmp_path) as (v, fake):
            await asyncio.wait_for(v.end("land"), 20)
            asyncio.get_running_loop().call_later(0.3, fake.take_over, POSCTL)
            # told, not timed out: a timeout returns False (event land_timeout), no error
            with pytest.raises(PilotOverrideError) as exc:
                await asyncio.wait_for(v.wait_landed(30.0), 40)
            assert "landing at the found point" in str(exc.value)
            await asyncio.sleep(0.3)
    _run(main)
    assert sent_after_foreign(tmp_path / "flight.tlog", POSCTL) == []


def test_a_frozen_decision_loop_is_a_stall_and_the_loop_is_told(tmp_path: Path) -> None:
    """Issue 7.3: a freeze longer than the stall timeout used to be hidden by the decision
    loop's kick running before the streamer's check."""
    async def main() -> None:
        async with flying(tmp_path, stall_timeout_s=0.5) as (v, fake):
            n = len(fake.agent_messages("SET_POSITION_TARGET_LOCAL_NED"))
            assert n > 0
            time.sleep(1.2)  # the decision loop blocks the event loop
            with pytest.raises(StallError):
                await v.sleep(0.3)
            await asyncio.sleep(0.3)
            assert v.streamer.stalled
            assert len(fake.agent_messages("SET_POSITION_TARGET_LOCAL_NED")) <= n + 1
    _run(main)


def test_px4_is_switched_to_hold_before_arming(tmp_path: Path) -> None:
    """Issue 12.3: PX4 in a manual mode without RC refuses to arm; the agent now commands
    Hold first."""
    async def main() -> None:
        async with flying(tmp_path, start_mode=POSCTL, command_timeout_s=0.2,
                          command_retries=2) as (v, fake):
            assert v.tel.armed
            cmds = [(m.command, m.param2, m.param3) for m in fake.agent_messages("COMMAND_LONG")
                    if m.command in (M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_COMPONENT_ARM_DISARM)]
            assert cmds[0] == (M.MAV_CMD_DO_SET_MODE, 4, 3)
            assert cmds[1][0] == M.MAV_CMD_COMPONENT_ARM_DISARM
    _run(main)


def test_an_arming_refusal_reports_the_result_and_the_autopilots_words(tmp_path: Path
                                                                        ) -> None:
    """Issue 12.3: each attempt was answered TEMPORARILY_REJECTED with a reason; the agent
    said "no acknowledgement after 6 attempts"."""
    async def main() -> None:
        async with flying(tmp_path, airborne=False, command_timeout_s=0.2,
                          command_retries=3) as (v, fake):
            def refuse() -> int:
                fake.text(M.MAV_SEVERITY_CRITICAL,
                          "Arming denied: Resolve system health failures first")
                return int(M.MAV_RESULT_TEMPORARILY_REJECTED)
            fake.arm_result = refuse
            with pytest.raises(CommandError) as exc:
                await asyncio.wait_for(v.arm_and_takeoff(3.0, 10.0), 20)
            msg = str(exc.value)
            assert "TEMPORARILY_REJECTED" in msg and "no acknowledgement" not in msg
            assert "Resolve system health failures first" in msg
    _run(main)


def test_an_unknown_height_never_ends_the_takeoff_as_success(tmp_path: Path) -> None:
    """Issue 7.5: a NaN height made the take-off loop's comparison false and the climb
    'done'."""
    async def main() -> None:
        async with flying(tmp_path, airborne=False) as (v, fake):
            fake.unknown_height_after_takeoff = True
            with pytest.raises(VehicleError) as exc:
                await asyncio.wait_for(v.arm_and_takeoff(3.0, 1.5), 20)
            assert "unknown height" in str(exc.value)
    _run(main)
