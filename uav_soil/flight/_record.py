"""What the flight records beside the decision loop, and how a step is judged.

:class:`Settling` decides when the vehicle has settled on a setpoint, so the image is taken
of where it stopped.

:class:`FlightRecorder` is a link listener: every position message of the vehicle becomes a
row of ``track.csv`` timed by the vehicle's own clock, and the path length is summed from
those rows while armed, so the record has the autopilot's rate at any simulator speed-up
and runs from the first message to the link's close (take-off and end actions included).
PX4's EVENT messages (refusal reasons among them) go to ``events.jsonl``.

:func:`asks_to_move` and :func:`same_place` define a step without progress: the policy asked
for a move, yet the next image was taken from the same place.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

from uav_soil.flight._planner import Decision
from uav_soil.mission._mission import Mission
from uav_soil.records._events import EventLog, TrackWriter
from uav_soil.vehicle._dialect import describe_event
from uav_soil.vehicle._link import Msg
from uav_soil.vehicle._targets import Capture, Setpoint
from uav_soil.world.camera import LEVELS

if TYPE_CHECKING:
    from uav_soil.vehicle._vehicle import Telemetry, Vehicle

__all__ = ["EXACT_M", "SETTLE_S", "FlightRecorder", "Settling", "asks_to_move", "same_place"]

_MAX_EVENT_SEQS = 4096

SETTLE_S = 2.0
"""Vehicle-clock seconds the vehicle must stay on its setpoint (within the arrival tolerance,
slower than ``SETTLE_SPEED_M_S``, on heading) before the capture, unless it is exactly on it
and at rest (``EXACT_M``) sooner: the image is taken of where the vehicle has settled, not
of a point it passes on the way. Judged from the autopilot's ``time_boot_ms`` and only on
position samples that arrived after the setpoint was sent, so it is the same time at any
simulator speed-up."""
SETTLE_SPEED_M_S = 0.5
"""Speed below which a vehicle within the tolerance counts as holding its setpoint."""
EXACT_M = 1e-4
"""A vehicle this close to its setpoint and at rest (below ``EXACT_SPEED_M_S``) has arrived
(the simulator's kinematics stop exactly on a target; float32 positions keep ~1e-5 m)."""
EXACT_SPEED_M_S = 1e-3
"""Speed of a vehicle at rest, for ``EXACT_M``."""


class Settling:
    """Whether the vehicle has settled on one setpoint: exactly on it and at rest
    (``EXACT_M``), or within the arrival tolerance, slower than ``SETTLE_SPEED_M_S`` and on
    heading for ``SETTLE_S`` of the vehicle's clock. Only position samples that arrived
    after the setpoint was first sent (``sent_at``, time.monotonic) count, so a sample taken
    before the autopilot had the setpoint never starts the wait."""

    def __init__(self, sp: Setpoint, *, tol_m: float) -> None:
        self.sp = sp
        self.tol_m = tol_m
        self.error_m = math.nan
        """Distance to the setpoint at the last check."""
        self._since_ms: int | None = None

    def settled(self, tel: Telemetry, sent_at: float | None) -> bool:
        sp = self.sp
        err = math.dist((tel.north_m, tel.east_m, tel.down_m),
                        (sp.north_m, sp.east_m, sp.down_m))
        self.error_m = err
        speed = math.hypot(tel.vn_m_s, tel.ve_m_s, tel.vd_m_s)
        yaw_err = abs((tel.yaw_deg - sp.yaw_deg + 180.0) % 360.0 - 180.0)
        # NaN position or speed: not arrived; NaN yaw: heading not known, not required
        on_target = err <= self.tol_m and speed < SETTLE_SPEED_M_S and not yaw_err > 3.0
        fresh = sent_at is not None and tel.updated > sent_at
        if not (on_target and fresh):
            self._since_ms = None
            return False
        if err <= EXACT_M and speed <= EXACT_SPEED_M_S:
            return True
        if self._since_ms is None:
            self._since_ms = tel.time_boot_ms
            return False
        return bool((tel.time_boot_ms - self._since_ms) & 0xFFFFFFFF >= SETTLE_S * 1000.0)



class FlightRecorder:
    """Position messages → ``track.csv`` and the path length; EVENTs → the event log.

    ``stats`` is the flight's statistics object: the recorder keeps its ``distance_m``,
    ``last_pos``, ``t0_boot_ms``, ``t_boot_ms`` and ``track_rows`` and reads ``steps``.
    """

    def __init__(self, vehicle: Vehicle, events: EventLog, track: TrackWriter,
                 stats: Any) -> None:
        self.v = vehicle
        self.events = events
        self.track = track
        self.stats = stats
        self._seen_local = False
        self._last_row_ms: int | None = None
        self._event_seqs: set[int] = set()

    def on_message(self, m: Msg) -> None:
        """The link listener (registered after the vehicle's own, so its telemetry is
        already updated by this message)."""
        v, st = self.v, self.stats
        if v.sysid == 0 or m.get_srcSystem() != v.sysid:
            return
        t = m.get_type()
        if t == "EVENT":
            self._on_event(m)
            return
        if t == "LOCAL_POSITION_NED":
            self._seen_local = True
        elif t != "GLOBAL_POSITION_INT" or self._seen_local:
            return  # the vehicle's telemetry follows the local position once it has one
        tel = v.tel
        if not (math.isfinite(tel.north_m) and math.isfinite(tel.east_m)
                and math.isfinite(tel.down_m)):
            return
        boot_ms = int(m.time_boot_ms)
        if boot_ms == self._last_row_ms:
            return  # the same sample twice (a forwarding router)
        self._last_row_ms = boot_ms
        if st.t0_boot_ms is None:
            st.t0_boot_ms = boot_ms
        st.t_boot_ms = boot_ms
        p = (tel.north_m, tel.east_m, tel.down_m)
        if st.last_pos is not None and tel.armed:
            st.distance_m += math.dist(p, st.last_pos)
        st.last_pos = p
        st.track_rows += 1
        self.track.write(t_vehicle_s=(boot_ms - st.t0_boot_ms) / 1000.0, time_boot_ms=boot_ms,
                         t_wall_s=time.monotonic() - st.t0_wall, north_m=p[0], east_m=p[1],
                         down_m=p[2], height_m=-p[2], yaw_deg=tel.yaw_deg, lat_deg=tel.lat_deg,
                         lon_deg=tel.lon_deg, alt_amsl_m=tel.alt_amsl_m, armed=int(tel.armed),
                         mode=tel.mode.value, step=st.steps, distance_m=st.distance_m)

    def _on_event(self, m: Msg) -> None:
        seq = int(m.sequence)
        if seq in self._event_seqs:  # events are re-sent on request
            return
        if len(self._event_seqs) >= _MAX_EVENT_SEQS:
            self._event_seqs.clear()
        self._event_seqs.add(seq)
        self.events.emit("autopilot_event", **describe_event(m))


def asks_to_move(mission: Mission, res_m: float, cap: Capture, d: Decision) -> bool:
    """Whether the policy's action (before clamping) moves the camera by more than the
    arrival tolerance or changes its level."""
    if d.action is None:
        return False
    a = d.action
    level = mission.altitude.level(cap.height_m)
    new_level = min(LEVELS, max(0, level + int(a.dlevel)))
    return bool(math.hypot(a.dx, a.dy) * res_m > mission.speeds.arrive_tolerance_m
                or new_level != level)


def same_place(a: Capture, b: Capture, *, tol_m: float) -> bool:
    """Two captures from one place (within ``tol_m``) with the same heading."""
    yaw = abs((a.yaw_deg - b.yaw_deg + 180.0) % 360.0 - 180.0)
    return (math.dist((a.north_m, a.east_m, a.height_m), (b.north_m, b.east_m, b.height_m))
            <= tol_m and not yaw > 3.0)
