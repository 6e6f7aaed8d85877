"""Hostile input: >= 100,000 random and mutated packets into the sans-IO stack (fast), and a
shorter burst over UDP; the vehicle keeps flying and answering."""

from __future__ import annotations

import math
import time

import numpy as np

from sim_vehicle.clock import FakeWallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.endpoint import Endpoint, Received
from sim_vehicle.flavours import Mode
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import mavlink as M
from sim_vehicle.vehicle import Vehicle
from sim_vehicle.world import World
from tests.sim_vehicle.helpers import Gcs, sim_thread, small_world, wait_until

NAN, INF = float("nan"), float("inf")
SPECIALS = [NAN, INF, -INF, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, 1.0, -1.0, 2**31]


def _templates(rng: np.random.Generator) -> list[M.MAVLink_message]:
    def f() -> float:
        return float(rng.choice(SPECIALS)) if rng.random() < 0.5 else float(rng.normal(0, 1e3))

    def tgt() -> int:
        return int(rng.choice([0, 1, 1, 1, 2, 255]))
    cmds = [400, 22, 21, 20, 176, 192, 512, 511, 2000, 2001, 178, 520, 410, 17, 31999, 0, 65535]
    return [
        M.MAVLink_command_long_message(tgt(), int(rng.choice([0, 1, 100, 7])),
                                       int(rng.choice(cmds)), int(rng.integers(0, 5)),
                                       *[f() for _ in range(7)]),
        M.MAVLink_command_int_message(tgt(), int(rng.choice([0, 1, 100])),
                                      int(rng.integers(0, 12)), int(rng.choice(cmds)), 0, 0,
                                      f(), f(), f(), f(), int(rng.integers(-2**31, 2**31)),
                                      int(rng.integers(-2**31, 2**31)), f()),
        M.MAVLink_set_position_target_local_ned_message(
            0, tgt(), 1, int(rng.integers(0, 25)), int(rng.integers(0, 65536)),
            *[f() for _ in range(11)]),
        M.MAVLink_set_position_target_global_int_message(
            0, tgt(), 1, int(rng.integers(0, 25)), int(rng.integers(0, 65536)),
            int(rng.integers(-2**31, 2**31)), int(rng.integers(-2**31, 2**31)),
            *[f() for _ in range(9)]),
        M.MAVLink_param_set_message(tgt(), 1, bytes(rng.choice(
            [b"MIS_TAKEOFF_ALT", b"COM_OF_LOSS_T", b"GF_ACTION", b"NOPE", b"\xff\xfe", b""])),
            f(), int(rng.integers(0, 12))),
        M.MAVLink_param_request_read_message(tgt(), 1, b"RTL_RETURN_ALT",
                                             int(rng.integers(-5, 100))),
        M.MAVLink_set_mode_message(tgt(), int(rng.integers(0, 256)),
                                   int(rng.integers(0, 2**32))),
        M.MAVLink_mission_count_message(tgt(), 1, int(rng.integers(0, 65536)),
                                        int(rng.integers(0, 256))),
        M.MAVLink_request_data_stream_message(tgt(), 1, int(rng.integers(0, 256)),
                                              int(rng.integers(0, 65536)),
                                              int(rng.integers(0, 3))),
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
    ]


def _packets(rng: np.random.Generator, gcs: Endpoint, n: int) -> list[bytes]:
    out: list[bytes] = []
    while len(out) < n:
        for msg in _templates(rng):
            try:
                pkt = bytearray(gcs.encode(msg, 190))
            except Exception:  # e.g. a value out of the field's range: not a packet at all
                continue
            kind = rng.integers(0, 8)
            if kind == 0:      # bad CRC
                pkt[-1] ^= 0x5A
            elif kind == 1:    # truncated
                pkt = pkt[: int(rng.integers(1, len(pkt)))]
            elif kind == 2:    # unknown message id
                pkt[7:10] = bytes(rng.integers(0, 256, 3, dtype=np.uint8))
            elif kind == 3:    # random bit flips anywhere
                for _ in range(int(rng.integers(1, 4))):
                    i = int(rng.integers(0, len(pkt)))
                    pkt[i] ^= 1 << int(rng.integers(0, 8))
            elif kind == 4:    # pure noise
                pkt = bytearray(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            elif kind == 5:    # wrong length byte
                pkt[1] = int(rng.integers(0, 256))
            # kinds 6, 7: well-formed (but hostile values)
            out.append(bytes(pkt))
    return out[:n]


def _flying_vehicle() -> tuple[Vehicle, FakeWallClock]:
    wall = FakeWallClock(0.0)
    v = Vehicle(config=VehicleConfig(), world=World(small_world()), wall=wall,
                store=ImageStore(capacity=50), base_url="http://127.0.0.1:1/")
    for _ in range(60):
        v.step()
        wall.advance(0.02)
    arm = M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    take = M.MAVLink_command_long_message(1, 1, 22, 0, *[NAN] * 7)
    for m in (arm, take):
        m._header = M.MAVLink_header(m.id, srcSystem=255, srcComponent=190)
        v.handle(m)
    for _ in range(500):
        v.step()
        wall.advance(0.02)
    assert v.autopilot.armed and v.autopilot.state.height_m > 2.0
    return v, wall


def test_sans_io_fuzz_100k_packets_vehicle_keeps_flying_and_answering() -> None:
    rng = np.random.default_rng(12345)
    vehicle, wall = _flying_vehicle()
    ep = Endpoint(sysid=1)
    gcs = Endpoint(sysid=255, compids=(190,))
    packets = _packets(rng, gcs, 100_000)
    received = 0
    for i, pkt in enumerate(packets):
        for ev in ep.receive(pkt, ("127.0.0.1", 5000 + i % 7)):
            if isinstance(ev, Received):
                received += 1
                for compid, reply in vehicle.handle(ev.msg):
                    ep.encode(reply, compid)  # every reply must be encodable
        if i % 50 == 0:
            vehicle.step()
            wall.advance(0.02)
            for compid, m in vehicle.due(wall.now()):
                ep.encode(m, compid)
    s = vehicle.autopilot.state
    assert all(math.isfinite(x) for x in (*s.pos_ned_m, *s.vel_ned_m_s, s.yaw_deg))
    assert ep.rejected > 10_000 and received > 10_000
    c = vehicle.autopilot.counters
    assert c.setpoints_nonfinite > 0 and c.wrong_target > 0 and c.commands_unsupported > 0
    # Still answering: a clean command gets a clean ACK.
    ping = gcs.encode(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0), 190)
    [ev] = ep.receive(ping, ("127.0.0.1", 9999))
    assert isinstance(ev, Received)
    types = [m.get_type() for _, m in vehicle.handle(ev.msg)]
    assert types == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    # Still flying (or, if the fuzz commanded a landing, doing so under control).
    assert s.height_m > 0.5 or vehicle.autopilot.mode in (Mode.LAND, Mode.RTL) \
        or not vehicle.autopilot.armed


def test_udp_fuzz_burst_simulator_keeps_answering(gcs: Gcs, gcs_port: int) -> None:
    import socket
    rng = np.random.default_rng(7)
    with sim_thread(out_port=gcs_port, speedup=10.0) as st:
        target = ("127.0.0.1", st.port())
        packets = _packets(rng, Endpoint(sysid=254, compids=(190,)), 5000)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i, pkt in enumerate(packets):
                s.sendto(pkt, target)
                if i % 200 == 0:
                    time.sleep(0.005)  # do not overflow the receive buffer
        # Let it work through the burst first (on a loaded machine that takes seconds, and
        # a command sent meanwhile can be dropped with a full socket buffer), then ask as a
        # ground station does: a few attempts.
        settled = [st.vehicle.bad_packets, time.monotonic()]

        def burst_done() -> bool:
            n = st.vehicle.bad_packets
            if n != settled[0]:
                settled[:] = [n, time.monotonic()]
            return time.monotonic() - settled[1] > 0.5

        assert wait_until(burst_done, 30.0)
        assert gcs.recv("HEARTBEAT", 5.0, src_comp=1) is not None
        ack = None
        for _ in range(3):
            ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148, timeout_s=3.0)
            if ack is not None:
                break
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert gcs.recv("AUTOPILOT_VERSION", 5.0) is not None
        assert st.vehicle.bad_packets > 100
        assert st.sim.links[0].handler_errors == 0 and st.error is None
