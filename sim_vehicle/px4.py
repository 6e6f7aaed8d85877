"""What PX4 (main of 2026-03, SIH) does on the wire that a generic autopilot does not (sans-IO).

Always on in the PX4 flavour:

* STATUSTEXT in PX4's chunks: every text gets a fresh ``id``; a text longer than 50 characters
  goes out as several messages with ``chunk_seq`` 0, 1, ...; a short last chunk is padded
  with NULs (PX4's log buffer holds 127 characters, so longer texts are cut there). A text
  PX4 also reports as an event ends in a tab, which is sent too (the arming refusal arrives
  as "...failures firs" + "t\\t").
* Events: EVENT (410) for what PX4 reports through its event interface (here: the arming
  refusal and mode changes), CURRENT_EVENT_SEQUENCE (411), LINK_NODE_STATUS (8) and
  TIME_ESTIMATE_TO_TARGET (380) as PX4 streams them (:mod:`sim_vehicle.px4_messages`).

:data:`QUIRKS` chosen with ``--px4-quirks`` (:data:`DEFAULT_QUIRKS`, the one place to change
the default, has ``home-drift`` on, as on every PX4 SIH flight):

* ``home-drift``: home is re-set at arming (a few decimetres sideways, as PX4 takes its
  current estimate) and its altitude is re-estimated for two minutes after take-off, each
  change sent as HOME_POSITION. ``relative_alt`` (GLOBAL_POSITION_INT and the camera's
  CAMERA_IMAGE_CAPTURED) is above the *current* home; LOCAL_POSITION_NED stays in the fixed
  EKF origin frame.
* ``manual-mode``: starts in Position, as a PX4 left in a manual mode (by a pilot, a ground
  station or an earlier session; SIH itself boots in Hold). Without RC, arming there is
  refused - TEMPORARILY_REJECTED, STATUSTEXT "Arming denied: Resolve system health failures
  first" and its EVENT - and the pre-arm health bit is clear, until the vehicle is in Hold.
* ``duplicate-camera``: camera traffic twice, as PX4 SITL's link forwarding delivers it. With
  the built-in camera every command to it reaches it twice and every CAMERA_IMAGE_CAPTURED
  goes out twice; without one (``--no-camera``, a follower camera beside it) the vehicle
  forwards what is not addressed to its autopilot between its peers as PX4 does, so a
  follower that also talks to the agent directly is heard, and hears, twice.
* ``double-ack``: DO_SET_MODE is acknowledged twice, as PX4 main does (every one in the
  recordings); a client must not take the second for the answer to its next command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.mav import Msg, mavlink
from sim_vehicle.px4_messages import (
    CURRENT_EVENT_SEQUENCE,
    EVENT,
    LINK_NODE_STATUS,
    TIME_ESTIMATE_TO_TARGET,
)

__all__ = ["DEFAULT_QUIRKS", "QUIRKS", "EventLog", "HomeDriftConfig", "HomeEstimator",
           "event_id", "extra_message", "statustext_chunks"]

M = mavlink

QUIRKS = ("home-drift", "manual-mode", "duplicate-camera", "double-ack")
"""PX4 behaviour a simulator run may switch on (``--px4-quirks``)."""
REALISTIC_QUIRKS: frozenset[str] = frozenset({"home-drift"})
"""What PX4 SIH does on every flight that no existing test's purpose forbids (``manual-mode``
and ``duplicate-camera`` are scenarios: a vehicle left in Position, PX4's SITL camera
forwarding; ``double-ack`` is real on every mode change, but the autopilot tests require one
ACK per command - the agent, MAVSDK and MAVProxy tests all pass with it on)."""
DEFAULT_QUIRKS: frozenset[str] = REALISTIC_QUIRKS
"""On unless told otherwise (``--px4-quirks none`` turns them off). The agent keeps one height
reference (its own home, fixed before arming), so home drift does not move its levels; a
client that trusts ``relative_alt`` (MAVSDK's relative altitude) sees the drift, as on PX4."""

STATUSTEXT_CHUNK = 50
"""Characters per STATUSTEXT."""
PX4_LOG_TEXT_MAX = 127
"""PX4's mavlink_log buffer (128 bytes with the terminator)."""

EXTRA_STREAMS_HZ: dict[int, float] = {8: 1.0, 380: 0.5, 411: 1.0 / 3.0}
"""As measured on PX4 SIH's onboard link (14540): LINK_NODE_STATUS 1 Hz,
TIME_ESTIMATE_TO_TARGET 0.5 Hz, CURRENT_EVENT_SEQUENCE every 3 s."""


def statustext_chunks(severity: int, text: str, text_id: int) -> list[Msg]:
    """One text as PX4 sends it: 50-character chunks sharing ``id``, the last NUL-padded."""
    raw = text.encode("ascii", "replace")[:PX4_LOG_TEXT_MAX]
    out: list[Msg] = []
    seq = 0
    while raw:
        chunk, raw = raw[:STATUSTEXT_CHUNK], raw[STATUSTEXT_CHUNK:]
        out.append(M.MAVLink_statustext_message(severity, chunk.ljust(STATUSTEXT_CHUNK, b"\0"),
                                                text_id & 0xFFFF, seq))
        seq += 1
    return out


def event_id(name: str) -> int:
    """PX4's event id of an event name: 24-bit FNV-1a of the name, autopilot component 1."""
    h = 0x811C9DC5
    for ch in name.encode():
        h = ((h ^ ch) * 0x01000193) & 0xFFFFFFFF
    return (h & 0xFFFFFF) | (1 << 24)


class EventLog:
    """PX4's event interface: a running sequence number and EVENT messages."""

    def __init__(self) -> None:
        self.sequence = 0
        """Sequence of the next event (CURRENT_EVENT_SEQUENCE reports the last one sent)."""

    def event(self, name: str, time_boot_ms: int, *, external: int = 2, internal: int = 6,
              args: bytes = b"") -> Msg:
        """An EVENT (log levels: external low nibble, internal high nibble, as libevents)."""
        msg = EVENT(0, 0, event_id(name), time_boot_ms & 0xFFFFFFFF, self.sequence & 0xFFFF,
                    (internal << 4) | external, list(args[:40]))
        self.sequence += 1
        return msg

    def current(self) -> Msg:
        return CURRENT_EVENT_SEQUENCE((self.sequence - 1) & 0xFFFF, 0)


def extra_message(msg_id: int, events: EventLog, time_s: float, sent: int) -> Msg | None:
    """LINK_NODE_STATUS / TIME_ESTIMATE_TO_TARGET / CURRENT_EVENT_SEQUENCE, or None."""
    if msg_id == 8:
        return LINK_NODE_STATUS(int(time_s * 1000), 0, 0, 0, 0, 0, 0, 0, sent & 0xFFFFFFFF, 0, 0)
    if msg_id == 380:
        return TIME_ESTIMATE_TO_TARGET(-1, -1, -1, -1, -1)  # no mission, nothing to estimate
    if msg_id == 411:
        return events.current()
    return None


@dataclass(frozen=True, kw_only=True)
class HomeDriftConfig:
    """How PX4's home moves. Measured on PX4 SIH (main of 2026-03, sihsim_quadx): at arming
    home jumped 0.35 m sideways to the vehicle's estimate; from ~5 s after take-off its
    altitude was re-estimated every ~2 s for two minutes (45-50 changes), each value about the
    EKF origin's altitude with a standard deviation of 0.51 m (range -0.96 ... +1.29 m), while
    GLOBAL_POSITION_INT.alt and LOCAL_POSITION_NED stayed steady."""

    arm_offset_m: float = 0.36
    """Horizontal distance of the home set at arming from the EKF origin, metres."""
    arm_alt_sigma_m: float = 0.05
    """Standard deviation of the altitude error of the home set at arming, metres."""
    drift_s: float = 120.0
    """Sim seconds after take-off during which the home altitude is re-estimated."""
    updates: int = 50
    """HOME_POSITION altitude changes in that window."""
    sigma_m: float = 0.5
    """Standard deviation of each re-estimate about the origin's altitude, metres."""
    limit_m: float = 1.3
    """Re-estimates are clipped to +- this, metres."""

    def __post_init__(self) -> None:
        vals = (self.arm_offset_m, self.arm_alt_sigma_m, self.drift_s, self.sigma_m,
                self.limit_m)
        if not all(math.isfinite(v) and v >= 0 for v in vals):
            raise ValueError("home drift parameters must be finite and >= 0")
        if self.drift_s <= 0 or self.updates < 1 or self.limit_m <= 0:
            raise ValueError("home drift needs drift_s > 0, updates >= 1, limit_m > 0")


class HomeEstimator:
    """The autopilot's home (lat, lon, alt AMSL) as PX4 estimates it.

    Without drift it is the EKF origin for ever. With drift: re-set at arming to the origin
    plus a seeded offset; after take-off its altitude takes ``updates`` seeded steps over
    ``drift_s`` sim seconds (independent clipped normal re-estimates about the origin), each
    one a change the caller announces with HOME_POSITION.
    """

    def __init__(self, *, origin_ned_m: tuple[float, float, float], drift: bool,
                 rng: np.random.Generator, config: HomeDriftConfig | None = None) -> None:
        self.origin_ned_m = origin_ned_m
        """The EKF origin (where the vehicle booted) in the world's NED metres."""
        self.drift = drift
        self.config = config or HomeDriftConfig()
        self._rng = rng
        self.home_ned_m: tuple[float, float, float] = origin_ned_m
        """Home in the world's NED metres (down = minus the altitude error)."""
        self.changes = 0
        """How often home moved (arming re-sets and altitude re-estimates)."""
        self._window: tuple[float, float] | None = None  # (start_s, next_update_s)
        self._done = 0

    @property
    def alt_offset_m(self) -> float:
        """Home altitude minus the origin's, metres."""
        return -self.home_ned_m[2]

    def on_arm(self) -> bool:
        """Arming re-sets home; True if it moved."""
        if not self.drift:
            return False
        c = self.config
        angle = float(self._rng.uniform(0.0, 2 * math.pi))
        dz = float(np.clip(self._rng.normal(0.0, c.arm_alt_sigma_m), -c.limit_m, c.limit_m))
        on, oe, _ = self.origin_ned_m
        self.home_ned_m = (on + c.arm_offset_m * math.cos(angle),
                           oe + c.arm_offset_m * math.sin(angle), -dz)
        self._window = None
        self._done = 0
        self.changes += 1
        return True

    def on_takeoff(self, time_s: float) -> None:
        """The vehicle left the ground: start re-estimating (once per arming)."""
        if self.drift and self._window is None and self._done == 0:
            self._window = (time_s, time_s + self.config.drift_s / self.config.updates)

    def step(self, time_s: float) -> bool:
        """Re-estimate when due; True if home moved."""
        if self._window is None:
            return False
        start, due = self._window
        if time_s + 1e-9 < due:
            return False
        c = self.config
        n, e, d = self.home_ned_m
        alt = -d
        new = alt
        for _ in range(100):  # every re-estimate announced is a change
            new = float(np.clip(self._rng.normal(0.0, c.sigma_m), -c.limit_m, c.limit_m))
            if abs(new - alt) >= 0.01:
                break
        self.home_ned_m = (n, e, -new)
        self._done += 1
        self.changes += 1
        self._window = None if self._done >= c.updates else (
            start, start + (self._done + 1) * c.drift_s / c.updates)
        return True
