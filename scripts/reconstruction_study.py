"""How close the GPIS comes to the truth on a set of objects: S1..S3 in the station, symmetric Chamfer.

    .venv/bin/python scripts/reconstruction_study.py [--names configs/paper_kinds.csv] [--seeds 3]
        [--objects ../shared/objects] [--touches 0,1] [--gpis-text '{floor_z: 0.0}'] [--csv out/rec.csv]
        [--scenario configs/paper_view.yaml] [--touch-rule variance|random|oracle]

For every object of the list and object seed 0..S-1 (the stable pose, yaw and scale of `vhgrasp
evaluate`'s trials), `apps.reconstruct.observe` with the station's camera and N touches, the
GPIS's 0-level mesh at the evaluation's resolution and its symmetric Chamfer distance to the
true mesh (`geometry.chamfer_distance`). The station and S2's settings are the scenario's
(`--scenario FILE`, repeatable as in `vhgrasp evaluate`: the paper view turns each object in 3D;
default: the default station, depth noise on), with `--touch-rule` over its rule
("grasp_contacts" needs the network's grasps, which this study does not plan: use `vhgrasp
evaluate` for it). `--gpis-text` overrides GpisConfig fields (YAML flow mapping) to compare
settings on the same scenes. Prints per object and touch count the mean
over seeds, then `reconstruction_chamfer_<N>touch_mean: <mm> mm` (the mean over objects) and how
many objects the touches made worse.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mean(values) -> float:
    """The mean of what there is (NaN for nothing: a scene that could not be made)."""
    values = list(values)
    return statistics.mean(values) if values else float("nan")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--names", type=Path, default=ROOT / "configs" / "paper_kinds.csv")
    parser.add_argument("--objects", type=Path, default=ROOT.parent / "shared" / "objects")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--touches", default="0,1")
    parser.add_argument("--gpis-text", default="{}", help="GpisConfig fields as a YAML flow mapping")
    parser.add_argument("--mesh-resolution", type=int, default=None, help="default: EvaluationConfig's")
    parser.add_argument("--csv", type=Path, help="write the per-scene rows here")
    parser.add_argument("--scenario", type=Path, action="append", default=[], metavar="FILE",
                        help="a scenario YAML (its station and pipeline.exploration), e.g. configs/paper_view.yaml")
    parser.add_argument("--touch-rule", choices=("variance", "random", "oracle"),
                        help="S2's rule (default: the scenario's)")
    args = parser.parse_args(argv)

    from apps.reconstruct import observe
    from systems.scenario import load_scenario
    from vhgrasp.atomic import atomic_write_csv
    from vhgrasp.config import load_config
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.geometry import chamfer_distance
    from vhgrasp.perception.gpis import GpisConfig
    from vhgrasp.scene.objects import names_from_csv

    names = names_from_csv(args.names)
    touches = [int(t) for t in args.touches.split(",")]
    gpis_config = load_config(GpisConfig, data=args.gpis_text, where="--gpis-text")
    scenario = load_scenario(args.scenario)
    exploration = scenario.pipeline.exploration
    if args.touch_rule:
        exploration = dataclasses.replace(exploration, rule=args.touch_rule)
    resolution = args.mesh_resolution or EvaluationConfig().mesh_resolution
    rows = []
    started = time.perf_counter()
    for name in names:
        for seed in range(args.seeds):
            config = dataclasses.replace(scenario.station, object_name=name, objects_dir=str(args.objects),
                                         object_seed=seed)
            for count in touches:
                try:
                    observation = observe(config, count, seed, gpis_config, exploration)
                except ValueError as error:  # e.g. no feasible touch on a flat object: left out, said
                    print(f"{name} seed {seed} touches {count}: {error}", flush=True)
                    continue
                estimate = observation.gpis.surface_mesh(resolution)
                rows.append({"object": name, "seed": seed, "touches": count, "felt": len(observation.contacts),
                             "chamfer_mm": 1000 * chamfer_distance(estimate, observation.truth)})
        means = {t: _mean(r["chamfer_mm"] for r in rows if r["object"] == name and r["touches"] == t)
                 for t in touches}
        print(f"{name}: " + ", ".join(f"{t} touch {m:.2f} mm" for t, m in means.items()), flush=True)
    per_object = {(n, t): _mean(r["chamfer_mm"] for r in rows if r["object"] == n and r["touches"] == t)
                  for n in names for t in touches}
    for t in touches:
        print(f"reconstruction_chamfer_{t}touch_mean: {_mean(per_object[n, t] for n in names):.2f} mm")
    if 0 in touches:
        for t in touches:
            if t:
                worse = [n for n in names if per_object[n, t] >= per_object[n, 0]]
                print(f"reconstruction_objects_not_better_with_{t}touch: {len(worse)} count ({', '.join(worse)})")
    print(f"reconstruction_study_time: {time.perf_counter() - started:.0f} s ({len(rows)} reconstructions)")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_csv(args.csv, rows[0], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
