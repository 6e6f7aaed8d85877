"""The MAVLink camera path against a real peer on loopback: a pymavlink camera that answers
IMAGE_START_CAPTURE and serves its images over HTTP, behaving as PX4's SITL forwarding does
(every capture message delivered twice, the copy late) and reporting a ``relative_alt`` from
a re-estimated home. Also: which image URLs are fetched, and how much of them."""

from __future__ import annotations

import asyncio
import http.server
import math
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest

from uav_soil.errors import VehicleError
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._mission import SafetySpec
from uav_soil.records._events import EventLog
from uav_soil.vehicle._camera import MavlinkCamera, OpenCvCamera, check_image_url, fetch_image
from uav_soil.vehicle._link import MavLink, mavlink
from uav_soil.vehicle._vehicle import Vehicle

HOME = GeoPoint(47.397742, 8.545594, 488.0)
PNG = bytes(cv2.imencode(".png", np.full((25, 25), 255, np.uint8))[1])


class _Images(http.server.BaseHTTPRequestHandler):
    body = PNG
    slow_s = 0.0
    dripped = 0
    """Bytes of a slow body sent so far."""
    stop: threading.Event
    """Ends a slow body where it is (the connection closes short of its length)."""

    def do_GET(self) -> None:
        if self.path.startswith("/redirect"):
            self.send_response(302)
            self.send_header("Location", "file:///etc/passwd")
            self.end_headers()
            return
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        if not self.path.startswith("/nolength"):
            self.send_header("Content-Length", str(len(self.body)))
        self.end_headers()
        if self.slow_s:  # the whole body, a byte at a time, until told to stop
            cls = type(self)
            for b in self.body:
                if cls.stop.is_set():
                    return
                self.wfile.write(bytes([b]))
                self.wfile.flush()
                cls.dripped += 1
                time.sleep(self.slow_s)
            return
        self.wfile.write(self.body)

    def log_message(self, *args: Any) -> None:
        pass


@pytest.fixture
def image_server() -> Iterator[tuple[str, type[_Images]]]:
    handler = type("H", (_Images,), {"stop": threading.Event()})
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/", handler
    finally:
        handler.stop.set()
        srv.shutdown()
        srv.server_close()


class _Sink:
    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, b: bytes) -> None:
        self.buf += b


class FakeCamera:
    """Camera component 100 of system 1 on its own UDP socket. Each capture message goes
    out twice, the copy just before the answer to the *next* request (a late duplicate)."""

    def __init__(self, agent_port: int, base_url: str, *, relative_alt_error_m: float) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.agent = ("127.0.0.1", agent_port)
        self.base_url = base_url
        self.rel_err_mm = int(relative_alt_error_m * 1000)
        self.sink = _Sink()
        self.enc = mavlink.MAVLink(self.sink, srcSystem=1, srcComponent=100)
        self.dec = mavlink.MAVLink(_Sink(), srcSystem=1, srcComponent=100)
        self.requests: list[float] = []
        self.index = 0
        self._pending_duplicate: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakeCamera:
        self._send(self.enc.heartbeat_encode(mavlink.MAV_TYPE_CAMERA,
                                             mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sock.close()

    def _send(self, msg: Any) -> bytes:
        self.enc.send(msg)
        data = bytes(self.sink.buf)
        self.sink.buf.clear()
        self.sock.sendto(data, self.agent)
        return data

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            for m in self.dec.parse_buffer(data) or []:
                if m.get_type() != "COMMAND_LONG" or m.target_component != 100:
                    continue
                if m.command != mavlink.MAV_CMD_IMAGE_START_CAPTURE:
                    continue
                self.requests.append(m.param4)
                if self._pending_duplicate is not None:
                    self.sock.sendto(self._pending_duplicate, self.agent)
                self._send(self.enc.command_ack_encode(m.command, 0, 0, 0, 255, 190))
                alt_mm = int(HOME.alt_m * 1000) + 5000  # 5.000 m above the agent's home
                cap = self._send(self.enc.camera_image_captured_encode(
                    1000 + self.index, 0, 0, int(HOME.lat_deg * 1e7), int(HOME.lon_deg * 1e7),
                    alt_mm, 5000 + self.rel_err_mm, [1.0, 0.0, 0.0, 0.0], self.index, 1,
                    f"{self.base_url}{self.index}.png".encode()))
                self._pending_duplicate = cap
                self.index += 1


def test_one_capture_per_request_and_the_height_is_amsl_minus_the_agents_home(
        tmp_path: Path, image_server: tuple[str, type[_Images]]) -> None:
    """Duplicated capture messages (PX4 SITL's forwarding) make no extra capture; the capture
    height is its AMSL altitude minus the agent's own home, not ``relative_alt`` (1.8 m off
    here, as PX4's re-estimated home made it)."""
    base_url, _ = image_server

    async def main() -> tuple[list[Any], MavlinkCamera, list[float]]:
        events = EventLog(tmp_path / "events.jsonl")
        async with MavLink("udpin://127.0.0.1:0") as link:
            vehicle = Vehicle(link, SafetySpec(), events)
            async with vehicle:
                vehicle.sysid = 1
                vehicle.decoder.frame = LocalFrame(HOME)  # the agent's own fixed frame
                vehicle.decoder.vehicle_home = HOME
                with FakeCamera(link.local_port, base_url, relative_alt_error_m=-1.8) as fake:
                    cam = MavlinkCamera(vehicle)
                    await cam.wait_present(5.0)
                    caps = [await cam.capture() for _ in range(6)]
                    return caps, cam, list(fake.requests)

    caps, cam, requests = asyncio.run(main())
    assert [c.index for c in caps] == list(range(6))
    assert len(requests) == 6 and len(set(requests)) == 6  # one request per capture
    assert cam.captures == 6 and cam.retries == 0 and cam.duplicates >= 5
    for c in caps:
        assert c.height_m == pytest.approx(5.0, abs=2e-3)
        assert abs(c.north_m) < 0.05 and abs(c.east_m) < 0.05
    assert cam.last_encoded == PNG


@pytest.mark.parametrize("url", ["file:///etc/passwd", "/etc/passwd", "ftp://127.0.0.1/a.png",
                                 "http://10.1.2.3/a.png", "http://example.com/a.png",
                                 "http://127.0.0.2/a.png"])
def test_image_urls_from_elsewhere_are_refused(url: str) -> None:
    with pytest.raises(VehicleError, match="refused"):
        check_image_url(url, "127.0.0.1")


def test_image_urls_from_the_peer_are_allowed() -> None:
    assert check_image_url("http://127.0.0.1:8080/1/0.png", "127.0.0.1")
    assert check_image_url("https://localhost/1/0.png", "127.0.0.1")
    assert check_image_url("http://192.168.4.2/x.jpg", "192.168.4.2")
    with pytest.raises(VehicleError, match="refused"):
        check_image_url("http://localhost/x.png", "192.168.4.2")  # not the peer
    with pytest.raises(VehicleError, match="refused"):
        check_image_url("http://127.0.0.1/x.png", None)  # sender unknown


def test_fetch_is_bounded_in_size_and_time_and_follows_no_redirect(
        image_server: tuple[str, type[_Images]]) -> None:
    base_url, handler = image_server
    img = asyncio.run(fetch_image(base_url + "0.png", "127.0.0.1"))
    assert img.shape == (25, 25)
    with pytest.raises(VehicleError, match="cannot fetch"):
        asyncio.run(fetch_image(base_url + "redirect", "127.0.0.1"))
    handler.body = b"\x89PNG" + b"\0" * (17 * 1024 * 1024)
    with pytest.raises(VehicleError, match="exceeds"):
        asyncio.run(fetch_image(base_url + "big.png", "127.0.0.1"))
    with pytest.raises(VehicleError, match="exceeds"):
        asyncio.run(fetch_image(base_url + "nolength/big.png", "127.0.0.1"))
    # A byte every 0.1 s: each read is in time, the whole 115-byte transfer (11.5 s) is not.
    # A deadline on each read only would wait for all of it and decode the image; with the
    # deadline on the transfer the caller is told while the body is still coming.
    handler.body, handler.slow_s = PNG, 0.1

    async def told_after() -> int:
        with pytest.raises(VehicleError, match="cannot fetch"):
            await fetch_image(base_url + "slow.png", "127.0.0.1", timeout_s=1.0)
        sent = handler.dripped
        handler.stop.set()  # (else asyncio.run waits for the fetch thread's whole read)
        return sent

    assert asyncio.run(told_after()) < len(PNG)


def test_opencv_camera_refuses_an_unknown_pose(tmp_path: Path) -> None:
    """An OpenCV frame whose telemetry pose is NaN or stale is never placed anywhere: the
    camera waits (bounded) for a valid pose, then raises."""
    cv2.imwrite(str(tmp_path / "f.png"), np.zeros((30, 30, 3), np.uint8))
    tel = SimpleNamespace(north_m=math.nan, east_m=1.0, height_m=2.0, yaw_deg=0.0,
                          time_boot_ms=1000)

    async def guard() -> None:
        return None

    vehicle = SimpleNamespace(tel=tel, guard=guard, position_fresh=True)
    cam = OpenCvCamera(vehicle, str(tmp_path / "*.png"), pose_attempts=3)  # type: ignore[arg-type]
    with pytest.raises(VehicleError, match="no valid pose"):
        asyncio.run(cam.capture())
    tel.north_m = 3.0
    vehicle.position_fresh = False
    with pytest.raises(VehicleError, match="stale"):
        asyncio.run(cam.capture())
    vehicle.position_fresh = True
    c = asyncio.run(cam.capture())
    assert (c.north_m, c.east_m, c.height_m) == (3.0, 1.0, 2.0)
    assert cam.invalid_poses == 6 and cam.captures == 1
