"""The sans-IO endpoint as an in-memory pair (no sockets)."""

from __future__ import annotations

from sim_vehicle.endpoint import Endpoint, Received, Rejected
from sim_vehicle.mav import mavlink as M

KEY = bytes(range(32))


def hb() -> M.MAVLink_heartbeat_message:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_pair_round_trip_is_mavlink2_with_per_component_sequences() -> None:
    vehicle, gcs = Endpoint(sysid=1), Endpoint(sysid=255, compids=(190,))
    a = vehicle.encode(hb(), 1)
    b = vehicle.encode(hb(), 1)
    c = vehicle.encode(hb(), 100)
    assert a[0] == 0xFD and c[0] == 0xFD  # MAVLink 2 magic
    assert (a[4], b[4], c[4]) == (0, 1, 0)  # each component counts its own packets
    events = gcs.receive(a + b + c, "vehicle")
    assert [type(e) for e in events] == [Received] * 3
    assert [e.msg.get_srcComponent() for e in events if isinstance(e, Received)] == [1, 1, 100]
    # Camera messages (id > 255) need MAVLink 2 and survive the round trip.
    cap = M.MAVLink_camera_image_captured_message(1, 2, 0, 3, 4, 5, 6, [1, 0, 0, 0], 7, 1,
                                                  b"http://127.0.0.1:1/1/7.png")
    [ev] = gcs.receive(vehicle.encode(cap, 100), "vehicle")
    assert isinstance(ev, Received) and ev.msg.file_url == "http://127.0.0.1:1/1/7.png"


def test_corrupt_and_truncated_packets_are_rejected_without_exceptions() -> None:
    vehicle, gcs = Endpoint(sysid=1), Endpoint(sysid=255, compids=(190,))
    good = gcs.encode(hb(), 190)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    events = vehicle.receive(bytes(bad_crc), "gcs")
    assert events and all(isinstance(e, Rejected) for e in events)
    assert vehicle.receive(good[:7], "gcs2") == []  # truncated: waits for more, no message
    assert vehicle.receive(b"\x00garbage\xff" * 10, "gcs3")
    # A fresh peer decodes normally afterwards.
    [ev] = vehicle.receive(good, "gcs4")
    assert isinstance(ev, Received)
    assert vehicle.rejected >= 2


def test_peers_have_separate_decoders() -> None:
    vehicle, gcs = Endpoint(sysid=1), Endpoint(sysid=255, compids=(190,))
    pkt = gcs.encode(hb(), 190)
    assert vehicle.receive(pkt[:5], "a") == []
    [ev] = vehicle.receive(pkt, "b")  # b is not confused by a's half packet
    assert isinstance(ev, Received)
    [ev] = vehicle.receive(pkt[5:], "a")
    assert isinstance(ev, Received)


def test_signing_rejects_unsigned_commands_accepts_signed() -> None:
    vehicle = Endpoint(sysid=1, signing_key=KEY)
    unsigned_gcs = Endpoint(sysid=255, compids=(190,))
    signed_gcs = Endpoint(sysid=255, compids=(190,), signing_key=KEY)
    wrong_key_gcs = Endpoint(sysid=254, compids=(190,), signing_key=bytes(32))
    arm = M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    [ev] = vehicle.receive(unsigned_gcs.encode(arm, 190), "u")
    assert isinstance(ev, Rejected) and vehicle.unsigned_rejected == 1
    [ev] = vehicle.receive(wrong_key_gcs.encode(arm, 190), "w")
    assert isinstance(ev, Rejected)
    [ev] = vehicle.receive(signed_gcs.encode(arm, 190), "s")
    assert isinstance(ev, Received) and ev.msg.command == 400
    # Heartbeats may stay unsigned (presence, not control).
    [ev] = vehicle.receive(unsigned_gcs.encode(hb(), 190), "u")
    assert isinstance(ev, Received)
    # And what the vehicle sends is signed: the signed peer accepts it, checking the signature.
    out = vehicle.encode(hb(), 1)
    assert out[2] & 0x01  # MAVLINK_IFLAG_SIGNED
    [ev] = signed_gcs.receive(out, "v")
    assert isinstance(ev, Received)
