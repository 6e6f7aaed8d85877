"""Run every benchmark in bench/ one after another and print their figures.

    .venv/bin/python bench/run_all.py

Each benchmark is its own script (run one alone for its options); none asserts a speed.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

BENCHES = ("bench_campaign.py", "bench_sim.py", "bench_agent.py", "bench_field.py",
           "bench_web.py")


def main() -> int:
    here = Path(__file__).resolve().parent
    failed = []
    for name in BENCHES:
        print(f"=== {name}", flush=True)
        t0 = time.monotonic()
        code = subprocess.call([sys.executable, str(here / name)])
        print(f"=== {name}: exit {code} in {time.monotonic() - t0:.0f} s\n", flush=True)
        if code:
            failed.append(name)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
