"""Kinematic multicopter dynamics: pure functions of (state, command, dt) -> state.

Frame: local NED in metres around home (north, east, down); the ground is the plane
``down_m = 0`` (flat field at home altitude), so height above ground is ``-down_m``.
Yaw is degrees clockwise from north in [0, 360).

The model is a velocity-controlled point mass: the command gives a position target per axis
(or none) and a feed-forward velocity; a position loop turns the position error into a desired
closing speed, which is clipped to the speed limits; the velocity then moves toward it no
faster than the acceleration limit. Far from the target the loop is proportional
(``pos_gain_1_s`` × error); near it the closing speed follows a constant-deceleration profile
(``sqrt(2 a e)`` with ``a = settle_accel_m_s2``), so the vehicle **arrives in finite time**,
and the step that would reach the target puts it there exactly with zero velocity. A vehicle
that has settled stays exactly on its target: where it stops is a function of the target
alone, never of when a client looked (what makes a simulated flight reproducible at any
speed-up). That is what a well-tuned PX4/ArduPilot position
controller looks like from outside at mission scale (metres, seconds), which is all a mission
agent can observe. Motors off means no thrust: the vehicle falls, and sits still on the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sim_vehicle.errors import ConfigError

__all__ = ["GRAVITY_M_S2", "Command", "DynamicsConfig", "State", "step", "wrap_deg"]

GRAVITY_M_S2 = 9.80665
_GROUND_EPS_M = 0.02


def wrap_deg(a: float) -> float:
    """An angle in degrees brought into [0, 360)."""
    w = math.fmod(a, 360.0)
    return w + 360.0 if w < 0.0 else w


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


@dataclass(frozen=True, kw_only=True)
class DynamicsConfig:
    """Limits of the kinematic model."""

    max_speed_h_m_s: float = 8.0
    """Horizontal speed limit (PX4 MPC_XY_VEL_MAX-like)."""
    max_speed_up_m_s: float = 3.0
    """Climb speed limit."""
    max_speed_down_m_s: float = 1.5
    """Descent speed limit."""
    max_accel_m_s2: float = 4.0
    """Limit on the change of the velocity vector."""
    max_yaw_rate_deg_s: float = 90.0
    """Yaw rate limit."""
    pos_gain_1_s: float = 1.2
    """Proportional gain from position error (m) to desired velocity (m/s)."""
    settle_accel_m_s2: float = 1.0
    """Deceleration of the final approach (closing speed ``sqrt(2 a e)`` once it exceeds the
    proportional one, within ``2 a / gain²`` of the target); at most ``max_accel_m_s2``."""
    hover_drain_frac_s: float = 1.0 / 1200.0
    """Battery fraction used per second with motors on (1/1200: 20 min of hover)."""
    speed_drain_frac_s_per_m_s: float = 1.0 / 40000.0
    """Extra battery fraction per second per m/s of speed."""

    def __post_init__(self) -> None:
        for name in ("max_speed_h_m_s", "max_speed_up_m_s", "max_speed_down_m_s",
                     "max_accel_m_s2", "max_yaw_rate_deg_s", "pos_gain_1_s"):
            v = getattr(self, name)
            if not (_finite(v) and v > 0):
                raise ConfigError(f"{name} must be a number > 0, got {v}")
        if not (_finite(self.settle_accel_m_s2)
                and 0.0 < self.settle_accel_m_s2 <= self.max_accel_m_s2):
            raise ConfigError(f"settle_accel_m_s2 must be in (0, max_accel_m_s2 = "
                              f"{self.max_accel_m_s2}], got {self.settle_accel_m_s2}")
        for name in ("hover_drain_frac_s", "speed_drain_frac_s_per_m_s"):
            v = getattr(self, name)
            if not (_finite(v) and v >= 0):
                raise ConfigError(f"{name} must be a number >= 0, got {v}")


@dataclass(frozen=True, slots=True, kw_only=True)
class State:
    """The vehicle's physical state."""

    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Position in local NED around home, metres."""
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Velocity in local NED, m/s."""
    yaw_deg: float = 0.0
    """Heading, degrees clockwise from north, [0, 360)."""
    yaw_rate_deg_s: float = 0.0
    """Yaw rate, degrees per second."""
    motors_on: bool = False
    """Whether the motors produce thrust (armed and battery not empty)."""
    battery_frac: float = 1.0
    """Remaining battery, 0..1."""
    on_ground: bool = True
    """In contact with the ground."""

    @property
    def height_m(self) -> float:
        """Height above ground, metres."""
        return -self.pos_ned_m[2]

    @property
    def speed_h_m_s(self) -> float:
        """Horizontal ground speed, m/s."""
        return math.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1])


@dataclass(frozen=True, slots=True, kw_only=True)
class Command:
    """What the autopilot asks of the airframe for one step. Fields are finite by contract:
    the autopilot rejects NaN/inf before they get here, and :func:`step` ignores any that slip
    through rather than propagate them."""

    motors_on: bool = False
    """Thrust on (armed)."""
    pos_ne_m: tuple[float, float] | None = None
    """Horizontal position target (north, east), or None to track ``vel_ned_m_s`` only."""
    down_m: float | None = None
    """Vertical position target (NED down), or None to track the vertical velocity only."""
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Feed-forward velocity, added to the position loop's output."""
    yaw_deg: float | None = None
    """Heading target, or None to keep the current heading."""
    max_speed_h_m_s: float | None = None
    """A lower horizontal speed limit for this command (DO_CHANGE_SPEED), or None."""


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def closing_speed_m_s(error_m: float, cfg: DynamicsConfig) -> float:
    """Desired speed toward a target ``error_m`` away (before the speed limits): the larger
    of the proportional law and the constant-deceleration profile, so it reaches zero only
    at the target and the approach ends in finite time."""
    if error_m <= 0.0:
        return 0.0
    return max(cfg.pos_gain_1_s * error_m, math.sqrt(2.0 * cfg.settle_accel_m_s2 * error_m))


def step(state: State, cmd: Command, dt_s: float, cfg: DynamicsConfig) -> State:
    """Advance the state by ``dt_s`` seconds under ``cmd``. Pure; never raises on bad numbers."""
    n, e, d = state.pos_ned_m
    vn, ve, vd = state.vel_ned_m_s
    motors = cmd.motors_on and state.battery_frac > 0.0

    if not motors:
        if state.on_ground:
            return replace(state, vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rate_deg_s=0.0,
                           motors_on=False, pos_ned_m=(n, e, 0.0))
        # No thrust: free fall, horizontal velocity kept (no drag at this fidelity).
        vd_new = vd + GRAVITY_M_S2 * dt_s
        d_new = d + vd_new * dt_s
        if d_new >= 0.0:
            return replace(state, pos_ned_m=(n + vn * dt_s, e + ve * dt_s, 0.0),
                           vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rate_deg_s=0.0,
                           motors_on=False, on_ground=True)
        return replace(state, pos_ned_m=(n + vn * dt_s, e + ve * dt_s, d_new),
                       vel_ned_m_s=(vn, ve, vd_new), motors_on=False, on_ground=False)

    ffn, ffe, ffd = cmd.vel_ned_m_s if _finite(*cmd.vel_ned_m_s) else (0.0, 0.0, 0.0)
    want_n, want_e, want_d = ffn, ffe, ffd
    target_ne = cmd.pos_ne_m if cmd.pos_ne_m is not None and _finite(*cmd.pos_ne_m) else None
    target_d = cmd.down_m if cmd.down_m is not None and math.isfinite(cmd.down_m) else None
    dist_h = 0.0
    if target_ne is not None:
        en, ee = target_ne[0] - n, target_ne[1] - e
        dist_h = math.hypot(en, ee)
        if dist_h > 0.0:
            v = closing_speed_m_s(dist_h, cfg)
            want_n += v * en / dist_h
            want_e += v * ee / dist_h
    if target_d is not None:
        ed = target_d - d
        want_d += math.copysign(closing_speed_m_s(abs(ed), cfg), ed)

    vmax_h = cfg.max_speed_h_m_s
    if cmd.max_speed_h_m_s is not None and math.isfinite(cmd.max_speed_h_m_s):
        vmax_h = _clip(cmd.max_speed_h_m_s, 0.1, vmax_h)
    sh = math.hypot(want_n, want_e)
    if sh > vmax_h:
        want_n, want_e = want_n * vmax_h / sh, want_e * vmax_h / sh
    want_d = _clip(want_d, -cfg.max_speed_up_m_s, cfg.max_speed_down_m_s)

    # The ground holds the vehicle until it asks to climb: no sliding on the ground.
    if state.on_ground and want_d >= 0.0:
        want_n = want_e = 0.0
        want_d = 0.0

    dvn, dve, dvd = want_n - vn, want_e - ve, want_d - vd
    dv = math.sqrt(dvn * dvn + dve * dve + dvd * dvd)
    dv_max = cfg.max_accel_m_s2 * dt_s
    if dv > dv_max:
        s = dv_max / dv
        dvn, dve, dvd = dvn * s, dve * s, dvd * s
    vn, ve, vd = vn + dvn, ve + dve, vd + dvd
    dist_d = abs(target_d - d) if target_d is not None else 0.0
    n, e, d = n + vn * dt_s, e + ve * dt_s, d + vd * dt_s

    # Arrival: the step that reaches a target ends exactly on it, at rest on that axis, when
    # stopping there keeps this step's velocity change within the acceleration limit (and no
    # feed-forward velocity asks to move on).
    v0n, v0e, v0d = state.vel_ned_m_s

    def within_limit(wn: float, we: float, wd: float) -> bool:
        return math.sqrt((wn - v0n) ** 2 + (we - v0e) ** 2 + (wd - v0d) ** 2) <= dv_max + 1e-12

    if (target_ne is not None and ffn == 0.0 and ffe == 0.0
            and math.hypot(vn, ve) * dt_s >= dist_h and within_limit(0.0, 0.0, vd)):
        n, e = target_ne
        vn = ve = 0.0
    if (target_d is not None and ffd == 0.0 and abs(vd) * dt_s >= dist_d
            and within_limit(vn, ve, 0.0)):
        d, vd = target_d, 0.0

    on_ground = False
    if d >= -_GROUND_EPS_M and vd >= 0.0:
        d, vn, ve, vd = 0.0, 0.0, 0.0, 0.0
        on_ground = True
    elif d > 0.0:
        d, vd = 0.0, min(vd, 0.0)

    yaw = state.yaw_deg
    yaw_rate = 0.0
    if cmd.yaw_deg is not None and math.isfinite(cmd.yaw_deg) and not on_ground:
        err = (cmd.yaw_deg - yaw + 180.0) % 360.0 - 180.0
        max_step = cfg.max_yaw_rate_deg_s * dt_s
        dyaw = _clip(err, -max_step, max_step)
        yaw = wrap_deg(yaw + dyaw)
        yaw_rate = dyaw / dt_s

    speed = math.sqrt(vn * vn + ve * ve + vd * vd)
    drain = (cfg.hover_drain_frac_s + cfg.speed_drain_frac_s_per_m_s * speed) * dt_s
    battery = max(0.0, state.battery_frac - drain)
    return State(pos_ned_m=(n, e, d), vel_ned_m_s=(vn, ve, vd), yaw_deg=yaw,
                 yaw_rate_deg_s=yaw_rate, motors_on=battery > 0.0, battery_frac=battery,
                 on_ground=on_ground)
