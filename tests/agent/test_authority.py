"""The authority core as in-memory sequences: a foreign mode at every point of every ending
step ends authority (nothing allowed after it, the Yield says what was pending); failsafes are
told from pilots; PX4's STATUSTEXT chunks are joined; PX4's pre-arm bit is read from health."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from uav_soil.vehicle._authority import Authority, Yield, is_failsafe_text
from uav_soil.vehicle._modes import FlightMode, StatusText, StatusTextJoiner
from uav_soil.vehicle._telemetry import TelemetryDecoder

F = FlightMode


@dataclass(frozen=True)
class Step:
    """One thing the shell does in an ending path: a request, or a heartbeat it receives."""

    kind: str
    """``request`` (the shell asks to command a mode), ``hb`` (a heartbeat of the agent's
    own making arrives), ``confirm`` (the shell saw the mode it asked for)."""
    mode: FlightMode


def _searching() -> Authority:
    """An authority in the search phase: armed, streaming, in OFFBOARD."""
    a = Authority()
    a.heartbeat(mode=F.HOLD, armed=False, now_s=0.0)
    assert a.request_mode(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=False, now_s=0.1)
    a.mode_confirmed(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=True, now_s=0.2)
    a.armed_by_agent()
    a.expect(frozenset({F.HOLD, F.TAKEOFF}))
    a.heartbeat(mode=F.TAKEOFF, armed=True, now_s=0.3)
    a.heartbeat(mode=F.HOLD, armed=True, now_s=0.4)
    assert a.request_mode(F.OFFBOARD)
    a.heartbeat(mode=F.OFFBOARD, armed=True, now_s=0.5)
    a.mode_confirmed(F.OFFBOARD)
    a.doing("searching")
    assert a.yielded is None
    return a


def _steps(*modes: FlightMode) -> list[Step]:
    out: list[Step] = []
    for m in modes:
        out += [Step("request", m), Step("hb", F.OFFBOARD if not out else out[-1].mode),
                Step("hb", m), Step("confirm", m)]
    return out


ENDINGS: dict[str, tuple[str, tuple[FlightMode, ...], bool]] = {
    # name: (step text, modes commanded in order, landing planned)
    "end hover": ("end action hover", (F.HOLD,), False),
    "end land": ("end action land", (F.LAND,), True),
    "end rtl": ("end action rtl", (F.RTL,), True),
    "Ctrl-C hold then rtl": ("interrupted: hold, then return to launch", (F.HOLD, F.RTL), True),
    "vehicle-error rtl": ("end action rtl", (F.RTL,), True),
}


def _run(a: Authority, steps: list[Step], at: int, foreign: Callable[[Authority, float], None]
         ) -> tuple[list[FlightMode], Yield | None, frozenset[FlightMode]]:
    """Run ``steps`` with ``foreign`` injected before step ``at``; returns the modes the core
    allowed to be commanded after the injection, the Yield and the modes expected then."""
    allowed_after: list[FlightMode] = []
    injected = False
    expected_then: frozenset[FlightMode] = frozenset()
    t = 10.0
    for i, st in enumerate([*steps, Step("end", F.OTHER)]):
        t += 0.1
        if i == at:
            expected_then = a.expected or frozenset()
            foreign(a, t)
            injected = a.yielded is not None
            t += 0.1
        if st.kind == "request":
            ok = a.request_mode(st.mode)
            if ok and injected:
                allowed_after.append(st.mode)
            if not ok:
                break  # the shell raises the Yield's error
        elif st.kind == "hb":
            if a.yielded is not None:
                continue  # whatever the vehicle says now, nothing is sent
            a.heartbeat(mode=st.mode, armed=True, now_s=t)
        elif st.kind == "confirm":
            a.mode_confirmed(st.mode)
        if injected:
            assert not a.may_command and not a.may_stream
    return allowed_after, a.yielded, expected_then


def _pilot_land(a: Authority, t: float) -> None:
    a.heartbeat(mode=F.LAND, armed=True, now_s=t, custom_mode=(4 << 16) | (6 << 24))


def _pilot_manual(a: Authority, t: float) -> None:
    a.heartbeat(mode=F.MANUAL, armed=True, now_s=t)


@pytest.mark.parametrize("name", list(ENDINGS))
@pytest.mark.parametrize("foreign", [_pilot_land, _pilot_manual], ids=["land", "manual"])
def test_a_foreign_mode_at_every_point_of_every_ending_ends_authority(
        name: str, foreign: Callable[[Authority, float], None]) -> None:
    step_text, modes, landing = ENDINGS[name]
    steps = _steps(*modes)
    foreign_mode = F.LAND if foreign is _pilot_land else F.MANUAL
    for at in range(len(steps) + 1):
        a = _searching()
        a.doing(step_text, modes)
        if landing:
            a.landing_planned()
        allowed_after, y, expected_then = _run(a, steps, at, foreign)
        if y is None:
            # LAND while the agent itself commands a landing (or a return that ends in one)
            # is no takeover.
            assert foreign_mode in expected_then, (
                f"{name} at {at}: a foreign {foreign_mode} did not end authority")
            continue
        assert foreign_mode not in expected_then
        assert allowed_after == [], f"{name} at {at}: {allowed_after} allowed after it"
        assert y.by == "pilot" and y.exit_code == 4 and y.status == "pilot_override"
        assert y.pending.startswith(step_text)
        not_confirmed = [s.mode for s in steps[at:] if s.kind == "confirm"]
        for m in not_confirmed:
            assert m.value in y.pending, f"{name} at {at}: {y.pending!r} omits {m.value}"


def test_the_observed_race_ctrl_c_hold_then_a_ground_station_land() -> None:
    """Issue 7.1 as observed: HOLD confirmed after Ctrl-C, a ground station commands LAND,
    the agent used to send RTL 2 s later."""
    a = _searching()
    a.doing("interrupted: hold, then return to launch", (F.HOLD, F.RTL))
    assert a.request_mode(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=True, now_s=20.0)
    a.mode_confirmed(F.HOLD)
    a.heartbeat(mode=F.LAND, armed=True, now_s=21.0)
    a.landing_planned()
    assert not a.request_mode(F.RTL)
    y = a.yielded
    assert y is not None and y.by == "pilot"
    assert y.pending == "interrupted: hold, then return to launch; never sent: rtl"


def test_waiting_for_the_landing_a_foreign_mode_still_ends_authority() -> None:
    a = _searching()
    a.doing("end action land", (F.LAND,))
    a.landing_planned()
    assert a.request_mode(F.LAND)
    a.heartbeat(mode=F.LAND, armed=True, now_s=20.0)
    a.mode_confirmed(F.LAND)
    a.doing("landing at the found point")
    a.heartbeat(mode=F.LAND, armed=True, now_s=25.0)
    assert a.yielded is None
    a.heartbeat(mode=F.MANUAL, armed=True, now_s=26.0)  # a pilot catches it in the air
    assert a.yielded is not None and "landing at the found point" in a.yielded.pending


def test_disarm_in_the_air_is_someone_elses_but_not_after_a_planned_landing() -> None:
    a = _searching()
    a.heartbeat(mode=F.OFFBOARD, armed=False, now_s=20.0)
    assert a.yielded is not None and "disarmed" in a.yielded.reason
    b = _searching()
    b.doing("end action land", (F.LAND,))
    b.landing_planned()
    assert b.request_mode(F.LAND)
    b.heartbeat(mode=F.LAND, armed=True, now_s=20.0)
    b.mode_confirmed(F.LAND)
    b.ground(on_ground=True, now_s=29.5)
    # landed: PX4 may report another mode in the same heartbeat as its disarm
    assert b.heartbeat(mode=F.HOLD, armed=False, now_s=30.0) is None
    assert b.yielded is None and b.expected is None
    c = _searching()  # a disarm before the landing mode is confirmed is someone else's
    c.doing("end action rtl", (F.RTL,))
    c.landing_planned()
    assert c.request_mode(F.RTL)
    y = c.heartbeat(mode=F.OFFBOARD, armed=False, now_s=20.0)
    assert y is not None and "disarmed" in y.reason


def test_a_foreign_mode_before_arming_is_someone_elses() -> None:
    a = Authority()
    a.heartbeat(mode=F.MANUAL, armed=False, now_s=0.0)
    assert a.request_mode(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=False, now_s=0.1)
    a.mode_confirmed(F.HOLD)
    y = a.heartbeat(mode=F.MANUAL, armed=False, now_s=0.2)
    assert y is not None and y.by == "pilot" and not a.request_mode(F.HOLD)


def test_after_the_last_command_the_vehicle_is_no_longer_watched() -> None:
    a = _searching()
    a.doing("end action rtl", (F.RTL,))
    assert a.request_mode(F.RTL)
    a.heartbeat(mode=F.RTL, armed=True, now_s=20.0)
    a.mode_confirmed(F.RTL)
    a.finish()
    a.heartbeat(mode=F.MANUAL, armed=True, now_s=21.0)
    assert a.yielded is None


def test_takeoff_and_return_go_where_they_go_by_themselves() -> None:
    a = _searching()
    a.doing("end action rtl", (F.RTL,))
    a.landing_planned()
    assert a.request_mode(F.RTL)
    a.heartbeat(mode=F.RTL, armed=True, now_s=20.0)
    a.mode_confirmed(F.RTL)
    a.heartbeat(mode=F.LAND, armed=True, now_s=30.0)
    a.heartbeat(mode=F.LAND, armed=False, now_s=31.0)
    assert a.yielded is None


# -- failsafe or pilot -------------------------------------------------------------------------

def test_a_failsafe_text_before_the_mode_change_is_the_autopilots() -> None:
    """Issue 7.2 as observed: the simulator's "Failsafe: offboard_loss, hold" then HOLD was
    reported as a pilot override (exit 4)."""
    a = _searching()
    a.statustext(StatusText(severity=2, text="Failsafe: offboard_loss, hold"), now_s=20.0)
    y = a.heartbeat(mode=F.HOLD, armed=True, now_s=20.05)
    assert y is not None and y.by == "failsafe" and y.exit_code == 3
    assert y.status == "vehicle_failsafe"
    assert y.autopilot_said == ("Failsafe: offboard_loss, hold",)
    assert "offboard_loss" in y.message()


def test_a_failsafe_text_just_after_the_change_reclassifies_it() -> None:
    a = _searching()
    a.heartbeat(mode=F.RTL, armed=True, now_s=20.0)
    assert a.yielded is not None and a.yielded.by == "pilot"
    a.statustext(StatusText(severity=2, text="GCS Failsafe"), now_s=20.3)
    assert a.yielded.by == "failsafe" and a.yielded.autopilot_said == ("GCS Failsafe",)
    assert not a.may_command


def test_an_old_failsafe_text_does_not_excuse_a_pilot() -> None:
    a = _searching()
    a.statustext(StatusText(severity=2, text="Failsafe: geofence, warn"), now_s=10.0)
    y = a.heartbeat(mode=F.HOLD, armed=True, now_s=20.0)
    assert y is not None and y.by == "pilot"
    a.statustext(StatusText(severity=6, text="Takeoff detected"), now_s=20.1)
    assert a.yielded is not None and a.yielded.by == "pilot"


@pytest.mark.parametrize("state,name", [(5, "CRITICAL"), (6, "EMERGENCY"),
                                        (8, "FLIGHT_TERMINATION")])
def test_a_critical_heartbeat_is_a_failsafe(state: int, name: str) -> None:
    a = _searching()
    y = a.heartbeat(mode=F.LAND, armed=True, now_s=20.0, system_status=state)
    assert y is not None and y.by == "failsafe" and f"MAV_STATE_{name}" in y.reason


def test_a_mode_change_after_the_agents_own_stall_is_the_autopilots() -> None:
    a = _searching()
    a.stream_stopped("stall: decision loop silent for 2.5 s (> 1.0 s)")
    y = a.heartbeat(mode=F.HOLD, armed=True, now_s=20.0)
    assert y is not None and y.by == "failsafe" and "stall" in y.reason


@pytest.mark.parametrize("text", ["Failsafe: offboard_loss, hold", "GCS Failsafe",
                                  "Failsafe activated: switching to Hold", "Fence Breached",
                                  "Geofence violation", "Connection to mission computer lost",
                                  "Battery Failsafe", "Crash: Disarming"])
def test_failsafe_words_are_recognised(text: str) -> None:
    assert is_failsafe_text(text)


@pytest.mark.parametrize("text", ["Takeoff detected", "Landing at current position",
                                  "Armed by external command", "Offboard denied: no setpoints"])
def test_ordinary_words_are_not_failsafes(text: str) -> None:
    assert not is_failsafe_text(text)


def test_yield_rejects_an_unknown_taker() -> None:
    with pytest.raises(ValueError):
        Yield(by="martians", reason="", pending="", autopilot_said=(), at_s=0.0)  # type: ignore[arg-type]


# -- STATUSTEXT chunks (issue 12.6) ------------------------------------------------------------

def _chunks(text: str, text_id: int) -> list[tuple[bytes, int]]:
    raw = text.encode()
    parts = [raw[i:i + 50] for i in range(0, len(raw), 50)] or [b""]
    if len(parts[-1]) == 50:
        parts.append(b"")
    return [(p.ljust(50, b"\0"), seq) for seq, p in enumerate(parts)]


def test_px4_chunks_are_joined_and_padding_stripped() -> None:
    long = ("Arming denied: Resolve system health failures first, then check the "
            "preflight checklist in QGroundControl")
    j = StatusTextJoiner()
    out: list[StatusText] = []
    for raw, seq in _chunks(long, 7):
        out += j.feed(source=(1, 1), severity=2, text=raw, text_id=7, chunk_seq=seq)
    assert [s.text for s in out] == [long]
    (single,) = j.feed(source=(1, 1), severity=4, text=b"Takeoff detected".ljust(50, b"\0"))
    assert single.text == "Takeoff detected" and single.severity == 4


def test_an_exactly_50_character_chunk_waits_for_the_rest() -> None:
    j = StatusTextJoiner()
    assert j.feed(source=(1, 1), severity=2, text="x" * 50, text_id=3, chunk_seq=0) == []
    (st,) = j.feed(source=(1, 1), severity=2, text="tail", text_id=3, chunk_seq=1)
    assert st.text == "x" * 50 + "tail"


def test_a_lost_chunk_is_marked_and_a_new_id_flushes_the_old() -> None:
    j = StatusTextJoiner()
    assert j.feed(source=(1, 1), severity=2, text="a" * 50, text_id=1, chunk_seq=0) == []
    out = j.feed(source=(1, 1), severity=2, text="b" * 50, text_id=1, chunk_seq=2)
    assert out == []
    out = j.feed(source=(1, 1), severity=3, text="next", text_id=2, chunk_seq=0)
    assert [s.text for s in out] == ["a" * 50 + "…" + "b" * 50, "next"]


def test_duplicated_chunks_and_other_sources_do_not_mix() -> None:
    j = StatusTextJoiner()
    j.feed(source=(1, 1), severity=2, text="a" * 50, text_id=1, chunk_seq=0)
    j.feed(source=(1, 1), severity=2, text="a" * 50, text_id=1, chunk_seq=0)
    j.feed(source=(2, 1), severity=2, text="c" * 50, text_id=1, chunk_seq=0)
    (st,) = j.feed(source=(1, 1), severity=2, text="end", text_id=1, chunk_seq=1)
    assert st.text == "a" * 50 + "end"


def test_many_unfinished_texts_stay_bounded() -> None:
    j = StatusTextJoiner()
    out: list[StatusText] = []
    for i in range(1, 30):
        out += j.feed(source=(1, 1), severity=2, text="z" * 50, text_id=i, chunk_seq=0)
    assert len(out) == 28  # each new id completes the one before


# -- PX4's pre-arm bit (issue 12.2) ------------------------------------------------------------

_HEALTH = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | M.MAV_SYS_STATUS_SENSOR_GPS)


def _sys_status(health: int) -> M.MAVLink_sys_status_message:
    present = _HEALTH  # PX4: PREARM_CHECK never in present
    return M.MAVLink_sys_status_message(present, present, health, 200, 12000, 100, 90, 0, 0,
                                        0, 0, 0, 0)


def test_px4_prearm_is_read_from_health_even_when_not_present() -> None:
    d = TelemetryDecoder("px4")
    d.feed(_sys_status(_HEALTH), 0.0)
    assert not d.ready.sys_status  # pre-arm checks failing: not ready
    d.feed(_sys_status(_HEALTH | M.MAV_SYS_STATUS_PREARM_CHECK), 0.1)
    assert d.ready.sys_status


def test_every_authority_is_its_own_object() -> None:
    a, b = _searching(), _searching()
    a.heartbeat(mode=F.MANUAL, armed=True, now_s=20.0)
    assert a.yielded is not None and b.yielded is None and b.may_command
    assert list(itertools.islice(iter(b.expected or ()), 1)) == [F.OFFBOARD]


# -- what the autopilot does by itself after the agent's own landing (issue 19) -------------

def _landing_to_sample(a: Authority | None = None, *, t: float = 20.0) -> Authority:
    """The agent in OFFBOARD lands on a sample: LAND confirmed, still armed in the air."""
    a = a or _searching()
    a.ground(on_ground=False, now_s=t - 1.0)
    a.doing("landing to sample", (F.LAND,))
    assert a.request_mode(F.LAND)
    a.heartbeat(mode=F.LAND, armed=True, now_s=t)
    a.mode_confirmed(F.LAND)
    a.touchdown_planned()
    assert a.settling and a.yielded is None
    return a


def test_px4s_disarm_by_landing_and_return_to_offboard_end_the_agents_landing() -> None:
    """PX4 SIH as observed: Landing detected, Disarmed by landing, OFFBOARD (the mode the
    agent chose last) while disarmed; the agent then arms again from Hold."""
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=28.0)  # Landing detected
    a.heartbeat(mode=F.LAND, armed=True, now_s=29.0)
    assert a.heartbeat(mode=F.OFFBOARD, armed=False, now_s=30.0) is None
    assert a.yielded is None and not a.settling and a.may_command
    assert a.heartbeat(mode=F.OFFBOARD, armed=False, now_s=31.0) is None
    a.doing("arming")
    assert a.request_mode(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=False, now_s=32.0)
    a.mode_confirmed(F.HOLD)
    a.heartbeat(mode=F.HOLD, armed=True, now_s=33.0)
    a.armed_by_agent()
    a.ground(on_ground=False, now_s=34.0)
    y = a.heartbeat(mode=F.HOLD, armed=False, now_s=40.0)  # a disarm in flight again
    assert y is not None and y.by == "pilot" and y.reason == "vehicle disarmed by someone else"


def test_ardupilots_disarm_in_land_on_touchdown_ends_the_agents_landing() -> None:
    """ArduCopter disarms as it touches down and stays in LAND; its EXTENDED_SYS_STATE may
    say ON_GROUND only after the heartbeat: the disarm waits for it, commanding nothing."""
    a = _landing_to_sample()
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=30.0) is None
    assert a.disarm_unconfirmed and not a.may_command and not a.may_stream and a.settling
    assert a.ground(on_ground=True, now_s=30.2) is None
    assert a.yielded is None and a.may_command and not a.settling
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=31.0) is None and a.yielded is None


@pytest.mark.parametrize("report", ["in the air", "none"])
def test_a_disarm_in_flight_during_the_agents_landing_is_still_someone_elses(
        report: str) -> None:
    a = _landing_to_sample()
    if report == "none":
        a.on_ground = None  # an autopilot that never said where it is
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=30.0) is None
    if report != "none":
        assert a.ground(on_ground=False, now_s=30.5) is None
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=31.0) is None  # within 2 s: waits
    assert not a.may_command
    y = a.heartbeat(mode=F.LAND, armed=False, now_s=32.5)
    where = "in the air" if report != "none" else "before the autopilot reported it on the ground"
    assert y is not None and y.by == "pilot"
    assert y.reason == f"vehicle disarmed {where} by someone else"
    assert y.pending.startswith("landing to sample") and not a.request_mode(F.HOLD)
    # the same for the end action's landing: a kill in the air is not the planned end
    b = _searching()
    b.ground(on_ground=False, now_s=19.0)
    b.doing("end action land", (F.LAND,))
    b.landing_planned()
    assert b.request_mode(F.LAND)
    b.heartbeat(mode=F.LAND, armed=True, now_s=20.0)
    b.mode_confirmed(F.LAND)
    assert b.heartbeat(mode=F.LAND, armed=False, now_s=21.0) is None and b.disarm_unconfirmed
    y = b.ground(on_ground=False, now_s=23.5)
    assert y is not None and y.reason == "vehicle disarmed in the air by someone else"


def test_a_stale_ground_report_does_not_confirm_a_disarm() -> None:
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=21.0)  # then the reports stop
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=30.0) is None and a.disarm_unconfirmed


@pytest.mark.parametrize("mode", [F.MANUAL, F.RTL, F.HOLD, F.OTHER])
def test_a_mode_the_agent_did_not_choose_with_the_disarm_is_someone_elses(
        mode: FlightMode) -> None:
    """PX4 returns to the last mode the agent chose (OFFBOARD here), never to RTL; HOLD was
    chosen before OFFBOARD, so it is not where PX4 goes back to either."""
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=28.0)
    y = a.heartbeat(mode=mode, armed=False, now_s=30.0)
    assert y is not None and y.by == "pilot" and f"changed to {mode.value}" in y.reason


def test_on_the_ground_after_the_disarm_a_mode_change_is_someone_elses() -> None:
    a = _landing_to_sample()
    a.ground(on_ground=True, now_s=28.0)
    assert a.heartbeat(mode=F.OFFBOARD, armed=False, now_s=30.0) is None
    y = a.heartbeat(mode=F.MANUAL, armed=False, now_s=35.0)  # a person picks Position
    assert y is not None and y.by == "pilot" and "landing to sample" in y.pending


def test_while_landing_to_sample_a_foreign_mode_in_the_air_is_someone_elses() -> None:
    a = _landing_to_sample()
    y = a.heartbeat(mode=F.HOLD, armed=True, now_s=25.0)  # a ground station's Hold
    assert y is not None and y.by == "pilot" and not a.settling


def test_a_failsafe_text_with_the_disarm_in_the_air_is_the_autopilots() -> None:
    a = _landing_to_sample()
    a.statustext(StatusText(severity=2, text="Crash: Disarming"), now_s=30.0)
    assert a.heartbeat(mode=F.LAND, armed=False, now_s=30.0, system_status=6) is None
    y = a.ground(on_ground=False, now_s=32.5)
    assert y is not None and y.by == "failsafe" and y.exit_code == 3
    assert "MAV_STATE_EMERGENCY" in y.reason
