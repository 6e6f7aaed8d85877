"""The kinematic model alone: limits, ground contact, yaw, battery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.dynamics import Command, DynamicsConfig, State, step, wrap_deg
from sim_vehicle.errors import ConfigError

CFG = DynamicsConfig()
DT = 0.02


def run(state: State, cmd: Command, seconds: float, cfg: DynamicsConfig = CFG) -> list[State]:
    out = []
    for _ in range(int(round(seconds / DT))):
        state = step(state, cmd, DT, cfg)
        out.append(state)
    return out


def airborne(h: float = 5.0) -> State:
    return State(pos_ned_m=(0.0, 0.0, -h), motors_on=True, on_ground=False)


def test_horizontal_speed_and_acceleration_limits() -> None:
    cmd = Command(motors_on=True, pos_ne_m=(500.0, 500.0), down_m=-5.0)
    states = run(airborne(), cmd, 10.0)
    speeds = [s.speed_h_m_s for s in states]
    assert max(speeds) <= CFG.max_speed_h_m_s + 1e-9
    assert max(speeds) > CFG.max_speed_h_m_s * 0.99  # it does reach the limit
    prev = (0.0, 0.0, 0.0)
    for s in states:
        dv = math.dist(s.vel_ned_m_s, prev)
        assert dv <= CFG.max_accel_m_s2 * DT + 1e-9
        prev = s.vel_ned_m_s


def test_vertical_limits_up_and_down() -> None:
    up = run(airborne(5.0), Command(motors_on=True, pos_ne_m=(0, 0), down_m=-100.0), 10.0)
    assert min(s.vel_ned_m_s[2] for s in up) >= -CFG.max_speed_up_m_s - 1e-9
    down = run(airborne(50.0), Command(motors_on=True, pos_ne_m=(0, 0), down_m=0.0), 10.0)
    assert max(s.vel_ned_m_s[2] for s in down) <= CFG.max_speed_down_m_s + 1e-9


def test_converges_to_a_position_target() -> None:
    s = run(airborne(), Command(motors_on=True, pos_ne_m=(10.0, -5.0), down_m=-8.0), 20.0)[-1]
    assert math.dist(s.pos_ned_m, (10.0, -5.0, -8.0)) < 0.05


def test_ground_contact_never_below_ground_and_no_sliding() -> None:
    # Asked to go below ground: it stops at the ground, on_ground, with zero velocity.
    states = run(airborne(2.0), Command(motors_on=True, pos_ne_m=(0, 0), down_m=10.0), 10.0)
    assert all(s.pos_ned_m[2] <= 0.0 for s in states)
    assert states[-1].on_ground and states[-1].vel_ned_m_s == (0.0, 0.0, 0.0)
    # On the ground with a horizontal target but no climb: it does not slide.
    g = State(motors_on=True)
    slid = run(g, Command(motors_on=True, pos_ne_m=(20.0, 0.0), down_m=0.0), 2.0)[-1]
    assert slid.pos_ned_m == (0.0, 0.0, 0.0)


def test_motors_off_falls_and_stops_on_the_ground() -> None:
    states = run(airborne(3.0), Command(motors_on=False), 3.0)
    assert states[-1].on_ground and states[-1].pos_ned_m[2] == 0.0
    assert any(s.vel_ned_m_s[2] > 3.0 for s in states)  # it really fell


def test_yaw_rate_limit_and_shortest_way() -> None:
    s0 = airborne()
    states = run(s0, Command(motors_on=True, pos_ne_m=(0, 0), down_m=-5.0, yaw_deg=270.0), 2.0)
    # 270 is 90 degrees anticlockwise from 0: it turns that way, at <= 90 deg/s.
    assert abs(states[-1].yaw_deg - 270.0) < 1e-6
    assert all(abs(s.yaw_rate_deg_s) <= CFG.max_yaw_rate_deg_s + 1e-9 for s in states)
    assert states[0].yaw_deg > 180.0


def test_battery_drains_only_with_motors_and_empty_means_no_thrust() -> None:
    on_ground_off = run(State(), Command(motors_on=False), 10.0)[-1]
    assert on_ground_off.battery_frac == 1.0
    flying = run(airborne(), Command(motors_on=True, pos_ne_m=(0, 0), down_m=-5.0), 10.0)[-1]
    assert flying.battery_frac == pytest.approx(1.0 - 10.0 * CFG.hover_drain_frac_s, rel=1e-3)
    empty = State(pos_ned_m=(0, 0, -5.0), motors_on=True, on_ground=False, battery_frac=0.0)
    after = run(empty, Command(motors_on=True, pos_ne_m=(0, 0), down_m=-5.0), 0.5)[-1]
    assert after.pos_ned_m[2] > -5.0 and not after.motors_on


def test_nonfinite_command_fields_are_ignored_not_propagated() -> None:
    nan = float("nan")
    cmd = Command(motors_on=True, pos_ne_m=(nan, 1.0), down_m=math.inf,
                  vel_ned_m_s=(nan, 0.0, 0.0), yaw_deg=nan)
    s = run(airborne(), cmd, 1.0)[-1]
    assert all(math.isfinite(v) for v in (*s.pos_ned_m, *s.vel_ned_m_s, s.yaw_deg))


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError):
        DynamicsConfig(max_speed_h_m_s=0.0)
    with pytest.raises(ConfigError):
        DynamicsConfig(max_accel_m_s2=float("nan"))
    with pytest.raises(TypeError):
        DynamicsConfig(8.0)  # type: ignore[misc]  # keyword-only


def test_wrap_deg() -> None:
    assert wrap_deg(-90.0) == 270.0 and wrap_deg(720.0) == 0.0


def test_a_position_target_is_reached_exactly_and_held_at_rest() -> None:
    """Arrival is exact and in finite time: the vehicle stops *on* the target with zero
    velocity and stays there, from any start (so where a simulated vehicle settles does not
    depend on when a client looks)."""
    rng = np.random.default_rng(11)
    for _ in range(25):
        start = airborne(float(rng.uniform(2.0, 8.0)))
        target = (float(rng.uniform(-30, 30)), float(rng.uniform(-30, 30)))
        down = float(rng.uniform(-8.0, -2.0))
        cmd = Command(motors_on=True, pos_ne_m=target, down_m=down, yaw_deg=90.0)
        states = run(start, cmd, 30.0)
        first = next(i for i, s in enumerate(states)
                     if s.pos_ned_m == (*target, down) and s.vel_ned_m_s == (0.0, 0.0, 0.0))
        assert first * DT < 20.0
        assert all(s.pos_ned_m == (*target, down) and s.vel_ned_m_s == (0.0, 0.0, 0.0)
                   for s in states[first:])
        prev = (0.0, 0.0, 0.0)  # the limits still hold on the final approach
        for s in states:
            assert math.dist(s.vel_ned_m_s, prev) <= CFG.max_accel_m_s2 * DT + 1e-9
            prev = s.vel_ned_m_s


def test_where_it_settles_does_not_depend_on_when_the_command_came() -> None:
    hover = run(airborne(4.0), Command(motors_on=True, pos_ne_m=(0.0, 0.0), down_m=-4.0), 5.0)
    cmd = Command(motors_on=True, pos_ne_m=(7.25, -3.5), down_m=-2.5)
    ends = []
    for wait in (0.0, 0.3, 1.7):
        s = run(hover[-1], Command(motors_on=True, pos_ne_m=(0.0, 0.0), down_m=-4.0), wait)
        s0 = s[-1] if s else hover[-1]
        ends.append(run(s0, cmd, 15.0)[-1].pos_ned_m)
    assert ends == [(7.25, -3.5, -2.5)] * 3


def test_settle_accel_must_not_exceed_the_acceleration_limit() -> None:
    with pytest.raises(ConfigError, match="settle_accel"):
        DynamicsConfig(settle_accel_m_s2=5.0)
    with pytest.raises(ConfigError, match="settle_accel"):
        DynamicsConfig(settle_accel_m_s2=0.0)
