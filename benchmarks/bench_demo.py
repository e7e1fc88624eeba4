"""`make demo`'s job as a user runs it: `vhgrasp demo` in a fresh process, warm (the second run).

    .venv/bin/python benchmarks/bench_demo.py [--runs 3]

The first run is untimed (it fills numba's and the mesh conversions' caches, as a set-up run
does); the next `--runs` are timed whole, start-up and the replay's writing included.

Prints:
* `demo_wall_seconds`: median wall time of a warm `vhgrasp demo`;
* `demo_real_time_rate`: median of the simulated seconds over the simulation's wall seconds the
  demo prints (`simulated S s in W s (real-time rate R)`);
* `demo_real_time_rate_approach`, `demo_real_time_rate_lift`: the same in the controller's
  approach and lift phases (the demo's `real-time rate by phase` line);
* `demo_lifted`: 1 when every timed run lifted the can.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RATE = re.compile(r"real-time rate ([0-9.]+)\)")
PHASES = ("approach", "lift")


def phase_rate(stdout: str, phase: str) -> float:
    found = re.search(rf"real-time rate by phase:.*\b{phase} ([0-9.]+)", stdout)
    return float(found.group(1)) if found else float("nan")


def demo_run() -> tuple[float, float, bool, dict[str, float]]:
    started = time.perf_counter()
    done = subprocess.run([str(ROOT / ".venv" / "bin" / "vhgrasp"), "demo"], cwd=ROOT, capture_output=True,
                          text=True)
    wall = time.perf_counter() - started
    rate = RATE.search(done.stdout)
    return (wall, float(rate.group(1)) if rate else float("nan"), done.returncode == 0,
            {phase: phase_rate(done.stdout, phase) for phase in PHASES})


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    demo_run()  # warm-up: caches, as after `make demo`'s set-up
    runs = [demo_run() for _ in range(max(1, args.runs))]
    print(f"demo_wall_seconds: {statistics.median(r[0] for r in runs):.1f} s")
    print(f"demo_real_time_rate: {statistics.median(r[1] for r in runs):.2f} x")
    for phase in PHASES:
        print(f"demo_real_time_rate_{phase}: {statistics.median(r[3][phase] for r in runs):.2f} x")
    print(f"demo_lifted: {int(all(r[2] for r in runs))} bool")
    return 0


if __name__ == "__main__":
    sys.exit(main())
