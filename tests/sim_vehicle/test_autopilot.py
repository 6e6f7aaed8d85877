"""Autopilot logic without any I/O: arming checks, commands, setpoints, failsafes, params."""

from __future__ import annotations

import math
import struct

import pytest

from sim_vehicle.autopilot import Autopilot
from sim_vehicle.clock import FakeWallClock, SimClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.flavours import Mode
from sim_vehicle.mav import mavlink as M
from sim_vehicle.world import World
from tests.sim_vehicle.helpers import small_world

NAN = float("nan")
WORLD = World(small_world())  # 40 m x 40 m field, fence margin 10 m


def make(autopilot: str = "px4", **params: float) -> tuple[Autopilot, FakeWallClock]:
    wall = FakeWallClock(100.0)
    ap = Autopilot(config=VehicleConfig(autopilot=autopilot,  # type: ignore[arg-type]
                                        params=tuple(params.items())),
                   world=WORLD, clock=SimClock(), wall=wall)
    return ap, wall


def run(ap: Autopilot, wall: FakeWallClock, seconds: float, *, wall_speed: float = 1.0,
        until: object = None) -> None:
    for _ in range(int(seconds * 50)):
        ap.step()
        wall.advance(0.02 / wall_speed)
        if callable(until) and until():
            return


def cmd(ap: Autopilot, command: int, *p: float) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    msg = M.MAVLink_command_long_message(1, 1, command, 0, *params)
    acks = [m for m in ap.handle(msg, 255, 190) if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].target_system == 255 and acks[0].target_component == 190
    return int(acks[0].result)


def local_sp(ap: Autopilot, n: float, e: float, d: float, yaw: float = 0.0,
             mask: int = 0x9F8) -> None:
    ap.handle(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0), 255, 190)


def airborne(ap: Autopilot, wall: FakeWallClock, alt: float = 5.0) -> None:
    run(ap, wall, 1.2)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, WORLD.home[2] + alt) == 0
    run(ap, wall, 15, until=lambda: ap.mode == Mode.HOLD)
    assert ap.mode == Mode.HOLD and ap.state.height_m == pytest.approx(alt, abs=0.2)


def test_arming_refused_until_position_estimate_is_ready() -> None:
    ap, wall = make()
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert not ap.armed
    run(ap, wall, 1.2)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED and ap.armed


def test_arming_refused_on_low_battery() -> None:
    ap, wall = make(BAT_LOW_THR=0.5)
    run(ap, wall, 1.2)
    ap.state = type(ap.state)(battery_frac=0.4)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_DENIED


def test_takeoff_with_nan_params_uses_mis_takeoff_alt_and_then_holds() -> None:
    ap, wall = make(MIS_TAKEOFF_ALT=4.0)
    run(ap, wall, 1.2)
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_DENIED  # not armed
    cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.TAKEOFF
    run(ap, wall, 15, until=lambda: ap.mode == Mode.HOLD)
    run(ap, wall, 3)
    assert ap.mode == Mode.HOLD and ap.state.height_m == pytest.approx(4.0, abs=0.05)


def test_disarm_in_the_air_needs_the_force_number() -> None:
    ap, wall = make()
    airborne(ap, wall)
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED and ap.armed
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == M.MAV_RESULT_ACCEPTED
    assert not ap.armed


def test_nan_and_out_of_fence_setpoints_are_rejected_and_counted() -> None:
    ap, wall = make()
    airborne(ap, wall)
    local_sp(ap, 1.0, 1.0, -5.0)
    assert ap.counters.setpoints_accepted == 1
    good = ap.setpoint
    local_sp(ap, NAN, 1.0, -5.0)
    local_sp(ap, 1.0, math.inf, -5.0)
    local_sp(ap, 1.0, 1.0, -5.0, yaw=NAN)
    local_sp(ap, 500.0, 0.0, -5.0)      # far outside the 40 m field + 10 m margin
    local_sp(ap, 0.0, 0.0, -500.0)      # above the height limit
    c = ap.counters
    assert (c.setpoints_nonfinite, c.setpoints_out_of_fence) == (3, 2)
    assert c.setpoints_rejected == 5 and ap.setpoint is good
    # NaN in a field the type mask says to ignore is fine (MAVSDK sends NaN there).
    local_sp(ap, 2.0, 2.0, -5.0, yaw=NAN, mask=0x9F8 | 0x400)
    assert ap.counters.setpoints_accepted == 2


def test_offboard_refused_without_a_recent_setpoint() -> None:
    ap, wall = make()
    airborne(ap, wall)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_DENIED
    local_sp(ap, 0.0, 0.0, -5.0)
    wall.advance(2.0)  # stale
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_DENIED
    local_sp(ap, 0.0, 0.0, -5.0)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.OFFBOARD


def test_offboard_loss_in_wall_time_holds_then_returns() -> None:
    ap, wall = make(COM_OF_LOSS_T=1.0, COM_FAIL_ACT_T=2.0)
    airborne(ap, wall)
    local_sp(ap, 3.0, 0.0, -5.0)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == 0
    # At 20x, a 20 Hz stream arrives once per sim second: must NOT count as lost.
    for _ in range(20):
        run(ap, wall, 1.0, wall_speed=20.0)
        local_sp(ap, 3.0, 0.0, -5.0)
    assert ap.mode == Mode.OFFBOARD and not ap.counters.failsafes
    # The stream stops: 19 s of sim time but 0.95 s of wall time later, still offboard...
    run(ap, wall, 19.0, wall_speed=20.0, until=lambda: ap.mode != Mode.OFFBOARD)
    assert ap.mode == Mode.OFFBOARD and not ap.counters.failsafes
    # ...past 1 s of wall time, hold; 2 s of sim later, RTL (COM_OBL_RC_ACT=3).
    run(ap, wall, 1.1, until=lambda: ap.mode != Mode.OFFBOARD)
    assert ap.mode == Mode.HOLD and ap.counters.failsafes == ["offboard_loss"]
    run(ap, wall, 2.1, until=lambda: ap.mode != Mode.HOLD)
    assert ap.mode == Mode.RTL
    run(ap, wall, 60, until=lambda: not ap.armed)
    assert not ap.armed and math.hypot(*ap.state.pos_ned_m[:2]) < 1.0


def test_offboard_loss_action_land() -> None:
    ap, wall = make(COM_OBL_RC_ACT=4, COM_FAIL_ACT_T=0.5)
    airborne(ap, wall)
    local_sp(ap, 0.0, 0.0, -5.0)
    cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0)
    run(ap, wall, 3.0, until=lambda: ap.mode == Mode.LAND)
    assert ap.mode == Mode.LAND


def test_geofence_breach_triggers_rtl() -> None:
    ap, wall = make()
    airborne(ap, wall, alt=6.0)
    # Lower the height limit under the vehicle: a breach, as if it had climbed through it.
    reply = ap.handle(M.MAVLink_param_set_message(1, 1, b"GF_MAX_VER_DIST", 4.0,
                                                  M.MAV_PARAM_TYPE_REAL32), 255, 190)
    assert reply and reply[0].param_value == pytest.approx(4.0)
    run(ap, wall, 0.1)
    assert ap.mode == Mode.RTL and ap.counters.failsafes == ["geofence"]
    run(ap, wall, 30, until=lambda: not ap.armed)
    assert not ap.armed


def test_low_battery_returns_and_critical_lands() -> None:
    ap, wall = make(SIM_BAT_DRAIN=0.02)  # 2 %/s
    airborne(ap, wall)
    run(ap, wall, 60, until=lambda: ap.mode == Mode.RTL)
    assert ap.mode == Mode.RTL and ap.counters.failsafes == ["battery_low"]
    assert ap.state.battery_frac <= 0.15
    ap2, wall2 = make(SIM_BAT_DRAIN=0.05, BAT_LOW_THR=0.5, BAT_CRIT_THR=0.45)
    airborne(ap2, wall2)
    run(ap2, wall2, 60, until=lambda: ap2.mode == Mode.LAND)
    assert ap2.mode == Mode.LAND and "battery_critical" in ap2.counters.failsafes


def test_reposition_out_of_fence_is_denied_inside_is_flown() -> None:
    ap, wall = make()
    airborne(ap, wall)
    lat, lon, alt = WORLD.ned_to_geodetic(8.0, -6.0, -5.0)
    far = WORLD.ned_to_geodetic(900.0, 0.0, -5.0)
    msg = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                        -1, 1, 0, NAN, int(far[0] * 1e7), int(far[1] * 1e7),
                                        far[2])
    [ack] = [m for m in ap.handle(msg, 255, 190) if m.get_type() == "COMMAND_ACK"]
    assert ack.result == M.MAV_RESULT_DENIED and ap.counters.setpoints_out_of_fence == 1
    msg = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                        -1, 1, 0, NAN, int(lat * 1e7), int(lon * 1e7), alt)
    [ack] = [m for m in ap.handle(msg, 255, 190) if m.get_type() == "COMMAND_ACK"]
    assert ack.result == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 20)
    assert math.dist(ap.state.pos_ned_m, (8.0, -6.0, -5.0)) < 0.1


def test_heartbeat_precedes_the_ack_of_a_state_change() -> None:
    ap, wall = make()
    run(ap, wall, 1.2)
    out = ap.handle(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 255, 190)
    assert [m.get_type() for m in out] == ["HEARTBEAT", "COMMAND_ACK"]
    assert out[0].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_unknown_command_is_unsupported_and_wrong_target_ignored() -> None:
    ap, _ = make()
    assert cmd(ap, 31999) == M.MAV_RESULT_UNSUPPORTED
    out = ap.handle(M.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 255, 190)
    assert out == [] and ap.counters.wrong_target == 1 and not ap.armed


def test_px4_int_params_are_bytewise_and_nan_param_set_is_refused() -> None:
    ap, _ = make()
    [pv] = ap.handle(M.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1), 255, 190)
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 3
    [echo] = ap.handle(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", NAN,
                                                   M.MAV_PARAM_TYPE_REAL32), 255, 190)
    assert echo.param_value == pytest.approx(2.5) and ap.counters.params_rejected == 1
    listing = ap.handle(M.MAVLink_param_request_list_message(1, 1), 255, 190)
    assert len(listing) == len(ap.params) and {m.param_index for m in listing} == set(
        range(len(ap.params)))


def test_mission_protocol_is_empty_but_valid() -> None:
    ap, _ = make()
    [count] = ap.handle(M.MAVLink_mission_request_list_message(1, 1, 0), 255, 190)
    assert count.get_type() == "MISSION_COUNT" and count.count == 0
    [fence] = ap.handle(M.MAVLink_mission_request_list_message(1, 1, 1), 255, 190)
    assert fence.count == 0 and fence.mission_type == 1
    [ack] = ap.handle(M.MAVLink_mission_count_message(1, 1, 3, 0), 255, 190)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    [ack] = ap.handle(M.MAVLink_mission_clear_all_message(1, 1, 0), 255, 190)
    assert ack.type == M.MAV_MISSION_ACCEPTED


def test_ardupilot_guided_refused_until_ekf_ready_and_auto_disarm() -> None:
    ap, wall = make("ardupilot")
    assert ap.heartbeat().autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert ap.heartbeat().custom_mode == 0  # STABILIZE
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_FAILED
    run(ap, wall, 5.1)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    assert ap.heartbeat().custom_mode == 4
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 9.5)
    assert ap.armed
    run(ap, wall, 1.0)
    assert not ap.armed  # DISARM_DELAY: 10 s armed on the ground without a takeoff


def test_ardupilot_takeoff_needs_guided_and_is_relative() -> None:
    ap, wall = make("ardupilot")
    run(ap, wall, 5.1)
    cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 5)  # LOITER
    cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == M.MAV_RESULT_FAILED
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 10)
    assert ap.state.height_m == pytest.approx(3.0, abs=0.1) and ap.mode == Mode.OFFBOARD
    local_sp(ap, 4.0, 4.0, -3.0)
    run(ap, wall, 15)
    assert math.dist(ap.state.pos_ned_m, (4.0, 4.0, -3.0)) < 0.1


def test_mavlink_ftp_is_nakked_at_once() -> None:
    ap, _ = make()
    req = bytearray(251)
    req[0:2] = (41).to_bytes(2, "little")
    req[3] = 3  # ListDirectory
    [nak] = ap.handle(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req)), 255, 190)
    p = bytes(nak.payload)
    assert int.from_bytes(p[0:2], "little") == 42 and p[3] == 129 and p[5] == 3
    assert (nak.target_system, nak.target_component) == (255, 190)


def test_rtl_climbs_where_it_is_not_where_it_last_held() -> None:
    ap, wall = make(RTL_RETURN_ALT=8.0)
    airborne(ap, wall)
    local_sp(ap, 10.0, 0.0, -5.0)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == 0
    run(ap, wall, 15, wall_speed=20.0)  # 0.75 s of wall: the setpoint stays fresh
    assert ap.mode == Mode.OFFBOARD
    assert ap.state.pos_ned_m[0] == pytest.approx(10.0, abs=0.1)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 4, 5) == 0
    run(ap, wall, 1.5)  # climbing to 8 m: straight up, not back toward the takeoff point
    assert ap.state.pos_ned_m[0] == pytest.approx(10.0, abs=0.2) and ap.state.height_m > 5.5
    run(ap, wall, 60, until=lambda: not ap.armed)
    assert math.hypot(*ap.state.pos_ned_m[:2]) < 1.0 and not ap.armed


# --- what the autopilot does by itself on the ground (issue 19, item 8) --------------------

def _texts(ap: Autopilot) -> list[str]:
    out = [bytes(m.text).decode(errors="replace").rstrip("\x00") if isinstance(m.text, bytes)
           else str(m.text).rstrip("\x00") for m in ap.outbox if m.get_type() == "STATUSTEXT"]
    ap.outbox.clear()
    return out


def _guided_armed(**params: float) -> tuple[Autopilot, FakeWallClock]:
    ap, wall = make("ardupilot", **params)
    run(ap, wall, 5.1)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    return ap, wall


def test_ardupilot_guided_takeoff_stays_landed_while_it_spools_up_then_climbs() -> None:
    ap, wall = _guided_armed()
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 1.1)  # MOT_SPOOL_TIME 0.5 + TKOFF_SLEW_TIME 2 x MOT_THST_HOVER 0.35
    assert ap.state.on_ground and ap.armed
    run(ap, wall, 10)
    assert ap.state.height_m == pytest.approx(5.0, abs=0.1)
    local_sp(ap, 3.0, 0.0, -5.0)  # once flying, a target replaces the take-off: flown
    run(ap, wall, 10)
    assert math.dist(ap.state.pos_ned_m, (3.0, 0.0, -5.0)) < 0.1
    assert ap.counters.takeoffs_overridden == 0


def test_ardupilot_position_target_during_the_spool_up_replaces_the_takeoff() -> None:
    """ArduCopter 4.7 SITL after a LAND: NAV_TAKEOFF ACCEPTED with the agent's stream still
    running, no climb, "Disarming motors" DISARM_DELAY later."""
    ap, wall = _guided_armed()
    local_sp(ap, 0.0, 0.0, -9.0)  # landed in GUIDED: taken, but it never lifts a copter
    assert ap.counters.setpoints_accepted == 1
    run(ap, wall, 2.0)
    assert ap.state.on_ground
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 9.0) == M.MAV_RESULT_ACCEPTED
    for _ in range(10):  # the stream goes on at 25 Hz of sim time
        local_sp(ap, 0.0, 0.0, -9.0)
        run(ap, wall, 0.04)
    assert ap.counters.takeoffs_overridden == 1 and ap.state.on_ground
    _texts(ap)
    run(ap, wall, 9.0, until=lambda: not ap.armed)
    assert ap.armed and ap.state.on_ground and ap.state.height_m == 0.0
    run(ap, wall, 1.5, until=lambda: not ap.armed)
    assert not ap.armed and ap.mode == Mode.OFFBOARD  # GUIDED stays, disarmed
    assert "Disarming motors" in _texts(ap)
    # the same take-off without a target arriving in the spool-up climbs
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 9.0) == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 12)
    assert ap.state.height_m == pytest.approx(9.0, abs=0.1)


def test_ardupilot_disarm_delay_is_its_parameter_in_sim_time() -> None:
    ap, wall = _guided_armed(DISARM_DELAY=4)
    run(ap, wall, 3.9, wall_speed=40.0)
    assert ap.armed
    run(ap, wall, 0.2, wall_speed=40.0)
    assert not ap.armed
    ap, wall = _guided_armed(DISARM_DELAY=0)  # 0: never by itself
    run(ap, wall, 30.0)
    assert ap.armed


def test_ardupilot_land_disarms_on_touchdown_and_stays_in_land() -> None:
    ap, wall = _guided_armed()
    cmd(ap, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    run(ap, wall, 10)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 9) == M.MAV_RESULT_ACCEPTED
    _texts(ap)
    run(ap, wall, 20, until=lambda: not ap.armed)
    assert not ap.armed and ap.mode == Mode.LAND and ap.heartbeat().custom_mode == 9
    assert "Disarming motors" in _texts(ap)


def _px4_offboard_flight() -> tuple[Autopilot, FakeWallClock]:
    ap, wall = make()
    airborne(ap, wall)
    local_sp(ap, 2.0, 0.0, -5.0)
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_ACCEPTED
    for _ in range(40):
        local_sp(ap, 2.0, 0.0, -5.0)
        run(ap, wall, 0.04)
    return ap, wall


def test_px4_returns_to_the_users_last_mode_after_disarmed_by_landing() -> None:
    """PX4 SIH: "Landing detected", "Disarmed by landing", then OFFBOARD (custom_mode
    393216) while disarmed: the mode chosen before the LAND."""
    ap, wall = _px4_offboard_flight()
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 4, 6) == M.MAV_RESULT_ACCEPTED  # AUTO.LAND
    _texts(ap)
    run(ap, wall, 20, until=lambda: ap.state.on_ground)
    run(ap, wall, 1.9)
    assert ap.armed and ap.mode == Mode.LAND  # COM_DISARM_LAND 2 s
    run(ap, wall, 0.2)
    assert not ap.armed and ap.mode == Mode.OFFBOARD
    hb = [m for m in ap.outbox if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == 393216 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert _texts(ap) == ["Landing detected", "Disarmed by landing"]
    run(ap, wall, 5)  # no failsafe while disarmed, the mode stays
    assert ap.mode == Mode.OFFBOARD and ap.counters.failsafes == []
    # and it arms again from Hold, as before
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 1, 4, 3) == M.MAV_RESULT_ACCEPTED
    assert cmd(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


def test_px4_mode_after_disarm_skips_landings_returns_and_takeoffs() -> None:
    ap, wall = make()
    airborne(ap, wall)  # Hold (boot) -> TAKEOFF -> Hold by itself
    assert cmd(ap, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    run(ap, wall, 60, until=lambda: not ap.armed)
    assert not ap.armed and ap.mode == Mode.HOLD  # not RTL: it prevents arming
    # a failsafe's mode is not the user's either
    ap, wall = _px4_offboard_flight()
    wall.advance(5.0)  # the stream stops: offboard loss -> Hold, then RTL
    run(ap, wall, 60, until=lambda: not ap.armed)
    assert ap.counters.failsafes[0] == "offboard_loss" and not ap.armed
    assert ap.mode == Mode.OFFBOARD


def test_px4_disarms_com_disarm_land_after_touchdown_in_any_mode() -> None:
    ap, wall = make(COM_DISARM_LAND=3.0)
    airborne(ap, wall)
    local_sp(ap, 0.0, 0.0, 0.5)  # below the ground: on the ground
    assert cmd(ap, M.MAV_CMD_DO_SET_MODE, 129, 6, 0) == M.MAV_RESULT_ACCEPTED
    for _ in range(300):
        local_sp(ap, 0.0, 0.0, 0.5)
        run(ap, wall, 0.1)
        if ap.state.on_ground:
            break
    assert ap.state.on_ground
    for _ in range(28):  # 2.8 s more (the touchdown was within the last 0.1 s)
        local_sp(ap, 0.0, 0.0, 0.5)
        run(ap, wall, 0.1)
    assert ap.armed
    for _ in range(3):
        local_sp(ap, 0.0, 0.0, 0.5)
        run(ap, wall, 0.1)
    assert not ap.armed and ap.mode == Mode.OFFBOARD
