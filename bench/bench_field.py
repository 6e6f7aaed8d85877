"""Field planning benchmark (prints figures, not a test).

Plans a 65 ha (160 acre) concave field with a 200-vertex boundary and two holes at 1 ha
cells: grid cells clipped to the field, small pieces merged, sample points inside the
margin, the in-field distances (visibility graph around bays and holes), the nearest-neighbour
+ 2-opt tour and the endurance check. Target: < 1 s per plan. Also sizes the simulated world
for it and generates that world with the fast generator.

    .venv/bin/python bench/bench_field.py [--repeats N] [--seed S]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uav_soil.field.budget import SamplingBudget, endurance_check  # noqa: E402
from uav_soil.field.sampling import SamplingSpec, plan_sampling  # noqa: E402
from uav_soil.field.synthetic import make_field  # noqa: E402
from uav_soil.field.world import world_size_px  # noqa: E402
from uav_soil.world import MapConfig, generate_map  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    times = []
    plan = None
    for i in range(args.repeats):
        # a fresh field each time: nothing cached between repeats
        shape = make_field(np.random.default_rng(args.seed + i), area_m2=65e4, vertices=200,
                           holes=2)
        t0 = time.perf_counter()
        plan = plan_sampling(shape, SamplingSpec(scheme="grid", cell_m=100.0), margin_m=5.0)
        check = endurance_check(plan, SamplingBudget(
            takeoff_s=10, search_s_per_cell=150, found_s_per_cell=10, horizontal_m_s=6,
            landing_s=10, usable_s=2400))
        times.append(time.perf_counter() - t0)
        print(f"field {i}: {shape.area_m2 / 1e4:.1f} ha, {shape.vertex_count} vertices, "
              f"{len(shape.holes_ne)} holes -> {len(plan.cells)} cells, "
              f"{len(plan.skipped)} skipped, tour {plan.tour_length_m:.0f} m, "
              f"{check['cells_that_fit']} cells fit 2400 s; planned in {times[-1]:.3f} s")
    print(f"plan 65 ha / 1 ha cells / 200 vertices / 2 holes: median {statistics.median(times):.3f}"
          f" s, max {max(times):.3f} s over {len(times)} fields (target < 1 s)")
    assert plan is not None
    res = 0.25
    side = world_size_px(plan.shape.bounds_ne, res)
    t0 = time.perf_counter()
    generate_map(np.random.default_rng(0), config=MapConfig(size_px=side, generator="fast"))
    print(f"simulated world for it at {res} m/px: {side} x {side} px, generated (fast) in "
          f"{time.perf_counter() - t0:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
