"""Flight fidelity: simulated flights against the campaign's episodes (prints figures).

For each seed, ``uav-soil fly --sim --seed S`` flies the mission end to end (agent, MAVLink,
the simulator's kinematics and camera) over the world the simulator generates from S; the
campaign's episode core (:func:`uav_soil.search.episode.run_episode`) runs the same method on
the same map (the simulator's generator and seed), with the same geometry (footprint, levels,
pattern), the policy's random stream seeded as the agent's, and the observation noise drawn
from the stream the simulated camera uses. It prints success, steps and end points side by
side with 95 % intervals (Wilson for rates, normal for means), and the paired agreement.

    .venv/bin/python bench/bench_flight_fidelity.py [--seeds N] [--first S] [--speedup X]
        [--jobs J] [--mission FILE] [--json OUT]

The flights run as subprocesses, ``--jobs`` at a time (default 2); at the default speed-up a
found flight takes a few seconds of wall time, a never-found one (all steps) longer.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uav_soil.agent import FlightPlanner, load_mission  # noqa: E402
from uav_soil.campaign.summary import Z95, wilson  # noqa: E402
from uav_soil.mission._sim_world import SimWorld  # noqa: E402
from uav_soil.search.episode import EpisodeConfig, run_episode  # noqa: E402
from uav_soil.world.visibility import VisibilityModel  # noqa: E402

_CAMERA_SYSID, _CAMERA_STREAM = 1, 100
"""The simulated camera draws its noise from ``default_rng([seed, sysid, 100])``."""


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """How one search ended, in mission metres."""

    found: bool
    """Soil was found."""
    steps: int
    """Actions taken, as the campaign counts them: a flight's last image, on which soil is
    found, leads to no move, so a found flight of S images took S - 1 actions."""
    north_m: float
    """End point (found point or last capture), metres north of home."""
    east_m: float
    """End point, metres east of home."""
    in_soil: bool
    """The end point lies in soil of the map."""
    status: str
    """The flight's or episode's own status word."""
    wall_s: float = math.nan
    """Wall time of the flight (NaN for an episode)."""
    error: str = ""
    """Why a flight ended otherwise than found or not found (its summary's error)."""


def fly(seed: int, speedup: float, mission: Path) -> Outcome:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        try:
            subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--seed",
                            str(seed), "--speedup", repr(speedup), "--mission", str(mission),
                            "--out", d, "--json"], capture_output=True, text=True,
                           timeout=900, cwd=REPO, stdin=subprocess.DEVNULL)
            s = json.loads((Path(d) / "summary.json").read_text())
        except (OSError, ValueError, subprocess.TimeoutExpired) as exc:
            s = {"status": f"no summary ({type(exc).__name__})", "steps": 0}
        wall = time.monotonic() - t0
    end = s.get("found") or s.get("last_capture") or {}
    found = s["status"] == "found"
    return Outcome(found=found, steps=int(s["steps"]) - (1 if found else 0),
                   north_m=float(end.get("north_m", math.nan)),
                   east_m=float(end.get("east_m", math.nan)),
                   in_soil=bool(s.get("sim", {}).get("found_in_soil")), status=s["status"],
                   wall_s=wall, error=str(s.get("error") or ""))


def episode(seed: int, mission_path: Path) -> Outcome:
    m = load_mission(mission_path)
    pl = FlightPlanner(m)
    sim = m.sim
    world = SimWorld.generate(seed, sim.size_px, sim.resolution_m_px,
                              sim.abundance if sim.abundance > 0 else None)
    cfg = EpisodeConfig(max_steps=m.search.max_steps, found_soil_fraction=m.found.soil_fraction,
                        found_max_level=m.found.max_level, start_level=m.altitude.start_level,
                        footprint=pl.footprint,
                        visibility=VisibilityModel.preset("calibrated", sim.theta))
    r = run_episode(world.soil, m.search.spec, config=cfg,
                    obs_rng=np.random.default_rng([seed, _CAMERA_SYSID, _CAMERA_STREAM]),
                    policy_rng=np.random.default_rng(m.search.seed), patterns=pl.patterns,
                    heuristic=pl.heuristic)
    cx, cy = world.soil.center_px
    north, east = -(r.final_y - cy) * world.res_m, (r.final_x - cx) * world.res_m
    return Outcome(found=r.status == "found", steps=r.steps, north_m=north, east_m=east,
                   in_soil=world.is_soil_ne(north, east), status=r.status)


def _rate(xs: list[bool]) -> str:
    k, n = sum(xs), len(xs)
    lo, hi = wilson(k, n)
    return f"{100 * k / n:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"


def _mean(xs: list[float]) -> str:
    xs = [x for x in xs if math.isfinite(x)]
    if not xs:
        return "n/a"
    mu = statistics.fmean(xs)
    half = Z95 * statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else math.nan
    return f"{mu:6.1f} ± {half:4.1f}"


def report(seeds: list[int], flights: list[Outcome], episodes: list[Outcome]
           ) -> dict[str, Any]:
    both = [(f, e) for f, e in zip(flights, episodes, strict=True)]
    f_found = [f for f in flights if f.found]
    e_found = [e for e in episodes if e.found]
    end_err = [math.hypot(f.north_m - e.north_m, f.east_m - e.east_m) for f, e in both
               if math.isfinite(f.north_m) and math.isfinite(e.north_m)]
    same_outcome = [f.found == e.found for f, e in both]
    same_steps = [f.found == e.found and f.steps == e.steps for f, e in both]
    n = len(seeds)
    print(f"flight fidelity over {n} seeds ({seeds[0]}..{seeds[-1]}); 95 % intervals")
    print(f"{'':28s} {'simulated flight':>26s}   {'campaign episode':>26s}")
    print(f"{'success':28s} {_rate([f.found for f in flights]):>26s}   "
          f"{_rate([e.found for e in episodes]):>26s}")
    print(f"{'actions (found)':28s} {_mean([float(f.steps) for f in f_found]):>26s}   "
          f"{_mean([float(e.steps) for e in e_found]):>26s}")
    print(f"{'actions (all)':28s} {_mean([float(f.steps) for f in flights]):>26s}   "
          f"{_mean([float(e.steps) for e in episodes]):>26s}")
    print(f"{'found point in soil':28s} {_rate([f.in_soil for f in f_found] or [False]):>26s}   "
          f"{_rate([e.in_soil for e in e_found] or [False]):>26s}")
    print("paired, seed by seed:")
    print(f"  same outcome (found / not)   {_rate(same_outcome)}")
    print(f"  same outcome and actions     {_rate(same_steps)}")
    print(f"  end-point distance flight-episode: mean {_mean(end_err)} m, median "
          f"{statistics.median(end_err) if end_err else math.nan:.2f} m, "
          f"<= 1 m in {_rate([x <= 1.0 for x in end_err] or [False])}")
    walls = [f.wall_s for f in flights]
    print(f"  flight wall time: median {statistics.median(walls):.1f} s, max {max(walls):.1f} s")
    statuses: dict[str, int] = {}
    for f in flights:
        statuses[f.status] = statuses.get(f.status, 0) + 1
    print(f"  flight statuses: {statuses}")
    for seed, f in zip(seeds, flights, strict=True):
        if f.status not in ("found", "not_found"):
            print(f"    seed {seed}: {f.status}: {f.error[:160]}")
    return {"seeds": seeds, "flights": [vars(f) for f in flights],
            "episodes": [vars(e) for e in episodes], "end_point_error_m": end_err}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=100, help="number of seeds (default 100)")
    ap.add_argument("--first", type=int, default=1, help="first seed (default 1)")
    ap.add_argument("--speedup", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2, help="flights at a time (default 2)")
    ap.add_argument("--mission", type=Path,
                    default=REPO / "missions" / "paper-high-visibility.toml")
    ap.add_argument("--json", type=Path, help="also write every outcome here")
    args = ap.parse_args()
    if args.seeds < 2 or args.jobs < 1 or not args.speedup > 0:
        ap.error("--seeds must be >= 2, --jobs >= 1, --speedup > 0")
    seeds = list(range(args.first, args.first + args.seeds))
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        flights = list(pool.map(lambda s: fly(s, args.speedup, args.mission), seeds))
    episodes = [episode(s, args.mission) for s in seeds]
    out = report(seeds, flights, episodes)
    print(f"(mission {args.mission.name}, speed-up {args.speedup:g}x, {args.jobs} at a time, "
          f"{time.monotonic() - t0:.0f} s in all)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
