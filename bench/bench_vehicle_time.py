"""Vehicle time and settling benchmark (prints figures, not a test; issue 21).

1. The same seed and mission at several speed-ups: vehicle time (``duration_vehicle_s``),
   steps, wall time. Target: within 2 % of each other.
2. ``[sim] realism = "field"`` (consumer GNSS, 5 m/s wind gusting 8, 50 ms capture latency):
   vehicle seconds per step (between consecutive captures), median and mean over the flights,
   and how many arrivals timed out. Target: median <= 4 s per step.

    .venv/bin/python bench/bench_vehicle_time.py [--seeds 3 4] [--speedups 8 40 200]
        [--field-seeds 1 2 3 4 5] [--mission paper-high-visibility]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from itertools import pairwise
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
UAV_SOIL = [str(Path(sys.executable).parent / "uav-soil")]


def _fly(mission: Path, seed: int, speedup: float, out: Path) -> dict:
    subprocess.run([*UAV_SOIL, "fly", "--sim", "--mission", str(mission), "--seed", str(seed),
                    "--speedup", repr(speedup), "--out", str(out)],
                   cwd=REPO, capture_output=True, text=True, timeout=1800, check=False)
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    times = [e["capture"]["time_s"] for e in events if e.get("event") == "step"]
    summary["_step_s"] = [b - a for a, b in pairwise(times)]
    summary["_timeouts"] = sum(e.get("event") == "arrive_timeout" for e in events)
    return summary


def _mission_file(name: str, tmp: Path, realism: str | None) -> Path:
    src = REPO / "missions" / f"{name}.toml"
    if realism is None:
        return src
    text = src.read_text()
    assert "\n[sim]\n" in text, "the mission needs a [sim] section"
    dst = tmp / f"{name}-{realism}.toml"
    dst.write_text(text.replace("\n[sim]\n", f'\n[sim]\nrealism = "{realism}"\n'))
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    ap.add_argument("--speedups", type=float, nargs="+", default=[8.0, 40.0, 200.0])
    ap.add_argument("--field-seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--field-speedup", type=float, default=40.0)
    ap.add_argument("--mission", default="paper-high-visibility")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain = _mission_file(a.mission, tmp, None)
        print(f"1. vehicle time by speed-up ({a.mission})")
        for seed in a.seeds:
            row = []
            for s in a.speedups:
                r = _fly(plain, seed, s, tmp / f"v{seed}-{s}")
                row.append((s, r["duration_vehicle_s"], r["steps"], r["duration_wall_s"]))
            vt = [x[1] for x in row]
            spread = 100.0 * (max(vt) - min(vt)) / min(vt)
            cells = ", ".join(f"{s:g}x {v:.1f} s ({n} steps, wall {w:.1f} s)"
                              for s, v, n, w in row)
            print(f"  seed {seed}: {cells}; spread {spread:.1f} %")
        field = _mission_file(a.mission, tmp, "field")
        print(f'2. realism = "field" at {a.field_speedup:g}x: vehicle seconds per step')
        steps: list[float] = []
        for seed in a.field_seeds:
            r = _fly(field, seed, a.field_speedup, tmp / f"f{seed}")
            steps += r["_step_s"]
            med = statistics.median(r["_step_s"]) if r["_step_s"] else float("nan")
            print(f"  seed {seed}: {r['status']}, {r['steps']} steps, median {med:.2f} s, "
                  f"{r['_timeouts']} arrival timeouts, vehicle {r['duration_vehicle_s']:.1f} s, "
                  f"found in soil {r.get('sim', {}).get('found_in_soil')}")
        if steps:
            print(f"  all: {len(steps)} steps, median {statistics.median(steps):.2f} s, "
                  f"mean {statistics.mean(steps):.2f} s, p90 "
                  f"{sorted(steps)[int(0.9 * (len(steps) - 1))]:.2f} s")


if __name__ == "__main__":
    main()
