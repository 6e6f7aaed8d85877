"""What the flight records beside the decision loop, and how a step is judged.

:class:`Settling` decides when the vehicle has settled on a setpoint, so the image is taken
of where it stopped, within a pixel of the image asked for (:func:`pixel_tolerance_m`).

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
from collections import deque
from itertools import pairwise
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

__all__ = ["EXACT_M", "SETTLE_WINDOW_S", "FlightRecorder", "Settling", "asks_to_move",
           "pixel_tolerance_m", "same_place"]

_MAX_EVENT_SEQS = 4096

SETTLE_WINDOW_S = 0.6
"""Vehicle-clock seconds of reported positions the arrival is judged on: their mean, so the
estimate's jitter averages out instead of having to stay inside the tolerance sample by
sample (a real vehicle on consumer GNSS never does: issue 21). Judged from the autopilot's
``time_boot_ms`` and only on samples that arrived after the setpoint was sent, so it is the
same time at any simulator speed-up."""
MIN_SAMPLES = 5
"""Fewest samples in the window (a 10 Hz stream gives 7)."""
EXACT_M = 1e-4
"""A vehicle this close to its setpoint and at rest (below ``EXACT_SPEED_M_S``) has arrived
at once (the simulator without field effects stops exactly on a target; float32 positions
keep ~1e-5 m)."""
EXACT_SPEED_M_S = 1e-3
"""Speed of a vehicle at rest, for ``EXACT_M``."""
SMOOTH_SPEED_M_S = 0.05
"""Speed below which a vehicle has stopped whatever its velocity's jitter."""
MIN_TOL_M = 0.02
"""The smallest arrival tolerance (a footprint pixel below it is past any GNSS)."""


def pixel_tolerance_m(height_m: float, hfov_deg: float, image_px: int) -> float:
    """The arrival tolerance at a height: the ground size of one image pixel there (the
    footprint ``2 h tan(hfov/2)`` over the image's pixels), so an arrived vehicle's image is
    within a pixel of the one the policy asked for; at least ``MIN_TOL_M``."""
    footprint_m = 2.0 * max(height_m, 0.0) * math.tan(math.radians(hfov_deg) / 2.0)
    px = footprint_m / max(image_px, 1)
    return max(px, MIN_TOL_M) if math.isfinite(px) else MIN_TOL_M


class Settling:
    """Whether the vehicle has settled on one setpoint, judged on the reported positions of
    the last ``SETTLE_WINDOW_S`` of the vehicle's clock: their mean lies within ``tol_m``
    (a footprint pixel, :func:`pixel_tolerance_m`) of the setpoint, widened by twice the
    mean's standard error (the sample-to-sample jitter a mean of that many samples cannot
    resolve, so the
    rule never waits for a stillness the vehicle cannot reach: a vehicle that wanders in
    gusts is judged where it wanders about); its speed no more than twice its velocity's own
    jitter (or ``SMOOTH_SPEED_M_S``): a vehicle still braking is waited for; and the heading
    is within 3°. A vehicle still on its way also has a mean that lags behind the setpoint.
    Horizontal and vertical are judged apart, each with its own jitter. A vehicle exactly on
    it and at rest (``EXACT_M``) has settled at once. Only samples that arrived
    after the setpoint was first sent (``sent_at``, time.monotonic) count."""

    def __init__(self, sp: Setpoint, *, tol_m: float) -> None:
        self.sp = sp
        self.tol_m = tol_m
        self.error_m = math.nan
        """Distance of the window's mean position to the setpoint at the last check (of
        the last sample while the window fills)."""
        self._window: deque[tuple[int, float, float, float, float, float, float]] = deque()
        self._last_ms: int | None = None

    def settled(self, tel: Telemetry, sent_at: float | None) -> bool:
        sp = self.sp
        p = (tel.north_m, tel.east_m, tel.down_m)
        err = math.dist(p, (sp.north_m, sp.east_m, sp.down_m))
        self.error_m = err
        speed = math.hypot(tel.vn_m_s, tel.ve_m_s, tel.vd_m_s)
        yaw_err = abs((tel.yaw_deg - sp.yaw_deg + 180.0) % 360.0 - 180.0)
        fresh = sent_at is not None and tel.updated > sent_at
        # NaN position or speed: not arrived; NaN yaw: heading not known, not required
        if not (fresh and math.isfinite(err) and math.isfinite(speed)) or yaw_err > 3.0:
            self._window.clear()
            return False
        if err <= EXACT_M and speed <= EXACT_SPEED_M_S:
            return True
        ms = int(tel.time_boot_ms)
        if ms == self._last_ms:
            return False  # the same sample again: nothing new to judge
        self._last_ms = ms
        w = self._window
        w.append((ms, *p, tel.vn_m_s, tel.ve_m_s, tel.vd_m_s))
        while w and (ms - w[0][0]) & 0xFFFFFFFF > SETTLE_WINDOW_S * 1000.0 + 1.0:
            w.popleft()
        if len(w) < MIN_SAMPLES or (ms - w[0][0]) & 0xFFFFFFFF < SETTLE_WINDOW_S * 1000.0 - 1.0:
            return False
        n = len(w)
        mean = [sum(x[i] for x in w) / n for i in (1, 2, 3)]
        # The jitter from successive differences (von Neumann): a vehicle still on its way
        # moves smoothly and does not widen its own tolerance, as a plain variance would.
        # Horizontal and vertical apart: GNSS jitters across, the height (baro) hardly.
        pts = list(w)

        def jitter_var(i: int) -> float:
            # differences about their mean: a steady motion is no jitter either
            d = [b[i] - a[i] for a, b in pairwise(pts)]
            m = sum(d) / len(d)
            return sum((x - m) ** 2 for x in d) / (2.0 * max(len(d) - 1, 1))
        se_h = math.sqrt((jitter_var(1) + jitter_var(2)) / n)
        se_v = math.sqrt(jitter_var(3) / n)
        err_h = math.hypot(mean[0] - sp.north_m, mean[1] - sp.east_m)
        err_v = abs(mean[2] - sp.down_m)
        self.error_m = math.hypot(err_h, err_v)
        # Still braking? A speed above what the velocity's own jitter explains (and above
        # SMOOTH_SPEED_M_S) is a vehicle on its way: one that stops (the simulator without
        # field effects) is waited for; one that wanders in gusts jitters as fast as it goes.
        sigma_v = math.sqrt(sum(jitter_var(i) for i in (4, 5, 6)) * 2.0 / 3.0)
        if speed > max(SMOOTH_SPEED_M_S, 2.0 * sigma_v):
            return False
        return err_h <= self.tol_m + 2.0 * se_h and err_v <= self.tol_m + 2.0 * se_v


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
