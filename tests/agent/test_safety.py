"""Safety on the agent's side, against sim-vehicle with a pymavlink ground station beside the
agent: killing the agent lets the simulator's offboard-loss failsafe take over; a mode change
from the ground station makes the agent yield (exit 4, no setpoint after it); link loss ends
with exit 3; Ctrl-C holds then returns (exit 130); a vehicle it did not start is not armed
without --allow-arm."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.agent.conftest import MISSIONS, PY, fly_cmd, free_udp_port, run_fly

PAPER = MISSIONS / "paper-high-visibility.toml"
PX4_OFFBOARD = 6 << 16
PX4_HOLD = (4 << 16) | (3 << 24)


class Sim:
    """sim-vehicle sending to the agent's port and to a ground-station port."""

    def __init__(self, seed: int, speedup: float, autopilot: str = "px4",
                 extra: tuple[str, ...] = ()) -> None:
        self.agent_port = free_udp_port()
        self.gcs_port = free_udp_port()
        self.proc = subprocess.Popen(
            [PY, "-m", "sim_vehicle", "--bind", "127.0.0.1:0", "--seed", str(seed),
             "--autopilot", autopilot,
             "--speedup", str(speedup), "--out", f"udp:127.0.0.1:{self.agent_port}",
             "--out", f"udp:127.0.0.1:{self.gcs_port}", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
            text=True)
        assert self.proc.stdout is not None
        ready = json.loads(self.proc.stdout.readline())
        assert ready["event"] == "ready"
        self.gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.gcs_port}",
                                              source_system=250, source_component=190)

    def heartbeat(self, timeout: float = 3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                return m
        return None

    def latest_heartbeat(self, window: float = 1.5):
        """The newest autopilot heartbeat after draining what queued up meanwhile."""
        last = None
        end = time.monotonic() + window
        while time.monotonic() < end:
            m = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                last = m
        return last

    def wait_mode(self, pred, timeout: float):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hb = self.heartbeat(1.0)
            if hb is not None and pred(hb):
                return hb
        return None

    def set_mode(self, main: int, sub: int) -> None:
        self.gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                       1 | 128, main, sub, 0, 0, 0, 0)

    def stop(self) -> dict:
        final: dict = {}
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)
            try:
                out, _ = self.proc.communicate(timeout=10)
                for ln in out.splitlines():
                    with contextlib.suppress(ValueError):
                        rec = json.loads(ln)
                        if rec.get("event") == "stopped":
                            final = rec
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate(timeout=5)
        self.gcs.close()
        return final


@contextlib.contextmanager
def sim(seed: int = 3, speedup: float = 10.0, autopilot: str = "px4",
        extra: tuple[str, ...] = ()) -> Iterator[Sim]:
    s = Sim(seed, speedup, autopilot, extra)
    try:
        yield s
    finally:
        s.stop()


def _agent(s: Sim, out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        fly_cmd("--connect", f"udpin://127.0.0.1:{s.agent_port}", "--allow-arm", "--out",
                str(out), *extra),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)


def _in_offboard(hb) -> bool:
    return (hb.custom_mode & 0xFF0000) == PX4_OFFBOARD


def _wait_exit(p: subprocess.Popen[str], timeout: float) -> int:
    try:
        p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate(timeout=5)
        pytest.fail("the agent did not exit in time")
    return int(p.returncode)


def _events(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]


def test_killing_the_agent_lets_the_simulator_failsafe_take_over(tmp_path: Path) -> None:
    with sim(seed=3) as s:
        agent = _agent(s, tmp_path / "run")
        try:
            assert s.wait_mode(_in_offboard, 30) is not None, "never reached OFFBOARD"
            time.sleep(1.0)  # mid-search
            agent.send_signal(signal.SIGKILL)
            agent.communicate(timeout=10)
            hb = s.wait_mode(lambda h: not _in_offboard(h), 15)
            assert hb is not None, "the vehicle stayed in OFFBOARD after the agent died"
            assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        finally:
            if agent.poll() is None:
                agent.kill()
                agent.communicate(timeout=5)
        final = s.stop()
    assert "offboard_loss" in final["vehicles"][0]["counters"]["failsafes"]


def test_mode_change_from_a_ground_station_makes_the_agent_yield(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(seed=3) as s:
        agent = _agent(s, out)
        try:
            assert s.wait_mode(_in_offboard, 30) is not None
            time.sleep(1.0)
            s.set_mode(4, 3)  # AUTO.LOITER (Hold), as QGroundControl would
            code = _wait_exit(agent, 20)
        finally:
            if agent.poll() is None:
                agent.kill()
                agent.communicate(timeout=5)
        hb = s.latest_heartbeat()
        assert hb is not None and hb.custom_mode == PX4_HOLD  # the agent did not fight back
    assert code == 4
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "pilot_override"
    ev = _events(out)
    assert any(e["event"] == "override" for e in ev)
    assert any(e["event"] == "stream_stopped" and "override" in e["reason"] for e in ev)
    # In the agent's own .tlog: no setpoint left the agent after the first heartbeat
    # reporting HOLD arrived.
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    t_hold = None
    last_sp = None
    seen_offboard = False
    for _ in range(500_000):
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            seen_offboard = seen_offboard or (m.custom_mode & 0xFF0000) == PX4_OFFBOARD
            if seen_offboard and m.custom_mode == PX4_HOLD and t_hold is None:
                t_hold = m._timestamp  # the ground station's HOLD
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.get_srcSystem() == 255:
            last_sp = m._timestamp
    assert t_hold is not None and last_sp is not None
    # The heartbeat is logged before its listeners run, and the listener stops the stream
    # synchronously: no setpoint can carry a later timestamp (the spec allows 1 s).
    assert last_sp <= t_hold


def test_link_loss_ends_with_exit_3(tmp_path: Path) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(PAPER.read_text().replace("heartbeat_timeout_s = 3.0",
                                                 "heartbeat_timeout_s = 1.0").replace(
        "link_loss_wait_s = 10.0", "link_loss_wait_s = 1.0"))
    out = tmp_path / "run"
    with sim(seed=3) as s:
        agent = _agent(s, out, "--mission", str(mission))
        try:
            assert s.wait_mode(_in_offboard, 30) is not None
            time.sleep(0.5)
            os.kill(s.proc.pid, signal.SIGSTOP)  # the vehicle falls silent
            code = _wait_exit(agent, 20)
        finally:
            os.kill(s.proc.pid, signal.SIGCONT)
            if agent.poll() is None:
                agent.kill()
                agent.communicate(timeout=5)
    assert code == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "link_lost"
    kinds = [e["event"] for e in _events(out)]
    assert "link_lost" in kinds


def test_ctrl_c_holds_then_returns(tmp_path: Path) -> None:
    out = tmp_path / "run"
    agent = subprocess.Popen(fly_cmd("--sim", "--seed", "3", "--speedup", "10", "--out",
                                     str(out)),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             stdin=subprocess.DEVNULL, text=True)
    try:
        for _ in range(300):
            ev = out / "events.jsonl"
            if ev.exists() and '"event": "step"' in ev.read_text():
                break
            time.sleep(0.1)
        else:
            pytest.fail("no search step within 30 s")
        agent.send_signal(signal.SIGINT)
        code = _wait_exit(agent, 30)
    finally:
        if agent.poll() is None:
            agent.kill()
            agent.communicate(timeout=5)
    assert code == 130
    ev = _events(out)
    modes = [e["mode"] for e in ev if e["event"] == "mode_set"]
    assert modes[-2:] == ["hold", "rtl"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    with contextlib.suppress(ProcessLookupError):
        os.kill(summary["sim"]["pid"], 0)
        pytest.fail("the simulator child outlived the agent")


def test_a_vehicle_the_agent_did_not_start_is_not_armed_without_allow_arm(tmp_path: Path
                                                                          ) -> None:
    with sim(seed=3) as s:
        r = run_fly("--connect", f"udpin://127.0.0.1:{s.agent_port}", "--out",
                    str(tmp_path / "run"), timeout=60)
        hb = s.latest_heartbeat()
    assert r.returncode == 2 and "--allow-arm" in r.stderr
    assert hb is not None and not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_no_camera_is_a_vehicle_error_before_arming(tmp_path: Path) -> None:
    agent_port = free_udp_port()
    proc = subprocess.Popen([PY, "-m", "sim_vehicle", "--no-camera", "--bind", "127.0.0.1:0",
                             "--out", f"udp:127.0.0.1:{agent_port}", "--speedup", "10"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None and json.loads(proc.stdout.readline())["event"] == "ready"
        mission = tmp_path / "m.toml"
        mission.write_text(PAPER.read_text().replace("link_loss_wait_s = 10.0",
                                                     "link_loss_wait_s = 10.0\n"
                                                     "connect_timeout_s = 3.0"))
        r = run_fly("--connect", f"udpin://127.0.0.1:{agent_port}", "--allow-arm",
                    "--mission", str(mission), "--out", str(tmp_path / "run"), timeout=60)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    assert r.returncode == 3 and "no camera heartbeat" in r.stdout
    final = json.loads(out.strip().splitlines()[-1])
    assert final["vehicles"][0]["armed"] is False


def test_camera_lost_mid_flight_returns_home_and_exits_3(tmp_path: Path) -> None:
    """A vehicle error while the link still answers: the agent commands RTL itself."""
    agent_port, follow_port, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
    sitl = subprocess.Popen([PY, "-m", "sim_vehicle", "--no-camera", "--bind", "127.0.0.1:0",
                             "--out", f"udp:127.0.0.1:{agent_port}",
                             "--out", f"udp:127.0.0.1:{follow_port}",
                             "--out", f"udp:127.0.0.1:{gcs_port}", "--seed", "3",
                             "--speedup", "10"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
    cam = subprocess.Popen([PY, "-m", "sim_vehicle", "camera", "--follow",
                            f"udpin:127.0.0.1:{follow_port}", "--out",
                            f"udp:127.0.0.1:{agent_port}", "--seed", "3"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           stdin=subprocess.DEVNULL, text=True)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250)
    out = tmp_path / "run"
    agent = None
    try:
        for p in (sitl, cam):
            assert p.stdout is not None and json.loads(p.stdout.readline())["event"] == "ready"
        agent = subprocess.Popen(
            fly_cmd("--connect", f"udpin://127.0.0.1:{agent_port}", "--allow-arm",
                    "--command-timeout", "0.1", "--out", str(out)),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        for _ in range(300):
            ev = out / "events.jsonl"
            if ev.exists() and ev.read_text().count('"event": "step"') >= 3:
                break
            time.sleep(0.1)
        else:
            pytest.fail("no search steps")
        cam.kill()  # the camera dies
        cam.communicate(timeout=5)
        # Watch while the agent ends: the vehicle returns and lands fast at 10x, and PX4
        # leaves RTL for the user's last mode once disarmed.
        rtl = None
        end = time.monotonic() + 40
        while time.monotonic() < end and (rtl is None or agent.poll() is None):
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if (m is not None and m.get_srcComponent() == 1
                    and m.custom_mode == (4 << 16) | (5 << 24)):
                rtl = m
        code = _wait_exit(agent, 5)
    finally:
        for p in (agent, cam, sitl):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.communicate(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.communicate(timeout=5)
        gcs.close()
    assert code == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "vehicle_error" and "capture" in summary["error"]
    assert rtl is not None  # the vehicle was sent home, not left to a failsafe


def test_ardupilot_mode_change_to_loiter_makes_the_agent_yield(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(seed=3, autopilot="ardupilot") as s:
        agent = _agent(s, out)
        try:
            guided = s.wait_mode(lambda h: h.custom_mode == 4 and bool(
                h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED), 40)
            assert guided is not None, "never armed in GUIDED"
            for _ in range(200):  # until the search has started
                ev = out / "events.jsonl"
                if ev.exists() and '"event": "step"' in ev.read_text():
                    break
                time.sleep(0.1)
            s.gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 5,
                                        0, 0, 0, 0, 0)  # LOITER
            code = _wait_exit(agent, 20)
        finally:
            if agent.poll() is None:
                agent.kill()
                agent.communicate(timeout=5)
        hb = s.latest_heartbeat()
    assert code == 4
    assert hb is not None and hb.custom_mode == 5
    assert json.loads((out / "summary.json").read_text())["status"] == "pilot_override"


def test_taking_over_an_airborne_vehicle_needs_allow_arm(tmp_path: Path) -> None:
    px4_rtl = (4 << 16) | (5 << 24)
    with sim(seed=6) as s:
        first = _agent(s, tmp_path / "first")
        try:
            assert s.wait_mode(_in_offboard, 30) is not None
            time.sleep(1.0)
            first.send_signal(signal.SIGKILL)
            first.communicate(timeout=10)
        finally:
            if first.poll() is None:
                first.kill()
                first.communicate(timeout=5)
        # the failsafe returns the vehicle; the ground station holds it in the air
        assert s.wait_mode(lambda h: h.custom_mode == px4_rtl, 15) is not None
        s.set_mode(4, 3)
        assert s.wait_mode(lambda h: h.custom_mode == PX4_HOLD, 5) is not None
        r = run_fly("--connect", f"udpin://127.0.0.1:{s.agent_port}", "--out",
                    str(tmp_path / "refused"), timeout=60)
        assert r.returncode == 2 and "take control of an airborne vehicle" in r.stderr
        hb = s.latest_heartbeat()
        assert hb is not None and not _in_offboard(hb)  # left to its failsafe
        second = _agent(s, tmp_path / "second")  # with --allow-arm
        code = _wait_exit(second, 60)
    assert code == 0
    kinds = [e["event"] for e in _events(tmp_path / "second")]
    assert "already_airborne" in kinds and "armed" not in kinds


def _wait_steps(out: Path, n: int = 1, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        ev = out / "events.jsonl"
        if ev.exists() and ev.read_text().count('"event": "step"') >= n:
            return
        time.sleep(0.1)
    pytest.fail(f"no {n} search steps within {timeout_s:.0f} s")


def _setpoints_after(tlog: Path, custom_mode: int) -> int:
    """Setpoints and commands the agent logged after the first autopilot heartbeat reporting
    ``custom_mode`` (after OFFBOARD was seen)."""
    log = mavutil.mavlink_connection(str(tlog))
    seen_offboard = seen = False
    after = 0
    for _ in range(500_000):
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            seen_offboard = seen_offboard or (m.custom_mode & 0xFF0000) == PX4_OFFBOARD
            seen = seen or (seen_offboard and m.custom_mode == custom_mode)
        elif seen and m.get_srcSystem() == 255 and m.get_type() in (
                "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"):
            if m.get_type() == "COMMAND_LONG" and m.command not in (
                    mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF,
                    mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM):
                continue
            after += 1
    assert seen, "the heartbeat is not in the tlog"
    return after


def test_an_autopilot_failsafe_is_not_a_pilot(tmp_path: Path) -> None:
    """Issue 7.2: the simulator's battery failsafe ("Failsafe: battery_low, rtl", then RTL)
    was reported as pilot_override by someone else, exit 4."""
    out = tmp_path / "run"
    px4_rtl = (4 << 16) | (5 << 24)
    with sim(seed=3, extra=("--param", "SIM_BAT_DRAIN=0.03")) as s:
        agent = _agent(s, out)
        try:
            code = _wait_exit(agent, 90)
        finally:
            if agent.poll() is None:
                agent.kill()
                agent.communicate(timeout=5)
        final = s.stop()
    summary = json.loads((out / "summary.json").read_text())
    assert "battery_low" in final["vehicles"][0]["counters"]["failsafes"]
    assert code == 3, summary
    assert summary["status"] == "vehicle_failsafe"
    assert "battery_low" in summary["error"] and "by the autopilot" in summary["error"]
    assert summary["yielded"]["to"] == "failsafe"
    assert _setpoints_after(out / "flight.tlog", px4_rtl) == 0


def _fly_sim_in_a_terminal(out: Path, *extra: str) -> subprocess.Popen[str]:
    """The agent as a shell starts a job: leader of its own process group, so a terminal's
    Ctrl-C (SIGINT to the foreground group) can be imitated with killpg."""
    return subprocess.Popen(fly_cmd("--sim", "--seed", "3", "--speedup", "10", "--out",
                                    str(out), *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)


def _ctrl_c_in_terminal(agent: subprocess.Popen[str], timeout_s: float) -> tuple[str, str]:
    """SIGINT to the agent's whole process group, as a terminal's Ctrl-C; its output."""
    os.killpg(agent.pid, signal.SIGINT)
    try:
        return agent.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(agent.pid, signal.SIGKILL)
        agent.communicate(timeout=5)
        pytest.fail("the agent did not exit in time")


def _sim_pid(out: Path) -> int:
    for e in _events(out):
        if e["event"] == "sim_started":
            return int(e["pid"])
    pytest.fail("no sim_started event")


def test_a_terminal_ctrl_c_reaches_only_the_agent(tmp_path: Path) -> None:
    """Issue 7.9: a real Ctrl-C also reached the simulator child, which stopped first; HOLD
    and RTL then failed and the simulator stayed armed in OFFBOARD."""
    out = tmp_path / "run"
    agent = _fly_sim_in_a_terminal(out)
    try:
        _wait_steps(out)
        _, err = _ctrl_c_in_terminal(agent, 60)
    finally:
        if agent.poll() is None:
            os.killpg(agent.pid, signal.SIGKILL)
            agent.communicate(timeout=5)
    assert agent.returncode == 130, err
    ev = _events(out)
    assert [e["mode"] for e in ev if e["event"] == "mode_set"][-2:] == ["hold", "rtl"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["end_action_failed"] is None
    assert summary["sim"]["final"]["mode"] == "RTL"  # stopped after the end actions


def test_a_failed_end_action_is_reported_on_screen_and_in_the_summary(tmp_path: Path) -> None:
    out = tmp_path / "run"
    agent = _fly_sim_in_a_terminal(out)
    sim_pid = None
    try:
        _wait_steps(out)
        sim_pid = _sim_pid(out)
        os.kill(sim_pid, signal.SIGSTOP)  # the vehicle stops answering
        stdout, err = _ctrl_c_in_terminal(agent, 90)
    finally:
        if sim_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(sim_pid, signal.SIGCONT)
        if agent.poll() is None:
            os.killpg(agent.pid, signal.SIGKILL)
            agent.communicate(timeout=5)
    assert agent.returncode == 130
    summary = json.loads((out / "summary.json").read_text())
    failed = summary["end_action_failed"]
    assert failed and failed[0].startswith("hold:") and any(f.startswith("rtl:") for f in failed)
    assert "end action failed: hold:" in err
    assert "END ACTION   FAILED: hold:" in stdout


def test_a_mission_area_larger_than_the_simulated_world_is_refused(tmp_path: Path) -> None:
    """Issue 7.2: a soil map smaller than the mission area made the simulator refuse the
    out-of-fence setpoints until its failsafe took over; now it is bad input before take-off."""
    mission = tmp_path / "m.toml"
    text = PAPER.read_text()
    assert "size_px = 1000" in text
    mission.write_text(text.replace("size_px = 1000", "size_px = 600"))
    out = tmp_path / "run"
    r = run_fly("--sim", "--seed", "3", "--mission", str(mission), "--out", str(out),
                timeout=60)
    assert r.returncode == 2, r.stderr
    assert "does not fit the simulated world" in r.stderr
    assert not (out / "flight.tlog").exists() or all(
        e["event"] != "armed" for e in _events(out))


def test_sysid_selects_the_autopilot(tmp_path: Path) -> None:
    """Issue 7.11: only the vehicle you mean; the default (first heard) is logged and shown."""
    mission = tmp_path / "m.toml"
    mission.write_text(PAPER.read_text().replace("link_loss_wait_s = 10.0",
                                                 "link_loss_wait_s = 10.0\n"
                                                 "connect_timeout_s = 3.0"))
    with sim(seed=3) as s:
        r = run_fly("--connect", f"udpin://127.0.0.1:{s.agent_port}", "--sysid", "7",
                    "--mission", str(mission), "--out", str(tmp_path / "other"), timeout=60)
        assert r.returncode == 3
        assert "no sysid 7 heartbeat" in r.stdout and "heard sysid 1" in r.stdout
        r = run_fly("--connect", f"udpin://127.0.0.1:{s.agent_port}", "--mission",
                    str(mission), "--out", str(tmp_path / "first"), timeout=60)
    assert r.returncode == 2 and "--allow-arm" in r.stderr  # connected, then refused to arm
    ev = _events(tmp_path / "first")
    assert any(e["event"] == "connected" and e["sysid"] == 1 and e["selected"] == "first heard"
               for e in ev)
    r = run_fly("--dry-run", "--sysid", "300", timeout=60)
    assert r.returncode == 2 and "--sysid" in r.stderr
