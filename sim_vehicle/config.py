"""Configuration of a simulator run: frozen, keyword-only, validated on construction.

The world's configuration (:class:`sim_vehicle.world.WorldConfig`) and the airframe's limits
(:class:`sim_vehicle.dynamics.DynamicsConfig`) live beside the code that uses them and are
re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from sim_vehicle.dynamics import DynamicsConfig
from sim_vehicle.errors import ConfigError
from sim_vehicle.px4 import DEFAULT_QUIRKS, QUIRKS
from sim_vehicle.realism import RealismConfig
from sim_vehicle.world import WorldConfig

__all__ = [
    "AutopilotKind",
    "DynamicsConfig",
    "LinkConfig",
    "RealismConfig",
    "SimConfig",
    "VehicleConfig",
    "WorldConfig",
    "parse_host_port",
]

AutopilotKind = Literal["px4", "ardupilot"]


def parse_host_port(text: str, *, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``udp:HOST:PORT``, ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``HOST:PORT`` or ``PORT``."""
    t = text.strip()
    for prefix in ("udpout:", "udpin:", "udp:", "udp://", "udpin://", "udpout://"):
        if t.startswith(prefix):
            t = t[len(prefix):]
            break
    t = t.lstrip("/")
    host, sep, port_s = t.rpartition(":")
    if not sep:
        host, port_s = default_host, t
    host = host or default_host
    try:
        port = int(port_s)
    except ValueError as exc:
        raise ConfigError(f"bad address {text!r}: expected [udp:]HOST:PORT") from exc
    if not 0 <= port <= 65535:
        raise ConfigError(f"bad port in {text!r}: must be 0..65535")
    return host, port


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """One simulated vehicle (autopilot + camera)."""

    autopilot: AutopilotKind = "px4"
    """Autopilot flavour: ``px4`` (default) or ``ardupilot`` (ArduCopter semantics)."""
    sysid: int = 1
    """MAVLink system id; the autopilot is component 1, the camera component 100."""
    camera: bool = True
    """Whether the camera component (compid 100) runs."""
    physics_hz: float = 50.0
    """Physics rate in sim time."""
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    """Airframe limits."""
    ekf_ready_s: float | None = None
    """Sim seconds after boot before position estimate/GPS are reported good; None = the
    flavour's default (PX4 1 s, ArduPilot 5 s)."""
    seed: int = 0
    """Seed of this vehicle's camera noise stream."""
    params: tuple[tuple[str, float], ...] = ()
    """Parameter overrides applied at boot, by flavour parameter name."""
    max_stream_hz: float = 100.0
    """Wall-time cap on any one telemetry stream: rates are sim-time rates (10 Hz position at
    10x is 100 Hz of wall), capped so a fast sim cannot flood a client."""
    realism: RealismConfig = field(default_factory=RealismConfig)
    """Field effects (position error, wind, capture latency), seeded from ``seed``; off by
    default."""
    lockstep: bool = False
    """Let a client pace sim time (``--lockstep``): once it sends a NAMED_VALUE_INT
    ``sim_until`` (a ``time_boot_ms``), the physics runs no further than that until the
    next one, so the time the client spends thinking is not vehicle time; streams then
    follow sim time alone (the client's pace is their cap). Without a permit for
    ``LOCKSTEP_IDLE_WALL_S`` (2 s) of wall time the simulator runs free again."""
    quirks: frozenset[str] = DEFAULT_QUIRKS
    """Opt-in real-PX4 behaviour (:data:`sim_vehicle.px4.QUIRKS`): ``home-drift`` and
    ``manual-mode`` act on the PX4 flavour only, ``duplicate-camera`` on both."""

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot"):
            raise ConfigError(f"autopilot must be 'px4' or 'ardupilot', got {self.autopilot!r}")
        if not 1 <= self.sysid <= 254:
            raise ConfigError(f"sysid must be in [1, 254], got {self.sysid}")
        if not (math.isfinite(self.physics_hz) and 10.0 <= self.physics_hz <= 1000.0):
            raise ConfigError(f"physics rate must be in [10, 1000] Hz, got {self.physics_hz}")
        if self.ekf_ready_s is not None and not (
                math.isfinite(self.ekf_ready_s) and 0.0 <= self.ekf_ready_s <= 600.0):
            raise ConfigError(f"ekf_ready_s must be in [0, 600], got {self.ekf_ready_s}")
        if not (math.isfinite(self.max_stream_hz) and 1.0 <= self.max_stream_hz <= 1000.0):
            raise ConfigError(f"max_stream_hz must be in [1, 1000], got {self.max_stream_hz}")
        for name, value in self.params:
            if not name or not math.isfinite(value):
                raise ConfigError(f"bad parameter override {name}={value}")
        unknown = sorted(set(self.quirks) - set(QUIRKS))
        if unknown:
            raise ConfigError(f"unknown PX4 quirk(s) {', '.join(unknown)}: choose from "
                              f"{', '.join(QUIRKS)}")


@dataclass(frozen=True, kw_only=True)
class LinkConfig:
    """The UDP side of one vehicle."""

    bind: tuple[str, int] = ("127.0.0.1", 18570)
    """Local address the vehicle's socket binds (port 0 = a free port)."""
    outs: tuple[tuple[str, int], ...] = (("127.0.0.1", 14540), ("127.0.0.1", 14550))
    """Addresses it sends to unprompted, like MAVProxy's --out; peers that speak to it are
    answered too."""
    loss: float = 0.0
    """Probability of dropping each datagram, in both directions (seeded)."""
    latency_ms: float = 0.0
    """Delay added to each datagram, in both directions."""
    signing_key: bytes | None = None
    """MAVLink 2 signing secret (32 bytes); when set, unsigned commands are rejected."""
    gcs: tuple[tuple[str, int], ...] = ()
    """Ground stations (QGroundControl, MAVProxy) every vehicle also sends to, unshifted by
    the vehicle index: one station watches them all and may take any over."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise ConfigError(f"loss must be in [0, 1), got {self.loss}")
        if not (math.isfinite(self.latency_ms) and 0.0 <= self.latency_ms <= 10000.0):
            raise ConfigError(f"latency must be in [0, 10000] ms, got {self.latency_ms}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError("signing key must be 32 bytes (64 hex digits)")


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """A whole simulator process: world, vehicles, links and clocks."""

    world: WorldConfig = field(default_factory=WorldConfig)
    """The world every vehicle flies over."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    """Template of vehicle 0; vehicle i gets sysid + i and seed + i."""
    link: LinkConfig = field(default_factory=LinkConfig)
    """Template of vehicle 0's link; vehicle i adds i to every non-zero port."""
    count: int = 1
    """Number of vehicles in this process."""
    speedup: float = 1.0
    """Sim seconds per wall second."""
    http_host: str = "127.0.0.1"
    """Address of the image server."""
    http_port: int = 0
    """Port of the image server (0 = a free port)."""
    log_path: str | None = None
    """A .tlog of every packet sent and received, or None."""
    seed: int = 0
    """Seed of the link fault injection."""

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 100:
            raise ConfigError(f"count must be in [1, 100], got {self.count}")
        if self.vehicle.sysid + self.count - 1 > 254:
            raise ConfigError("sysid + count - 1 must stay <= 254")
        if not (math.isfinite(self.speedup) and 0.05 <= self.speedup <= 10000.0):
            raise ConfigError(f"speedup must be in [0.05, 10000], got {self.speedup}")
        if not 0 <= self.http_port <= 65535:
            raise ConfigError(f"http port must be 0..65535, got {self.http_port}")

    def vehicle_config(self, i: int) -> VehicleConfig:
        from dataclasses import replace
        return replace(self.vehicle, sysid=self.vehicle.sysid + i, seed=self.vehicle.seed + i)

    def link_config(self, i: int) -> LinkConfig:
        from dataclasses import replace

        def shift(a: tuple[str, int]) -> tuple[str, int]:
            return (a[0], a[1] + i) if a[1] else a
        outs = tuple(shift(o) for o in self.link.outs) + self.link.gcs
        return replace(self.link, bind=shift(self.link.bind), outs=tuple(dict.fromkeys(outs)))
