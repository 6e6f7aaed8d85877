"""The simulator's fence, sans-IO: upload, download, limits, refusals, and the polygons enforced
(setpoints refused outside them, a breach firing the fence failsafe)."""

from __future__ import annotations

import pytest

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.flavours import Mode
from sim_vehicle.mav import mavlink as M
from tests.sim_vehicle.test_autopilot import WORLD, airborne, local_sp, make, run

FENCE = M.MAV_MISSION_TYPE_FENCE
INCL, EXCL = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
              M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
SQUARE = [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)]
POND = [(4.0, -2.0), (4.0, 2.0), (8.0, 2.0), (8.0, -2.0)]


def items(polys: list[tuple[int, list[tuple[float, float]]]]) -> list[tuple[int, int, int, int]]:
    """(command, vertex count, lat_e7, lon_e7) per vertex of (command, (north, east) ring)."""
    out = []
    for command, ring in polys:
        for n, e in ring:
            lat, lon, _ = WORLD.ned_to_geodetic(n, e, 0.0)
            out.append((command, len(ring), round(lat * 1e7), round(lon * 1e7)))
    return out


def item_msg(seq: int, it: tuple[int, int, int, int]) -> object:
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL, it[0], 0, 1,
                                              float(it[1]), 0, 0, 0, it[2], it[3], 0, FENCE)


def upload(ap: Autopilot, its: list[tuple[int, int, int, int]]) -> int:
    [req] = ap.handle(M.MAVLink_mission_count_message(1, 1, len(its), FENCE), 255, 190)
    if req.get_type() == "MISSION_ACK":
        return int(req.type)
    for seq, it in enumerate(its):
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == seq
        assert req.mission_type == FENCE and req.target_system == 255
        [req] = ap.handle(item_msg(seq, it), 255, 190)
    assert req.get_type() == "MISSION_ACK" and req.mission_type == FENCE
    return int(req.type)


def download(ap: Autopilot, as_int: bool = True) -> list[tuple[int, int, int, int]]:
    [count] = ap.handle(M.MAVLink_mission_request_list_message(1, 1, FENCE), 255, 190)
    assert count.get_type() == "MISSION_COUNT" and count.mission_type == FENCE
    out = []
    for seq in range(count.count):
        req = (M.MAVLink_mission_request_int_message if as_int
               else M.MAVLink_mission_request_message)(1, 1, seq, FENCE)
        [it] = ap.handle(req, 255, 190)
        assert it.seq == seq
        if as_int:
            out.append((it.command, int(it.param1), it.x, it.y))
        else:
            out.append((it.command, int(it.param1), round(it.x * 1e7), round(it.y * 1e7)))
    assert ap.handle(M.MAVLink_mission_ack_message(1, 1, 0, FENCE), 255, 190) == []
    return out


def test_upload_then_download_gives_the_same_items_both_flavours_of_request() -> None:
    ap, _ = make()
    its = items([(INCL, SQUARE), (EXCL, POND)])
    assert upload(ap, its) == M.MAV_MISSION_ACCEPTED
    assert download(ap) == its
    got = download(ap, as_int=False)  # MISSION_REQUEST -> MISSION_ITEM in float degrees
    assert all(abs(a[2] - b[2]) <= 20 and abs(a[3] - b[3]) <= 20 for a, b in
               zip(got, its, strict=True))
    assert ap.fence.uploads_accepted == 1


def test_a_repeated_item_is_answered_by_asking_for_the_expected_one() -> None:
    ap, _ = make()
    its = items([(INCL, SQUARE)])
    [req] = ap.handle(M.MAVLink_mission_count_message(1, 1, 4, FENCE), 255, 190)
    [req] = ap.handle(item_msg(0, its[0]), 255, 190)
    assert req.seq == 1
    [again] = ap.handle(item_msg(0, its[0]), 255, 190)  # our request was lost: a resend
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 1
    for seq in (1, 2, 3):
        [req] = ap.handle(item_msg(seq, its[seq]), 255, 190)
    assert req.get_type() == "MISSION_ACK" and req.type == 0
    assert download(ap) == its


@pytest.mark.parametrize(("flavour", "limit"), [("px4", 64), ("ardupilot", 60)])
def test_too_many_vertices_is_no_space_and_the_old_fence_stays(flavour: str, limit: int) -> None:
    ap, _ = make(flavour)
    its = items([(INCL, SQUARE)])
    assert upload(ap, its) == 0
    assert upload(ap, [(INCL, limit, 0, 0)] * limit) != M.MAV_MISSION_NO_SPACE  # fits (bad)
    assert upload(ap, [(INCL, limit + 1, 0, 0)] * (limit + 1)) == M.MAV_MISSION_NO_SPACE
    assert download(ap) == its


def test_bad_polygons_are_refused_with_their_reason() -> None:
    ap, _ = make()
    good = items([(INCL, SQUARE)])
    bad_count = [(c, 5, la, lo) for c, _, la, lo in good]  # param1 says 5, 4 vertices follow
    assert upload(ap, bad_count) == M.MAV_MISSION_INVALID_PARAM1
    bow = items([(INCL, [(-10.0, -10.0), (10.0, 10.0), (-10.0, 10.0), (10.0, -10.0)])])
    assert upload(ap, bow) == M.MAV_MISSION_ERROR  # self-intersecting
    circle = [(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, la, lo) for _, _, la, lo in good[:1]]
    assert upload(ap, circle) == M.MAV_MISSION_UNSUPPORTED
    assert download(ap) == [] and not ap.fence.uploaded


def test_the_uploaded_polygons_replace_the_box_for_setpoints_and_arming() -> None:
    ap, wall = make()
    assert ap.fence.inside(15.0, 0.0, -5.0, 20.0)  # the world's box reaches ±30 m
    assert upload(ap, items([(INCL, SQUARE), (EXCL, POND)])) == 0
    assert not ap.fence.inside(15.0, 0.0, -5.0, 20.0)
    assert not ap.fence.inside(6.0, 0.0, -5.0, 20.0)  # over the pond
    assert ap.fence.inside(0.0, 0.0, -5.0, 20.0)
    airborne(ap, wall)
    refused = ap.counters.setpoints_out_of_fence
    local_sp(ap, 15.0, 0.0, -5.0)
    local_sp(ap, 6.0, 0.0, -5.0)
    assert ap.counters.setpoints_out_of_fence == refused + 2


def test_a_breach_of_the_uploaded_fence_fires_the_fence_failsafe() -> None:
    ap, wall = make()
    assert upload(ap, items([(INCL, SQUARE)])) == 0
    airborne(ap, wall)
    ap.set_mode(Mode.OFFBOARD)
    for _ in range(400):  # fly north on a velocity target: nothing refuses it until the fence
        ap.handle(M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0xDC7, 0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0), 255, 190)
        run(ap, wall, 0.02)
        if ap.counters.failsafes:
            break
    assert ap.counters.failsafes == ["geofence"]
    assert ap.mode == Mode.RTL  # GF_ACTION 3
    assert 9.5 < ap.state.pos_ned_m[0] < 11.0


def test_clear_all_returns_to_the_box() -> None:
    ap, _ = make()
    assert upload(ap, items([(INCL, SQUARE)])) == 0
    [ack] = ap.handle(M.MAVLink_mission_clear_all_message(1, 1, FENCE), 255, 190)
    assert ack.type == 0 and not ap.fence.uploaded and ap.fence.inside(15.0, 0.0, -5.0, 20.0)
