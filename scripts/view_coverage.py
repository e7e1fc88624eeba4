"""How much of each object the head camera sees, and how much S1's kept points cover.

    .venv/bin/python scripts/view_coverage.py [--scenario FILE ...] [--scenario-text YAML] \
        [--names configs/paper_kinds.csv] [--poses 3] [--out out/view_coverage.json]

What makes sight suffice (issue "The touch that pays", item 3) is first a matter of view: the
paper's camera captures the object's front and the robot touches its back (Fig. 1). Per object
and pose (the fc evaluation's poses: `vhgrasp.evaluation.evaluate.object_seed` of the run's
seed, the object, the trial), on the scenario's station:

* `seen`: the share of the true surface (2,000 points spread evenly over it by area, less its
  bottom: what faces the table, which no camera sees and no touch reaches) within 5 mm of a
  camera return on the object (the camera's whole cloud on the object, before S1's sampling);
* `front_seen`, `back_seen`: the same for the surface facing the camera and facing away from it
  (outward normal towards or away from the camera), the back being what only a touch can tell;
* `kept_cover`: the share of the true surface within 1.5 cm of one of S1's ~100 kept points
  (what the GPIS is fitted on);
* `camera_elevation_deg`: the angle above the horizontal at which the camera looks at the
  object's centre, and `camera_distance` (m).

Prints a table per object (means over poses) and the means over objects; writes the rows as
JSON. The camera's whole cloud on the object is taken as the returns within 1 cm of the true
surface (the ground truth segments it; S1 segments it without).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SEEN_WITHIN = 0.005
COVER_WITHIN = 0.015
SURFACE_SAMPLES = 2000
ON_OBJECT = 0.01
BOTTOM = 0.7  # a surface whose outward normal points down by more than this is the object's bottom


def coverage(station_config, seed: int) -> dict:
    """The row of one object pose (see the module docstring)."""
    import dataclasses

    import trimesh
    from scipy.spatial import cKDTree

    from apps.reconstruct import camera_view, settle
    from systems.perception import perception_config_for
    from systems.station import build_station
    from vhgrasp.grasping.sdf import ObjectSdf
    from vhgrasp.perception.surface import observe_surface

    station = build_station(station_config)
    context = settle(station)
    cloud, camera = camera_view(station, context)
    truth = station.object_mesh_in_world(context)
    points = cloud.T[np.all(np.isfinite(cloud.T), axis=1)]
    lo, hi = truth.bounds
    points = points[np.all((points >= lo - ON_OBJECT) & (points <= hi + ON_OBJECT), axis=1)]
    distance = np.abs(ObjectSdf.from_mesh(truth).distance(points)) if len(points) else np.zeros(0)
    on_object = points[distance <= ON_OBJECT]
    kept = observe_surface(cloud, camera, dataclasses.replace(perception_config_for(station_config), seed=seed)).points
    samples, faces = trimesh.sample.sample_surface_even(truth, SURFACE_SAMPLES, seed=seed)
    normals = truth.face_normals[faces]
    sides = normals[:, 2] > -BOTTOM  # what faces the table no camera sees and no touch reaches
    samples, normals = samples[sides], normals[sides]
    facing = np.einsum("ij,ij->i", normals, camera - samples) > 0
    seen = (cKDTree(on_object).query(samples)[0] <= SEEN_WITHIN) if len(on_object) else np.zeros(len(samples), bool)
    covered = cKDTree(kept).query(samples)[0] <= COVER_WITHIN if len(kept) else np.zeros(len(samples), bool)
    to_object = truth.centroid - camera
    return dict(seen=float(seen.mean()), front_seen=float(seen[facing].mean()) if facing.any() else 0.0,
                back_seen=float(seen[~facing].mean()) if (~facing).any() else 0.0,
                back_share=float((~facing).mean()), kept_cover=float(covered.mean()),
                camera_elevation_deg=float(np.degrees(np.arcsin(-to_object[2] / np.linalg.norm(to_object)))),
                camera_distance=float(np.linalg.norm(to_object)))


def main(argv=None) -> int:
    from tqdm import tqdm

    from systems.scenario import load_scenario
    from vhgrasp.evaluation.evaluate import object_seed
    from vhgrasp.scene.objects import resolve_objects

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", action="append", default=[], metavar="FILE")
    parser.add_argument("--scenario-text", default=None, metavar="YAML")
    parser.add_argument("--names", default="configs/paper_kinds.csv")
    parser.add_argument("--poses", type=int, default=3)
    parser.add_argument("--out", default="out/view_coverage.json")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario, args.scenario_text)
    station = scenario.station
    objects_dir = station.objects_dir or "../shared/objects"
    names = resolve_objects(Path(objects_dir), args.names)
    rows = []
    import dataclasses

    for name in tqdm(names, desc="objects"):
        for trial in range(args.poses):
            seed = object_seed(scenario.evaluation.seed, name, trial)
            config = dataclasses.replace(station, object_name=name, objects_dir=objects_dir, object_seed=seed)
            try:
                rows.append(dict(object=name, trial=trial, **coverage(config, seed)))
            except (ValueError, RuntimeError) as error:  # a pose the station cannot take
                print(f"{name} trial {trial}: {type(error).__name__}: {str(error)[:120]}")
    keys = ("seen", "front_seen", "back_seen", "back_share", "kept_cover", "camera_elevation_deg", "camera_distance")
    print("| object | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    means = []
    for name in names:
        own = [r for r in rows if r["object"] == name]
        if own:
            mean = {k: float(np.mean([r[k] for r in own])) for k in keys}
            means.append(mean)
            print(f"| {name} | " + " | ".join(f"{mean[k]:.2f}" for k in keys) + " |")
    print("| **mean** | " + " | ".join(f"{np.mean([m[k] for m in means]):.2f}" for k in keys) + " |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
