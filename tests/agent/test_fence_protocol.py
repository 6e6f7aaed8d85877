"""The agent's fence client, sans-IO: scripted vehicle replies in, messages out."""

from __future__ import annotations

import pytest

from uav_soil.field.geometry import FieldShape, fence_rings
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.vehicle._fence import (
    EXCLUSION,
    FENCE,
    INCLUSION,
    FenceDownload,
    FenceItem,
    FenceUpload,
    compare_items,
    fence_items,
)
from uav_soil.vehicle._link import mavlink as M

HOME = GeoPoint(47.397742, 8.545594, 488.0)
_VEHICLE = M.MAVLink(None, srcSystem=1, srcComponent=1)
_DEC = M.MAVLink(None, srcSystem=255, srcComponent=190)


def from_vehicle(msg: object) -> object:
    """A message as the agent would receive it from system 1, component 1 (real header)."""
    out = _DEC.parse_buffer(msg.pack(_VEHICLE))  # type: ignore[attr-defined]
    assert out is not None and len(out) == 1
    return out[0]


def items() -> tuple[FenceItem, ...]:
    field = FieldShape.from_rings([(-20, -20), (-20, 20), (20, 20), (20, -20)],
                                  [[(5, -2), (5, 2), (9, 2), (9, -2)]])
    return fence_items(fence_rings(field, margin_m=2.0, max_vertices=64), LocalFrame(HOME))


def req(seq: int, *, as_int: bool = True) -> object:
    cls = M.MAVLink_mission_request_int_message if as_int else M.MAVLink_mission_request_message
    return from_vehicle(cls(255, 190, seq, FENCE))


def ack(result: int) -> object:
    return from_vehicle(M.MAVLink_mission_ack_message(255, 190, result, FENCE))


def upload(its: tuple[FenceItem, ...] | None = None, **kw: object) -> FenceUpload:
    return FenceUpload(items() if its is None else its, target_system=1, own_system=255,
                       timeout_s=1.0, retries=2, **kw)  # type: ignore[arg-type]


def test_items_are_global_int_vertices_with_the_polygon_size_in_param1() -> None:
    its = items()
    assert [i.command for i in its] == [INCLUSION] * 4 + [EXCLUSION] * 4
    assert {i.vertex_count for i in its} == {4}
    msg = its[0].message(0, 1, 1)
    assert msg.frame == M.MAV_FRAME_GLOBAL and msg.mission_type == FENCE
    assert msg.param1 == 4.0 and abs(msg.x - 473_975_000) < 300_000


def test_happy_path_count_items_ack() -> None:
    up = upload()
    [count] = up.start(0.0)
    assert count.get_type() == "MISSION_COUNT" and count.count == 8 and count.mission_type == 1
    for seq in range(8):
        [item] = up.receive(req(seq), 0.1 * seq)
        assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq
        assert item.target_system == 1 and item.target_component == 1
    assert up.receive(ack(M.MAV_MISSION_ACCEPTED), 1.0) == []
    assert up.done and up.error is None and up.resends == 0 and up.rerequests == 0


def test_a_lost_item_is_re_requested_and_sent_again_old_request_too() -> None:
    up = upload()
    up.start(0.0)
    [i0] = up.receive(req(0), 0.1)
    [i1] = up.receive(req(1, as_int=False), 0.2)  # MISSION_REQUEST: answered with ITEM_INT
    assert i1.get_type() == "MISSION_ITEM_INT" and i1.seq == 1
    [again] = up.receive(req(1), 0.4)  # item 1 was lost on the way: the vehicle asks again
    assert again.seq == 1 and again.x == i1.x and up.rerequests == 1
    for seq in range(2, 8):
        up.receive(req(seq), 0.5)
    up.receive(ack(0), 0.6)
    assert up.done and i0.seq == 0


def test_silence_retries_the_last_message_then_fails_and_cancels() -> None:
    up = upload()
    up.start(0.0)
    assert up.tick(0.5) == []               # not yet
    [c1] = up.tick(1.0)                     # no request within 1 s: the count again
    assert c1.get_type() == "MISSION_COUNT"
    up.receive(req(0), 1.2)
    [i0] = up.tick(2.2)                     # then the last item again
    assert i0.get_type() == "MISSION_ITEM_INT" and i0.seq == 0
    assert up.tick(3.0) == []
    [i0b] = up.tick(3.2)
    assert i0b.seq == 0 and up.resends == 3 and not up.finished
    [cancel] = up.tick(4.2)                 # retries (2) spent on this step: give up
    assert cancel.get_type() == "MISSION_ACK"
    assert cancel.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert up.error is not None and "MISSION_REQUEST_INT for item 1" in up.error
    assert "3 attempts" in up.error and not up.done
    assert up.tick(10.0) == [] and up.receive(req(1), 10.0) == []


def test_refusal_names_the_mission_result() -> None:
    up = upload()
    up.start(0.0)
    assert up.receive(ack(M.MAV_MISSION_NO_SPACE), 0.1) == []
    assert up.error == "the vehicle refused the fence of 8 vertices: MAV_MISSION_NO_SPACE"


def test_an_early_accept_is_not_success() -> None:
    up = upload()
    up.start(0.0)
    up.receive(req(0), 0.1)
    up.receive(ack(0), 0.2)
    assert not up.done and up.error is not None and "after 1 of 8 items" in up.error


def test_requests_out_of_range_or_from_others_are_not_followed() -> None:
    up = upload()
    up.start(0.0)
    other = M.MAVLink(None, srcSystem=7, srcComponent=1)
    stranger = _DEC.parse_buffer(M.MAVLink_mission_request_int_message(255, 190, 0, FENCE)
                                 .pack(other))[0]
    assert up.receive(stranger, 0.1) == []
    mission = from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0, 0))
    assert up.receive(mission, 0.1) == []  # a flight-plan request is not ours
    [nak] = up.receive(req(8), 0.2)
    assert nak.type == M.MAV_MISSION_INVALID_SEQUENCE and "item 8 of 8" in str(up.error)


def _item_back(it: FenceItem, seq: int) -> object:
    return from_vehicle(M.MAVLink_mission_item_int_message(
        255, 190, seq, M.MAV_FRAME_GLOBAL, it.command, 0, 1, float(it.vertex_count), 0, 0, 0,
        it.lat_e7, it.lon_e7, 0, FENCE))


def test_download_reads_every_item_and_acks() -> None:
    its = items()
    down = FenceDownload(target_system=1, own_system=255, timeout_s=1.0, retries=1)
    [lst] = down.start(0.0)
    assert lst.get_type() == "MISSION_REQUEST_LIST" and lst.mission_type == FENCE
    [r0] = down.receive(from_vehicle(M.MAVLink_mission_count_message(255, 190, 8, FENCE)), 0.1)
    assert r0.get_type() == "MISSION_REQUEST_INT" and r0.seq == 0
    [again] = down.tick(1.1)  # item 0 lost: asked again
    assert again.seq == 0
    for seq, it in enumerate(its):
        out = down.receive(_item_back(it, seq), 1.2)
        if seq == 2:
            assert down.receive(_item_back(it, seq), 1.2) == []  # a duplicate is ignored
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == 0
    assert down.done and down.items == its and compare_items(its, down.items) is None


def test_read_back_mismatch_is_reported_by_item() -> None:
    its = items()
    moved = (*its[:3], FenceItem(command=its[3].command, vertex_count=4,
                                 lat_e7=its[3].lat_e7 + 50, lon_e7=its[3].lon_e7), *its[4:])
    assert compare_items(its, moved) is not None
    assert "fence item 3" in str(compare_items(its, moved))
    assert "holds 7 fence items, 8 were sent" in str(compare_items(its, its[:7]))
    nudged = (*its[:3], FenceItem(command=its[3].command, vertex_count=4,
                                  lat_e7=its[3].lat_e7 + 1, lon_e7=its[3].lon_e7), *its[4:])
    assert compare_items(its, nudged) is None  # 1e-7 degree: an autopilot storing doubles


def test_bad_timing_is_refused() -> None:
    with pytest.raises(ValueError, match="timeout"):
        FenceDownload(target_system=1, own_system=255, timeout_s=0.0)
    with pytest.raises(ValueError, match="retries"):
        FenceDownload(target_system=1, own_system=255, retries=-1)


def _pump(transfer: FenceUpload | FenceDownload, ap: object, drop: set[int]) -> int:
    """Run a transfer against the simulator's autopilot in memory, dropping the messages
    (both ways, counted in order) whose numbers are in ``drop``; returns the steps used."""
    agent_enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    to_vehicle = M.MAVLink(None, srcSystem=1, srcComponent=1)
    now, n = 0.0, 0
    outbox = list(transfer.start(now))
    for step in range(2000):
        replies = []
        for msg in outbox:
            n += 1
            if n in drop:
                continue
            [got] = to_vehicle.parse_buffer(msg.pack(agent_enc))
            for r in ap.handle(got, 255, 190):  # type: ignore[attr-defined]
                n += 1
                if n not in drop:
                    replies.append(from_vehicle(r))
        outbox = []
        for r in replies:
            outbox += transfer.receive(r, now)
        now += 0.25
        outbox += transfer.tick(now)
        if transfer.finished:
            return step
    raise AssertionError("transfer did not finish")


@pytest.mark.parametrize("drop", [set(), {2, 5, 6, 11, 17, 18, 19}, set(range(3, 60, 4))])
def test_upload_and_read_back_against_the_simulator_through_a_lossy_link(drop: set[int]) -> None:
    from sim_vehicle.autopilot import Autopilot
    from sim_vehicle.clock import FakeWallClock, SimClock
    from sim_vehicle.config import VehicleConfig
    from sim_vehicle.world import World
    from tests.sim_vehicle.helpers import small_world

    ap = Autopilot(config=VehicleConfig(), world=World(small_world(map_size_px=64)),
                   clock=SimClock(), wall=FakeWallClock(0.0))
    its = items()
    up = FenceUpload(its, target_system=1, own_system=255, timeout_s=1.0, retries=5)
    _pump(up, ap, drop)
    assert up.done and up.error is None, up.error
    assert (up.resends + up.rerequests > 0) == bool(drop)
    down = FenceDownload(target_system=1, own_system=255, timeout_s=1.0, retries=3)
    _pump(down, ap, {d - 40 for d in drop if d > 40})
    assert down.done and compare_items(its, down.items) is None
    assert ap.fence.uploaded and len(ap.fence.exclusions) == 1
