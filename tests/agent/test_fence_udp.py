"""The fence over real loopback UDP: the agent's client uploads the field to sim-vehicle and
reads it back; the simulator then refuses setpoints outside it and its fence failsafe fires on
a breach; too many vertices are refused with NO_SPACE and the old fence kept."""

from __future__ import annotations

import asyncio
import math
import time

from tests.sim_vehicle.helpers import free_udp_port, sim_thread
from uav_soil.field.geometry import FieldShape, fence_rings
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.vehicle._fence import (
    FenceDownload,
    FenceItem,
    FenceUpload,
    compare_items,
    fence_items,
    run_transfer,
)
from uav_soil.vehicle._link import MavLink, Msg
from uav_soil.vehicle._link import mavlink as M

HOME = GeoPoint(47.397742, 8.545594, 488.0)  # the simulator's default home
FIELD = FieldShape.from_rings([(-12, -12), (-12, 12), (12, 12), (12, 4), (3, 4), (3, -4),
                               (12, -4), (12, -12)],   # a U opening north
                              [[(-8, -2), (-8, 2), (-5, 2), (-5, -2)]])  # a pond in its base
NAN = math.nan


async def _until(pred: object, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():  # type: ignore[operator]
            return True
        await asyncio.sleep(0.02)
    return bool(pred())  # type: ignore[operator]


async def _command(link: MavLink, cmd: int, *p: float) -> int:
    fut = link.expect(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)
    params = [float(x) for x in p] + [0.0] * (7 - len(p))
    for attempt in range(5):
        link.send(M.MAVLink_command_long_message(1, 1, cmd, attempt, *params))
        done, _ = await asyncio.wait({fut}, timeout=1.0)
        if done:
            return int(fut.result().result)
    fut.cancel()
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


def _kw() -> dict[str, object]:
    return {"target_system": 1, "own_system": 255, "timeout_s": 0.5, "retries": 4}


async def _fly(port: int, st: object) -> dict[str, object]:
    ap = st.vehicle.autopilot  # type: ignore[attr-defined]
    out: dict[str, object] = {}
    async with MavLink(f"udpin://127.0.0.1:{port}") as link:
        hb = link.expect(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        await asyncio.wait_for(hb, 10.0)
        rings = fence_rings(FIELD, margin_m=1.0, max_vertices=64)
        items = fence_items(rings, LocalFrame(HOME))
        up = FenceUpload(items, **_kw())  # type: ignore[arg-type]
        await asyncio.wait_for(run_transfer(link, up), 30.0)
        down = FenceDownload(**_kw())  # type: ignore[arg-type]
        await asyncio.wait_for(run_transfer(link, down), 30.0)
        out.update(up_error=up.error, down_error=down.error, diff=compare_items(items, down.items),
                   n=len(items), stored=len(ap.fence.items))
        # too many vertices: NO_SPACE, and the fence read back is still ours
        big = tuple(FenceItem(command=items[0].command, vertex_count=65, lat_e7=items[0].lat_e7,
                              lon_e7=items[0].lon_e7) for _ in range(65))
        refused = FenceUpload(big, **_kw())  # type: ignore[arg-type]
        await asyncio.wait_for(run_transfer(link, refused), 30.0)
        again = FenceDownload(**_kw())  # type: ignore[arg-type]
        await asyncio.wait_for(run_transfer(link, again), 30.0)
        out.update(refused=refused.error, kept=compare_items(items, again.items))
        # fly: take off at home (in the U's base), then try to leave
        assert await _until(lambda: ap.prearm_ok(), 10.0)
        out["arm"] = await _command(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        out["takeoff"] = await _command(link, M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN,
                                        NAN, HOME.alt_m + 4.0)
        assert await _until(lambda: ap.state.height_m > 3.5, 20.0)

        def sp(n: float, e: float, vn: float = 0.0, mask: int = 0x9F8) -> Msg:
            return M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, n, e, -4.0, vn, 0, 0, 0, 0, 0, 0, 0)
        before = ap.counters.setpoints_out_of_fence
        link.send(sp(6.0, 0.0))    # in the U's gap: inside the old box, outside the fence
        link.send(sp(-6.5, 0.0))   # over the pond
        assert await _until(lambda: ap.counters.setpoints_out_of_fence >= before + 2, 5.0)
        out["refused_setpoints"] = ap.counters.setpoints_out_of_fence - before
        # a velocity target north: nothing checks it until the vehicle crosses into the gap
        for _ in range(10):
            link.send(sp(0, 0, 1.5, 0xDC7))
            await asyncio.sleep(0.05)
        out["offboard"] = await _command(link, M.MAV_CMD_DO_SET_MODE, 129, 6, 0)
        rtl = link.expect(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                          and (m.custom_mode >> 16) & 0xFF == 4
                          and (m.custom_mode >> 24) & 0xFF == 5)
        end = time.monotonic() + 30.0
        while not rtl.done() and time.monotonic() < end:
            link.send(sp(0, 0, 1.5, 0xDC7))
            await asyncio.sleep(0.05)
        out["rtl_heartbeat"] = rtl.done()
        rtl.cancel()
        out["failsafes"] = list(ap.counters.failsafes)
        out["breach_north_m"] = ap.state.pos_ned_m[0]
    return out


def test_fence_upload_read_back_and_breach_over_udp() -> None:
    port = free_udp_port()
    with sim_thread(out_port=port, speedup=10.0) as st:
        out = asyncio.run(_fly(port, st))
    assert out["up_error"] is None and out["down_error"] is None and out["diff"] is None
    assert out["n"] == out["stored"] == 12
    assert out["refused"] == ("the vehicle refused the fence of 65 vertices: "
                              "MAV_MISSION_NO_SPACE")
    assert out["kept"] is None
    assert out["arm"] == out["takeoff"] == out["offboard"] == M.MAV_RESULT_ACCEPTED
    assert out["refused_setpoints"] == 2
    assert out["rtl_heartbeat"] is True and out["failsafes"] == ["geofence"]
    assert 2.9 < float(out["breach_north_m"]) < 4.5  # at the gap's edge (north 3), not beyond
