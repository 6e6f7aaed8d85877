"""World placement conventions and the camera rendered through the science core."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim_vehicle.camera import CameraComponent, Pose
from sim_vehicle.clock import SimClock
from sim_vehicle.errors import ConfigError, WorldError
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import mavlink as M
from sim_vehicle.world import World, WorldConfig, level_for_altitude
from tests.sim_vehicle.helpers import small_world
from uav_soil.world import CameraModel, Footprint, VisibilityModel, render_view

WORLD = World(small_world())


def test_map_to_ned_convention() -> None:
    w = World(WorldConfig(seed=2, abundance=0.2, map_size_px=200, resolution_m_px=0.5))
    assert w.center_px == (100.0, 100.0)
    assert w.px_to_ned(100.0, 100.0) == (0.0, 0.0)
    assert w.px_to_ned(110.0, 100.0) == (0.0, 5.0)      # x (col) grows east
    assert w.px_to_ned(100.0, 90.0) == (5.0, 0.0)       # y (row) grows south
    assert w.ned_to_px(*w.px_to_ned(37.0, 151.0)) == pytest.approx((37.0, 151.0))
    assert (w.north_max_m, w.east_min_m) == (50.0, -50.0)


def test_geodetic_round_trip_with_pymap3d() -> None:
    lat, lon, alt = WORLD.ned_to_geodetic(10.0, -20.0, -5.0)
    assert lat > WORLD.home[0] and lon < WORLD.home[1] and alt == pytest.approx(493.0, abs=1e-3)
    assert WORLD.geodetic_to_ned(lat, lon, alt) == pytest.approx((10.0, -20.0, -5.0), abs=1e-6)


def test_height_band_and_levels_match_the_paper_geometry() -> None:
    w = World(WorldConfig(seed=0, abundance=0.2, map_size_px=1000))
    assert w.h_min_m == pytest.approx(2.165, abs=1e-3) and w.h_max_m == pytest.approx(7.578,
                                                                                     abs=1e-3)
    cam = CameraModel(hfov_deg=60.0)
    for level in range(11):
        alt = cam.level_altitude_m(level, w.h_min_m, w.h_max_m)
        assert level_for_altitude(cam, alt, 0.1) == level
        assert w.crop_px_for_altitude(alt) == Footprint().crop_px(level)  # 25, 31, 38, ...
    assert w.level_for_altitude(0.0) == 0 and w.level_for_altitude(100.0) == 10


def test_gray_render_is_the_science_core_observation() -> None:
    w = WORLD
    n, e, alt, yaw = 3.0, -4.0, 4.0, 30.0
    img = w.render(n, e, alt, yaw, np.random.default_rng(5))
    x, y = w.ned_to_px(n, e)
    view = render_view(w.soil.mask, x, y, w.crop_px_for_altitude(alt), out_px=25, yaw_deg=yaw)
    expect = VisibilityModel(theta=0.7).observe(view, w.level_for_altitude(alt),
                                                np.random.default_rng(5))
    assert img.shape == (25, 25) and img.dtype == np.uint8
    assert np.array_equal(img == 255, expect)


def test_rgb_render_has_soil_brown_where_soil_is() -> None:
    w = World(small_world(image_mode="rgb", rgb_px=100, abundance=0.4))
    ys, xs = np.nonzero(w.soil.mask)
    n, e = w.px_to_ned(float(xs[len(xs) // 2]), float(ys[len(ys) // 2]))
    img = w.render(n, e, 2.2, 0.0, np.random.default_rng(0))
    assert img.shape == (100, 100, 3)
    centre = img[45:55, 45:55].reshape(-1, 3).mean(axis=0)
    assert centre[2] > centre[1]  # red over green: brown soil under the camera
    far = w.render(1e3, 1e3, 2.2, 0.0, np.random.default_rng(0))  # off the map: all grass
    assert far.reshape(-1, 3).mean(axis=0)[1] > far.reshape(-1, 3).mean(axis=0)[2]


def test_world_config_rejects_bad_values_and_maps() -> None:
    with pytest.raises(ConfigError):
        WorldConfig(abundance=1.5)
    with pytest.raises(ConfigError):
        WorldConfig(resolution_m_px=float("nan"))
    with pytest.raises(WorldError):
        World(WorldConfig(map_path="/nonexistent/map.png"))


def test_loaded_png_map(tmp_path: object) -> None:
    from pathlib import Path
    mask = np.zeros((60, 80), np.uint8)
    mask[10:20, 50:70] = 255
    p = Path(str(tmp_path)) / "m.png"
    cv2.imwrite(str(p), mask)
    w = World(WorldConfig(map_path=str(p), resolution_m_px=1.0))
    assert (w.soil.width_px, w.soil.height_px) == (80, 60)
    n, e = w.px_to_ned(60.0, 15.0)
    assert w.soil.is_soil(*w.ned_to_px(n, e))


def _camera() -> tuple[CameraComponent, ImageStore]:
    store = ImageStore()
    pose = Pose(lat_deg=47.4, lon_deg=8.5, alt_amsl_m=493.0, height_m=5.0, relative_alt_m=5.0,
                north_m=1.0,
                east_m=2.0, yaw_deg=90.0, q=(math.cos(math.pi / 4), 0.0, 0.0,
                                             math.sin(math.pi / 4)))
    cam = CameraComponent(sysid=1, world=WORLD, clock=SimClock(), pose=lambda: pose,
                          store=store, base_url="http://127.0.0.1:9/",
                          rng=np.random.default_rng(0))
    return cam, store


def _cmd(cam: CameraComponent, command: int, *p: float) -> list[object]:
    params = list(p) + [0.0] * (7 - len(p))
    return cam.handle(M.MAVLink_command_long_message(1, 100, command, 0, *params), 255, 190)


def test_capture_protocol_and_retransmission() -> None:
    cam, store = _camera()
    ack, cap = _cmd(cam, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1)
    assert ack.result == 0 and cap.get_type() == "CAMERA_IMAGE_CAPTURED"
    assert (cap.image_index, cap.capture_result, cap.relative_alt) == (0, 1, 5000)
    assert cap.lat == 474000000 and cap.file_url == "http://127.0.0.1:9/1/0.png"
    assert store.get(1, 0) is not None
    # Same sequence number again (our ACK was lost): no second picture.
    ack2, cap2 = _cmd(cam, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1)
    assert ack2.result == 0 and cam.image_count == 1 and cap2.image_index == 0
    _cmd(cam, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 2)
    # MAVSDK's re-request with a NaN index: resend the recent captures.
    out = _cmd(cam, M.MAV_CMD_REQUEST_MESSAGE, 263, float("nan"))
    assert out[0].result == 0 and [m.image_index for m in out[1:]] == [0, 1]
    out = _cmd(cam, M.MAV_CMD_REQUEST_MESSAGE, 263, 1)
    assert [m.image_index for m in out[1:]] == [1]
    assert _cmd(cam, M.MAV_CMD_REQUEST_MESSAGE, 263, 7)[0].result == M.MAV_RESULT_FAILED
    # Status polls are answered; unknown commands to the camera are UNSUPPORTED.
    for msg_id in (259, 260, 261, 262):
        out = _cmd(cam, M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert out[0].result == 0 and len(out) == 2
    assert _cmd(cam, 400, 1)[0].result == M.MAV_RESULT_UNSUPPORTED


def test_interval_capture_on_sim_time() -> None:
    cam, _ = _camera()
    ack, _first = _cmd(cam, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.5, 3, 0)
    assert ack.result == 0
    for _ in range(200):
        cam.clock.tick()
        cam.step()
    assert cam.image_count == 3 and len(cam.outbox) == 2
    assert _cmd(cam, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.0, 0, 0)[0].result == \
        M.MAV_RESULT_DENIED  # endless capture with no interval


def test_image_store_is_bounded_by_count_and_bytes() -> None:
    store = ImageStore(capacity=3, max_bytes=250)
    for i in range(5):
        store.put(1, i, bytes(100))
    assert store.keys() == [(1, 3), (1, 4)]  # 3 x 100 bytes would exceed 250
    store = ImageStore(capacity=3, max_bytes=10_000)
    for i in range(5):
        store.put(1, i, bytes(10))
    assert store.keys() == [(1, 2), (1, 3), (1, 4)] and store.get(1, 0) is None
