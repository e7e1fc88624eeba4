"""S4 planners and S5 filter speed: hypotheses per second, filter throughput.

    .venv/bin/python benchmarks/bench_planners.py [--repeats 3]

One line per figure, `name: value unit`, medians over repeats. Planner figures
include the skeleton and the back-off on the procedural `cylinder` and `box`
placed where the station puts objects; the object's distance grid is cached per
mesh after the first repeat (its build is the `distance_field_*` line).
Baseline figures (`vhgrasp.grasping.baseline`): grasps scored per second by closing the
hand on the mesh and the epsilon of those in force closure, the mesh's 2 mm grid
built beforehand (`baseline_sdf_*`), with the default 4-edge cones and, as the
reference, 8; `baseline_gpis_*` on the GPIS estimate of the station's can after
one touch (`apps.reconstruct.observe`), all planned and the S5-filtered ones.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from vhgrasp.grasping.baseline import BaselineConfig, baseline_scores
from vhgrasp.grasping.filtering import FilterConfig, ReachabilityMap, filter_hypotheses
from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.scene.objects import ObjectLibrary
from vhgrasp.grasping.planners import (
    OpenHandGeometry,
    curve_skeleton,
    plan_grasps,
    plan_skeleton_grasps,
    plan_surface_grasps,
    stack_poses,
)
from vhgrasp.grasping.quality import ContactModel

OBJECT_XY = (0.66, -0.20)


def _median_time(function, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def _baseline_figures(label: str, mesh, hypotheses, repeats: int) -> None:
    seconds, _ = _median_time(lambda: ObjectSdf.from_mesh(mesh, spacing=BaselineConfig().sdf_spacing,
                                                          cache=False), repeats)
    print(f"baseline_sdf_{label}: {seconds * 1000:.0f} ms")
    sdf = ObjectSdf.from_mesh(mesh, spacing=BaselineConfig().sdf_spacing)
    n = len(hypotheses)
    four, scores = _median_time(lambda: baseline_scores(hypotheses, sdf), repeats)
    eight_edges = BaselineConfig(model=ContactModel(mu=BaselineConfig().model.mu, num_edges=8))
    eight, _ = _median_time(lambda: baseline_scores(hypotheses, sdf, eight_edges), repeats)
    print(f"baseline_{label}: {n / four:.0f} scores/s ({n} in {four:.2f} s, {np.mean(scores > 0) * 100:.0f} % "
          f"in force closure; 8 edges: {n / eight:.0f} scores/s, x{eight / four:.1f} the time)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    hand = OpenHandGeometry.from_model()
    library = ObjectLibrary()
    all_hypotheses = []
    for name in ("cylinder", "box"):
        mesh = library.load(name).mesh.apply_translation([*OBJECT_XY, 0.0])
        first_of_object = len(all_hypotheses)
        # cache=False: the build itself (planners reuse the cached grid of a mesh).
        seconds, _ = _median_time(lambda: ObjectSdf.from_mesh(mesh, spacing=0.004, cache=False), args.repeats)
        print(f"distance_field_{name}: {seconds * 1000:.0f} ms")
        seconds, hypotheses = _median_time(lambda: plan_surface_grasps(mesh, hand_geometry=hand), args.repeats)
        print(f"surface_planner_{name}: {len(hypotheses) / seconds:.0f} hypotheses/s "
              f"({len(hypotheses)} in {seconds:.2f} s)")
        all_hypotheses += hypotheses
        seconds, _ = _median_time(lambda: curve_skeleton(mesh), args.repeats)
        print(f"curve_skeleton_{name}: {seconds * 1000:.0f} ms")
        seconds, hypotheses = _median_time(lambda: plan_skeleton_grasps(mesh, hand_geometry=hand), args.repeats)
        print(f"skeleton_planner_{name}: {len(hypotheses) / seconds:.0f} hypotheses/s "
              f"({len(hypotheses)} in {seconds:.2f} s)")
        _baseline_figures(name, mesh, all_hypotheses[first_of_object:] + hypotheses, args.repeats)
        all_hypotheses += hypotheses

    from apps.reconstruct import observe
    from systems.station import StationConfig, station_kinematics

    estimate = observe(StationConfig(), touches=1).gpis.surface_mesh()
    planned = plan_grasps(estimate)
    _baseline_figures("gpis_can_all", estimate, planned, args.repeats)
    kept, _ = filter_hypotheses(planned, FilterConfig(reachability="none"))
    _baseline_figures("gpis_can_filtered", estimate, kept, args.repeats)

    n = len(all_hypotheses)
    geometric = FilterConfig(reachability="none")
    seconds, (kept, _) = _median_time(lambda: filter_hypotheses(all_hypotheses, geometric, hand), args.repeats)
    print(f"filter_direction_table: {n / seconds:.0f} hypotheses/s ({n} in {seconds * 1000:.1f} ms)")
    reach_input = len(kept)
    without_direction = FilterConfig(reachability="none", from_above=False)
    seconds, _ = _median_time(lambda: filter_hypotheses(all_hypotheses, without_direction, hand), args.repeats)
    print(f"filter_table_only: {n / seconds:.0f} hypotheses/s")

    kinematics = station_kinematics(StationConfig())  # the pipeline's arm: S5's IK keeps clear of the table
    seconds, (kept_ik, report) = _median_time(
        lambda: filter_hypotheses(all_hypotheses, FilterConfig(reachability="ik"), hand, kinematics), 1)
    print(f"filter_with_ik: {n / seconds:.0f} hypotheses/s ({reach_input} reach IK: "
          f"{seconds / max(reach_input, 1) * 1000:.1f} ms each; {report})")
    with tempfile.TemporaryDirectory() as folder:
        reach = ReachabilityMap(kinematics, cache_path=Path(folder) / "map.npz")
        start = time.perf_counter()
        kept_map, _ = filter_hypotheses(all_hypotheses, FilterConfig(reachability="map"), hand, reach)
        cold = time.perf_counter() - start
        print(f"filter_with_map_cold: {n / cold:.0f} hypotheses/s ({reach.known_cells} cells, {reach.ik_calls} IK)")
        warm_map = ReachabilityMap(kinematics, cache_path=Path(folder) / "map.npz")
        seconds, _ = _median_time(
            lambda: filter_hypotheses(all_hypotheses, FilterConfig(reachability="map"), hand, warm_map), args.repeats)
        print(f"filter_with_map_warm: {n / seconds:.0f} hypotheses/s "
              f"({warm_map.boundary_queries / args.repeats:.0f} boundary-cell IK per run)")
        same = len({id(h) for h in kept_map} & {id(h) for h in kept_ik})
        print(f"map_vs_ik_kept_overlap: {same / max(len(kept_ik), len(kept_map), 1) * 100:.0f} %")
    print(f"poses_checked: {len(stack_poses(all_hypotheses))} hypotheses")


if __name__ == "__main__":
    main()
