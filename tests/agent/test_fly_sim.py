"""``uav-soil fly --sim`` end to end against sim-vehicle: it finds soil on fixed seeds and the
found point lies in soil of the simulator's world; artefacts are complete; nothing is left
running; --dry-run flies nothing; ArduPilot flavour; 20 % packet loss; north-east at two yaws
through the simulated camera."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from pymavlink import mavutil

from tests.agent.conftest import MISSIONS, PY, pid_alive, run_fly

PAPER = MISSIONS / "paper-high-visibility.toml"


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _events(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("seed", [1, 5, 6, 7])
def test_fly_sim_finds_soil_inside_a_soil_region(tmp_path: Path, seed: int) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--seed", str(seed), "--out", str(out), "--speedup", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["status"] == "found" and s["exit_code"] == 0
    assert s["sim"]["world_matches"] is True  # the recomputed world is the simulator's
    assert s["sim"]["found_in_soil"] is True
    assert s["sim"]["soil_fraction_true"] > 0.9
    assert s["soil_fraction_end"] > 0.95 and s["level_end"] == 0
    f = s["found"]
    assert {"north_m", "east_m", "lat_deg", "lon_deg"} <= set(f)
    assert abs(f["north_m"]) <= 49.0 and abs(f["east_m"]) <= 49.0
    assert s["steps"] >= 1 and s["distance_m"] > 0 and s["duration_vehicle_s"] > 0
    assert not pid_alive(s["sim"]["pid"])  # the simulator child is gone
    counters = s["sim"]["final"]["counters"]  # the simulator's own view of the flight
    assert counters["setpoints_accepted"] > 0
    assert counters["setpoints_rejected"] == 0  # never NaN, never outside its fence
    assert counters["failsafes"] == []
    assert s["sim"]["final"]["mode"] == "HOLD"  # the hover end action
    assert "found" in r.stdout and "IS in soil" in r.stdout


def test_artefacts_are_complete_and_the_tlog_is_readable(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--seed", "6", "--out", str(out), "--speedup", "25")
    assert r.returncode == 0, r.stderr
    for name in ("summary.json", "track.csv", "events.jsonl", "flight.tlog", "trajectory.png"):
        assert (out / name).stat().st_size > 0, name
    with (out / "track.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) > 3 and {"north_m", "east_m", "height_m", "lat_deg"} <= set(rows[0])
    kinds = [e["event"] for e in _events(out)]
    for k in ("start", "connected", "ready", "armed", "takeoff", "step", "end_action", "end"):
        assert k in kinds, k
    assert cv2.imread(str(out / "trajectory.png")) is not None
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    types: set[str] = set()
    for _ in range(200_000):
        m = log.recv_match()
        if m is None:
            break
        types.add(m.get_type())
    assert {"HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "COMMAND_ACK",
            "CAMERA_IMAGE_CAPTURED", "GLOBAL_POSITION_INT"} <= types
    dump = subprocess.run([PY, str(Path(PY).parent / "mavlogdump.py"), "--types", "HEARTBEAT",
                           str(out / "flight.tlog")], capture_output=True, text=True,
                          timeout=60)
    assert dump.returncode == 0 and "HEARTBEAT" in dump.stdout


def test_dry_run_flies_nothing(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        port = sock.getsockname()[1]
        out = tmp_path / "run"
        r = run_fly("--dry-run", "--connect", f"udpout://127.0.0.1:{port}", "--out", str(out))
        assert r.returncode == 0, r.stderr
        for word in ("area", "altitudes", "footprint", "spacing", "pattern", "worst case",
                     "endurance"):
            assert word in r.stdout
        assert not out.exists()
        with pytest.raises(TimeoutError):
            sock.recvfrom(4096)  # not one packet was sent to the "vehicle"
    r = run_fly("--dry-run", "--json", "--mission", str(MISSIONS / "field-survey.toml"))
    plan = json.loads(r.stdout)
    assert plan["fits_endurance"] is True and plan["altitude_m"]["h_min"] == 8.0


def test_ardupilot_flavour_flies_guided(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--autopilot", "ardupilot", "--seed", "5", "--out", str(out),
                "--speedup", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["autopilot"] == "ardupilot" and s["sim"]["found_in_soil"] is True
    ev = _events(out)
    assert any(e["event"] == "mode_set" and e["mode"] == "offboard" for e in ev)  # GUIDED


def test_twenty_percent_packet_loss_still_completes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_fly("--sim", "--loss", "0.2", "--seed", "4", "--out", str(out), "--speedup", "20")
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["sim"]["found_in_soil"] is True
    # the loss was real: the simulator dropped ~20 % of its datagrams both ways (~55 of ~280
    # here); whether a command needed a retry depends on which ones, so that is not asserted
    assert s["sim"]["final"]["packets_dropped"] > 20


def _ne_mission(tmp_path: Path, yaw: float) -> Path:
    mask = np.zeros((600, 600), np.uint8)
    # a blob centred 4 m north and 4 m east of home (0.1 m/px, home = pixel (300, 300))
    cv2.circle(mask, (340, 260), 30, 255, -1)
    cv2.imwrite(str(tmp_path / "ne.png"), mask)
    text = PAPER.read_text()
    text = text.replace("north_min_m = -50.0", "north_min_m = -29.0").replace(
        "north_max_m = 50.0", "north_max_m = 29.0").replace(
        "east_min_m = -50.0", "east_min_m = -29.0").replace("east_max_m = 50.0",
                                                            "east_max_m = 29.0")
    text = text.replace("yaw_deg = 0.0", f"yaw_deg = {yaw}").replace(
        "size_px = 1000", "size_px = 600\nmap = \"ne.png\"")
    p = tmp_path / f"ne-{int(yaw)}.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("yaw", [0.0, 90.0])
def test_blob_north_east_of_home_first_step_is_north_east(tmp_path: Path, yaw: float) -> None:
    mission = _ne_mission(tmp_path, yaw)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission), "--out", str(out), "--speedup", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    steps = [e for e in _events(out) if e["event"] == "step"]
    first = steps[0]
    assert first["capture"]["yaw_deg"] == pytest.approx(yaw, abs=2.0)
    assert first["reason"] == "centroid"
    assert first["setpoint"]["north_m"] > 1.0 and first["setpoint"]["east_m"] > 1.0
    s = _summary(out)
    assert s["found"]["north_m"] > 2.0 and s["found"]["east_m"] > 2.0
    assert s["sim"]["found_in_soil"] is True


def test_make_fly_default_runs_from_the_repo(tmp_path: Path) -> None:
    """`make fly` is `uav-soil fly --sim` on defaults: the default mission resolves."""
    r = subprocess.run([PY, "-m", "uav_soil.cli", "fly", "--dry-run"], capture_output=True,
                       text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0 and "paper-high-visibility" in r.stdout


def test_sitl_setup_with_a_follower_camera(tmp_path: Path) -> None:
    """The documented SITL setup: an autopilot without a camera, `sim-vehicle camera
    --follow` beside it, and the agent on --connect; both talk to the agent's one port."""
    from tests.agent.conftest import free_udp_port

    agent_port, follow_port = free_udp_port(), free_udp_port()
    procs = [
        subprocess.Popen([PY, "-m", "sim_vehicle", "--no-camera", "--bind", "127.0.0.1:0",
                          "--out", f"udp:127.0.0.1:{agent_port}",
                          "--out", f"udp:127.0.0.1:{follow_port}", "--seed", "6",
                          "--speedup", "10"], stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True),
        subprocess.Popen([PY, "-m", "sim_vehicle", "camera", "--follow",
                          f"udpin:127.0.0.1:{follow_port}", "--out",
                          f"udp:127.0.0.1:{agent_port}", "--seed", "6"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         stdin=subprocess.DEVNULL, text=True),
    ]
    try:
        for p in procs:
            assert p.stdout is not None
            assert json.loads(p.stdout.readline())["event"] == "ready"
        out = tmp_path / "run"
        r = run_fly("--connect", f"udpin://127.0.0.1:{agent_port}", "--allow-arm", "--out",
                    str(out), timeout=90)
        assert r.returncode == 0, r.stdout + r.stderr
        s = _summary(out)
        assert s["status"] == "found" and s["camera"]["captures"] == s["steps"]
        assert "sim" not in s  # not started by the agent: no world to judge against
        assert cv2.imread(str(out / "trajectory.png")) is not None  # footprints only
    finally:
        for p in procs:
            p.send_signal(2)
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate(timeout=5)


def test_land_to_sample_waits_until_down(tmp_path: Path) -> None:
    mission = tmp_path / "land.toml"
    mission.write_text(PAPER.read_text().replace('action = "hover"', 'action = "land"'))
    out = tmp_path / "run"
    r = run_fly("--sim", "--seed", "6", "--mission", str(mission), "--out", str(out),
                "--speedup", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["landed"] is True
    kinds = [e["event"] for e in _events(out)]
    assert kinds.index("landed") > kinds.index("end_action")
