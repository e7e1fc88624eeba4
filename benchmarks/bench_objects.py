"""Object set figures: build and load times, and the real-time rate of a dropped object settling.

Run: .venv/bin/python benchmarks/bench_objects.py [--repeats N] [--shared NAME ...]

Prints one line per figure, `name: value unit` (medians over repeats). The settle scene is
the one of tests/test_objects.py: 1 ms discrete plant, lagged SAP, hydroelastic with
fallback, a compliant-hydroelastic table box (1e7 Pa), the object dropped from 1 mm with
resting_pose and simulated for 1 s; its speed and penetration at the end are printed too.
"""

from __future__ import annotations

import argparse
import statistics
import time


from systems.settling import drop_on_table
from vhgrasp.scene import objects
from vhgrasp import paths
from vhgrasp.scene.objects import ObjectLibrary

DEFAULT_SHARED = ("cob-pringles", "ele-YcbMasterChefCan", "gag-ddg-ycb_003_cracker_box")


def settle(obj, seconds: float = 1.0) -> tuple[float, float, float]:
    """(wall seconds of the simulation, lowest point z (m), fastest mesh point (m/s))."""
    result = drop_on_table(obj, seconds)
    return result.wall_seconds, result.lowest_z, result.max_speed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--shared", nargs="*", default=list(DEFAULT_SHARED),
                        help="names from ../shared/objects to include (skipped when the folder is absent)")
    args = parser.parse_args()

    shared_dir = paths.shared_objects_dir()
    library = ObjectLibrary(shared_dir)
    names = list(objects.PROCEDURAL_NAMES)
    if shared_dir is not None:
        names += [name for name in args.shared if name in library.names()]

    for name in objects.PROCEDURAL_NAMES:
        times = []
        for _ in range(args.repeats):
            objects._procedural_base.cache_clear()
            objects._procedural_in_pose.cache_clear()
            start = time.perf_counter()
            library.load(name)
            times.append(time.perf_counter() - start)
        print(f"build_{name}: {1e3 * statistics.median(times):.1f} ms")
    for name in names:
        library.load(name)  # warm the caches
        times = []
        for seed in range(max(args.repeats, 5)):
            start = time.perf_counter()
            library.load(name, seed=seed)
            times.append(time.perf_counter() - start)
        print(f"load_seeded_{name}: {1e3 * statistics.median(times):.2f} ms")

    for name in names:
        obj = library.load(name)
        runs = [settle(obj) for _ in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        _, lowest, speed = runs[-1]
        print(f"settle_realtime_rate_{name}: {1.0 / wall:.2f} x ({len(obj.mesh.faces)} faces)")
        print(f"settle_speed_after_1s_{name}: {1e3 * speed:.3f} mm/s")
        print(f"settle_penetration_after_1s_{name}: {-1e3 * min(lowest, 0.0):.3f} mm")


if __name__ == "__main__":
    main()
