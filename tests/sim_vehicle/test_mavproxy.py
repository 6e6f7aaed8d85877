"""MAVProxy routes a whole MAVSDK session (camera included) to the simulator."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sim_vehicle.helpers import REPO, SimProcess, free_udp_port, wait_until

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


def _mavproxy_runs() -> bool:
    if not MAVPROXY.exists():
        return False
    try:
        r = subprocess.run([sys.executable, str(MAVPROXY), "--help"], capture_output=True,
                           timeout=30, cwd=REPO)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


@pytest.mark.skipif(not _mavproxy_runs(), reason="MAVProxy is not installed or cannot run")
def test_mavproxy_routes_a_mavsdk_mission(tmp_path: Path) -> None:
    from tests.sim_vehicle.test_mavsdk import fly_mission
    master, out = free_udp_port(), free_udp_port()
    sim = SimProcess(["--speedup", "10", "--bind", "127.0.0.1:0", "--out",
                      f"udp:127.0.0.1:{master}", "--map-size", "400",
                      "--param", "COM_DISARM_LAND=0"])
    proxy = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{master}",
         f"--out=udpout:127.0.0.1:{out}", "--non-interactive", "--state-basedir",
         str(tmp_path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        result = asyncio.run(asyncio.wait_for(
            fly_mission(f"udpin://127.0.0.1:{out}", None), 150))
        # MAVProxy also downloaded the parameters (FTP is NAKed, so PARAM_REQUEST_LIST).
        parm = tmp_path / "mav.parm"
        assert wait_until(lambda: parm.exists() and "MIS_TAKEOFF_ALT" in parm.read_text(),
                          30.0, step_s=0.2)
    finally:
        proxy.terminate()
        try:
            proxy.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait(timeout=5)
        assert sim.stop() == 0
    assert len(result["captures"]) >= 2
    assert all(c.is_success for c in result["captures"])
