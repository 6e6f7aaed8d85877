"""Settling and arrival under noise (issue 21, item 2): the arrival is judged on the mean of
the reported positions, to a footprint pixel, widened by what that mean cannot resolve; no
stillness is asked that a vehicle on consumer GNSS cannot reach. The old rule (0.25 m held
sample by sample for 2 s) never settled under 0.3 m of jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uav_soil.flight._record import SETTLE_WINDOW_S, Settling, pixel_tolerance_m
from uav_soil.vehicle._modes import Telemetry
from uav_soil.vehicle._targets import Setpoint

SP = Setpoint(3.0, -2.0, -2.1650635094611, 0.0)
TOL_M = pixel_tolerance_m(-SP.down_m, 60.0, 25)


def _tel(t_ms: int, n: float, e: float, d: float, v: float = 0.0) -> Telemetry:
    tel = Telemetry()
    tel.north_m, tel.east_m, tel.down_m = n, e, d
    tel.vn_m_s, tel.ve_m_s, tel.vd_m_s = v, 0.0, 0.0
    tel.yaw_deg = 0.0
    tel.time_boot_ms = t_ms
    tel.updated = 10.0 + t_ms / 1000.0
    return tel


def _settle_time_s(samples: list[tuple[float, float, float, float]]) -> float | None:
    """Vehicle seconds (from the first sample) until settled, or None."""
    s = Settling(SP, tol_m=TOL_M)
    for i, (n, e, d, v) in enumerate(samples):
        if s.settled(_tel(100 * i, n, e, d, v), sent_at=1.0):
            return 0.1 * i
    return None


def test_the_tolerance_is_a_footprint_pixel() -> None:
    # the paper's h_min: a 2.5 m footprint over 25 px
    assert pytest.approx(0.1) == TOL_M
    assert pixel_tolerance_m(7.5777222831138, 60.0, 25) == pytest.approx(0.35)
    assert pixel_tolerance_m(0.0, 60.0, 25) == 0.02  # never below MIN_TOL_M


@pytest.mark.parametrize("seed", range(5))
def test_jitter_of_consumer_gnss_settles_within_a_window(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # 10 s at 10 Hz: 0.3 m per axis on the position, 0.2 m/s on the velocity
    samples = [(SP.north_m + float(a), SP.east_m + float(b), SP.down_m, float(c))
               for a, b, c in rng.normal(0.0, [0.3, 0.3, 0.2], (100, 3))]
    t = _settle_time_s(samples)
    assert t is not None and t <= SETTLE_WINDOW_S + 0.5


def test_a_vehicle_on_its_way_is_not_settled_until_it_is_there() -> None:
    rng = np.random.default_rng(7)
    samples = []
    for i in range(60):  # 2 m out, closing at 0.5 m/s, jittering 0.3 m
        dist = max(0.0, 2.0 - 0.05 * i)
        a, b = rng.normal(0.0, 0.3, 2)
        samples.append((SP.north_m + dist + float(a), SP.east_m + float(b), SP.down_m,
                        (-0.5 if dist else 0.0) + float(rng.normal(0.0, 0.2))))
    t = _settle_time_s(samples)
    assert t is not None and t >= 3.5  # it is there at 4.0 s; the mean trails it a little


def test_a_smooth_climb_is_not_settled_by_its_own_motion() -> None:
    # no jitter at all, still 0.5 m below and climbing: a plain variance would widen the
    # tolerance by the motion; the sample-to-sample jitter does not
    samples = [(SP.north_m, SP.east_m, SP.down_m + max(0.0, 0.5 - 0.05 * i),
                0.5 if i < 10 else 0.0) for i in range(30)]
    t = _settle_time_s(samples)
    assert t is not None and t >= 0.9


def test_a_smooth_vehicle_still_braking_is_waited_for() -> None:
    # no jitter, within a pixel but still braking at 0.3 m/s: it will stop, so wait
    s = Settling(SP, tol_m=TOL_M)
    for i in range(20):
        tel = _tel(100 * i, SP.north_m + 0.03, SP.east_m, SP.down_m, 0.3)
        assert not s.settled(tel, sent_at=1.0)


def test_exactly_on_it_and_at_rest_settles_at_once() -> None:
    s = Settling(SP, tol_m=TOL_M)
    assert s.settled(_tel(0, SP.north_m, SP.east_m, SP.down_m), sent_at=1.0)


def test_a_sample_from_before_the_setpoint_never_counts() -> None:
    s = Settling(SP, tol_m=TOL_M)
    tel = _tel(0, SP.north_m, SP.east_m, SP.down_m)
    assert not s.settled(tel, sent_at=None)
    assert not s.settled(tel, sent_at=tel.updated + 1.0)


def test_off_heading_or_unknown_position_is_not_settled() -> None:
    s = Settling(SP, tol_m=TOL_M)
    for i in range(30):
        tel = _tel(100 * i, SP.north_m, SP.east_m, SP.down_m, 0.2)
        tel.yaw_deg = 10.0
        assert not s.settled(tel, sent_at=1.0)
    tel = _tel(4000, math.nan, SP.east_m, SP.down_m)
    assert not s.settled(tel, sent_at=1.0)
