"""Agent benchmark (prints figures, not a test).

1. Image in → setpoint out: PNG decode + FlightPlanner.decide (the one SearchPolicy, found
   check, clamping) + handing the setpoint to the streamer, on images from the simulator's
   camera model. Target p95 ≤ 5 ms.
2. ``uav-soil fly --sim`` start to summary, wall time at the default speed-up, over seeds.
   Target ≤ 30 s.

    .venv/bin/python bench/bench_agent.py [--images N] [--seeds 1 2 3 ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sim_vehicle.world import World, WorldConfig  # noqa: E402
from uav_soil.agent import Capture, FlightPlanner, SetpointStreamer, load_mission  # noqa: E402


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def bench_decide(n: int) -> dict[str, float]:
    mission = load_mission(REPO / "missions" / "paper-high-visibility.toml")
    planner = FlightPlanner(mission)
    streamer = SetpointStreamer(lambda sp: None, rate_hz=20.0, stall_timeout_s=1.0)
    streamer.start(planner.start_setpoint())
    world = World(WorldConfig(seed=3))
    rng = np.random.default_rng(0)
    pngs = []
    poses = []
    for _ in range(n):
        north, east = rng.uniform(-45, 45, 2)
        level = int(rng.integers(0, 11))
        h = mission.altitude.altitude(level)
        yaw = float(rng.choice([0.0, 90.0, 37.0]))
        img = world.render(float(north), float(east), h, yaw, rng)
        pngs.append(world.encode_png(img))
        poses.append((float(north), float(east), h, yaw))
    total, decide_only = [], []
    for png, (north, east, h, yaw) in zip(pngs, poses, strict=True):
        t0 = time.perf_counter()
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        t1 = time.perf_counter()
        d = planner.decide(Capture(image=img, north_m=north, east_m=east, height_m=h,
                                   yaw_deg=yaw))
        streamer.set_target(d.setpoint)
        t2 = time.perf_counter()
        total.append((t2 - t0) * 1e3)
        decide_only.append((t2 - t1) * 1e3)
    return {"images": n, "p50_ms": _pct(total, 50), "p95_ms": _pct(total, 95),
            "p99_ms": _pct(total, 99), "max_ms": max(total),
            "decide_p95_ms": _pct(decide_only, 95)}


def bench_fly(seeds: list[int], mission: Path | None = None) -> list[dict[str, object]]:
    out = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as d:
            extra = ["--mission", str(mission)] if mission else []
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--seed",
                                str(seed), "--out", d, "--json", *extra], capture_output=True,
                               text=True, timeout=300, cwd=REPO)
            wall = time.monotonic() - t0
            s = json.loads((Path(d) / "summary.json").read_text())
        out.append({"seed": seed, "exit": r.returncode, "status": s["status"],
                    "steps": s["steps"], "wall_s": round(wall, 2),
                    "vehicle_s": s.get("duration_vehicle_s"),
                    "found_in_soil": s.get("sim", {}).get("found_in_soil")})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=3000)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3, 4, 5, 6, 7, 8])
    ap.add_argument("--no-worst", dest="worst", action="store_false",
                    help="skip the 300-step never-found flight")
    args = ap.parse_args()
    d = bench_decide(args.images)
    print(f"image in -> setpoint out over {d['images']} simulated images "
          f"(PNG decode + decide + clamp + stream):")
    print(f"  p50 {d['p50_ms']:.3f} ms  p95 {d['p95_ms']:.3f} ms  p99 {d['p99_ms']:.3f} ms  "
          f"max {d['max_ms']:.3f} ms   (decide only p95 {d['decide_p95_ms']:.3f} ms)  "
          f"target p95 <= 5 ms: {'OK' if d['p95_ms'] <= 5 else 'MISSED'}")
    if args.seeds:
        runs = bench_fly(args.seeds)
        print("uav-soil fly --sim, start to summary (default speed-up):")
        for r in runs:
            print(f"  seed {r['seed']:3d}: {r['status']:>10} exit {r['exit']} "
                  f"{r['steps']:4d} steps  wall {r['wall_s']:6.2f} s  vehicle "
                  f"{r['vehicle_s'] or 0:7.1f} s  in soil {r['found_in_soil']}")
        walls = [float(r["wall_s"]) for r in runs]  # type: ignore[arg-type]
        print(f"  median {statistics.median(walls):.2f} s  max {max(walls):.2f} s   "
              f"target <= 30 s: {'OK' if max(walls) <= 30 else 'MISSED'}")
    if args.worst:
        # The worst case: a field without soil, so all max_steps are flown.
        with tempfile.TemporaryDirectory() as d:
            cv2.imwrite(str(Path(d) / "bare.png"), np.zeros((1000, 1000), np.uint8))
            m = Path(d) / "never.toml"
            m.write_text((REPO / "missions" / "paper-high-visibility.toml").read_text()
                         .replace("size_px = 1000", 'size_px = 1000\nmap = "bare.png"'))
            (w,) = bench_fly([3], m)
        print(f"worst case (all {w['steps']} steps, never found): wall {w['wall_s']:.2f} s, "
              f"vehicle {w['vehicle_s'] or 0:.1f} s, status {w['status']}   target <= 30 s: "
              f"{'OK' if float(w['wall_s']) <= 30 else 'MISSED'}")  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    sys.exit(main())
