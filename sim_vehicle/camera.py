"""The camera component (compid 100): its own heartbeat, its own encoder, the MAVLink camera
protocol, and images rendered from the world through the science core.

Protocol (as MAVSDK 4 drives it): on the camera's first heartbeat MAVSDK sends
REQUEST_MESSAGE(CAMERA_INFORMATION) -> ACK, CAMERA_INFORMATION (empty definition URI).
IMAGE_START_CAPTURE (p2 interval s, p3 count, p4 sequence) -> ACK, then CAMERA_IMAGE_CAPTURED
with the capture pose (lat/lon degE7, alt/relative_alt mm, attitude quaternion including yaw),
image_index, capture_result = 1 and a ``file_url`` on the loopback image server. A
REQUEST_MESSAGE(263) whose index (p2) is NaN - MAVSDK's re-request of a missed capture - is
answered by re-sending the recent captures. Status polls (settings, storage, capture status)
get real answers.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_vehicle.clock import SimClock
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import COMPID_CAMERA, Msg, mavlink, pad_name
from sim_vehicle.world import World

__all__ = ["CameraComponent", "Pose"]

M = mavlink
_RESEND_RECENT = 5


@dataclass(frozen=True, slots=True)
class Pose:
    """Where the camera is when it fires."""

    lat_deg: float
    """Latitude, degrees."""
    lon_deg: float
    """Longitude, degrees."""
    alt_amsl_m: float
    """Altitude above mean sea level, metres."""
    height_m: float
    """Height above the ground, metres: what sets the footprint (the truth)."""
    relative_alt_m: float
    """Height above the autopilot's current home, metres: what CAMERA_IMAGE_CAPTURED reports
    as ``relative_alt`` (PX4 re-estimates home, so it can differ from ``height_m``)."""
    north_m: float
    """Local NED north of home, metres (where on the map)."""
    east_m: float
    """Local NED east of home, metres."""
    yaw_deg: float
    """Heading, degrees clockwise from north (the image top points to it)."""
    q: tuple[float, float, float, float]
    """Attitude quaternion (w, x, y, z)."""


@dataclass(frozen=True, slots=True)
class _Capture:
    index: int
    msg: Msg


class CameraComponent:
    """One camera. ``pose`` returns the current pose, or None while it is unknown."""

    def __init__(self, *, sysid: int, world: World, clock: SimClock,
                 pose: Callable[[], Pose | None], store: ImageStore, base_url: str,
                 rng: np.random.Generator, latency_s: float = 0.0,
                 reported_pose: Callable[[], Pose | None] | None = None) -> None:
        self.sysid = sysid
        self.world = world
        self.clock = clock
        self._pose = pose
        self._reported_pose = reported_pose or pose
        self.latency_s = latency_s
        """From a capture request to its exposure, sim seconds: the image and the pose sent
        with it are the vehicle's then (the capture message follows, unasked)."""
        self._exposure: float | None = None
        self.store = store
        self.base_url = base_url
        self._rng = rng
        self.image_count = 0
        self._recent: deque[_Capture] = deque(maxlen=64)
        self._last_seq: float | None = None
        self._interval: tuple[float, float, int] | None = None  # (period_s, next_t, remaining)
        self.outbox: list[Msg] = []
        """Captures from interval shooting, for the vehicle to broadcast."""
        self.capture_failures = 0

    @property
    def image_px(self) -> int:
        return (self.world.footprint.image_px if self.world.config.image_mode == "gray"
                else self.world.config.rgb_px)

    def heartbeat(self) -> Msg:
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                           M.MAV_STATE_ACTIVE, 3)

    def information(self) -> Msg:
        cam = self.world.camera
        px = self.image_px
        return M.MAVLink_camera_information_message(
            self.clock.time_boot_ms, pad_name("uav-soil", 32), pad_name("sim-nadir", 32),
            0x01000000, cam.focal_length_mm, cam.sensor_width_mm, cam.sensor_width_mm, px, px,
            0, M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE, 0, b"")

    def _message(self, msg_id: int, p2: float) -> list[Msg] | None:
        tb = self.clock.time_boot_ms
        if msg_id == M.MAVLINK_MSG_ID_CAMERA_INFORMATION:
            return [self.information()]
        if msg_id == M.MAVLINK_MSG_ID_CAMERA_SETTINGS:
            return [M.MAVLink_camera_settings_message(tb, M.CAMERA_MODE_IMAGE, math.nan,
                                                      math.nan)]
        if msg_id == M.MAVLINK_MSG_ID_STORAGE_INFORMATION:
            return [M.MAVLink_storage_information_message(
                tb, 1, 1, M.STORAGE_STATUS_READY, 1024.0, 0.0, 1024.0, 100.0, 100.0)]
        if msg_id == M.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS:
            busy = 3 if self._interval is not None else 0
            period = self._interval[0] if self._interval else 0.0
            return [M.MAVLink_camera_capture_status_message(tb, busy, 0, period, 0, 1024.0,
                                                            self.image_count)]
        if msg_id == M.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
            if math.isfinite(p2) and p2 >= 0:
                hits = [c.msg for c in self._recent if c.index == int(p2)]
                return hits or None
            return [c.msg for c in list(self._recent)[-_RESEND_RECENT:]]
        return None

    def handle(self, msg: Msg, src_sys: int, src_comp: int) -> list[Msg]:
        """Replies (from compid 100) to a message addressed to the camera."""
        if msg.get_msgId() not in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            return []
        if getattr(msg, "target_system", 0) not in (0, self.sysid):
            return []
        tgt_comp = int(getattr(msg, "target_component", 0))
        if tgt_comp not in (0, COMPID_CAMERA):
            return []
        cmd = int(msg.command)
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]

        def ack(result: int) -> Msg:
            return M.MAVLink_command_ack_message(cmd, result, 0, 0, src_sys, src_comp)

        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return [] if tgt_comp == 0 else [ack(M.MAV_RESULT_DENIED)]
            out = self._message(int(p[0]), p[1])
            if out is None:
                # Broadcast requests for non-camera messages are the autopilot's business.
                if tgt_comp == 0:
                    return []
                if int(p[0]) == M.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
                    return [ack(M.MAV_RESULT_FAILED)]
                return [ack(M.MAV_RESULT_UNSUPPORTED)]
            return [ack(M.MAV_RESULT_ACCEPTED), *out]
        legacy = {M.MAV_CMD_REQUEST_CAMERA_INFORMATION: M.MAVLINK_MSG_ID_CAMERA_INFORMATION,
                  M.MAV_CMD_REQUEST_CAMERA_SETTINGS: M.MAVLINK_MSG_ID_CAMERA_SETTINGS,
                  M.MAV_CMD_REQUEST_STORAGE_INFORMATION: M.MAVLINK_MSG_ID_STORAGE_INFORMATION,
                  M.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS:
                      M.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS}
        if cmd in legacy:
            return [ack(M.MAV_RESULT_ACCEPTED), *(self._message(legacy[cmd], math.nan) or [])]
        if cmd == M.MAV_CMD_IMAGE_START_CAPTURE:
            return self._start_capture(p, ack)
        if cmd == M.MAV_CMD_IMAGE_STOP_CAPTURE:
            self._interval = None
            return [ack(M.MAV_RESULT_ACCEPTED)]
        if cmd == M.MAV_CMD_SET_CAMERA_MODE:
            ok = math.isfinite(p[1]) and int(p[1]) == M.CAMERA_MODE_IMAGE
            return [ack(M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED)]
        if tgt_comp == 0:
            return []
        return [ack(M.MAV_RESULT_UNSUPPORTED)]

    def _start_capture(self, p: list[float], ack: Callable[[int], Msg]) -> list[Msg]:
        interval_s, count, seq = p[1], p[2], p[3]
        if not math.isfinite(count) or count < 0 or (count != 1 and not (
                math.isfinite(interval_s) and interval_s >= 0.05)):
            return [ack(M.MAV_RESULT_DENIED)]
        if count == 1 and math.isfinite(seq) and seq > 0 and seq == self._last_seq:
            # A retransmission (our ACK was lost): re-ACK and re-send, do not shoot twice.
            if self._exposure is not None:
                return [ack(M.MAV_RESULT_ACCEPTED)]  # still exposing: its capture follows
            last = [c.msg for c in self._recent][-1:]
            return [ack(M.MAV_RESULT_ACCEPTED), *last]
        if self._pose() is None:
            return [ack(M.MAV_RESULT_TEMPORARILY_REJECTED)]
        self._last_seq = seq if math.isfinite(seq) else None
        if count == 1 and self.latency_s > 0.0:
            self._exposure = self.clock.time_s + self.latency_s
            return [ack(M.MAV_RESULT_ACCEPTED)]
        captured = self.capture()
        if captured is None:
            return [ack(M.MAV_RESULT_FAILED)]
        if count != 1:
            remaining = int(count) - 1 if count > 1 else -1
            self._interval = (interval_s, self.clock.time_s + interval_s, remaining)
        return [ack(M.MAV_RESULT_ACCEPTED), captured]

    def step(self) -> None:
        """A pending exposure, and interval shooting, on sim time."""
        if self._exposure is not None and self.clock.time_s + 1e-9 >= self._exposure:
            self._exposure = None
            msg = self.capture()
            if msg is not None:
                self.outbox.append(msg)
        if self._interval is None:
            return
        period, next_t, remaining = self._interval
        if self.clock.time_s + 1e-9 < next_t:
            return
        msg = self.capture()
        if msg is not None:
            self.outbox.append(msg)
        remaining = remaining - 1 if remaining > 0 else remaining
        self._interval = None if remaining == 0 else (period, next_t + period, remaining)

    def capture(self) -> Msg | None:
        """Render the world at the current (true) pose, store the PNG, return
        CAMERA_IMAGE_CAPTURED with the pose as the autopilot estimates it then."""
        pose = self._pose()
        said = self._reported_pose()
        if pose is None or said is None:
            self.capture_failures += 1
            return None
        image = self.world.render(pose.north_m, pose.east_m, pose.height_m, pose.yaw_deg,
                                  self._rng)
        png = self.world.encode_png(image)
        index = self.image_count
        self.image_count += 1
        self.store.put(self.sysid, index, png)
        url = f"{self.base_url}{self.sysid}/{index}.png".encode()[:205]
        msg = M.MAVLink_camera_image_captured_message(
            self.clock.time_boot_ms, int(time.time() * 1e6), 0,
            int(round(said.lat_deg * 1e7)), int(round(said.lon_deg * 1e7)),
            int(round(said.alt_amsl_m * 1000)), int(round(said.relative_alt_m * 1000)),
            list(said.q), index, 1, url)
        self._recent.append(_Capture(index, msg))
        return msg
