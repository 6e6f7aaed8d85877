"""The MAVLink link: MAVSDK-style URLs, the UDP/TCP transports, garbage tolerance, the .tlog."""

from __future__ import annotations

import asyncio
import os
import socket
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from uav_soil.agent import MavLink, parse_url
from uav_soil.errors import ConfigError, VehicleError
from uav_soil.vehicle._link import mavlink, source_host


class _Sink:
    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, b: bytes) -> None:
        self.buf += b


def _heartbeat_bytes(sysid: int = 1) -> bytes:
    sink = _Sink()
    enc = mav2.MAVLink(sink, srcSystem=sysid, srcComponent=1)
    enc.send(enc.heartbeat_encode(mav2.MAV_TYPE_QUADROTOR, mav2.MAV_AUTOPILOT_PX4, 0, 0, 3))
    return bytes(sink.buf)


@pytest.mark.parametrize(("url", "kind", "host", "port"), [
    ("udpin://127.0.0.1:14540", "udpin", "127.0.0.1", 14540),
    ("udpin://:14540", "udpin", "0.0.0.0", 14540),
    ("udp://:14540", "udpin", "0.0.0.0", 14540),
    ("udpout://10.0.0.2:14550", "udpout", "10.0.0.2", 14550),
    ("tcpout://127.0.0.1:5760", "tcpout", "127.0.0.1", 5760),
    ("serial:///dev/ttyUSB0:921600", "serial", "/dev/ttyUSB0", 921600),
    ("serial:///dev/ttyACM0", "serial", "/dev/ttyACM0", 57600),
])
def test_urls(url: str, kind: str, host: str, port: int) -> None:
    ep = parse_url(url)
    assert (ep.kind, ep.host, ep.port) == (kind, host, port)


@pytest.mark.parametrize("url", ["http://x:1", "udpin://127.0.0.1", "udpout://:14550",
                                 "udpin://h:99999", "serial:///dev/ttyUSB0:fast",
                                 "tcpout://127.0.0.1:notaport"])
def test_bad_urls(url: str) -> None:
    with pytest.raises(ConfigError):
        parse_url(url)


def test_udpin_answers_every_live_peer_and_survives_garbage(tmp_path: Path) -> None:
    async def main() -> None:
        got = []
        async with MavLink("udpin://127.0.0.1:0", tlog=tmp_path / "t.tlog") as link:
            link.add_listener(got.append)
            link.add_listener(lambda m: 1 / 0)  # a broken listener is counted, not raised
            port = link.local_port
            a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for s in (a, b):
                s.bind(("127.0.0.1", 0))
                s.setblocking(False)
            a.sendto(b"\xfe\x00garbage\xfd\xff" * 20, ("127.0.0.1", port))
            a.sendto(_heartbeat_bytes(), ("127.0.0.1", port))
            b.sendto(_heartbeat_bytes(), ("127.0.0.1", port))
            for _ in range(100):
                if len(got) >= 2:
                    break
                await asyncio.sleep(0.01)
            assert len(got) == 2 and link.listener_errors == 2
            link.send(link.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID,
                                                0, 0, 4))
            await asyncio.sleep(0.05)
            for s in (a, b):
                data = s.recv(4096)
                assert data[0] == 0xFD  # MAVLink 2
                s.close()
    asyncio.run(main())
    log = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    types = []
    for _ in range(10):
        m = log.recv_match()
        if m is None:
            break
        types.append((m.get_type(), m.get_srcSystem()))
    assert types == [("HEARTBEAT", 1), ("HEARTBEAT", 1), ("HEARTBEAT", 255)]


def test_udpout_and_tcpout_round_trip() -> None:
    async def main() -> None:
        # udpout: we send first (the vehicle learns us from our packets)
        srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        srv.bind(("127.0.0.1", 0))
        srv.setblocking(False)
        got = []
        async with MavLink(f"udpout://127.0.0.1:{srv.getsockname()[1]}") as link:
            link.add_listener(got.append)
            link.send(link.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID,
                                                0, 0, 4))
            loop = asyncio.get_running_loop()
            data, addr = await asyncio.wait_for(loop.sock_recvfrom(srv, 4096), 2)
            assert data[0] == 0xFD
            srv.sendto(_heartbeat_bytes(7), addr)
            for _ in range(100):
                if got:
                    break
                await asyncio.sleep(0.01)
            assert got and got[0].get_srcSystem() == 7
        srv.close()

        # tcpout
        received = asyncio.Queue()

        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writer.write(_heartbeat_bytes(9))
            await writer.drain()
            received.put_nowait(await reader.read(4096))
            writer.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        got2 = []
        async with MavLink(f"tcpout://127.0.0.1:{port}") as link:
            link.add_listener(got2.append)
            link.send(link.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID,
                                                0, 0, 4))
            data = await asyncio.wait_for(received.get(), 2)
            assert data[0] == 0xFD
            for _ in range(100):
                if got2:
                    break
                await asyncio.sleep(0.01)
            assert got2 and got2[0].get_srcSystem() == 9
        server.close()
        await server.wait_closed()

    asyncio.run(main())


def test_unreachable_endpoints_are_vehicle_errors() -> None:
    async def main(url: str) -> None:
        async with MavLink(url):
            pass

    port = None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(VehicleError):
        asyncio.run(main(f"tcpout://127.0.0.1:{port}"))  # nobody listens
    with pytest.raises(VehicleError):
        asyncio.run(main("serial:///dev/no-such-tty:57600"))


def _packet(msg: object, sysid: int = 1, compid: int = 1) -> bytes:
    sink = _Sink()
    enc = mavlink.MAVLink(sink, srcSystem=sysid, srcComponent=compid)
    enc.send(msg)
    return bytes(sink.buf)


def test_px4_messages_decode_and_only_malformed_packets_count_as_bad(tmp_path: Path) -> None:
    """PX4 sends LINK_NODE_STATUS, TIME_ESTIMATE_TO_TARGET, EVENT and CURRENT_EVENT_SEQUENCE
    on every link: they decode; a well-framed message of an id nobody knows is counted as
    unknown; only garbage and a corrupted checksum are bad."""
    from uav_soil.vehicle._dialect import message_class

    px4 = [
        mavlink.MAVLink_link_node_status_message(123, 50, 60, 1000, 2000, 0, 0, 0, 5, 6, 0),
        mavlink.MAVLink_time_estimate_to_target_message(-1, -1, -1, -1, -1),
        mavlink.MAVLink_event_message(0, 0, 0x0501ABCD, 4321, 7, 0x33, [1, 2, 3] + [0] * 37),
        mavlink.MAVLink_current_event_sequence_message(7, 0),
    ]
    future = message_class(59_999, "FROM_THE_FUTURE", (("uint32_t", "x", 0),))(5)
    corrupt = bytearray(_heartbeat_bytes())
    corrupt[-1] ^= 0xFF

    async def main() -> MavLink:
        got: list[object] = []
        async with MavLink("udpin://127.0.0.1:0", tlog=tmp_path / "t.tlog") as link:
            link.add_listener(got.append)
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            for m in px4:
                s.sendto(_packet(m), ("127.0.0.1", link.local_port))
            s.sendto(_packet(future), ("127.0.0.1", link.local_port))
            s.sendto(bytes(corrupt), ("127.0.0.1", link.local_port))
            for _ in range(200):
                if len(got) >= 4 and link.unknown and link.bad:
                    break
                await asyncio.sleep(0.01)
            s.close()
            assert [m.get_type() for m in got] == [  # type: ignore[attr-defined]
                "LINK_NODE_STATUS", "TIME_ESTIMATE_TO_TARGET", "EVENT", "CURRENT_EVENT_SEQUENCE"]
            ev = got[2]
            assert ev.id == 0x0501ABCD and list(ev.arguments[:3]) == [1, 2, 3]  # type: ignore[attr-defined]
            assert {source_host(m) for m in got} == {"127.0.0.1"}
        return link

    link = asyncio.run(main())
    assert link.received == 4 and link.unknown == 1 and link.unknown_ids == {59_999: 1}
    assert link.bad == 1  # the corrupted heartbeat, nothing else


def test_event_description_names_id_levels_and_arguments() -> None:
    from uav_soil.vehicle._dialect import describe_event

    m = mavlink.MAVLink_event_message(0, 0, 0x0501ABCD, 4321, 7, 0x63, [0xDE, 0xAD] + [0] * 38)
    d = describe_event(m)
    assert d["id_hex"] == "0x0501abcd" and d["namespace"] == 5 and d["sub_id"] == 0x01ABCD
    assert d["level"] == "error" and d["internal_level"] == "info"
    assert d["arguments_hex"] == "dead" and d["sequence"] == 7


def test_dialect_crc_extras_match_pymavlinks_generator() -> None:
    """The added messages' CRC extras follow pymavlink's generator rule: checked on every
    message of the common set without extension fields."""
    import pymavlink
    from pymavlink.generator import mavparse

    from uav_soil.vehicle._dialect import crc_extra

    xml = mavparse.MAVXML(str(Path(pymavlink.__file__).parent / "dialects/v20/common.xml"),
                          "2.0")
    checked = 0
    for m in xml.message:
        if m.extensions_start is None:
            fields = [(f.type, f.name, f.array_length) for f in m.fields]
            assert crc_extra(m.name, fields) == m.crc_extra, m.name
            checked += 1
    assert checked > 100
    # the published CRC extras of the added messages (MAVLink common set)
    assert {i: mavlink.mavlink_map[i].crc_extra for i in (8, 380, 410, 411, 412, 413)} == {
        8: 117, 380: 232, 410: 160, 411: 106, 412: 33, 413: 77}
