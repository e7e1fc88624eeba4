"""Arm IK with the station's obstacles (the table): the cost of one grasp-pose question.

    .venv/bin/python benchmarks/bench_robot.py [--poses 60]

`ArmKinematics.solve` solves each seed first without the clearance constraint and
adds it only when that solution comes closer than `clearance` to an obstacle. The
baseline, run in the same process on the same poses and seeds, is what solve did
before: every seed with Drake's minimum-distance constraint. Poses are grasp-like
(approach within 65 degrees of straight down, any roll) around where the station
puts objects, some beyond the arm's reach. Prints medians and means per pose, their
ratio, how often the two agree on reachable / not reachable, and the poses only one reaches.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.solvers import Solve
from scipy.spatial.transform import Rotation

from systems.station import StationConfig, station_kinematics
from vhgrasp.grasping.filtering import IK_RESTARTS
from vhgrasp.robot.kinematics import ArmKinematics

OBJECT_XY = (0.66, -0.20)


def grasp_like_poses(count: int, seed: int = 0) -> list[RigidTransform]:
    """Approach (G's z) within 65 degrees of -z, any roll, 2-20 cm above the table around OBJECT_XY
    (a fifth of them 40 cm further out, mostly beyond reach)."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(count):
        tilt = np.radians(rng.uniform(0.0, 65.0))
        R = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)) * Rotation.from_euler("x", np.pi + tilt) \
            * Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
        far = 0.4 if i % 5 == 4 else 0.0
        p = [OBJECT_XY[0] + far + rng.uniform(-0.15, 0.15), OBJECT_XY[1] + rng.uniform(-0.15, 0.15),
             rng.uniform(0.02, 0.20)]
        poses.append(RigidTransform(RotationMatrix(R.as_matrix()), p))
    return poses


def constrained_only(kinematics: ArmKinematics, X_WG: RigidTransform, restarts: int) -> bool:
    """The former solve: every seed with the clearance constraint, `solve`'s own task and tolerances."""
    add_task, evaluate = kinematics.pose_task(X_WG)
    ik, q = kinematics._arm_ik(None, add_task, with_clearance=True)
    q_now = kinematics.plant.GetPositions(kinematics.context)
    for seed_arm in kinematics.seeds(None, restarts):
        seed = q_now.copy()
        seed[kinematics._arm_q_index] = seed_arm
        solution = Solve(ik.prog(), seed)
        if evaluate(solution.GetSolution(q)[kinematics._arm_q_index], solution.is_success()).success:
            return True
    return False


def _timed(function, poses) -> tuple[np.ndarray, list]:
    times, answers = [], []
    for X in poses:
        start = time.perf_counter()
        answers.append(function(X))
        times.append(time.perf_counter() - start)
    return np.array(times), answers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=60)
    args = parser.parse_args()
    config = StationConfig()
    kinematics = station_kinematics(config)
    poses = grasp_like_poses(args.poses)
    kinematics.solve(poses[0])  # warm-up (first-call set-up) outside the timings
    new_t, results = _timed(lambda X: kinematics.solve(X, restarts=IK_RESTARTS), poses)
    old_t, old = _timed(lambda X: constrained_only(kinematics, X, IK_RESTARTS), poses)
    new = [r.success for r in results]
    clear = [kinematics.clearance_at(r.q_arm) >= kinematics.clearance for r in results if r.success]
    print(f"ik_with_obstacles_median: {np.median(new_t) * 1e3:.1f} ms")
    print(f"ik_with_obstacles_mean: {np.mean(new_t) * 1e3:.1f} ms")
    print(f"ik_constrained_only_median: {np.median(old_t) * 1e3:.1f} ms")
    print(f"ik_constrained_only_mean: {np.mean(old_t) * 1e3:.1f} ms")
    print(f"ik_speedup_mean: {np.mean(old_t) / np.mean(new_t):.1f} x")
    print(f"ik_reachable_share: {np.mean(new) * 100:.0f} %")
    new, old = np.array(new), np.array(old)
    print(f"ik_agreement_with_constrained_only: {np.mean(new == old) * 100:.0f} %")
    print(f"ik_reached_only_by_solve: {int(np.sum(new & ~old))} poses")
    print(f"ik_reached_only_by_constrained_only: {int(np.sum(old & ~new))} poses")
    print(f"ik_solutions_clear: {np.mean(clear) * 100 if clear else float('nan'):.0f} %")


if __name__ == "__main__":
    main()
