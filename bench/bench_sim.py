"""Benchmark of the simulator (prints figures; not a test).

1. One vehicle, flying, camera shooting every 0.5 sim-s, at an unreachable --speedup: the
   achieved sim/wall speed factor (goal >= 100x at 50 Hz physics).
2. Ten vehicles in one process, the same way (goal >= 20x).
3. CPU per vehicle at 1x: ten vehicles in a child process for a few seconds, CPU seconds of the
   process per wall second per vehicle.
4. Bare physics (autopilot + dynamics step) per vehicle, steps per second, for reference.

Usage: .venv/bin/python bench/bench_sim.py [--seconds S]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from sim_vehicle.clock import FakeWallClock
from sim_vehicle.config import LinkConfig, SimConfig, VehicleConfig
from sim_vehicle.http import ImageStore
from sim_vehicle.mav import mavlink as M
from sim_vehicle.shell import SimThread
from sim_vehicle.vehicle import Vehicle
from sim_vehicle.world import World, WorldConfig

REPO = Path(__file__).resolve().parents[1]
NAN = float("nan")


def _launch(st: SimThread, i: int) -> mavutil.mavfile:
    """Arm, take off and start interval shooting on vehicle i through its own socket."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{st.port(i)}", source_system=255)
    sysid = i + 1

    def command(cmd: int, *p: float, comp: int = 1) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        for _ in range(20):
            conn.mav.command_long_send(sysid, comp, cmd, 0, *params)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None and ack.command == cmd and ack.result == 0:
                return
            time.sleep(0.05)
        raise RuntimeError(f"vehicle {sysid}: command {cmd} not accepted")
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 488.0 + 5.0)
    command(M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0.5, 0, 0, comp=100)
    return conn


def speed_factor(count: int, seconds: float) -> dict[str, float]:
    cfg = SimConfig(world=WorldConfig(seed=1, abundance=0.2),
                    # No battery drain, and no auto-disarm: at ~1000x the 10 sim-s between
                    # arming and takeoff are a few ms of wall time.
                    vehicle=VehicleConfig(params=(("SIM_BAT_DRAIN", 0.0),
                                                  ("COM_DISARM_PRFLT", 0.0))),
                    link=LinkConfig(bind=("127.0.0.1", 0), outs=()), count=count,
                    speedup=10000.0)
    with SimThread(cfg) as st:
        conns = [_launch(st, i) for i in range(count)]
        sim = st.sim
        t0, s0 = time.perf_counter(), sim.steps
        images0 = sum(v.camera.image_count for v in sim.vehicles if v.camera)
        time.sleep(seconds)
        t1, s1 = time.perf_counter(), sim.steps
        images1 = sum(v.camera.image_count for v in sim.vehicles if v.camera)
        flying = sum(1 for v in sim.vehicles if v.autopilot.armed and v.autopilot.in_air)
        for c in conns:
            c.close()
    sim_s = (s1 - s0) / cfg.vehicle.physics_hz
    return {"vehicles": count, "speed_factor": sim_s / (t1 - t0),
            "images_per_wall_s": (images1 - images0) / (t1 - t0), "flying": flying}


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def cpu_per_vehicle_at_1x(count: int, seconds: float) -> dict[str, float]:
    proc = subprocess.Popen([sys.executable, "-m", "sim_vehicle", "--count", str(count),
                             "--bind", "127.0.0.1:0", "--out", "udp:127.0.0.1:9",
                             "--speedup", "1"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        json.loads(proc.stdout.readline())
        time.sleep(0.5)
        hz = os.sysconf("SC_CLK_TCK")
        c0, t0 = _cpu_ticks(proc.pid), time.perf_counter()
        time.sleep(seconds)
        c1, t1 = _cpu_ticks(proc.pid), time.perf_counter()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    cpu = (c1 - c0) / hz / (t1 - t0)
    return {"vehicles": count, "cpu_fraction_total": cpu, "cpu_fraction_per_vehicle": cpu / count}


def bare_physics(seconds: float) -> float:
    wall = FakeWallClock()
    v = Vehicle(config=VehicleConfig(params=(("SIM_BAT_DRAIN", 0.0),)),
                world=World(WorldConfig(seed=1, abundance=0.2)),
                wall=wall, store=ImageStore(), base_url="http://127.0.0.1:1/")
    for _ in range(60):
        v.step()
    for m in (M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
              M.MAVLink_command_long_message(1, 1, 22, 0, *[NAN] * 6, 488.0 + 5.0)):
        m._header = M.MAVLink_header(m.id, srcSystem=255, srcComponent=190)
        v.handle(m)
    for _ in range(500):
        v.step()
    # Flying a position hold with telemetry sampled every step, as the shell may do.
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(500):
            v.step()
            wall.advance(0.001)
            v.due(wall.now())
        n += 500
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="measurement window per case")
    args = ap.parse_args()
    one = speed_factor(1, args.seconds)
    print(f"1 vehicle, camera shooting: {one['speed_factor']:.0f}x real time "
          f"({one['images_per_wall_s']:.0f} images/s of wall, {one['flying']} flying)")
    ten = speed_factor(10, args.seconds)
    print(f"10 vehicles, cameras shooting: {ten['speed_factor']:.0f}x real time "
          f"({ten['images_per_wall_s']:.0f} images/s of wall, {ten['flying']} flying)")
    cpu = cpu_per_vehicle_at_1x(10, args.seconds)
    print(f"CPU at 1x, 10 vehicles: {100 * cpu['cpu_fraction_total']:.1f} % of a core, "
          f"{100 * cpu['cpu_fraction_per_vehicle']:.2f} % per vehicle")
    rate = bare_physics(min(args.seconds, 2.0))
    print(f"bare physics: {rate:.0f} steps/s per vehicle = {rate / 50:.0f}x at 50 Hz")
    print(json.dumps({"one": one, "ten": ten, "cpu_1x": cpu, "bare_steps_per_s": rate}))


if __name__ == "__main__":
    main()
