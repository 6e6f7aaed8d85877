"""The real MAVSDK 4 client flies the simulator started as a child process (the CLI path)."""

from __future__ import annotations

import asyncio
import json
import math
import urllib.request
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pymap3d
import pytest

from sim_vehicle.world import World, WorldConfig
from tests.sim_vehicle.helpers import SimProcess, free_udp_port

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.camera import CameraAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import PositionGlobalYaw, PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

T = 20.0  # bound on every single wait


async def first(agen: Any, pred: Any, timeout_s: float = T) -> Any:
    async def go() -> Any:
        async for item in agen:
            if pred(item):
                return item
        return None
    try:
        return await asyncio.wait_for(go(), timeout_s)
    finally:
        await agen.aclose()


async def fly_mission(url: str, camera_url: str | None, *, photos: bool = True
                      ) -> dict[str, Any]:
    """Connect, arm, take off, fly an offboard square, photograph, hold, RTL, land, disarm."""
    out: dict[str, Any] = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=10)
        assert system is not None, "no autopilot discovered"
        tel, act = TelemetryAsync(system), ActionAsync(system)
        off, cam = OffboardAsync(system), CameraAsync(system)
        health = await first(tel.subscribe_health(), lambda h: h.is_global_position_ok
                             and h.is_home_position_ok and h.is_local_position_ok
                             and h.is_armable)
        assert health is not None
        home = await first(tel.subscribe_home(), lambda h: True)
        out["home"] = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)

        await asyncio.wait_for(act.arm(), T)
        assert await first(tel.subscribe_armed(), lambda a: a) is True
        await asyncio.wait_for(act.takeoff(), T)
        pos = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.3)
        assert pos is not None
        assert await first(tel.subscribe_in_air(), lambda a: a) is True

        await asyncio.wait_for(off.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0)), T)
        await asyncio.wait_for(off.start(), T)
        assert await first(tel.subscribe_flight_mode(),
                           lambda m: m == FlightMode.OFFBOARD) is not None
        captures: list[Any] = []

        async def collect() -> None:
            async for ci in cam.subscribe_capture_info():
                captures.append(ci)
        collector = asyncio.ensure_future(collect())
        if photos:
            await first(cam.subscribe_camera_list(), lambda cl: len(cl.cameras) > 0)
        corners = [(6.0, 0.0, 0.0), (6.0, 6.0, 90.0), (0.0, 6.0, 180.0), (0.0, 0.0, 270.0)]
        for k, (n, e, yaw) in enumerate(corners):
            await asyncio.wait_for(off.set_position_ned(PositionNedYaw(n, e, -5.0, yaw)), T)
            pv = await first(tel.subscribe_position_velocity_ned(),
                             lambda p, n=n, e=e: abs(p.position.north_m - n) < 0.3
                             and abs(p.position.east_m - e) < 0.3)
            assert pv is not None, f"corner {k} not reached"
            if photos and k in (1, 2):
                await asyncio.sleep(0.3)  # let the yaw settle
                await asyncio.wait_for(cam.take_photo(100), T)
        if photos:
            for _ in range(200):
                if len(captures) >= 2:
                    break
                await asyncio.sleep(0.05)
        collector.cancel()
        out["captures"] = captures
        if camera_url is not None:  # the images behind the URLs, while the server runs
            out["images"] = {}
            for c in captures:
                with urllib.request.urlopen(c.file_url, timeout=5) as resp:
                    out["images"][c.index] = resp.read()

        # A global setpoint (SET_POSITION_TARGET_GLOBAL_INT), relative altitude.
        lat0, lon0, alt0 = out["home"]
        lat, lon, _ = pymap3d.ned2geodetic(3.0, 3.0, 0.0, lat0, lon0, alt0)
        await asyncio.wait_for(off.set_position_global(PositionGlobalYaw(
            lat, lon, 6.0, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)), T)
        assert await first(tel.subscribe_position_velocity_ned(),
                           lambda p: math.dist((p.position.north_m, p.position.east_m,
                                                p.position.down_m), (3.0, 3.0, -6.0)) < 0.3)

        await asyncio.wait_for(off.stop(), T)
        await asyncio.wait_for(act.hold(), T)
        assert await first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
        # goto_location: DO_REPOSITION as COMMAND_INT, AMSL altitude.
        lat, lon, alt = pymap3d.ned2geodetic(-4.0, 2.0, -5.0, lat0, lon0, alt0)
        await asyncio.wait_for(act.goto_location(lat, lon, alt, 45.0), T)
        assert await first(tel.subscribe_position_velocity_ned(),
                           lambda p: math.dist((p.position.north_m, p.position.east_m,
                                                p.position.down_m), (-4.0, 2.0, -5.0)) < 0.3)
        await asyncio.wait_for(act.return_to_launch(), T)
        assert await first(tel.subscribe_flight_mode(),
                           lambda m: m == FlightMode.RETURN_TO_LAUNCH)
        await first(tel.subscribe_position_velocity_ned(),
                    lambda p: math.hypot(p.position.north_m, p.position.east_m) < 0.5,
                    timeout_s=30)
        await asyncio.wait_for(act.land(), T)
        assert await first(tel.subscribe_in_air(), lambda a: not a, timeout_s=30) is False
        await asyncio.wait_for(act.disarm(), T)
        assert await first(tel.subscribe_armed(), lambda a: not a) is False
        info = await asyncio.wait_for(cam.camera_list(), T) if photos else None
        out["camera_list"] = info
    return out


def test_mavsdk_flies_the_whole_mission(tmp_path: Path) -> None:
    port = free_udp_port()
    tlog = tmp_path / "flight.tlog"
    sim = SimProcess(["--speedup", "10", "--bind", "127.0.0.1:0", "--out",
                      f"udp:127.0.0.1:{port}", "--seed", "4", "--map-size", "400",
                      "--param", "COM_DISARM_LAND=0", "--log", str(tlog)])
    try:
        ready = sim.ready
        assert ready["event"] == "ready" and ready["vehicles"][0]["sysid"] == 1
        assert ready["vehicles"][0]["out"] == [f"127.0.0.1:{port}"]
        camera_url = ready["vehicles"][0]["camera_url"]
        result = asyncio.run(asyncio.wait_for(
            fly_mission(f"udpin://127.0.0.1:{port}", camera_url), 150))
    finally:
        rc = sim.stop()
    assert rc == 0, sim.stderr()
    caps = result["captures"]
    assert len(caps) >= 2
    seen = {c.index: c for c in caps}
    assert {0, 1} <= set(seen)
    cam_list = result["camera_list"]
    assert cam_list is not None and len(cam_list.cameras) == 1
    cinfo = cam_list.cameras[0]
    assert cinfo.component_id == 100
    assert cinfo.focal_length_mm == pytest.approx(6.17 / (2 * math.tan(math.radians(30))),
                                                  rel=1e-3)
    for idx, expect_yaw in ((0, 90.0), (1, 180.0)):
        c = seen[idx]
        assert c.is_success
        # relative to PX4's *current* home, which the PX4 flavour re-estimates after take-off
        # as real PX4 does (docs/sim_vehicle.md): the AMSL altitude is checked against the
        # fixed origin, the relative one only to within that drift
        origin_alt_m = ready["world"]["home"][2]
        assert c.position.absolute_altitude_m - origin_alt_m == pytest.approx(5.0, abs=0.3)
        assert c.position.relative_altitude_m == pytest.approx(5.0, abs=2.5)
        assert c.file_url.startswith(camera_url)
        # The attitude quaternion carries the heading (MAVSDK converts it to Euler too).
        q = c.attitude_quaternion
        yaw = math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y),
                                      1 - 2 * (q.y * q.y + q.z * q.z))) % 360
        assert c.attitude_euler_angle.yaw_deg % 360 == pytest.approx(yaw, abs=0.5)
        assert min(abs(yaw - expect_yaw), 360 - abs(yaw - expect_yaw)) < 5.0
    # Each image is the world seen from the reported pose, through the science core: redo
    # the render from the capture info with the same seeded camera stream.
    world = World(WorldConfig(seed=4, map_size_px=400))
    rng = np.random.default_rng([4, 1, 100])
    for idx in sorted(result["images"]):
        img = cv2.imdecode(np.frombuffer(result["images"][idx], np.uint8), cv2.IMREAD_UNCHANGED)
        assert img.shape == (25, 25) and set(np.unique(img)) <= {0, 255}, idx
        c = seen[idx]
        n, e, d = world.geodetic_to_ned(c.position.latitude_deg, c.position.longitude_deg,
                                        c.position.absolute_altitude_m)
        again = world.render(n, e, -d,  # height above the fixed origin, not the drifted home
                             c.attitude_euler_angle.yaw_deg % 360, rng)
        assert float(np.mean(again == img)) > 0.95, idx
    # The stopped line carries the counters; nothing was rejected on the happy path.
    line = sim.next_line(5.0)
    assert line is not None
    stopped = json.loads(line)
    assert stopped["event"] == "stopped"
    counters = stopped["vehicles"][0]["counters"]
    assert counters["setpoints_accepted"] > 10 and counters["setpoints_rejected"] == 0
    assert stopped["vehicles"][0]["images"] == 2 and not stopped["vehicles"][0]["armed"]
    # The .tlog is readable by pymavlink and holds both directions.
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    kinds: set[str] = set()
    for _ in range(200_000):
        m = log.recv_match()
        if m is None:
            break
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "CAMERA_IMAGE_CAPTURED",
            "SET_POSITION_TARGET_LOCAL_NED"} <= kinds


def test_captured_image_is_downloadable_png(tmp_path: Path) -> None:
    """The camera's file_url serves the PNG over loopback HTTP (pymavlink drives it)."""
    from tests.sim_vehicle.helpers import Gcs
    port = free_udp_port()
    gcs = Gcs(port)
    sim = SimProcess(["--speedup", "10", "--bind", "127.0.0.1:0", "--out",
                      f"udp:127.0.0.1:{port}", "--map-size", "400", "--http-port", "0"])
    try:
        assert gcs.recv("HEARTBEAT", 10.0, src_comp=100) is not None
        ack = gcs.command(2000, 0, 0, 1, 1, comp=100)
        assert ack is not None and ack.result == 0
        cap = gcs.recv("CAMERA_IMAGE_CAPTURED", 5.0)
        assert cap is not None and cap.capture_result == 1
        with urllib.request.urlopen(cap.file_url, timeout=5) as resp:
            assert resp.headers["Content-Type"] == "image/png"
            data = resp.read()
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img.shape == (25, 25) and set(np.unique(img)) <= {0, 255}
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(cap.file_url.replace("/0.png", "/99.png"), timeout=5)
    finally:
        gcs.close()
        assert sim.stop(2) == 0  # SIGINT: a clean stop too
