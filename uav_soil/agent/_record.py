"""What the flight records beside the decision loop, and how a step is judged.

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

from uav_soil.agent._dialect import describe_event
from uav_soil.agent._events import EventLog, TrackWriter
from uav_soil.agent._link import Msg
from uav_soil.agent._mission import Mission
from uav_soil.agent._planner import Capture, Decision
from uav_soil.world.camera import LEVELS

if TYPE_CHECKING:
    from uav_soil.agent._vehicle import Vehicle

__all__ = ["FlightRecorder", "asks_to_move", "same_place"]

_MAX_EVENT_SEQS = 4096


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
