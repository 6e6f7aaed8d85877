"""``--gcs URL`` (issue 9.3): the simulator also talks to ground stations, which can watch and
take over; ``uav-soil fly --sim --gcs URL`` passes it through and reports the takeover."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from sim_vehicle.mav import mavlink as M
from tests.sim_vehicle.helpers import REPO, Gcs, free_udp_port, sim_process

PX4_OFFBOARD, PX4_AUTO, PX4_LOITER = 6, 4, 3


def test_every_vehicle_talks_to_the_gcs_port_unshifted() -> None:
    port = free_udp_port()
    gcs = Gcs(port)
    try:
        with sim_process(["--bind", "127.0.0.1:0", "--out", f"udp:127.0.0.1:{free_udp_port()}",
                          "--count", "2", "--gcs", f"udp:127.0.0.1:{port}", "--speedup", "5",
                          "--map-size", "400"]) as sp:
            assert [v["out"][-1] for v in sp.ready["vehicles"]] == [f"127.0.0.1:{port}"] * 2
            seen: set[int] = set()
            end = time.monotonic() + 10.0
            while len(seen) < 2 and time.monotonic() < end:
                hb = gcs.recv("HEARTBEAT", 1.0, src_comp=1)
                if hb is not None:
                    seen.add(hb.get_srcSystem())
            assert seen == {1, 2}
            # The station commands vehicle 2 at the address its packets come from (arming is
            # refused until its position estimate is good: retried, bounded).
            host, port2 = sp.ready["vehicles"][1]["bind"].rsplit(":", 1)
            arm = gcs.conn.mav.command_long_encode(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                   1, 0, 0, 0, 0, 0, 0)
            result = None
            for _ in range(40):
                time.sleep(0.2)
                gcs.drain()  # two vehicles' telemetry queue up faster than this test reads
                gcs.conn.port.sendto(arm.pack(gcs.conn.mav), (host, int(port2)))
                ack = gcs.recv("COMMAND_ACK", 0.4, cond=lambda m: m.get_srcSystem() == 2)
                result = None if ack is None else ack.result
                if result == M.MAV_RESULT_ACCEPTED:
                    break
            assert result == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


def test_gcs_flag_rejects_a_listening_url_with_one_line() -> None:
    r = subprocess.run([sys.executable, "-m", "sim_vehicle", "--gcs", "udpin:127.0.0.1:14550"],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "--gcs" in json.loads(err[0])["error"]
    assert "Traceback" not in r.stderr


def test_fly_rejects_a_bad_gcs_url_before_starting_anything(tmp_path: Path) -> None:
    for url in ("udpin:127.0.0.1:14550", "udp:127.0.0.1", "tcp:127.0.0.1:5760"):
        r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--gcs", url,
                            "--out", str(tmp_path / "run")], capture_output=True, text=True,
                           timeout=60, cwd=REPO, stdin=subprocess.DEVNULL)
        assert r.returncode == 2, r.stdout + r.stderr
        assert "--gcs" in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_a_ground_station_takes_over_a_simulated_flight(tmp_path: Path) -> None:
    port = free_udp_port()
    gcs = Gcs(port)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--seed", "1", "--speedup", "5",
         "--out", str(out), "--gcs", f"udp:127.0.0.1:{port}"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        stdin=subprocess.DEVNULL)
    try:
        # The station sees the vehicle, waits until the agent flies it in OFFBOARD, and
        # switches it to Hold as a pilot would from QGroundControl.
        offboard = gcs.recv("HEARTBEAT", 60.0, src_comp=1, cond=lambda h: (
            (h.custom_mode >> 16) & 0xFF) == PX4_OFFBOARD and bool(
            h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
        assert offboard is not None, "the station never saw the agent's OFFBOARD flight"
        sysid = offboard.get_srcSystem()
        gcs.conn.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO,
                                       PX4_LOITER, 0, 0, 0, 0)
        ack = gcs.recv("COMMAND_ACK", 5.0, cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=20)
        gcs.close()
    stdout, stderr = proc.communicate(timeout=10)
    assert code == 4, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "pilot_override"
    events = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "override" for e in events)
