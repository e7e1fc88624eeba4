"""The fc evaluation's throughput: observation-cells an hour on this machine.

    .venv/bin/python benchmarks/bench_fc_evaluation.py [--objects N] [--trials T] [--touches 0..5] [--workers W]

A cell is one (object, trial, touch count) judged for every scorer of Table I (dnn, dnn+check,
baseline): what a Table I of 12 objects x 100 trials x 6 touch counts needs 7,200 of. The run is
`vhgrasp.evaluation.evaluate.evaluate_objects` as `vhgrasp evaluate` makes it (`apps.reconstruct.observe`,
one touch sequence per trial shared by its touch counts, the arm's IK, the shipped network), on
the paper's kinds (`configs/paper_kinds.csv`, where `../shared/objects` is present) or on the
procedural validation objects, seed 0. Start-up (imports, the network, the arm, numba's cache)
is outside the timing: one untimed observation first.

Prints:
* `fc_evaluation_rate`: cells an hour over the whole timed run (with W workers);
* `fc_evaluation_observation_seconds`: median of one observation (station, render, S1, S2 with
  the most touches, the GPIS refits), made once per trial (one worker only);
* `fc_evaluation_cell_seconds`: median of one cell's S4..S7 and judge for the three scorers (one
  worker only);
* `fc_evaluation_table1_hours`: the hours a 12 x 100 x 6 Table I takes at that rate.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OBSERVATION_SECONDS: list[float] = []


def timed_observe(*args, **kwargs):
    """`apps.reconstruct.observe`, its wall time kept (in this process: one worker)."""
    from apps.reconstruct import observe

    started = time.perf_counter()
    try:
        return observe(*args, **kwargs)
    finally:
        OBSERVATION_SECONDS.append(time.perf_counter() - started)


def objects_of_the_run(count: int) -> tuple[list[str], str | None]:
    from vhgrasp.scene.objects import names_from_csv
    from vhgrasp.paths import shared_objects_dir

    shared = shared_objects_dir()
    if shared is not None:
        return names_from_csv(ROOT / "configs" / "paper_kinds.csv")[:count], str(shared)
    return ["drill", "spray_bottle", "cylinder", "box", "sphere"][:count], None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", type=int, default=3)
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--touches", default="0..5")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    import dataclasses
    import functools

    from systems.station import StationConfig, station_kinematics
    from vhgrasp.evaluation.evaluate import EvaluationConfig, evaluate_objects, parse_touches
    from vhgrasp.learning.scorer import DnnScorer

    names, objects_dir = objects_of_the_run(args.objects)
    config = EvaluationConfig(touches=tuple(parse_touches(args.touches)), trials=args.trials,
                              scorers=("dnn", "dnn+check", "baseline"), seed=0)
    station = dataclasses.replace(StationConfig(), objects_dir=objects_dir)
    dnn = DnnScorer()
    run = functools.partial(evaluate_objects, observe_fn=timed_observe, dnn=dnn, objects_dir=objects_dir,
                            station_config_fn=functools.partial(dataclasses.replace, station), progress=False,
                            log=lambda line: None, kinematics_fn=station_kinematics)
    run(names[:1], config=dataclasses.replace(config, touches=(0,), trials=1, seed=1))  # start-up, untimed
    OBSERVATION_SECONDS.clear()
    started = time.perf_counter()
    result = run(names, config=config, workers=args.workers)
    wall = time.perf_counter() - started
    cells = len({(t.object, t.trial, t.touches) for t in result.trials})
    rate = cells / wall * 3600
    print(f"fc_evaluation_rate: {rate:.0f} observation-cells/hour")
    if args.workers == 1 and len(OBSERVATION_SECONDS) == cells // len(config.touches):
        # One observation per (object, trial), in the run's order; each row's seconds is its cell's
        # own time plus an equal share of the observation (`evaluate._observation_rows`).
        print(f"fc_evaluation_observation_seconds: {statistics.median(OBSERVATION_SECONDS):.2f} s")
        observed = dict(zip(dict.fromkeys((t.object, t.trial) for t in result.trials), OBSERVATION_SECONDS))
        own = {(t.object, t.trial, t.touches): t.seconds - observed[t.object, t.trial] / len(config.touches)
               for t in result.trials}
        print(f"fc_evaluation_cell_seconds: {statistics.median(own.values()):.2f} s")
    print(f"fc_evaluation_table1_hours: {12 * 100 * 6 / rate:.1f} h")
    return 0


if __name__ == "__main__":
    sys.exit(main())
