"""A field as it is (issue 21, item 1): each effect is really applied, seeded, off by default.

* Position error: the reported position differs from the truth by the configured σ, and the
  camera renders the truth.
* Wind: it moves a hovering vehicle and tilts it.
* Capture latency: the capture is the vehicle's at exposure, so an image from a latency-shifted
  pose differs from one at the request.
* Lockstep: a client's permits hold the physics (real UDP, pymavlink as the client).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sim_vehicle.camera import CameraComponent
from sim_vehicle.clock import FakeWallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.errors import ConfigError
from sim_vehicle.flavours import Mode
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import mavlink as M
from sim_vehicle.realism import FIELD, RealismConfig
from sim_vehicle.shell import SimThread
from sim_vehicle.vehicle import Vehicle
from sim_vehicle.world import World
from tests.sim_vehicle.helpers import sim_config, small_world
from tests.sim_vehicle.test_autopilot import NAN, cmd, local_sp

WORLD = World(small_world(abundance=0.3))


def _vehicle(realism: RealismConfig, seed: int = 3) -> tuple[Vehicle, FakeWallClock]:
    wall = FakeWallClock(100.0)
    v = Vehicle(config=VehicleConfig(seed=seed, realism=realism), world=WORLD, wall=wall,
                store=ImageStore(), base_url="http://127.0.0.1:1/")
    return v, wall


def _run(v: Vehicle, wall: FakeWallClock, seconds: float) -> None:
    for _ in range(int(round(seconds * 50))):
        v.step()
        wall.advance(0.02)


def _hover(v: Vehicle, wall: FakeWallClock, alt: float = 5.0) -> None:
    _run(v, wall, 1.2)
    ap = v.autopilot
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, WORLD.home[2] + alt) == 0
    _run(v, wall, 15)


def _reported_ne(v: Vehicle) -> tuple[float, float]:
    m = v.autopilot.message(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert m is not None
    n, e, _ = v.autopilot.to_local_ned(v.autopilot.state.pos_ned_m)
    dn, de = m.x - n, m.y - e  # reported minus estimate, in the local frame
    est = v.autopilot.state.pos_ned_m
    return est[0] + dn, est[1] + de


def test_off_by_default_the_report_is_the_truth() -> None:
    v, wall = _vehicle(RealismConfig())
    _hover(v, wall)
    truth = v.pose()
    for _ in range(20):
        _run(v, wall, 0.1)
        rn, re = _reported_ne(v)
        assert (rn, re) == pytest.approx((truth.north_m, truth.east_m), abs=1e-4)
    assert v.autopilot.attitude_rad()[:2] == (0.0, 0.0)  # still air: level


def test_reported_position_differs_from_the_truth_by_the_configured_sigma() -> None:
    v, wall = _vehicle(RealismConfig(gps_noise_m=0.5))
    _hover(v, wall)
    err = []
    for _ in range(400):
        _run(v, wall, 0.1)
        truth = v.pose()  # the camera's pose: where the vehicle is
        rn, re = _reported_ne(v)
        err.append((rn - truth.north_m, re - truth.east_m))
    e = np.asarray(err)
    assert e.std(axis=0) == pytest.approx([0.5, 0.5], rel=0.15)
    assert np.abs(e.mean(axis=0)).max() < 0.1  # white: no bias without the walk


def test_the_bias_walks_and_moves_the_true_vehicle_not_the_report() -> None:
    walk = RealismConfig(gps_bias_walk_m_s=0.3, gps_bias_tau_s=60.0)
    v, wall = _vehicle(walk)
    _hover(v, wall)
    offsets = []
    for _ in range(120):
        _run(v, wall, 1.0)
        truth = v.pose()
        rn, re = _reported_ne(v)
        offsets.append((rn - truth.north_m, re - truth.east_m))
    o = np.asarray(offsets)
    # the autopilot holds its estimate on the setpoint: the report stays, the truth drifts
    assert np.abs(o).max() > 0.5
    steps = np.diff(o, axis=0)
    assert np.abs(steps).max() < 1.0  # a walk, not jumps
    # stationary spread walk * sqrt(tau / 2) = 1.64 m: after 2 minutes well under 3 sigma
    assert np.abs(o).max() < 3 * 0.3 * math.sqrt(30.0)


def test_the_same_seed_draws_the_same_errors_and_another_seed_others() -> None:
    def track(seed: int) -> list[tuple[float, float]]:
        v, wall = _vehicle(FIELD, seed)
        _hover(v, wall)
        out = []
        for _ in range(20):
            _run(v, wall, 0.1)
            out.append(_reported_ne(v))
        return out
    assert track(3) == track(3)
    assert track(3) != track(4)


def test_wind_moves_a_hovering_vehicle_and_tilts_it() -> None:
    still, wall0 = _vehicle(RealismConfig())
    windy, wall1 = _vehicle(RealismConfig(wind_m_s=5.0, gust_m_s=8.0, wind_from_deg=270.0))
    for v, wall in ((still, wall0), (windy, wall1)):
        _hover(v, wall)
    hold = still.autopilot.state.pos_ned_m
    dev, tilt_east = [], []
    for _ in range(300):
        _run(still, wall0, 0.1)
        _run(windy, wall1, 0.1)
        assert still.autopilot.state.pos_ned_m == hold  # still air: exactly on its target
        n, e, _ = windy.autopilot.state.pos_ned_m
        dev.append(math.hypot(n - hold[0], e - hold[1]))
        roll, _, _ = windy.autopilot.attitude_rad()
        tilt_east.append(roll)  # heading north: a westerly is leaned into with a left roll
    assert max(dev) > 0.1  # gusts push it off its point...
    assert float(np.median(dev)) < 1.0  # ...and the position controller brings it back
    assert float(np.mean(tilt_east)) < -math.radians(3.0)  # leans west, into the wind


def test_an_image_from_a_latency_shifted_pose_differs() -> None:
    """The camera fires ``capture_latency_ms`` after the request: moving at 4 m/s, the image
    and the pose sent with it are the vehicle's then, not at the request."""
    def shoot(latency_ms: float) -> tuple[np.ndarray, float, int]:
        v, wall = _vehicle(RealismConfig(capture_latency_ms=latency_ms))
        _hover(v, wall, alt=2.2)
        ap = v.autopilot
        for _ in range(10):  # PX4 wants a setpoint stream before OFFBOARD
            local_sp(ap, 15.0, 0.0, -2.2)
            _run(v, wall, 0.02)
        assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_ACCEPTED
        assert ap.mode == Mode.OFFBOARD
        for _ in range(40):  # under way north, the stream kept up
            local_sp(ap, 15.0, 0.0, -2.2)
            _run(v, wall, 0.05)
        assert ap.state.vel_ned_m_s[0] > 1.0
        cam = v.camera
        assert isinstance(cam, CameraComponent)
        t_req = v.clock.time_boot_ms
        replies = cam.handle(M.MAVLink_command_long_message(
            1, 100, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 1, 1, 0, 0, 0), 255, 190)
        got = [m for m in replies if m.get_type() == "CAMERA_IMAGE_CAPTURED"]
        if not got:
            assert latency_ms > 0 and [m.get_type() for m in replies] == ["COMMAND_ACK"]
            for _ in range(100):
                local_sp(ap, 15.0, 0.0, -2.2)
                _run(v, wall, 0.02)
                got = [m for m in cam.outbox if m.get_type() == "CAMERA_IMAGE_CAPTURED"]
                if got:
                    break
        assert len(got) == 1
        png = cam.store.get(1, int(got[0].image_index))
        assert png is not None
        img = np.frombuffer(png, np.uint8)
        return img, got[0].lat / 1e7, int(got[0].time_boot_ms) - t_req

    now_img, now_lat, now_dt = shoot(0.0)
    late_img, late_lat, late_dt = shoot(200.0)
    assert now_dt == 0 and late_dt == 200  # exposure 200 ms after the request
    assert late_lat > now_lat  # reported where it was at exposure: further north
    assert not np.array_equal(now_img, late_img)  # another piece of ground


def test_bad_values_are_refused_with_the_field_named() -> None:
    with pytest.raises(ConfigError, match="gust_m_s"):
        RealismConfig(wind_m_s=5.0, gust_m_s=3.0)
    with pytest.raises(ConfigError, match="gps_noise_m"):
        RealismConfig(gps_noise_m=-1.0)
    with pytest.raises(ConfigError, match="capture_latency_ms"):
        RealismConfig(capture_latency_ms=math.nan)


def test_lockstep_permits_hold_the_physics_over_udp() -> None:
    from dataclasses import replace

    from pymavlink import mavutil

    cfg = sim_config(speedup=50.0)
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, lockstep=True))
    with SimThread(cfg) as st:
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{st.port()}", source_system=255,
                                         dialect="common")
        try:
            assert isinstance(gcs.mav, mavlink2.MAVLink)
            gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(0.5)  # at 50x, free running would be 25 s of sim time by now
            assert st.vehicle.clock.time_s == 0.0  # held at boot for the first permit
            gcs.mav.named_value_int_send(0, b"sim_until", 2000)
            end = time.monotonic() + 5.0
            while st.vehicle.clock.time_boot_ms < 2000 and time.monotonic() < end:
                time.sleep(0.01)
            time.sleep(0.3)
            assert st.vehicle.clock.time_boot_ms == 2000  # ran to the permit, not beyond
            time.sleep(2.2)  # no further permit for LOCKSTEP_IDLE_WALL_S: free again
            assert st.vehicle.clock.time_boot_ms > 2000
        finally:
            gcs.close()
