"""A scripted PX4-like autopilot on real loopback UDP, in the test's own event loop, so a test
can put a foreign mode change exactly where it wants in the agent's ending steps.

It streams HEARTBEAT, SYS_STATUS (health with PX4's pre-arm bit, never in present),
HOME_POSITION, GLOBAL_POSITION_INT and LOCAL_POSITION_NED at 20 Hz, obeys DO_SET_MODE, arming
and take-off (an instant climb), and calls ``on_set_mode`` hooks that may answer otherwise.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M

HOLD = (4 << 16) | (3 << 24)
TAKEOFF = (4 << 16) | (2 << 24)
RTL = (4 << 16) | (5 << 24)
LAND = (4 << 16) | (6 << 24)
OFFBOARD = 6 << 16
POSCTL = 3 << 16
"""PX4 Position mode: what a pilot switches to on the RC."""

_HEALTH = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | M.MAV_SYS_STATUS_SENSOR_GPS)


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


class FakePx4(asyncio.DatagramProtocol):
    """One fake autopilot (sysid 1, compid 1) sending to ``agent_port``."""

    def __init__(self, agent_port: int, *, mode: int = HOLD, sysid: int = 1) -> None:
        self.agent = ("127.0.0.1", agent_port)
        self._sink = _Sink()
        self.mav = M.MAVLink(self._sink, srcSystem=sysid, srcComponent=1)
        self.dec = M.MAVLink(_Sink())
        self.dec.robust_parsing = True
        self.mode = mode
        self.armed = False
        self.height_m = 0.0
        self.transport: asyncio.DatagramTransport | None = None
        self.received: list[M.MAVLink_message] = []
        self.on_set_mode: Callable[[int], bool] | None = None
        """Called with the requested custom_mode; return False to answer it yourself."""
        self.arm_result: Callable[[], int] | None = None
        """Called on an arm command; returns the MAV_RESULT (default: accept in Hold)."""
        self._task: asyncio.Task[None] | None = None
        self.unknown_height_after_takeoff = False
        """After NAV_TAKEOFF, report LOCAL_POSITION_NED z as NaN and climb no further."""

    async def start(self) -> FakePx4:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, local_addr=("127.0.0.1", 0))
        self._task = asyncio.create_task(self._stream(), name="fake-px4")
        return self

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self.transport is not None:
            self.transport.close()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def send(self, *msgs: M.MAVLink_message) -> None:
        """Send messages in one datagram (the agent decodes them in one go)."""
        self._sink.data = b""
        for msg in msgs:
            self.mav.send(msg)
        if self.transport is not None:
            self.transport.sendto(self._sink.data, self.agent)

    def heartbeat_msg(self, custom_mode: int | None = None) -> M.MAVLink_message:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
            self.mode if custom_mode is None else custom_mode,
            M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY, 3)

    def heartbeat(self, custom_mode: int | None = None) -> None:
        self.send(self.heartbeat_msg(custom_mode))

    def take_over(self, custom_mode: int) -> None:
        """A pilot switches mode on the vehicle (heartbeat sent at once)."""
        self.mode = custom_mode
        self.heartbeat()

    def text(self, severity: int, text: str) -> None:
        """As PX4 does: NUL-padded, and a text over 50 characters in chunks of one id."""
        raw = text.encode()
        if len(raw) <= 50:
            self.send(M.MAVLink_statustext_message(severity, raw.ljust(50, b"\0"), 0, 0))
            return
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        parts = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        for seq, part in enumerate(parts):
            self.send(M.MAVLink_statustext_message(severity, part.ljust(50, b"\0"),
                                                   self._text_id, seq))

    def ack_msg(self, cmd: int, result: int) -> M.MAVLink_message:
        return M.MAVLink_command_ack_message(cmd, result, 0, 0, 255, 190)

    def ack(self, cmd: int, result: int) -> None:
        self.send(self.ack_msg(cmd, result))

    async def _stream(self) -> None:
        while True:
            self.heartbeat()
            self.send(M.MAVLink_sys_status_message(
                _HEALTH, _HEALTH, _HEALTH | M.MAV_SYS_STATUS_PREARM_CHECK, 200, 12000, 100, 90,
                0, 0, 0, 0, 0, 0))
            self.send(M.MAVLink_home_position_message(473977420, 85455940, 488000, 0, 0, 0,
                                                      [1, 0, 0, 0], 0, 0, 0))
            self.send(M.MAVLink_global_position_int_message(
                0, 473977420, 85455940, int((488.0 + self.height_m) * 1000),
                int(self.height_m * 1000), 0, 0, 0, 0))
            z = float("nan") if self.unknown_height_after_takeoff and self.armed \
                else -self.height_m
            self.send(M.MAVLink_local_position_ned_message(0, 0.0, 0.0, z, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.05)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for m in self.dec.parse_buffer(data) or []:
            self.received.append(m)
            if m.get_type() == "COMMAND_LONG":
                self._command(m)

    def _command(self, m: M.MAVLink_message) -> None:
        cmd = m.command
        if cmd == M.MAV_CMD_DO_SET_MODE:
            want = (int(m.param2) << 16) | (int(m.param3) << 24)
            if self.on_set_mode is not None and not self.on_set_mode(want):
                return
            self.mode = want
            self.ack(cmd, M.MAV_RESULT_ACCEPTED)
            self.heartbeat()
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            result = (self.arm_result() if self.arm_result is not None
                      else M.MAV_RESULT_ACCEPTED if self.mode == HOLD
                      else M.MAV_RESULT_TEMPORARILY_REJECTED)
            if result == M.MAV_RESULT_ACCEPTED:
                self.armed = m.param1 == 1
            self.ack(cmd, result)
            self.heartbeat()
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            self.mode = TAKEOFF
            self.ack(cmd, M.MAV_RESULT_ACCEPTED)
            if not self.unknown_height_after_takeoff:
                self.height_m = m.param7 - 488.0
            self.heartbeat()
            self.mode = HOLD
        else:
            self.ack(cmd, M.MAV_RESULT_ACCEPTED)

    def agent_messages(self, kind: str) -> list[M.MAVLink_message]:
        return [m for m in self.received if m.get_type() == kind]
