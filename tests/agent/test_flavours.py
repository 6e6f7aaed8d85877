"""An autopilot flavour is one object chosen once from HEARTBEAT.autopilot: a third flavour
defined and registered in this one file flies through connect, readiness, arming, take-off
and the setpoint stream, against a scripted autopilot on real loopback UDP."""

from __future__ import annotations

import asyncio
import dataclasses
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.agent.conftest import MISSIONS
from tests.agent.fake_autopilot import POSCTL, FakePx4, M
from uav_soil.agent import Setpoint, Vehicle, load_mission
from uav_soil.errors import CommandError, VehicleError
from uav_soil.field.geometry import FieldShape
from uav_soil.records._events import EventLog
from uav_soil.vehicle import flavours
from uav_soil.vehicle._fence import fence_preview
from uav_soil.vehicle._link import MavLink
from uav_soil.vehicle._modes import FlightMode
from uav_soil.vehicle._telemetry import Readiness

PAPER = MISSIONS / "paper-high-visibility.toml"
VEHICLE_PKG = Path(__file__).resolve().parents[2] / "uav_soil" / "vehicle"

# -- the third flavour: everything it takes ------------------------------------------------

_TOY_MODES = {(4, 3): FlightMode.HOLD, (4, 2): FlightMode.TAKEOFF, (6, 0): FlightMode.OFFBOARD,
              (4, 6): FlightMode.LAND}
_TOY_STREAM = (M.MAVLINK_MSG_ID_ATTITUDE, 123_456)


@dataclass(frozen=True, kw_only=True)
class ToyFlavour(flavours.Flavour):
    """A made-up autopilot: PX4's mode numbers, its own readiness and stream request."""

    def decode_mode(self, custom_mode: int) -> FlightMode:
        key = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return _TOY_MODES.get(key, FlightMode.OTHER)

    def set_mode_args(self, mode: FlightMode, *, armed: bool) -> tuple[float, ...]:
        for (main, sub), m in _TOY_MODES.items():
            if m is mode:
                return (float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))
        raise CommandError(f"Toy has no mode for {mode.value}")

    def ready(self, r: Readiness) -> bool:
        return r.home and r.global_pos and r.local_pos  # no health check at all


TOY = ToyFlavour(name="toy", label="Toy", mav_autopilot=M.MAV_AUTOPILOT_PPZ,
                 pre_arm_mode=FlightMode.HOLD,
                 takeoff_modes=frozenset({FlightMode.HOLD, FlightMode.TAKEOFF}),
                 takeoff_alt_amsl=True, fence_vertex_limit=12, streams=(_TOY_STREAM,),
                 offboard_prime_s=0.1)


@pytest.fixture
def toy() -> Iterator[flavours.Flavour]:
    flavours.register(TOY)
    try:
        yield TOY
    finally:
        flavours.unregister(TOY)


class FakeToy(FakePx4):
    """The scripted autopilot, announcing itself as the toy's MAV_AUTOPILOT."""

    def heartbeat_msg(self, custom_mode: int | None = None) -> M.MAVLink_message:
        hb = super().heartbeat_msg(custom_mode)
        hb.autopilot = M.MAV_AUTOPILOT_PPZ
        return hb


async def _fly_toy(tmp: Path) -> tuple[str, flavours.Flavour, list[M.MAVLink_message]]:
    m = load_mission(PAPER)
    spec = dataclasses.replace(m.safety, connect_timeout_s=10.0)
    events = EventLog(tmp / "events.jsonl")
    try:
        async with MavLink("udpin://127.0.0.1:0") as link:
            fake = await FakeToy(link.local_port, mode=POSCTL).start()
            try:
                async with Vehicle(link, spec, events, started_by_us=True) as v:
                    await asyncio.wait_for(v.connect(), 10)
                    await asyncio.wait_for(v.wait_ready(), 10)
                    await asyncio.wait_for(v.arm_and_takeoff(3.0, 10.0), 20)
                    await asyncio.wait_for(v.start_setpoints(Setpoint(0.0, 0.0, -3.0, 0.0)), 10)
                    assert v.tel.mode is FlightMode.OFFBOARD and v.tel.armed
                    return v.autopilot, v.flavour, fake.agent_messages("COMMAND_LONG")
            finally:
                await fake.stop()
    finally:
        events.close()


def test_a_third_flavour_registered_in_one_file_is_selected_and_flies(
        toy: flavours.Flavour, tmp_path: Path) -> None:
    name, chosen, commands = asyncio.run(asyncio.wait_for(_fly_toy(tmp_path), 60))
    assert name == "toy" and chosen is toy
    streams = [(int(c.param1), int(c.param2)) for c in commands
               if c.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert streams == [_TOY_STREAM]  # the toy's stream request, and nothing of ArduPilot's
    takeoff = [c for c in commands if c.command == M.MAV_CMD_NAV_TAKEOFF]
    assert takeoff and takeoff[0].param7 == pytest.approx(488.0 + 3.0)  # AMSL, as declared
    modes = [(int(c.param2), int(c.param3)) for c in commands
             if c.command == M.MAV_CMD_DO_SET_MODE]
    assert modes[0] == (4, 3) and modes[-1] == (6, 0)  # pre-arm HOLD, then OFFBOARD
    preview = fence_preview(FieldShape.box(north_min_m=0, north_max_m=50, east_min_m=0,
                                            east_max_m=50), 2.0)
    assert list(preview) == ["px4", "ardupilot", "toy"]  # the built-in ones first
    assert preview["toy"]["limit"] == 12


async def _connect_only(tmp: Path) -> None:
    m = load_mission(PAPER)
    spec = dataclasses.replace(m.safety, connect_timeout_s=5.0)
    events = EventLog(tmp / "events.jsonl")
    try:
        async with MavLink("udpin://127.0.0.1:0") as link:
            fake = await FakeToy(link.local_port).start()
            try:
                async with Vehicle(link, spec, events, started_by_us=True) as v:
                    await asyncio.wait_for(v.connect(), 10)
            finally:
                await fake.stop()
    finally:
        events.close()


def test_an_autopilot_without_a_flavour_is_refused_at_connect(tmp_path: Path) -> None:
    with pytest.raises(VehicleError, match=r"unsupported \(9\).*only PX4 and ArduPilot"):
        asyncio.run(asyncio.wait_for(_connect_only(tmp_path), 30))


@pytest.mark.parametrize("name", ["px4", "ardupilot"])
def test_each_builtin_flavour_decodes_the_modes_it_encodes(name: str) -> None:
    f = flavours.named(name)
    assert flavours.for_heartbeat(f.mav_autopilot) is f
    encodable = 0
    for mode in FlightMode:
        try:
            _, main, sub = f.set_mode_args(mode, armed=False)
        except CommandError:
            continue
        encodable += 1
        custom = int(main) if name == "ardupilot" else (int(main) << 16) | (int(sub) << 24)
        assert f.decode_mode(custom) is mode
    assert encodable >= 4  # hold, land, rtl, offboard at least


def test_the_vehicle_package_has_no_flavour_string_branch() -> None:
    """Flavour knowledge lives in vehicle/flavours/: nothing else names an autopilot."""
    found = [f"{p.relative_to(VEHICLE_PKG)}:{i}" for p in VEHICLE_PKG.rglob("*.py")
             if "flavours" not in p.parts
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if re.search(r"""["'](px4|ardupilot)["']""", line, re.IGNORECASE)]
    assert found == []
