"""A day's sampling job in battery sorties, flown by the agent against the simulator (prints
figures, not a test).

Writes a 25 ha field (a 500 m × 500 m square with a pond) and a 1 ha grid mission whose
endurance needs at least three batteries, then:

1. ``uav-soil fly --sim --mission M``: the whole job in one command, the simulator swapping the
   battery on the ground between sorties;
2. the same job with a Ctrl-C (SIGINT) in the second sortie, then ``fly --sim --resume RUN``.

For each it reports the cells sampled, the sorties and swaps, the lowest battery read while
armed against the reserve, whether every cell is in samples.csv exactly once (and, for the
resume, whether the rows from before the Ctrl-C are unchanged and no id repeats), and the wall
time.

    .venv/bin/python bench/bench_sorties.py [--seed S] [--speedup F] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uav_soil.frames import GeoPoint, LocalFrame  # noqa: E402

HOME = (47.397742, 8.545594, 488.0)
SIDE_M = 500.0
POND_NE = [(140.0, 140.0), (140.0, 190.0), (180.0, 190.0), (180.0, 140.0)]


def _ring(frame: LocalFrame, ring: list[tuple[float, float]]) -> list[list[float]]:
    pts = [frame.to_geodetic(n, e) for n, e in ring]
    out = [[g.lon_deg, g.lat_deg] for g in pts]
    return [*out, out[0]]


def write_mission(d: Path, *, endurance_s: float, speedup: float) -> Path:
    frame = LocalFrame(GeoPoint(*HOME))
    s = SIDE_M
    field = [(-20.0, -20.0), (-20.0, s - 20), (s - 20, s - 20), (s - 20, -20.0)]
    (d / "field25.geojson").write_text(json.dumps({
        "type": "Feature", "properties": {"name": "25 ha field"},
        "geometry": {"type": "Polygon",
                     "coordinates": [_ring(frame, field), _ring(frame, POND_NE[::-1])]}}))
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    text = text.replace('boundary = "fields/demo-farm.geojson"', 'boundary = "field25.geojson"')
    text = text.replace("endurance_s = 3000.0", f"endurance_s = {endurance_s}")
    text = text.replace("speedup = 40.0", f"speedup = {speedup}")
    p = d / "sorties25.toml"
    p.write_text(text)
    return p


def _fly(*args: str) -> list[str]:
    return [sys.executable, "-m", "uav_soil.cli", "fly", "--no-live", *args]


def _events(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines() if ln]


def _rows(out: Path) -> list[dict[str, str]]:
    """The visited cells' rows of samples.csv (it has one per cell of the plan)."""
    with (out / "samples.csv").open() as fh:
        return [r for r in csv.DictReader(fh) if r["status"] not in ("pending", "not_visited")]


def report(name: str, out: Path, n_cells: int, wall_s: float) -> dict:
    rows = _rows(out)
    s = json.loads((out / "summary.json").read_text())
    ev = _events(out)
    smp = s["sampling"]
    cells = [r["cell"] for r in rows]
    res = {
        "run": name, "exit_code": s["exit_code"], "cells": n_cells,
        "sampled": smp["sampled"], "not_found": smp["not_found"],
        "sampled_pct": round(100 * smp["sampled"] / n_cells, 1),
        "sorties": sum(e["event"] == "sortie_start" for e in ev),
        "swaps": sum(e["event"] == "battery_swapped" for e in ev),
        "early_returns": sum(e["event"] == "battery_return" for e in ev),
        "battery_min_pct": smp["battery"]["min_pct"], "reserve_pct": smp["battery"]["reserve_pct"],
        "every_cell_once": sorted(cells) == sorted(set(cells)) and len(cells) == n_cells,
        "ids_unique": len({r["id"] for r in rows}) == len(rows),
        "wall_s": round(wall_s, 1), "run_dir": str(out),
    }
    print(json.dumps(res))
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speedup", type=float, default=40.0)
    ap.add_argument("--endurance", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    d = args.out or Path(tempfile.mkdtemp(prefix="bench-sorties-"))
    d.mkdir(parents=True, exist_ok=True)
    m = write_mission(d, endurance_s=args.endurance, speedup=args.speedup)
    plan = subprocess.run([sys.executable, "-m", "uav_soil.cli", "plan", str(m), "--out",
                           str(d / "plan"), "--json"], capture_output=True, text=True,
                          check=True, cwd=REPO)
    e = json.loads(plan.stdout)["endurance"]
    print(json.dumps({"field_ha": json.loads(plan.stdout)["field"]["area_ha"],
                      "cells": e["cells"], "batteries": e["batteries"],
                      "sorties": [s["labels"] for s in e["sorties"]]}))
    n = e["cells"]
    out1 = d / "whole"
    t0 = time.monotonic()
    subprocess.run(_fly("--sim", "--seed", str(args.seed), "--mission", str(m), "--out",
                        str(out1)), cwd=REPO, stdin=subprocess.DEVNULL,
                   stdout=subprocess.DEVNULL, check=False)
    report("one command", out1, n, time.monotonic() - t0)

    out2 = d / "ctrl-c"
    t0 = time.monotonic()
    proc = subprocess.Popen(_fly("--sim", "--seed", str(args.seed), "--mission", str(m),
                                 "--out", str(out2)), cwd=REPO, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL)
    end = time.monotonic() + 600
    while time.monotonic() < end and proc.poll() is None:
        ev = _events(out2) if (out2 / "events.jsonl").is_file() else []
        starts = [k for k, x in enumerate(ev) if x["event"] == "sortie_start"
                  and x["sortie"] == 2]
        if starts and sum(x["event"] == "cell_end" for x in ev[starts[0]:]) >= 2:
            proc.send_signal(signal.SIGINT)  # two cells into the second sortie
            break
        time.sleep(0.1)
    proc.wait(timeout=120)
    before = _rows(out2)
    print(json.dumps({"ctrl_c_exit": proc.returncode, "rows_before": len(before)}))
    subprocess.run(_fly("--sim", "--seed", str(args.seed), "--resume", str(out2)), cwd=REPO,
                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, check=False)
    res = report("ctrl-c + resume", out2, n, time.monotonic() - t0)
    after = {r["cell"]: r for r in _rows(out2)}
    kept = all(after.get(r["cell"]) == r for r in before if r["status"] != "found")
    print(json.dumps({"rows_before_kept": kept, "every_cell_once": res["every_cell_once"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
