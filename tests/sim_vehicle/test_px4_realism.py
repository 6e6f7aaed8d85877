"""The PX4 flavour as strict as real PX4 SIH (issue 12): pre-arm bits, arming refusal, chunked
STATUSTEXT, events and PX4's extra messages, home re-estimation, duplicated camera traffic."""

from __future__ import annotations

import math

import pytest

from sim_vehicle import px4_messages
from sim_vehicle.autopilot import Autopilot
from sim_vehicle.clock import FakeWallClock, SimClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.flavours import Mode
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import COMPID_CAMERA, Msg
from sim_vehicle.mav import mavlink as M
from sim_vehicle.px4 import HomeEstimator, event_id, statustext_chunks
from sim_vehicle.vehicle import Vehicle
from sim_vehicle.world import World
from tests.sim_vehicle.helpers import Gcs, free_udp_port, sim_thread, small_world, wait_until

NAN = float("nan")
WORLD = World(small_world())
HEALTH_TEXT = "Arming denied: Resolve system health failures first\t"  # PX4 sends the tab


def make(quirks: frozenset[str] = frozenset(), autopilot: str = "px4"
         ) -> tuple[Autopilot, FakeWallClock]:
    wall = FakeWallClock(100.0)
    ap = Autopilot(config=VehicleConfig(autopilot=autopilot, quirks=quirks),  # type: ignore[arg-type]
                   world=WORLD, clock=SimClock(), wall=wall)
    return ap, wall


def run(ap: Autopilot, wall: FakeWallClock, seconds: float) -> None:
    for _ in range(int(seconds * 50)):
        ap.step()
        wall.advance(0.02)


def cmd(ap: Autopilot, command: int, *p: float) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    msg = M.MAVLink_command_long_message(1, 1, command, 0, *params)
    acks = [m for m in ap.handle(msg, 255, 190) if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1
    return int(acks[0].result)


def set_mode(ap: Autopilot, main: int, sub: int) -> int:
    return cmd(ap, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def joined_texts(msgs: list[Msg]) -> list[str]:
    """STATUSTEXT chunks joined by id, as a ground station must."""
    by_id: dict[int, list[Msg]] = {}
    for m in msgs:
        if m.get_type() == "STATUSTEXT":
            by_id.setdefault(int(m.id), []).append(m)
    out = []
    for chunks in by_id.values():
        chunks.sort(key=lambda c: int(c.chunk_seq))
        raw = b"".join(c.text if isinstance(c.text, bytes) else c.text.encode()
                       for c in chunks)
        out.append(raw.split(b"\0", 1)[0].decode())
    return out


def test_px4_reports_prearm_in_health_only_ardupilot_in_present_too() -> None:
    ap, wall = make()
    run(ap, wall, 1.2)
    st = ap.message(M.MAVLINK_MSG_ID_SYS_STATUS)
    bit = M.MAV_SYS_STATUS_PREARM_CHECK
    assert not st.onboard_control_sensors_present & bit
    assert not st.onboard_control_sensors_enabled & bit
    assert st.onboard_control_sensors_health & bit
    apm, wall2 = make(autopilot="ardupilot")
    run(apm, wall2, 5.5)
    assert apm.message(M.MAVLINK_MSG_ID_SYS_STATUS).onboard_control_sensors_present & bit


def test_arming_in_a_manual_mode_is_refused_as_px4_does_then_hold_arms() -> None:
    ap, wall = make(frozenset({"manual-mode"}))
    assert ap.mode == Mode.MANUAL
    hb = ap.heartbeat()
    assert (hb.custom_mode >> 16) & 0xFF == 3 and hb.base_mode == 81  # Position, as real PX4
    run(ap, wall, 1.2)
    assert not ap.message(M.MAVLINK_MSG_ID_SYS_STATUS).onboard_control_sensors_health \
        & M.MAV_SYS_STATUS_PREARM_CHECK
    ap.outbox.clear()
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert not ap.armed
    assert HEALTH_TEXT in joined_texts(ap.outbox)
    events = [m for m in ap.outbox if m.get_msgId() == 410]
    # the id real PX4 SIH sent (FNV-1a of the event name, autopilot component)
    assert [e.id for e in events] == [event_id("commander_arm_denied_resolve_failures")] \
        == [16910493]
    assert events[0].log_levels == 0x62  # critical to the user, info to the log, as PX4
    assert set_mode(ap, 4, 3) == M.MAV_RESULT_ACCEPTED  # Hold (AUTO_LOITER)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


def test_long_statustext_goes_out_in_px4_chunks_with_one_id_and_padding() -> None:
    text = "x" * 60 + "y" * 60 + "z" * 20  # 140 characters: cut at PX4's 127
    chunks = statustext_chunks(M.MAV_SEVERITY_CRITICAL, text, 7)
    assert [int(c.chunk_seq) for c in chunks] == [0, 1, 2]
    assert {int(c.id) for c in chunks} == {7}
    texts = [c.text if isinstance(c.text, bytes) else c.text.encode() for c in chunks]
    assert [len(x.rstrip(b"\0")) for x in texts] == [50, 50, 27]  # the wire pads the last
    assert joined_texts(chunks) == [text[:127]]
    # In the autopilot: the 51-character refusal is two chunks of one text, ids advance.
    ap, wall = make(frozenset({"manual-mode"}))
    run(ap, wall, 1.2)
    ap.outbox.clear()
    cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    texts = [m for m in ap.outbox if m.get_type() == "STATUSTEXT"]
    assert [(int(m.id) - int(texts[0].id), int(m.chunk_seq)) for m in texts] == [
        (0, 0), (0, 1), (1, 0), (1, 1)]
    assert joined_texts(texts) == [HEALTH_TEXT, HEALTH_TEXT]


def _fly(ap: Autopilot, wall: FakeWallClock, alt: float = 5.0) -> None:
    run(ap, wall, 1.2)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, WORLD.home[2] + alt) == 0


def test_home_is_reset_at_arming_and_its_altitude_reestimated_after_takeoff() -> None:
    ap, wall = make(frozenset({"home-drift"}))
    run(ap, wall, 1.2)
    origin = WORLD.home
    h0 = ap.message(M.MAVLINK_MSG_ID_HOME_POSITION)
    assert h0.altitude == round(origin[2] * 1000)
    ap.outbox.clear()
    _fly(ap, wall)
    homes = [m for m in ap.outbox if m.get_type() == "HOME_POSITION"]
    assert len(homes) == 1  # re-set at arming, announced at once
    moved = math.hypot(homes[0].x, homes[0].y)
    assert moved == pytest.approx(0.36, abs=1e-6)
    seen_alt: list[float] = []
    mismatch = 0.0
    for _ in range(130):
        run(ap, wall, 1.0)
        seen_alt += [m.altitude / 1000 for m in ap.outbox if m.get_type() == "HOME_POSITION"]
        ap.outbox.clear()
        g = ap.message(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
        lp = ap.message(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
        home = ap.message(M.MAVLINK_MSG_ID_HOME_POSITION)
        # relative_alt is above the current home; LOCAL_POSITION_NED in the fixed origin frame
        assert g.relative_alt == pytest.approx(g.alt - home.altitude, abs=2)
        assert -lp.z == pytest.approx(ap.state.height_m, abs=1e-6)
        mismatch = max(mismatch, abs(g.relative_alt / 1000 - (-lp.z)))
    assert len(seen_alt) >= 49 and len(set(seen_alt)) >= 40
    assert min(seen_alt) >= origin[2] - 1.3 - 1e-3 and max(seen_alt) <= origin[2] + 1.3 + 1e-3
    assert mismatch > 0.3  # the two height references really differ
    run(ap, wall, 30.0)
    assert not [m for m in ap.outbox if m.get_type() == "HOME_POSITION"]  # settled


def test_home_estimator_without_drift_is_the_origin_for_ever() -> None:
    import numpy as np
    est = HomeEstimator(origin_ned_m=(0.0, 0.0, 0.0), drift=False, rng=np.random.default_rng(1))
    assert not est.on_arm()
    est.on_takeoff(0.0)
    assert not any(est.step(t * 0.5) for t in range(400))
    assert est.home_ned_m == (0.0, 0.0, 0.0)


def _vehicle(quirks: frozenset[str]) -> Vehicle:
    store = ImageStore()
    return Vehicle(config=VehicleConfig(quirks=quirks), world=WORLD, wall=FakeWallClock(0.0),
                   store=store, base_url="http://127.0.0.1:1/")


def _capture_cmd(seq: float) -> Msg:
    m = M.MAVLink_command_long_message(1, COMPID_CAMERA, M.MAV_CMD_IMAGE_START_CAPTURE, 0,
                                       0, 0, 1, seq, 0, 0, 0)
    m._header = M.MAVLink_header(m.id, srcSystem=255, srcComponent=190)
    return m


def test_camera_relative_alt_is_above_the_current_home() -> None:
    v = _vehicle(frozenset({"home-drift"}))
    ap = v.autopilot
    wall = FakeWallClock(100.0)
    ap.wall = wall
    _fly(ap, wall)
    run(ap, wall, 40.0)
    replies = v.handle(_capture_cmd(1))
    cap = next(m for _, m in replies if m.get_type() == "CAMERA_IMAGE_CAPTURED")
    home = ap.message(M.MAVLINK_MSG_ID_HOME_POSITION)
    assert cap.relative_alt == pytest.approx(cap.alt - home.altitude, abs=2)
    assert abs(cap.relative_alt / 1000 - ap.state.height_m) > 0.01


def test_duplicate_camera_delivers_each_command_and_capture_twice() -> None:
    v = _vehicle(frozenset())
    once = [m.get_type() for _, m in v.handle(_capture_cmd(0))]
    assert once.count("CAMERA_IMAGE_CAPTURED") == 1 and once.count("COMMAND_ACK") == 1
    d = _vehicle(frozenset({"duplicate-camera"}))
    twice = [m for _, m in d.handle(_capture_cmd(0))]
    caps = [m for m in twice if m.get_type() == "CAMERA_IMAGE_CAPTURED"]
    assert [m.get_type() for m in twice].count("COMMAND_ACK") == 2
    # two deliveries, each capture sent twice: 2 images (no sequence to deduplicate) x 2
    assert sorted(int(c.image_index) for c in caps) == [0, 0, 1, 1]
    assert d.camera is not None and d.camera.image_count == 2


def test_px4_streams_link_node_status_time_estimate_and_event_sequence_over_udp() -> None:
    px4_messages.register(M)  # the test's pymavlink decoder learns PX4's extra messages
    port = free_udp_port()
    gcs = Gcs(port)
    with sim_thread(out_port=port, speedup=5.0):
        seen: set[str] = set()
        def got_all() -> bool:
            m = gcs.recv(["LINK_NODE_STATUS", "TIME_ESTIMATE_TO_TARGET",
                          "CURRENT_EVENT_SEQUENCE"], timeout_s=0.5)
            if m is not None:
                seen.add(m.get_type())
            return len(seen) == 3
        assert wait_until(got_all, 20.0, step_s=0.0), seen
        bad = [m for m in [gcs.conn.recv_match(blocking=True, timeout=0.2) for _ in range(50)]
               if m is not None and m.get_type() == "BAD_DATA"]
        assert not bad


def test_px4_messages_are_the_shared_definitions_with_px4s_wire_bytes() -> None:
    """The simulator sends the classes the agent decodes (uav_soil.mavlink_px4), in the
    simulator's dialect, with the published CRC extras and the bytes PX4 puts on the wire."""
    from uav_soil import mavlink_px4

    assert mavlink_px4.mavlink is M
    sent = px4_messages.PX4_EXTRA_MESSAGES
    assert sent == tuple(mavlink_px4.MESSAGE_CLASSES[i] for i in (8, 380, 410, 411))
    assert [c.crc_extra for c in sent] == [117, 232, 160, 106]

    class Sink:
        buf = b""

        def write(self, b: bytes) -> None:
            self.buf += bytes(b)

    sink = Sink()
    M.MAVLink(sink, srcSystem=1, srcComponent=1).send(
        px4_messages.EVENT(0, 0, 0x0501ABCD, 4321, 7, 0x33, [1, 2, 3]))
    assert sink.buf.hex() == "fd1000000001019a0100cdab0105e110000007000000330102033534"


def test_px4_takes_position_on_the_ground_but_cannot_arm_there() -> None:
    ap, wall = make()  # boots in Hold, as PX4 SIH
    run(ap, wall, 1.2)
    assert ap.mode == Mode.HOLD
    assert set_mode(ap, 3, 0) == M.MAV_RESULT_ACCEPTED  # Position, disarmed: PX4 accepts
    assert ap.mode == Mode.MANUAL
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert set_mode(ap, 4, 3) == M.MAV_RESULT_ACCEPTED
    _fly(ap, wall)
    run(ap, wall, 5.0)
    assert set_mode(ap, 3, 0) == M.MAV_RESULT_DENIED  # in the air without RC: no
    assert ap.mode != Mode.MANUAL


def test_double_ack_acknowledges_do_set_mode_twice_as_px4_main() -> None:
    for quirks, expected in ((frozenset(), 1), (frozenset({"double-ack"}), 2)):
        ap, wall = make(quirks)
        run(ap, wall, 1.2)
        msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                             M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0, 0, 0, 0,
                                             0)
        acks = [m for m in ap.handle(msg, 255, 190) if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [(176, 0)] * expected
        arm = M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        assert len([m for m in ap.handle(arm, 255, 190) if m.get_type() == "COMMAND_ACK"]) == 1
