"""A field as it is: position error, wind and capture latency, each seeded and off by default.

Sans-IO processes stepped once per physics tick by the vehicle (:mod:`sim_vehicle.vehicle`):

* :class:`PositionError` - what the autopilot's estimate gets wrong. A slow bias (a random
  walk, pulled back to zero over ``gps_bias_tau_s``: consumer GNSS drifts by metres over
  minutes, but not without bound) and white noise on each reported sample. The autopilot
  *controls its estimate*, so the vehicle truly stands ``bias`` away from where it reports;
  the camera renders the truth.
* :class:`Wind` - a mean wind and gusts (an Ornstein-Uhlenbeck gust vector of time constant
  ``gust_tau_s``, peaks about ``gust_m_s``). A change of the wind pushes the vehicle until its
  position controller has rejected it (``reject_tau_s``); the body tilts against the drag.

The figures of ``realism = "field"`` (:data:`FIELD`) and where they come from are in
docs/sim_vehicle.md, "A field as it is".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.dynamics import GRAVITY_M_S2
from sim_vehicle.errors import ConfigError

__all__ = ["FIELD", "PRESETS", "PositionError", "RealismConfig", "Wind"]

_DRAG_1_M = 0.028
"""Drag acceleration per (m/s)² of airspeed: 8 m/s of wind tilts a small quadcopter ~10°."""
_PUSH = 0.5
"""Share of a sudden change of wind that becomes ground speed before the controller reacts."""


@dataclass(frozen=True, kw_only=True)
class RealismConfig:
    """The field effects of one vehicle; all zero (off) by default."""

    gps_noise_m: float = 0.0
    """Standard deviation of the white noise on each reported horizontal position sample,
    per axis, metres (the estimate's jitter; not fed back into control)."""
    gps_bias_walk_m_s: float = 0.0
    """Random walk of the estimate's horizontal bias, per axis: its spread grows by this many
    metres in the first second (m/√s), pulled back over ``gps_bias_tau_s``."""
    gps_bias_tau_s: float = 60.0
    """Time constant of the bias's return to zero, seconds (stationary σ of the bias =
    ``gps_bias_walk_m_s`` × √(τ/2))."""
    wind_m_s: float = 0.0
    """Mean wind speed, m/s."""
    wind_from_deg: float = 270.0
    """Where the wind blows from, degrees clockwise from north (270: a westerly)."""
    gust_m_s: float = 0.0
    """Gust peaks, m/s (0: no gusts; otherwise at least ``wind_m_s``): the gust vector's σ is
    half of ``gust_m_s - wind_m_s`` per axis."""
    gust_tau_s: float = 3.0
    """Correlation time of the gusts, seconds."""
    reject_tau_s: float = 0.6
    """Time constant of the position controller's rejection of a wind change, seconds."""
    capture_latency_ms: float = 0.0
    """From a capture request to the exposure, milliseconds: the image and its pose are the
    vehicle's at exposure."""

    def __post_init__(self) -> None:
        for name, hi in (("gps_noise_m", 50.0), ("gps_bias_walk_m_s", 10.0),
                         ("wind_m_s", 40.0), ("gust_m_s", 60.0),
                         ("capture_latency_ms", 5000.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= hi):
                raise ConfigError(f"{name} must be in [0, {hi:g}], got {v}")
        for name in ("gps_bias_tau_s", "gust_tau_s", "reject_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.01 <= v <= 1e5):
                raise ConfigError(f"{name} must be in [0.01, 1e5] s, got {v}")
        if not math.isfinite(self.wind_from_deg):
            raise ConfigError(f"wind_from_deg must be finite, got {self.wind_from_deg}")
        if self.gust_m_s and self.gust_m_s < self.wind_m_s:
            raise ConfigError(f"gust_m_s ({self.gust_m_s}) must be 0 or at least wind_m_s "
                              f"({self.wind_m_s})")

    @property
    def any(self) -> bool:
        """Whether any effect is on."""
        return bool(self.gps_noise_m or self.gps_bias_walk_m_s or self.wind_m_s
                    or self.gust_m_s or self.capture_latency_ms)


FIELD = RealismConfig(gps_noise_m=0.3, gps_bias_walk_m_s=0.27, gps_bias_tau_s=60.0,
                      wind_m_s=5.0, wind_from_deg=270.0, gust_m_s=8.0, gust_tau_s=3.0,
                      capture_latency_ms=50.0)
"""``realism = "field"``: consumer GNSS without RTK (bias σ ≈ 1.5 m, jitter 0.3 m), 5 m/s
wind gusting 8, 50 ms from request to exposure (docs/sim_vehicle.md)."""

PRESETS: dict[str, RealismConfig] = {"off": RealismConfig(), "field": FIELD}
"""Named presets (``--realism``, ``[sim] realism``)."""


class PositionError:
    """The estimate's error: a mean-reverting random-walk bias plus white noise per sample."""

    def __init__(self, cfg: RealismConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.bias_ne_m = (0.0, 0.0)
        """Where the estimate is, minus where the vehicle is (north, east), metres."""
        self.noise_ne_m = (0.0, 0.0)
        """This tick's white noise on the reported position."""

    def step(self, dt_s: float) -> None:
        c = self.cfg
        if c.gps_bias_walk_m_s:
            a = math.exp(-dt_s / c.gps_bias_tau_s)
            # exact discretisation of the Ornstein-Uhlenbeck process of that diffusion
            s = c.gps_bias_walk_m_s * math.sqrt(c.gps_bias_tau_s / 2.0 * (1.0 - a * a))
            dn, de = self._rng.normal(0.0, s, 2)
            self.bias_ne_m = (self.bias_ne_m[0] * a + float(dn),
                              self.bias_ne_m[1] * a + float(de))
        if c.gps_noise_m:
            wn, we = self._rng.normal(0.0, c.gps_noise_m, 2)
            self.noise_ne_m = (float(wn), float(we))


class Wind:
    """Mean wind plus gusts, and the push they give a vehicle holding position."""

    def __init__(self, cfg: RealismConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        to = math.radians(cfg.wind_from_deg + 180.0)  # blowing toward
        self.mean_ne_m_s = (cfg.wind_m_s * math.cos(to), cfg.wind_m_s * math.sin(to))
        self.gust_ne_m_s = (0.0, 0.0)
        self.drift_ne_m_s = (0.0, 0.0)
        """Ground velocity the wind adds that the controller has not rejected yet."""

    @property
    def wind_ne_m_s(self) -> tuple[float, float]:
        """The wind now (mean + gust), toward north and east, m/s."""
        return (self.mean_ne_m_s[0] + self.gust_ne_m_s[0],
                self.mean_ne_m_s[1] + self.gust_ne_m_s[1])

    def step(self, dt_s: float, airborne: bool) -> tuple[float, float]:
        """Advance by ``dt_s``; returns the drift velocity (north, east) to add this tick."""
        c = self.cfg
        before = self.wind_ne_m_s
        if c.gust_m_s > 0.0:
            sigma = (c.gust_m_s - c.wind_m_s) / 2.0
            a = math.exp(-dt_s / c.gust_tau_s)
            s = sigma * math.sqrt(1.0 - a * a)
            gn, ge = self._rng.normal(0.0, s, 2)
            self.gust_ne_m_s = (self.gust_ne_m_s[0] * a + float(gn),
                                self.gust_ne_m_s[1] * a + float(ge))
        after = self.wind_ne_m_s
        if not airborne:
            self.drift_ne_m_s = (0.0, 0.0)
            return self.drift_ne_m_s
        r = math.exp(-dt_s / c.reject_tau_s)
        self.drift_ne_m_s = (self.drift_ne_m_s[0] * r + _PUSH * (after[0] - before[0]),
                             self.drift_ne_m_s[1] * r + _PUSH * (after[1] - before[1]))
        return self.drift_ne_m_s

    def drag_accel_ne_m_s2(self, vel_ne_m_s: tuple[float, float]) -> tuple[float, float]:
        """Drag of the air moving past the body: what the thrust leans against (the tilt)."""
        wn, we = self.wind_ne_m_s
        an, ae = wn - vel_ne_m_s[0], we - vel_ne_m_s[1]
        speed = math.hypot(an, ae)
        k = min(_DRAG_1_M * speed, GRAVITY_M_S2 / max(speed, 1e-9))  # tilt below 45°
        return (k * an, k * ae)
