"""Image sources: the MAVLink camera protocol, and OpenCV (RTSP, V4L2 devices, files).

Both return a :class:`~uav_soil.agent._planner.Capture`: the image **with the pose of its
capture** (MAVLink: the pose in CAMERA_IMAGE_CAPTURED; OpenCV: the telemetry sample nearest
to the frame's arrival), never the pose the vehicle has when the agent gets round to it.
"""

from __future__ import annotations

import asyncio
import glob
import math
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from uav_soil.agent._link import Msg, mavlink
from uav_soil.agent._planner import Capture
from uav_soil.errors import CommandError, ConfigError, VehicleError
from uav_soil.frames import GeoPoint, quaternion_to_yaw_deg

if TYPE_CHECKING:
    from uav_soil.agent._vehicle import Vehicle

__all__ = ["ColourSegmenter", "MavlinkCamera", "OpenCvCamera", "fetch_image"]

CAMERA_COMPID = 100


def _fetch_blocking(url: str, timeout_s: float) -> bytes:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme in ("", "file"):
        return Path(urllib.parse.unquote(parts.path)).read_bytes()
    if parts.scheme not in ("http", "https"):
        raise VehicleError(f"unsupported image URL {url!r}")
    with urllib.request.urlopen(url, timeout=timeout_s) as resp:
        return bytes(resp.read(16 * 1024 * 1024))


async def fetch_image(url: str, timeout_s: float = 2.0) -> np.ndarray:
    """Fetch and decode an image (grey or colour as stored) from ``file_url``; the blocking
    urllib call runs in a thread and is bounded twice (socket timeout and asyncio.timeout)."""
    try:
        async with asyncio.timeout(timeout_s + 0.5):
            data = await asyncio.to_thread(_fetch_blocking, url, timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise VehicleError(f"cannot fetch image {url}: {exc}") from exc
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise VehicleError(f"image {url} is not a decodable image")
    return np.asarray(img)


class MavlinkCamera:
    """MAVLink camera protocol: IMAGE_START_CAPTURE → ACK + CAMERA_IMAGE_CAPTURED (pose,
    file_url) → HTTP fetch. A lost request or capture is retried with a new sequence number
    (the camera treats a repeated sequence number as a retransmission)."""

    def __init__(self, vehicle: Vehicle, *, compid: int = CAMERA_COMPID, attempts: int = 8,
                 capture_timeout_s: float | None = None, fetch_timeout_s: float = 2.0,
                 segmenter: ColourSegmenter | None = None) -> None:
        self.vehicle = vehicle
        self.compid = compid
        self.attempts = attempts
        self.capture_timeout_s = (capture_timeout_s if capture_timeout_s is not None
                                  else vehicle.command_timeout_s)
        self.fetch_timeout_s = fetch_timeout_s
        self.segmenter = segmenter
        self._seq = 0
        self._last_index = -1
        self.captures = 0
        self.retries = 0

    async def wait_present(self, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not self.vehicle.camera_seen:
            if time.monotonic() > end:
                raise VehicleError(f"no camera heartbeat (component {self.compid}) within "
                                   f"{timeout_s:.0f} s; use --camera for another source")
            await self.vehicle.sleep(0.05)

    async def capture(self) -> Capture:
        v = self.vehicle
        link = v.link
        last_exc: Exception | None = None
        for attempt in range(self.attempts):
            await v.guard()
            self._seq += 1
            seq = self._seq

            def on_capture(m: Msg) -> bool:
                return bool(m.get_type() == "CAMERA_IMAGE_CAPTURED"
                            and m.get_srcSystem() == v.sysid
                            and m.get_srcComponent() == self.compid
                            and m.capture_result == 1)
            waiter = link.expect(on_capture)
            try:
                await v.command(mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, seq,
                                target_comp=self.compid, retries=3,
                                timeout_s=self.capture_timeout_s)
                msg = await v.wait_msg(waiter, self.capture_timeout_s * 1.5)
            except (CommandError, TimeoutError) as exc:
                if waiter.done() and not waiter.cancelled():
                    msg = waiter.result()  # the capture came, only its ACK was lost
                else:
                    last_exc = exc
                    self.retries += 1
                    v.events.emit("capture_retry", attempt=attempt + 1, error=repr(exc))
                    continue
            finally:
                waiter.cancel()
            if int(msg.image_index) <= self._last_index:
                last_exc = VehicleError(f"stale capture {msg.image_index}")
                continue
            self._last_index = int(msg.image_index)
            try:
                img = await fetch_image(msg.file_url.rstrip("\x00") if isinstance(
                    msg.file_url, str) else bytes(msg.file_url).rstrip(b"\0").decode(),
                    self.fetch_timeout_s)
            except VehicleError as exc:
                last_exc = exc
                self.retries += 1
                v.events.emit("capture_retry", attempt=attempt + 1, error=repr(exc))
                continue
            cap = self._to_capture(msg, img)
            if not (math.isfinite(cap.north_m) and math.isfinite(cap.east_m)
                    and math.isfinite(cap.height_m)
                    and math.hypot(cap.north_m, cap.east_m) < 50_000.0):
                last_exc = VehicleError(f"capture {msg.image_index} has no valid pose")
                self.retries += 1
                v.events.emit("capture_retry", attempt=attempt + 1, error=str(last_exc))
                continue
            self.captures += 1
            return cap
        raise VehicleError(f"no image after {self.attempts} capture attempts: {last_exc}")

    def _to_capture(self, m: Msg, img: np.ndarray) -> Capture:
        v = self.vehicle
        assert v.home is not None
        n, e, _ = v.home.to_ned(GeoPoint(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0))
        yaw = quaternion_to_yaw_deg(list(m.q))
        if not math.isfinite(yaw):
            yaw = v.tel.yaw_deg
        if img.ndim == 3:  # a colour camera: segment soil by colour
            img = (self.segmenter or ColourSegmenter()).segment(img)
        return Capture(image=img, north_m=n, east_m=e, height_m=m.relative_alt / 1000.0,
                       yaw_deg=yaw, time_s=m.time_boot_ms / 1000.0, index=int(m.image_index))


@dataclass(frozen=True, kw_only=True)
class ColourSegmenter:
    """Colour soil segmenter for real cameras: a pixel is soil when its HSV value lies in
    the box below (defaults: brown bare earth against green vegetation). Calibrate with
    :meth:`calibrate` from a sample of soil pixels."""

    h_min: int = 0
    """Lowest hue (OpenCV scale 0..179)."""
    h_max: int = 30
    """Highest hue; brown/orange earth sits at 5-25, vegetation at 35-85."""
    s_min: int = 40
    """Lowest saturation (0..255): greys and haze are not soil."""
    s_max: int = 255
    """Highest saturation."""
    v_min: int = 30
    """Lowest value (0..255): shadows are not soil."""
    v_max: int = 230
    """Highest value: glare is not soil."""
    open_px: int = 3
    """Size of a morphological opening that removes speckle (0 = none)."""

    def segment(self, bgr: np.ndarray) -> np.ndarray:
        """A 0/255 uint8 soil mask of a BGR image."""
        hsv = cv2.cvtColor(bgr[..., :3], cv2.COLOR_BGR2HSV)
        mask = cv2.inRange(hsv, (self.h_min, self.s_min, self.v_min),
                           (self.h_max, self.s_max, self.v_max))
        if self.open_px > 1:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.open_px, self.open_px))
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        return np.asarray(mask)

    @classmethod
    def calibrate(cls, bgr: np.ndarray, soil_mask: np.ndarray, *, quantile: float = 0.005
                  ) -> ColourSegmenter:
        """Fit the HSV box to the soil pixels of a labelled image (their quantiles)."""
        hsv = cv2.cvtColor(bgr[..., :3], cv2.COLOR_BGR2HSV).reshape(-1, 3)
        sel = hsv[np.asarray(soil_mask).reshape(-1) > 0]
        if len(sel) < 10:
            raise ConfigError("calibration needs at least 10 soil pixels")
        lo = np.quantile(sel, quantile, axis=0)
        hi = np.quantile(sel, 1.0 - quantile, axis=0)
        return cls(h_min=int(lo[0]), h_max=int(hi[0]), s_min=int(lo[1]), s_max=int(hi[1]),
                   v_min=int(lo[2]), v_max=int(hi[2]))


class OpenCvCamera:
    """Frames from OpenCV (``rtsp://…``, ``/dev/video0``, or a glob like ``'frames/*.png'``),
    segmented by colour; the pose is the telemetry sample at the frame's arrival."""

    def __init__(self, vehicle: Vehicle, source: str, *,
                 segmenter: ColourSegmenter | None = None, read_timeout_s: float = 2.0) -> None:
        self.vehicle = vehicle
        self.source = source
        self.segmenter = segmenter or ColourSegmenter()
        self.read_timeout_s = read_timeout_s
        self._files: list[str] | None = None
        self._cap: Any = None
        self._i = 0
        self.captures = 0
        if any(ch in source for ch in "*?[") or source.endswith((".png", ".jpg", ".jpeg")):
            self._files = sorted(glob.glob(source))
            if not self._files:
                raise ConfigError(f"--camera {source!r}: no files match")
        else:
            dev: int | str = source
            if source.startswith("/dev/video") and source[10:].isdigit():
                dev = int(source[10:])
            self._cap = cv2.VideoCapture(dev)
            if not self._cap.isOpened():
                raise VehicleError(f"--camera {source!r}: OpenCV cannot open it")

    async def wait_present(self, timeout_s: float) -> None:
        del timeout_s

    def _read_blocking(self) -> np.ndarray | None:
        if self._files is not None:
            path = self._files[self._i % len(self._files)]
            self._i += 1
            return cv2.imread(path, cv2.IMREAD_COLOR)
        ok, frame = self._cap.read()
        return frame if ok else None

    async def capture(self) -> Capture:
        v = self.vehicle
        await v.guard()
        try:
            async with asyncio.timeout(self.read_timeout_s):
                frame = await asyncio.to_thread(self._read_blocking)
        except TimeoutError as exc:
            raise VehicleError(f"camera {self.source!r}: no frame in "
                               f"{self.read_timeout_s:.1f} s") from exc
        tel = v.tel  # the sample at the frame's arrival
        if frame is None:
            raise VehicleError(f"camera {self.source!r}: no frame")
        self.captures += 1
        return Capture(image=self.segmenter.segment(frame), north_m=tel.north_m,
                       east_m=tel.east_m, height_m=tel.height_m, yaw_deg=tel.yaw_deg,
                       time_s=tel.time_boot_ms / 1000.0, index=self.captures - 1)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
