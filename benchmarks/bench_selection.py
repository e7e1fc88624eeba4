"""S7's estimate check (`vhgrasp.grasping.selection`): what `--scorer dnn+check` adds to an observation.

The network's best 5 of the planners' hypotheses on a procedural can are closed on the
estimate (here the can's own mesh) under 50 perturbed poses each. The estimate's distance
grid is built once per mesh and shared with the baseline score (`object_distance_field`'s
cache); it is timed on its own. The paper's S7 (`select_best`) is timed in the same process
as the reference.

Prints `name: value unit`, medians over repeats.
"""

from __future__ import annotations

import numpy as np
from timing import median_seconds

from vhgrasp.grasping.filtering import FilterConfig, filter_hypotheses
from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.scene.objects import ObjectLibrary
from vhgrasp.grasping.planners import plan_grasps, stack_poses
from vhgrasp.grasping.selection import EstimateCheck, checked_selection_values, select_best


def main() -> None:
    mesh = ObjectLibrary().load("cylinder").mesh
    kept, _ = filter_hypotheses(plan_grasps(mesh), FilterConfig(reachability="none"))
    poses = stack_poses(kept)
    scores = np.random.default_rng(0).random(len(poses))
    check = EstimateCheck()
    sdf_build = median_seconds(lambda: ObjectSdf.from_mesh(mesh, spacing=check.sdf_spacing, cache=False), repeats=3)
    sdf = ObjectSdf.from_mesh(mesh, spacing=check.sdf_spacing)
    checked = median_seconds(lambda: checked_selection_values(scores, poses, sdf, check), repeats=5)
    argmax = median_seconds(lambda: select_best(scores), repeats=5)
    print(f"selection_hypotheses: {len(poses)} count")
    print(f"selection_estimate_sdf_build_s: {sdf_build:.3f} s")
    print(f"selection_estimate_check_{check.top_k}x{check.perturbations}_s: {checked:.3f} s")
    print(f"selection_argmax_ms: {argmax * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
