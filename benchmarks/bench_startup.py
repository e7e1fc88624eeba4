"""Start-up of the `vhgrasp` command (issue 17): wall seconds of a fresh process.

Run: .venv/bin/python benchmarks/bench_startup.py [--repeats N]

Runs `vhgrasp --help`, `vhgrasp objects` and `vhgrasp evaluate --help` (the console script
beside this interpreter, else `python -m apps.cli`), each in a fresh subprocess, the three
in turn `repeats` times (default 7, at least 5), so that a load on the machine falls on all
of them alike; a bare `python -c pass` runs in the same rounds as the floor. Prints one line
per figure, `name: value unit`, the median over the rounds. The target is 1.5 s on a 2-core
machine: the parser and `objects` must not import torch, pydrake, numba, matplotlib, trimesh
or scipy (tests/test_cli_startup.py checks the imports).

The subprocesses inherit the environment: with PYTHONDONTWRITEBYTECODE=1 every module of
the project is compiled from source in each run, as it is here.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "startup_help": ["--help"],
    "startup_objects": ["objects"],
    "startup_evaluate_help": ["evaluate", "--help"],
}


def vhgrasp_command() -> list[str]:
    """The installed console script next to this interpreter, else the module."""
    script = Path(sys.executable).with_name("vhgrasp")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "apps.cli"]


def wall_seconds(argv: list[str]) -> float:
    start = time.perf_counter()
    result = subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {result.returncode}: {result.stderr.strip()[-2000:]}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="rounds of the commands (at least 5)")
    args = parser.parse_args()

    vhgrasp = vhgrasp_command()
    runs = {"startup_python": [sys.executable, "-c", "pass"]}
    runs.update({name: vhgrasp + argv for name, argv in COMMANDS.items()})
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(max(args.repeats, 5)):
        for name, argv in runs.items():
            times[name].append(wall_seconds(argv))
    for name, values in times.items():
        print(f"{name}: {statistics.median(values):.2f} s")


if __name__ == "__main__":
    main()
