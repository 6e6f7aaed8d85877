"""Frame conventions and the planner: image ↔ map ↔ NED ↔ WGS84, the north-east yaw test,
clamping to area and band, the found check."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pymap3d
import pytest

from tests.agent.conftest import MISSIONS
from uav_soil.agent import Capture, FlightPlanner, Setpoint, load_mission
from uav_soil.errors import UnknownStateError
from uav_soil.frames import (
    GeoPoint,
    LocalFrame,
    PixelGrid,
    image_offset_to_ned,
    quaternion_to_yaw_deg,
)
from uav_soil.world import render_view

PAPER = MISSIONS / "paper-high-visibility.toml"


def test_pixel_grid_convention_matches_simulator() -> None:
    g = PixelGrid(0.1, cx=500, cy=500)
    assert g.to_ne(500, 500) == (0.0, 0.0)
    n, e = g.to_ne(510, 480)  # 10 px east, 20 px up the image (north)
    assert n == pytest.approx(2.0) and e == pytest.approx(1.0)
    assert g.to_px(n, e) == pytest.approx((510, 480))


def test_local_frame_round_trip_uses_pymap3d() -> None:
    f = LocalFrame(GeoPoint(47.397742, 8.545594, 488.0))
    p = f.to_geodetic(30.0, -40.0, -5.0)
    ref = pymap3d.ned2geodetic(30.0, -40.0, -5.0, 47.397742, 8.545594, 488.0)
    assert (p.lat_deg, p.lon_deg, p.alt_m) == pytest.approx(ref, abs=1e-9)
    assert f.to_ned(p) == pytest.approx((30.0, -40.0, -5.0), abs=1e-6)
    assert p.lat_deg > 47.397742 and p.lon_deg < 8.545594 and p.alt_m > 488.0


@pytest.mark.parametrize(("yaw", "expect"), [
    (0.0, (1.0, 0.0)),     # image top = north: up the image (-v) is north
    (90.0, (0.0, 1.0)),    # heading east: up the image is east
    (180.0, (-1.0, 0.0)),
    (270.0, (0.0, -1.0)),
])
def test_image_up_is_heading(yaw: float, expect: tuple[float, float]) -> None:
    n, e = image_offset_to_ned(0.0, -10.0, yaw, 0.1)
    assert (n, e) == pytest.approx((expect[0], expect[1]), abs=1e-9)


def test_quaternion_yaw() -> None:
    for yaw in (0.0, 45.0, 90.0, 200.0, 359.0):
        h = math.radians(yaw) / 2
        assert quaternion_to_yaw_deg((math.cos(h), 0.0, 0.0, math.sin(h))) == pytest.approx(
            yaw % 360, abs=1e-9)
    assert math.isnan(quaternion_to_yaw_deg((0.0, 0.0, 0.0, 0.0)))
    assert math.isnan(quaternion_to_yaw_deg((math.nan, 0.0, 0.0, 1.0)))


def _ne_blob_map() -> tuple[np.ndarray, float, float]:
    mask = np.zeros((400, 400), np.uint8)
    cx, cy = 200.0, 200.0
    cv2.circle(mask, (int(cx + 14), int(cy - 14)), 9, 255, -1)  # 1.4 m north, 1.4 m east
    return mask, cx, cy


@pytest.mark.parametrize("yaw", [0.0, 90.0, 37.0, 225.0])
def test_soil_north_east_of_home_steps_north_east_at_any_yaw(yaw: float) -> None:
    """The image is rendered by the science core's camera (image top = heading); the
    planner must rotate the step back by the capture's yaw and step north-east."""
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    mask, cx, cy = _ne_blob_map()
    level = m.altitude.start_level
    h = m.altitude.altitude(level)
    crop = pl.footprint.crop_px(level)
    view = render_view(mask, cx, cy, crop, out_px=m.camera.image_px, yaw_deg=yaw)
    assert view.any()  # the blob is in view
    d = pl.decide(Capture(image=view, north_m=0.0, east_m=0.0, height_m=h, yaw_deg=yaw))
    assert d.action is not None and d.action.reason == "centroid"
    sp = d.setpoint
    assert sp.north_m == pytest.approx(1.4, abs=0.35)
    assert sp.east_m == pytest.approx(1.4, abs=0.35)
    assert -sp.down_m == pytest.approx(m.altitude.altitude(level - 1))  # descended one level


def test_capture_pose_not_current_pose_is_the_origin_of_the_step() -> None:
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    mask, cx, cy = _ne_blob_map()
    level = 5
    view = render_view(mask, cx, cy, pl.footprint.crop_px(level), out_px=25)
    d = pl.decide(Capture(image=view, north_m=10.0, east_m=-20.0,
                          height_m=m.altitude.altitude(level), yaw_deg=0.0))
    assert d.setpoint.north_m == pytest.approx(11.4, abs=0.35)
    assert d.setpoint.east_m == pytest.approx(-18.6, abs=0.35)


def test_setpoints_are_clamped_and_never_nan() -> None:
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    lim = 50.0 - m.area.geofence_margin_m
    for sp in (Setpoint(80.0, -90.0, -30.0, 0.0), Setpoint(0.0, 0.0, 0.0, math.nan)):
        out, changed = pl.clamp(sp)
        assert changed and out.is_finite()
        assert -lim <= out.north_m <= lim and -lim <= out.east_m <= lim
        assert m.altitude.h_min_m <= -out.down_m <= m.altitude.h_max_m
    # an empty image at the top of the band near the edge: the step stays inside
    empty = np.zeros((25, 25), np.uint8)
    for _ in range(50):
        d = pl.decide(Capture(image=empty, north_m=49.0, east_m=49.0,
                              height_m=m.altitude.h_max_m, yaw_deg=0.0))
        assert d.setpoint.is_finite()
        assert abs(d.setpoint.north_m) <= lim and abs(d.setpoint.east_m) <= lim


def test_found_criteria_on_the_lowest_level_only() -> None:
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    full = np.full((25, 25), 255, np.uint8)
    d = pl.decide(Capture(image=full, north_m=3.0, east_m=4.0, height_m=m.altitude.h_min_m,
                          yaw_deg=0.0))
    assert d.found and d.action is None and d.soil_fraction == 1.0
    assert (d.setpoint.north_m, d.setpoint.east_m) == (3.0, 4.0)
    d = pl.decide(Capture(image=full, north_m=3.0, east_m=4.0,
                          height_m=m.altitude.altitude(3), yaw_deg=0.0))
    assert not d.found and d.action is not None and d.action.dlevel == -1
    almost = full.copy()
    almost[:2, :] = 0  # 92 % soil: not more than 95 %
    d = pl.decide(Capture(image=almost, north_m=0.0, east_m=0.0, height_m=m.altitude.h_min_m,
                          yaw_deg=0.0))
    assert not d.found


def test_images_of_other_sizes_are_resized_like_the_paper() -> None:
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    big = np.zeros((200, 200), np.uint8)
    big[:, 100:] = 255
    b = pl.binary(big)
    assert b.shape == (25, 25) and b[:, 13:].all() and not b[:, :12].any()
    rgb = np.dstack([big, big, big])
    assert pl.binary(rgb).shape == (25, 25)


@pytest.mark.parametrize("bad", [Setpoint(math.nan, 0.0, -3.0, 0.0),
                                 Setpoint(0.0, math.inf, -3.0, 0.0),
                                 Setpoint(0.0, 0.0, math.nan, 0.0),
                                 Setpoint(math.nan, math.inf, math.nan, 0.0)])
def test_an_unknown_position_never_becomes_a_target(bad: Setpoint) -> None:
    """Issue 7.5: NaN north/east/height used to become home and the lowest level."""
    pl = FlightPlanner(load_mission(PAPER))
    with pytest.raises(UnknownStateError):
        pl.clamp(bad)


def test_an_unknown_height_has_no_level_and_is_never_found() -> None:
    """Issue 7.5: level(NaN) was the lowest level, so a full-soil image at an unknown height
    passed the found test."""
    m = load_mission(PAPER)
    with pytest.raises(UnknownStateError):
        m.altitude.level(math.nan)
    pl = FlightPlanner(m)
    full = np.full((25, 25), 255, np.uint8)
    for pose in ((math.nan, 0.0, m.altitude.h_min_m), (0.0, 0.0, math.nan),
                 (0.0, math.inf, m.altitude.h_min_m)):
        with pytest.raises(UnknownStateError):
            pl.decide(Capture(image=full, north_m=pose[0], east_m=pose[1], height_m=pose[2],
                              yaw_deg=0.0))


def test_found_needs_a_height_inside_the_band() -> None:
    """A full-soil image far below the band's floor (issue 12: 1.14 m under a 2.17 m floor)
    is not a level-0 image; at the floor it is."""
    m = load_mission(PAPER)
    pl = FlightPlanner(m)
    full = np.full((25, 25), 255, np.uint8)
    spacing = (m.altitude.h_max_m - m.altitude.h_min_m) / 10
    low = m.altitude.h_min_m - 2 * spacing - m.speeds.arrive_tolerance_m
    d = pl.decide(Capture(image=full, north_m=0.0, east_m=0.0, height_m=low, yaw_deg=0.0))
    assert not d.found and d.level == 0
    d = pl.decide(Capture(image=full, north_m=0.0, east_m=0.0,
                          height_m=m.altitude.h_min_m - 0.2, yaw_deg=0.0))
    assert d.found
