"""Image sources: the MAVLink camera protocol, and OpenCV (RTSP, V4L2 devices, files).

Both return a :class:`~uav_soil.flight._planner.Capture`: the image **with the pose of its
capture** (MAVLink: the pose in CAMERA_IMAGE_CAPTURED; OpenCV: the telemetry sample nearest
to the frame's arrival), never the pose the vehicle has when the agent gets round to it.
"""

from __future__ import annotations

import asyncio
import glob
import ipaddress
import math
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from uav_soil.errors import CommandError, ConfigError, VehicleError
from uav_soil.frames import GeoPoint, quaternion_to_yaw_deg
from uav_soil.vehicle._link import Msg, mavlink, source_host
from uav_soil.vehicle._targets import Capture

if TYPE_CHECKING:
    from uav_soil.vehicle._vehicle import Vehicle

__all__ = ["ColourSegmenter", "MavlinkCamera", "OpenCvCamera", "check_image_url", "fetch_image",
           "valid_pose"]

CAMERA_COMPID = 100


MAX_IMAGE_BYTES = 16 * 1024 * 1024
"""The largest image fetched from the network (a 16 MB JPEG is far past any drone camera)."""


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None  # a redirect could point anywhere: refused (urllib raises HTTPError)


_OPENER = urllib.request.build_opener(urllib.request.ProxyHandler({}), _NoRedirect())


def _host_allowed(host: str, peer_host: str | None) -> bool:
    """An image host is the link's peer itself (its IP literal), or ``localhost`` for a
    loopback peer; names are never resolved."""
    if peer_host is None:
        return False
    try:
        peer = ipaddress.ip_address(peer_host)
    except ValueError:
        return False
    if host.lower() == "localhost":
        return peer.is_loopback
    try:
        return ipaddress.ip_address(host.strip("[]")) == peer
    except ValueError:
        return False


def check_image_url(url: str, peer_host: str | None) -> str:
    """``url`` if it may be fetched: http(s) from the host the capture message came from.
    Anything else (``file://``, another host, a name to resolve, a message without a known
    sender) is a VehicleError naming the URL."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("http", "https"):
        raise VehicleError(f"image URL {url!r} refused: only http(s) URLs from the link's peer "
                           "are fetched")
    host = parts.hostname or ""
    if not _host_allowed(host, peer_host):
        raise VehicleError(f"image URL {url!r} refused: its host is not the link's peer "
                           f"({peer_host or 'unknown'})")
    return url


def _fetch_blocking(url: str, timeout_s: float, max_bytes: int) -> bytes:
    """GET with a deadline on the whole transfer (not only on each socket read), no
    redirects, no proxies, at most ``max_bytes``."""
    deadline = time.monotonic() + timeout_s
    with _OPENER.open(url, timeout=timeout_s) as resp:
        length = resp.headers.get("Content-Length")
        if length is not None and length.isdigit() and int(length) > max_bytes:
            raise ValueError(f"image of {int(length)} bytes exceeds {max_bytes}")
        chunks: list[bytes] = []
        total = 0
        while True:
            if time.monotonic() > deadline:
                raise TimeoutError(f"image transfer took longer than {timeout_s:.1f} s")
            chunk = resp.read(65536)
            if not chunk:
                break
            total += len(chunk)
            if total > max_bytes:
                raise ValueError(f"image exceeds {max_bytes} bytes")
            chunks.append(chunk)
        return b"".join(chunks)


async def fetch_image_bytes(url: str, peer_host: str | None, timeout_s: float = 2.0, *,
                            max_bytes: int = MAX_IMAGE_BYTES) -> bytes:
    """The bytes of an image URL from a capture message: checked with
    :func:`check_image_url`, fetched in a thread and bounded in size and time."""
    check_image_url(url, peer_host)
    try:
        async with asyncio.timeout(timeout_s + 0.5):
            return await asyncio.to_thread(_fetch_blocking, url, timeout_s, max_bytes)
    except (OSError, TimeoutError, ValueError) as exc:
        raise VehicleError(f"cannot fetch image {url}: {exc}") from exc


def decode_image(data: bytes, what: str) -> np.ndarray:
    """An encoded image (PNG, JPEG, ...) as an array, grey or colour as stored."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise VehicleError(f"image {what} is not a decodable image")
    return np.asarray(img)


async def fetch_image(url: str, peer_host: str | None, timeout_s: float = 2.0) -> np.ndarray:
    """Fetch (see :func:`fetch_image_bytes`) and decode an image."""
    return decode_image(await fetch_image_bytes(url, peer_host, timeout_s), url)


def valid_pose(north_m: float, east_m: float, height_m: float) -> bool:
    """A capture pose the policy may use: finite, within 50 km of home, height not below
    the ground by more than a metre (sensor noise on the ground) nor above 10 km."""
    return (math.isfinite(north_m) and math.isfinite(east_m) and math.isfinite(height_m)
            and math.hypot(north_m, east_m) < 50_000.0 and -1.0 <= height_m <= 10_000.0)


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
        """Images used (one per :meth:`capture`)."""
        self.retries = 0
        """Capture requests repeated (lost request, lost image, bad pose)."""
        self.duplicates = 0
        """Capture messages ignored because their image index was already used."""
        self.last_encoded: bytes | None = None
        """The encoded bytes of the last image, as received (for the flight's archive)."""

    async def wait_present(self, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not self.vehicle.camera_seen:
            if time.monotonic() > end:
                raise VehicleError(f"no camera heartbeat (component {self.compid}) within "
                                   f"{timeout_s:.0f} s; use --camera for another source")
            await self.vehicle.sleep(0.05)

    async def capture(self) -> Capture:
        """One image per call. A capture message whose image index is not newer than the
        last one used (a duplicate from a forwarding router, a late retransmission) is
        ignored while waiting, so it never triggers another capture."""
        v = self.vehicle
        link = v.link
        last_exc: Exception | None = None
        for attempt in range(self.attempts):
            await v.guard()
            self._seq += 1
            seq = self._seq
            floor = self._last_index

            def on_capture(m: Msg, floor: int = floor) -> bool:
                if not (m.get_type() == "CAMERA_IMAGE_CAPTURED"
                        and m.get_srcSystem() == v.sysid
                        and m.get_srcComponent() == self.compid):
                    return False
                if int(m.image_index) <= floor:
                    self.duplicates += 1  # seen before: not this request's image
                    return False
                return bool(m.capture_result == 1)
            waiter = link.expect(on_capture)
            try:
                await v.command(mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, seq,
                                target_comp=self.compid, retries=3,
                                timeout_s=self.capture_timeout_s)
                # the exposure takes vehicle time (the camera's latency): a paced simulator
                # is let run to it, no further than the timeout in vehicle time
                msg = await v.wait_msg(waiter, self.capture_timeout_s * 1.5,
                                       pace=bool(getattr(v, "lockstep", False)))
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
            self._last_index = int(msg.image_index)
            url = (msg.file_url.rstrip("\x00") if isinstance(msg.file_url, str)
                   else bytes(msg.file_url).rstrip(b"\0").decode(errors="replace"))
            try:
                data = await fetch_image_bytes(url, source_host(msg), self.fetch_timeout_s)
                img = decode_image(data, url)
            except VehicleError as exc:
                last_exc = exc
                self.retries += 1
                v.events.emit("capture_retry", attempt=attempt + 1, error=str(exc))
                continue
            cap = self._to_capture(msg, img)
            if not valid_pose(cap.north_m, cap.east_m, cap.height_m):
                last_exc = VehicleError(f"capture {msg.image_index} has no valid pose")
                self.retries += 1
                v.events.emit("capture_retry", attempt=attempt + 1, error=str(last_exc))
                continue
            self.captures += 1
            self.last_encoded = data
            return cap
        raise VehicleError(f"no image after {self.attempts} capture attempts: {last_exc}")

    def _to_capture(self, m: Msg, img: np.ndarray) -> Capture:
        """The capture pose in the agent's frame. Its height is the capture's AMSL altitude
        minus the agent's own home altitude (fixed once, before arming): the same reference
        as the local-position heights the agent commands and judges arrival by. The
        message's ``relative_alt`` is not used: it is relative to the autopilot's *current*
        home, which PX4 re-estimates after take-off and re-sets at arming."""
        v = self.vehicle
        assert v.frame is not None
        alt_amsl_m = m.alt / 1000.0
        n, e, _ = v.frame.to_ned(GeoPoint(m.lat / 1e7, m.lon / 1e7, alt_amsl_m))
        yaw = quaternion_to_yaw_deg(list(m.q))
        if not math.isfinite(yaw):
            yaw = v.tel.yaw_deg
        if img.ndim == 3:  # a colour camera: segment soil by colour
            img = (self.segmenter or ColourSegmenter()).segment(img)
        return Capture(image=img, north_m=n, east_m=e, height_m=alt_amsl_m - v.frame.home.alt_m,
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
                 segmenter: ColourSegmenter | None = None, read_timeout_s: float = 2.0,
                 pose_attempts: int = 20) -> None:
        if pose_attempts < 1:
            raise ConfigError(f"pose_attempts must be >= 1, got {pose_attempts}")
        self.vehicle = vehicle
        self.pose_attempts = pose_attempts
        self.invalid_poses = 0
        """Frames dropped because the pose at their arrival was not valid."""
        self.last_encoded: bytes | None = None
        """The last frame as JPEG (for the flight's archive)."""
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
        """The next frame with the telemetry pose at its arrival. The pose is validated as
        on the MAVLink path: an unknown, stale or impossible pose is waited out (bounded:
        ``pose_attempts`` frames), then a VehicleError - never an image placed at home."""
        v = self.vehicle
        last = "no frame"
        for _ in range(self.pose_attempts):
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
            fresh = bool(getattr(v, "position_fresh", True))
            if fresh and valid_pose(tel.north_m, tel.east_m, tel.height_m):
                self.captures += 1
                ok, enc = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
                self.last_encoded = bytes(enc) if ok else None
                return Capture(image=self.segmenter.segment(frame), north_m=tel.north_m,
                               east_m=tel.east_m, height_m=tel.height_m, yaw_deg=tel.yaw_deg,
                               time_s=tel.time_boot_ms / 1000.0, index=self.captures - 1)
            last = ("stale position" if not fresh else
                    f"pose N {tel.north_m} E {tel.east_m} h {tel.height_m}")
            self.invalid_poses += 1
            events = getattr(v, "events", None)
            if events is not None:
                events.emit("capture_retry", error=f"camera {self.source!r}: no valid pose "
                            f"({last})")
            await asyncio.sleep(0.1)
        raise VehicleError(f"camera {self.source!r}: no valid pose for {self.pose_attempts} "
                           f"frames ({last})")

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
