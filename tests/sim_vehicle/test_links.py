"""Links: signing, several vehicles in one process, the camera following another autopilot,
and lossy links."""

from __future__ import annotations

import asyncio
import os
import threading
import time
from dataclasses import replace

import pytest
from pymavlink import mavutil

from sim_vehicle.config import LinkConfig
from sim_vehicle.follow import FollowCamera
from sim_vehicle.mav import mavlink as M
from sim_vehicle.shell import SimThread
from tests.sim_vehicle.helpers import (
    Gcs,
    free_udp_port,
    sim_config,
    sim_thread,
    small_world,
    wait_until,
)

KEY = bytes.fromhex("42" * 32)


def _follower(follow_port: int, out_port: int, **kw: bool) -> tuple[FollowCamera,
                                                                    threading.Thread]:
    """A follower camera listening on ``follow_port``, sending to ``out_port``, on its own
    event loop once the caller starts the thread (stopped with ``request_stop``)."""
    cam = FollowCamera(world_config=small_world(), follow=f"udpin:127.0.0.1:{follow_port}",
                       sysid=1, link=LinkConfig(bind=("127.0.0.1", 0),
                                                outs=(("127.0.0.1", out_port),)),
                       out=open(os.devnull, "w"), **kw)  # noqa: SIM115 - closed on exit
    return cam, threading.Thread(target=lambda: asyncio.run(cam.main()), daemon=True)
NAN = float("nan")


def test_signing_rejects_unsigned_commands(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0, signing_key=KEY) as st:
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        time.sleep(0.2)  # EKF ready
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        assert not st.vehicle.autopilot.armed
        # A station with the key talks to the vehicle's socket directly.
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{st.port()}",
                                          source_system=254, source_component=190)
        try:
            conn.setup_signing(KEY, sign_outgoing=True)
            conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                       0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
            assert ack is not None and ack.result == 0 and ack._signed
            assert st.vehicle.autopilot.armed
        finally:
            conn.close()
        assert st.sim.links[0].endpoint.unsigned_rejected >= 1


def test_count_runs_several_vehicles_in_one_process() -> None:
    cfg = sim_config(speedup=20.0, count=3)
    with SimThread(cfg) as st:
        ready = st.ready
        assert ready is not None
        assert [v["sysid"] for v in ready["vehicles"]] == [1, 2, 3]
        for i in range(3):
            conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{st.port(i)}",
                                              source_system=255)
            try:
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                hb = None
                end = time.monotonic() + 5.0
                while time.monotonic() < end:
                    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                    if hb is not None and hb.get_srcComponent() == 1:
                        break
                assert hb is not None and hb.get_srcSystem() == i + 1
                conn.mav.command_long_send(i + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
                assert ack is not None and ack.get_srcSystem() == i + 1
            finally:
                conn.close()
        armed = [v.autopilot.armed for v in st.sim.vehicles]
        assert armed == [True, True, True]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_camera_follows_another_autopilot(autopilot: str) -> None:
    # ArduPilot streams nothing unasked: the follower must request the position itself.
    follow_port, gcs_port, pilot_port = free_udp_port(), free_udp_port(), free_udp_port()
    base = sim_config(speedup=5.0, autopilot=autopilot, ekf_ready_s=0.5)
    cfg = replace(base, vehicle=replace(base.vehicle, camera=False),
                  link=replace(base.link, outs=(("127.0.0.1", follow_port),
                                                ("127.0.0.1", pilot_port))))
    pilot, photographer = Gcs(pilot_port), Gcs(gcs_port)
    cam, t = _follower(follow_port, gcs_port)
    try:
        with SimThread(cfg) as st:
            t.start()
            assert pilot.recv("HEARTBEAT", 5.0, src_comp=1) is not None
            if autopilot == "ardupilot":
                assert wait_until(lambda: pilot.command(176, 1, 4).result == 0, 5.0, 0.1)
            else:
                time.sleep(0.3)
            assert pilot.command(400, 1).result == 0
            alt = 4.0 if autopilot == "ardupilot" else 488.0 + 4.0
            assert pilot.command(22, *[0.0 if autopilot == "ardupilot" else NAN] * 6,
                                 alt).result == 0
            assert wait_until(lambda: st.vehicle.autopilot.state.height_m > 3.9, 15.0)
            hb = photographer.recv("HEARTBEAT", 5.0, src_comp=100)
            assert hb is not None and hb.type == M.MAV_TYPE_CAMERA
            assert wait_until(lambda: cam.pose() is not None and cam.pose().height_m > 3.9,
                              10.0)
            ack = photographer.command(2000, 0, 0, 1, 1, comp=100)
            assert ack is not None and ack.result == 0
            cap = photographer.recv("CAMERA_IMAGE_CAPTURED", 5.0)
            assert cap is not None and cap.capture_result == 1
            assert abs(cap.relative_alt - 4000) < 150
            lat, lon, _ = st.sim.world.ned_to_geodetic(*st.vehicle.autopilot.state.pos_ned_m)
            assert abs(cap.lat - lat * 1e7) < 50 and abs(cap.lon - lon * 1e7) < 50
            assert cam.store.get(1, 0) is not None
    finally:
        cam.request_stop()
        t.join(timeout=5)
        pilot.close()
        photographer.close()


def test_lossy_link_still_flies(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0, loss=0.3) as st:
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        time.sleep(0.2)
        for _ in range(20):  # retry like a real client: 30 % of packets vanish each way
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.3)
            if ack is not None and ack.result == 0:
                break
        assert st.vehicle.autopilot.armed
        assert st.sim.links[0].dropped > 0


def test_latency_delays_both_directions(gcs: Gcs, gcs_port: int) -> None:
    with sim_thread(out_port=gcs_port, speedup=20.0, latency_ms=60.0) as st:
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        t0 = time.monotonic()
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        rtt = time.monotonic() - t0
        assert ack is not None and ack.result == 0
        assert rtt >= 0.11  # 60 ms in, 60 ms out: a lower bound, never a speed assertion
        assert st.sim.links[0].handler_errors == 0


def test_heartbeats_keep_wall_time_when_sim_time_is_slow(gcs: Gcs, gcs_port: int) -> None:
    # At 0.2x one sim-second is five wall-seconds; a ground station still needs >= 1 Hz.
    # Counted in sim time: heartbeats at 1 Hz of sim time would take 4 sim-s (20 wall-s) for
    # the next four; paced by the wall clock they come in well under one sim-second (a busy
    # host only slows sim time further).
    with sim_thread(out_port=gcs_port, speedup=0.2) as st:
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        sim0 = st.sim.sim_time_s
        for _ in range(4):
            assert gcs.recv("HEARTBEAT", 10.0, src_comp=1) is not None
        assert st.sim.sim_time_s - sim0 < 1.0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_follower_takes_home_from_the_autopilot_unless_told(autopilot: str) -> None:
    # The SITL's home is not the follower's default (as SIH's 489.4 m is not 488 m).
    follow_port, gcs_port = free_udp_port(), free_udp_port()
    sitl_world = small_world(home_lat_deg=47.3977432, home_lon_deg=8.5455939, home_alt_m=489.4)
    base = sim_config(speedup=5.0, autopilot=autopilot, ekf_ready_s=0.5, world=sitl_world)
    cfg = replace(base, vehicle=replace(base.vehicle, camera=False),
                  link=replace(base.link, outs=(("127.0.0.1", follow_port),)))
    photographer = Gcs(gcs_port)
    cam, t = _follower(follow_port, gcs_port, home_from_autopilot=True)
    assert cam.pose() is None
    try:
        with SimThread(cfg) as st:
            t.start()
            assert wait_until(lambda: cam.home_known and cam.pose() is not None, 15.0)
            assert cam.world.home == pytest.approx(sitl_world_home(st), abs=1e-6)
            pose = cam.pose()
            assert pose is not None and abs(pose.height_m) < 0.05
            assert abs(pose.north_m) < 0.05 and abs(pose.east_m) < 0.05
    finally:
        cam.request_stop()
        t.join(timeout=5)
        photographer.close()
    fixed = FollowCamera(world_config=small_world(), follow="udpin:127.0.0.1:0", sysid=1,
                         link=LinkConfig(bind=("127.0.0.1", 0), outs=()),
                         out=open("/dev/null", "w"))  # noqa: SIM115
    assert fixed.home_known and fixed.world.home[2] == 488.0


def sitl_world_home(st: SimThread) -> tuple[float, float, float]:
    lat, lon, alt = st.sim.world.home
    return (round(lat * 1e7) / 1e7, round(lon * 1e7) / 1e7, round(alt * 1000) / 1000)


def _send(gcs: Gcs, msg: object, port: int) -> None:
    gcs.conn.port.sendto(msg.pack(gcs.conn.mav), ("127.0.0.1", port))  # type: ignore[attr-defined]


def _captures(gcs: Gcs, seconds: float) -> list[int]:
    out: list[int] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = gcs.recv("CAMERA_IMAGE_CAPTURED", 0.2)
        if m is not None:
            out.append(int(m.image_index))
    return out


def test_duplicate_camera_forwards_a_follower_s_traffic_as_px4_sitl_does() -> None:
    """PX4's forwarding beside a follower camera: what the agent sends the camera reaches it
    through the autopilot and directly, and each capture comes back both ways."""
    follow_port, agent_port = free_udp_port(), free_udp_port()
    base = sim_config(speedup=5.0, ekf_ready_s=0.5)
    cfg = replace(base, vehicle=replace(base.vehicle, camera=False,
                                        quirks=frozenset({"duplicate-camera"})),
                  link=replace(base.link, outs=(("127.0.0.1", follow_port),
                                                ("127.0.0.1", agent_port))))
    agent = Gcs(agent_port)
    cam, t = _follower(follow_port, agent_port)
    try:
        with SimThread(cfg) as st:
            t.start()
            sim_port = st.port()
            assert wait_until(lambda: st.vehicle.autopilot.ekf_ready, 10.0)
            mav = agent.conn.mav
            _send(agent, mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), sim_port)
            _send(agent, mav.command_long_encode(1, 1, 22, 0, *[NAN] * 6, 488.0 + 4.0),
                  sim_port)
            assert wait_until(lambda: cam.pose() is not None and cam.pose().height_m > 3.5,
                              20.0)
            cam_port = cam.links[1].bind[1]  # the follower's --out socket, as the agent hears it
            def shoot(seq: float) -> object:
                return mav.command_long_encode(1, 100, M.MAV_CMD_IMAGE_START_CAPTURE, 0,
                                               0, 0, 1, seq, 0, 0, 0)
            agent.drain()
            _send(agent, shoot(0), sim_port)  # only to the autopilot: it forwards it
            assert _captures(agent, 2.0) == [0]
            # As the agent answers every peer it hears: through the autopilot and directly.
            agent.drain()
            _send(agent, shoot(0), sim_port)
            _send(agent, shoot(0), cam_port)
            assert sorted(_captures(agent, 2.0)) == [1, 2]  # no sequence: shot twice
            agent.drain()
            _send(agent, shoot(7), sim_port)
            _send(agent, shoot(7), cam_port)
            assert _captures(agent, 2.0) == [3, 3]  # one shot, heard twice
            assert cam.camera is not None and cam.camera.image_count == 4
    finally:
        cam.request_stop()
        t.join(timeout=5)
        agent.close()


def test_follower_keeps_the_first_home_as_the_agent_does() -> None:
    """The agent measures every height from the first HOME_POSITION it hears and keeps it;
    PX4 re-sets home at arming (and re-estimates its altitude). A follower that took the
    later home put its camera's ground up to ~0.5 m off the agent's on real PX4 SIH, so the
    images came from another height than the agent believed. The follower keeps the first."""
    from sim_vehicle.mav import mavlink as mv

    cam = FollowCamera(world_config=small_world(), follow="udpin:127.0.0.1:0", sysid=1,
                       link=LinkConfig(bind=("127.0.0.1", 0), outs=()),
                       out=open("/dev/null", "w"), home_from_autopilot=True)  # noqa: SIM115
    enc, dec = mv.MAVLink(None, srcSystem=1, srcComponent=1), mv.MAVLink(None)

    def feed(msg: object) -> None:
        cam._on_message(dec.decode(bytearray(msg.pack(enc))), ("127.0.0.1", 14540))  # type: ignore[attr-defined]

    def home(alt_m: float, lat_e7: int = 473977432) -> object:
        return mv.MAVLink_home_position_message(lat_e7, 85455939, round(alt_m * 1000), 0, 0, 0,
                                                [1.0, 0.0, 0.0, 0.0], 0, 0, 0)

    def gpi(alt_m: float, rel_m: float) -> object:
        return mv.MAVLink_global_position_int_message(1000, 473977432, 85455939,
                                                      round(alt_m * 1000), round(rel_m * 1000),
                                                      0, 0, 0, 0)

    feed(home(489.4))
    feed(gpi(489.4, 0.0))
    feed(home(489.1, lat_e7=473977460))  # the re-set at arming, still on the ground
    feed(gpi(493.4, 4.3))  # airborne: 4 m above the first home
    feed(home(489.9))  # an in-flight re-estimate
    assert cam.world.home[2] == pytest.approx(489.4, abs=1e-6)
    assert cam.world.home[0] == pytest.approx(47.3977432, abs=1e-9)
    pose = cam.pose()
    assert pose is not None and pose.height_m == pytest.approx(4.0, abs=1e-6)
