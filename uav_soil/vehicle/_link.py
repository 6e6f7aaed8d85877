"""The MAVLink link: transports for MAVSDK-style URLs, pymavlink's generated codec, a .tlog.

Why pymavlink here and not MAVSDK 4 (docs/mavlink-notes.md has the whole account):

* MAVSDK's offboard plugin re-sends the last setpoint from its own C++ thread; when the
  coroutine that produces setpoints dies, stale setpoints keep flowing and PX4's offboard-loss
  failsafe never fires (MAVSDK-Python #374). The agent must own the stream to stop it.
* MAVSDK 4's async calls are blocking C calls in worker threads: a cancelled await leaves the
  thread waiting up to its own 2 s timeout, which fights the agent's 1 s yield requirement.
* MAVSDK requests no streams; ArduPilot sends nothing until SET_MESSAGE_INTERVAL asks for it.
* The agent records every packet in both directions to a .tlog (mavlogdump.py reads it).

So the whole link is pymavlink's **generated codec** (``MAVLink`` with a file-like sink, never
``mavutil``; the ``ardupilotmega`` dialect plus the common-set messages PX4 sends that
pymavlink lacks, see :mod:`uav_soil.vehicle._dialect`) on asyncio transports; MAVSDK's URL
syntax is kept so ``--connect`` takes the same strings (udpin://, udpout://, tcpout://,
serial://). Third-party errors become
VehicleError at this boundary.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from uav_soil.errors import ConfigError, VehicleError
from uav_soil.vehicle._dialect import mavlink

__all__ = ["Endpoint", "MavLink", "mavlink", "parse_url", "source_host"]

Msg = Any
"""A pymavlink message (its generated classes are not precisely typed)."""


def source_host(m: Msg) -> str | None:
    """The IP address a received message came from (UDP: the datagram's sender; TCP: the
    connected peer), or None (serial, or a message built locally)."""
    host = getattr(m, "_uav_peer_host", None)
    return host if isinstance(host, str) else None


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed connection URL."""

    kind: str
    """udpin, udpout, tcpout or serial."""
    host: str
    """Host (or serial device path)."""
    port: int
    """Port (or serial baud rate)."""


def parse_url(url: str) -> Endpoint:
    """MAVSDK connection URLs: ``udpin://HOST:PORT``, ``udpout://HOST:PORT``,
    ``tcpout://HOST:PORT``, ``serial:///dev/ttyUSB0:57600``; the legacy ``udp://:14540`` is
    udpin on all interfaces."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "serial":
        path = (parts.netloc + parts.path) or ""
        dev, sep, baud_s = path.rpartition(":")
        if not sep:
            dev, baud_s = path, "57600"
        try:
            baud = int(baud_s)
        except ValueError as exc:
            raise ConfigError(f"bad serial URL {url!r}: baud rate must be an integer") from exc
        if not dev:
            raise ConfigError(f"bad serial URL {url!r}: expected serial:///dev/DEVICE[:BAUD]")
        return Endpoint("serial", dev, baud)
    if scheme not in ("udpin", "udpout", "tcpout", "udp", "tcp"):
        raise ConfigError(f"unsupported connection URL {url!r}: use udpin://HOST:PORT, "
                          "udpout://HOST:PORT, tcpout://HOST:PORT or serial:///dev/DEV:BAUD")
    kind = {"udp": "udpin", "tcp": "tcpout"}.get(scheme, scheme)
    try:
        port = parts.port
    except ValueError as exc:
        raise ConfigError(f"bad port in connection URL {url!r}") from exc
    if port is None:
        raise ConfigError(f"connection URL {url!r} needs a port")
    host = parts.hostname or ("0.0.0.0" if kind == "udpin" else "")
    if not host:
        raise ConfigError(f"connection URL {url!r} needs a host")
    return Endpoint(kind, host, port)


class _Sink:
    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, b: bytes) -> None:
        self.buf += b

    def take(self) -> bytes:
        out = bytes(self.buf)
        self.buf.clear()
        return out


class _Udp(asyncio.DatagramProtocol):
    """A UDP socket. In udpin mode every peer heard in the last ``peer_ttl_s`` gets what we
    send (as a MAVLink router does): an autopilot and a separate camera process (``sim-vehicle
    camera --follow``) may both talk to the agent's port."""

    MAX_PEERS = 8

    def __init__(self, on_data: Callable[[bytes, tuple[str, int]], None],
                 peer_ttl_s: float = 10.0) -> None:
        self.on_data = on_data
        self.peer: tuple[str, int] | None = None
        self.peers: dict[tuple[str, int], float] = {}
        self.peer_ttl_s = peer_ttl_s
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        if addr not in self.peers and len(self.peers) >= self.MAX_PEERS:
            self.peers.pop(min(self.peers, key=self.peers.__getitem__))
        self.peers[addr] = now
        self.peer = addr
        self.on_data(data, addr)

    def live_peers(self) -> list[tuple[str, int]]:
        now = time.monotonic()
        for a in [a for a, t in self.peers.items() if now - t > self.peer_ttl_s]:
            del self.peers[a]
        return list(self.peers)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable and the like on loopback: the peer is not up yet.
        pass


class MavLink:
    """A MAVLink 2 link to one vehicle: an async context manager.

    Received messages go to :meth:`add_listener` callbacks and to :meth:`wait_for` waiters;
    every packet in both directions is written to ``tlog`` (8-byte big-endian µs timestamp +
    packet, the format mavlogdump.py reads).
    """

    def __init__(self, url: str, *, tlog: str | Path | None = None, sysid: int = 255,
                 compid: int = 190) -> None:
        self.endpoint = parse_url(url)
        self.url = url
        self._sink = _Sink()
        self._enc = mavlink.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self._dec = mavlink.MAVLink(_Sink(), srcSystem=sysid, srcComponent=compid)
        self._dec.robust_parsing = True
        self._peer_decoders: dict[tuple[str, int], Any] = {}
        self._tlog_path = Path(tlog) if tlog else None
        self._tlog: Any = None
        self._listeners: list[Callable[[Msg], None]] = []
        self._udp: _Udp | None = None
        self._tcp_writer: asyncio.StreamWriter | None = None
        self._serial: Any = None
        self._reader_task: asyncio.Task[None] | None = None
        self._serial_thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.received = 0
        """Messages decoded so far."""
        self.bad = 0
        """Malformed input: garbage runs, bad checksums, packets the codec cannot parse."""
        self.unknown = 0
        """Well-framed packets of message ids the dialect does not know (not bad: a valid
        message of a newer protocol version); by id in :attr:`unknown_ids`."""
        self.unknown_ids: dict[int, int] = {}
        """Unknown message id -> packets received."""
        self.sent = 0
        """Messages sent so far."""
        self.listener_errors = 0
        """Messages a listener could not handle (counted, not raised)."""
        self.last_rx_monotonic = 0.0
        """time.monotonic() of the last message received."""
        self._stream_peer_host: str | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    async def __aenter__(self) -> MavLink:
        self._loop = asyncio.get_running_loop()
        if self._tlog_path is not None:
            self._tlog_path.parent.mkdir(parents=True, exist_ok=True)
            self._tlog = self._tlog_path.open("wb")
        ep = self.endpoint
        try:
            if ep.kind in ("udpin", "udpout"):
                proto = _Udp(self._on_datagram)
                if ep.kind == "udpin":
                    await self._loop.create_datagram_endpoint(
                        lambda: proto, local_addr=(ep.host, ep.port), family=socket.AF_INET)
                else:
                    await self._loop.create_datagram_endpoint(
                        lambda: proto, remote_addr=(ep.host, ep.port), family=socket.AF_INET)
                    proto.peer = (ep.host, ep.port)
                self._udp = proto
            elif ep.kind == "tcpout":
                reader, writer = await asyncio.wait_for(
                    asyncio.open_connection(ep.host, ep.port), 10.0)
                self._tcp_writer = writer
                peername = writer.get_extra_info("peername")
                self._stream_peer_host = str(peername[0]) if peername else None
                self._reader_task = asyncio.create_task(self._tcp_reader(reader),
                                                        name="mavlink-tcp-reader")
            else:
                self._open_serial(ep)
        except (OSError, TimeoutError) as exc:
            await self._close_tlog()
            raise VehicleError(f"cannot open {self.url}: {exc}") from exc
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        if self._udp is not None and self._udp.transport is not None:
            self._udp.transport.close()
            self._udp = None
        if self._reader_task is not None:
            self._reader_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reader_task
            self._reader_task = None
        if self._tcp_writer is not None:
            self._tcp_writer.close()
            with contextlib.suppress(Exception):
                await self._tcp_writer.wait_closed()
            self._tcp_writer = None
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
            self._serial = None
        await self._close_tlog()

    async def _close_tlog(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def _open_serial(self, ep: Endpoint) -> None:
        try:
            import serial  # pyserial
        except ImportError as exc:
            raise VehicleError("serial:// needs pyserial (pip install pyserial)") from exc
        try:
            self._serial = serial.Serial(ep.host, ep.port, timeout=0.1)
        except (OSError, ValueError, serial.SerialException) as exc:
            raise VehicleError(f"cannot open serial port {ep.host}: {exc}") from exc
        loop = self._loop
        assert loop is not None

        def pump() -> None:  # blocking reads in a thread, bytes handed to the loop
            port = self._serial
            while port is not None and port.is_open:
                try:
                    data = port.read(512)
                except Exception:
                    return
                if data:
                    loop.call_soon_threadsafe(self._on_bytes, bytes(data))
                port = self._serial
        self._serial_thread = threading.Thread(target=pump, name="mavlink-serial",
                                               daemon=True)
        self._serial_thread.start()

    async def _tcp_reader(self, reader: asyncio.StreamReader) -> None:
        while True:
            data = await reader.read(4096)
            if not data:
                return
            self._on_bytes(data)

    # -- rx / tx -------------------------------------------------------------------------------

    def add_listener(self, fn: Callable[[Msg], None]) -> None:
        self._listeners.append(fn)

    def _new_decoder(self) -> Any:
        dec = mavlink.MAVLink(_Sink(), srcSystem=self._enc.srcSystem,
                              srcComponent=self._enc.srcComponent)
        dec.robust_parsing = True
        return dec

    def _on_datagram(self, data: bytes, peer: tuple[str, int]) -> None:
        """A UDP datagram holds whole packets: each peer has its own decoder, and a partial
        packet left by one datagram is dropped, so garbage from one peer (or one datagram)
        cannot swallow the next good packet."""
        dec = self._peer_decoders.get(peer)
        if dec is None:
            if len(self._peer_decoders) >= 8:
                self._peer_decoders.pop(next(iter(self._peer_decoders)))
            dec = self._peer_decoders[peer] = self._new_decoder()
        dec.buf = bytearray()
        dec.buf_index = 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        dec.have_prefix_error = False
        self._parse(dec, data, peer)

    def _on_bytes(self, data: bytes) -> None:
        """A stream (TCP, serial): one decoder, packets may span reads."""
        self._parse(self._dec, data, None)

    def _parse(self, dec: Any, data: bytes, peer: tuple[str, int] | None) -> None:
        try:
            msgs = dec.parse_buffer(data) or []
        except Exception:  # pymavlink raises a zoo of errors on hostile input
            self.bad += 1
            if peer is None:
                self._dec = self._new_decoder()
            else:
                self._peer_decoders.pop(peer, None)
            return
        now = time.monotonic()
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            if isinstance(m, mavlink.MAVLink_unknown):
                # No CRC extra to check it with: a MAVLink 2 frame of a new id is a valid
                # message we cannot read; a MAVLink 1 frame (ids < 256, all known to
                # autopilots that speak MAVLink 2) is garbage that happened to look framed.
                buf = bytes(m.get_msgbuf())
                if len(buf) < 10 or buf[0] != mavlink.PROTOCOL_MARKER_V2:
                    self.bad += 1
                    continue
                self.unknown += 1
                mid = buf[7] | buf[8] << 8 | buf[9] << 16
                if mid in self.unknown_ids or len(self.unknown_ids) < 64:
                    self.unknown_ids[mid] = self.unknown_ids.get(mid, 0) + 1
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + m.get_msgbuf())
            if isinstance(m, mavlink.MAVLink_unknown):
                continue
            self.received += 1
            self.last_rx_monotonic = now
            # where it came from: an image URL is fetched only from the address it came from
            m._uav_peer_host = peer[0] if peer is not None else self._stream_peer_host
            for fn in list(self._listeners):
                try:
                    fn(m)
                except Exception:  # a hostile or odd message must not kill the receiver
                    self.listener_errors += 1

    def send(self, msg: Msg) -> None:
        """Encode and send one message (never blocks; a UDP send to a closed port is
        silently dropped, as on a radio)."""
        self._enc.send(msg)
        data = self._sink.take()
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + data)
        self.sent += 1
        try:
            if self._udp is not None and self._udp.transport is not None:
                if self.endpoint.kind == "udpout":
                    self._udp.transport.sendto(data)
                else:
                    for addr in self._udp.live_peers():
                        self._udp.transport.sendto(data, addr)
            elif self._tcp_writer is not None:
                self._tcp_writer.write(data)
            elif self._serial is not None:
                self._serial.write(data)
        except OSError as exc:
            raise VehicleError(f"send on {self.url} failed: {exc}") from exc

    @property
    def local_port(self) -> int:
        """The local UDP port (useful with udpin://127.0.0.1:0)."""
        if self._udp is None or self._udp.transport is None:
            raise VehicleError("not a UDP link")
        return int(self._udp.transport.get_extra_info("sockname")[1])

    @property
    def mav(self) -> Any:
        """The encoder (for ``mav.xxx_encode`` message constructors)."""
        return self._enc

    def expect(self, predicate: Callable[[Msg], bool]) -> asyncio.Future[Msg]:
        """A future for the next message matching ``predicate``, registered *now* (before
        the request that provokes it is sent). Cancel it to stop listening."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Msg] = loop.create_future()

        def check(m: Msg) -> None:
            if fut.done():
                return
            try:
                ok = predicate(m)
            except Exception:
                ok = False
            if ok:
                fut.set_result(m)

        def unhook(_f: object) -> None:
            with contextlib.suppress(ValueError):
                self._listeners.remove(check)
        self._listeners.append(check)
        fut.add_done_callback(unhook)
        return fut
