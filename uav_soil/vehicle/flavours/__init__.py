"""Autopilot flavours: what differs between PX4, ArduPilot and the next one, in one object each.

A flavour is chosen once, from HEARTBEAT.autopilot of the autopilot the agent selects
(:func:`for_heartbeat`); the vehicle, the telemetry decoder and the fence upload ask it and
never compare names. Each module in this package registers its flavour with
:func:`register` (found on first use): a new autopilot is a new module here, or a module
anywhere that calls :func:`register` before the vehicle connects.
"""

from __future__ import annotations

import abc
import importlib
import math
import pkgutil
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uav_soil.vehicle._link import mavlink
from uav_soil.vehicle._modes import FlightMode

if TYPE_CHECKING:
    from uav_soil.vehicle._telemetry import Readiness

__all__ = ["Flavour", "all_flavours", "for_heartbeat", "named", "register", "unregister"]

HEALTH_NEEDED = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                 | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
"""SYS_STATUS health bits every flavour needs before it may fly."""


@dataclass(frozen=True, kw_only=True)
class Flavour(abc.ABC):
    """One autopilot's dialect of the flight: modes, arming, take-off, readiness, streams,
    fence. Subclasses give the mode encoding and the readiness rule."""

    name: str
    """Short name for summaries, events and ``vehicle.autopilot`` (``px4``)."""
    label: str
    """Name for people (``PX4``)."""
    mav_autopilot: int
    """The HEARTBEAT.autopilot value (MAV_AUTOPILOT) that selects this flavour."""
    pre_arm_mode: FlightMode
    """The mode commanded before arming (one that arms without RC)."""
    takeoff_modes: frozenset[FlightMode]
    """The modes the autopilot reports during MAV_CMD_NAV_TAKEOFF (the authority expects
    them)."""
    takeoff_alt_amsl: bool
    """MAV_CMD_NAV_TAKEOFF param 7 is AMSL (else relative to home)."""
    fence_vertex_limit: int
    """Fence vertices (items) the autopilot stores."""
    streams: tuple[tuple[int, int], ...] = ()
    """(message id, interval µs) to request with SET_MESSAGE_INTERVAL before waiting for
    readiness (an autopilot that sends only what is asked for)."""
    offboard_prime_s: float = 0.0
    """Seconds of setpoint stream before commanding OFFBOARD (the autopilot refuses it
    without a recent stream)."""
    offboard_reset: bool = False
    """Command OFFBOARD when starting the stream even if the vehicle reports it already."""
    fence_enable_param: str | None = None
    """A parameter set to 1 after a fence upload (the autopilot enforces nothing until
    then); None: the fence is enforced once stored."""

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"flavour name must be an identifier, got {self.name!r}")
        if self.fence_vertex_limit < 3:
            raise ValueError(f"fence_vertex_limit must be >= 3, got {self.fence_vertex_limit}")
        if not self.takeoff_modes:
            raise ValueError("takeoff_modes must not be empty")
        if not (math.isfinite(self.offboard_prime_s) and self.offboard_prime_s >= 0):
            raise ValueError(f"offboard_prime_s must be >= 0, got {self.offboard_prime_s}")

    @abc.abstractmethod
    def decode_mode(self, custom_mode: int) -> FlightMode:
        """The flight mode of a HEARTBEAT's ``custom_mode``."""

    @abc.abstractmethod
    def set_mode_args(self, mode: FlightMode, *, armed: bool) -> tuple[float, ...]:
        """MAV_CMD_DO_SET_MODE params 1..3; CommandError for a mode the flavour lacks."""

    @abc.abstractmethod
    def ready(self, r: Readiness) -> bool:
        """Whether what the vehicle has shown so far lets it fly."""

    def sys_status_ok(self, health: int) -> bool:
        """Whether SYS_STATUS ``onboard_control_sensors_health`` is good."""
        return (health & HEALTH_NEEDED) == HEALTH_NEEDED

    def missing(self, r: Readiness) -> list[str]:
        """What is not ready yet, for the error that says so."""
        return r.missing()

    def takeoff_alt_m(self, *, home_alt_m: float, height_m: float) -> float:
        """MAV_CMD_NAV_TAKEOFF param 7 for a height above home."""
        return home_alt_m + height_m if self.takeoff_alt_amsl else height_m


_FLAVOURS: dict[int, Flavour] = {}
_loaded = False


def register(flavour: Flavour) -> None:
    """Make ``flavour`` the one selected by its HEARTBEAT.autopilot value."""
    _load()  # the built-in ones first, whenever another is added
    taken = [f.name for f in _FLAVOURS.values()]
    if flavour.mav_autopilot in _FLAVOURS or flavour.name in taken:
        raise ValueError(f"flavour {flavour.name!r} (MAV_AUTOPILOT {flavour.mav_autopilot}) "
                         "is already registered")
    _FLAVOURS[flavour.mav_autopilot] = flavour


def unregister(flavour: Flavour) -> None:
    """Remove a registered flavour (for tests that add one)."""
    if _FLAVOURS.get(flavour.mav_autopilot) is flavour:
        del _FLAVOURS[flavour.mav_autopilot]


def _load() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for m in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name != "px4"):
            if not m.name.startswith("_"):
                importlib.import_module(f"{__name__}.{m.name}")


def for_heartbeat(mav_autopilot: int) -> Flavour | None:
    """The flavour of a HEARTBEAT.autopilot value (None: no flavour for it)."""
    _load()
    return _FLAVOURS.get(int(mav_autopilot))


def named(name: str) -> Flavour:
    """The flavour called ``name`` (KeyError when none is registered)."""
    for f in all_flavours():
        if f.name == name:
            return f
    raise KeyError(f"no autopilot flavour {name!r}")


def all_flavours() -> tuple[Flavour, ...]:
    """Every registered flavour, the built-in ones first (PX4, ArduPilot), in order."""
    _load()
    return tuple(_FLAVOURS.values())
