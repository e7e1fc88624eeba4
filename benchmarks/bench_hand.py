"""Kinematic hand speed: SDF build, closings per second, ground-truth labels per second.

Run: .venv/bin/python benchmarks/bench_hand.py
Single core: the numpy work is pinned to one thread (the figures are per core).
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "IGL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")


import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from timing import median_seconds  # noqa: E402
from vhgrasp.grasping.ground_truth import grasp_quality_labels  # noqa: E402
from vhgrasp.robot.hand import ClosingConfig, KinematicHand  # noqa: E402
from vhgrasp.scene.objects import ObjectLibrary  # noqa: E402
from vhgrasp.grasping.success import PoseUncertainty, perturbed_poses  # noqa: E402
from vhgrasp.grasping.sdf import ObjectSdf  # noqa: E402

REPEATS = 3


def top_down(height: float) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.0, 0.0, height]
    return X


def planner_like_grasps(hand: KinematicHand, mesh: trimesh.Trimesh, sdf: ObjectSdf, count: int,
                        rng: np.random.Generator) -> np.ndarray:
    """Grasps like the surface planner's: approach against the normal of a random surface
    point, random roll about it, backed off in 5 mm steps until the open hand is free."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[faces]
    poses = np.tile(np.eye(4), (count, 1, 1))
    for i, n in enumerate(normals):
        z = -n
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        roll = rng.uniform(0, 2 * np.pi)
        poses[i, :3, :3] = np.stack([np.cos(roll) * x + np.sin(roll) * y,
                                     -np.sin(roll) * x + np.cos(roll) * y, z], axis=1)
    offsets = np.full(count, np.nan)
    for offset in np.arange(0.0, 0.15, 0.005):
        trial = poses.copy()
        trial[:, :3, 3] = points - poses[:, :3, 2] * offset
        free = ~hand.close(trial, sdf, table_z=None, params=ClosingConfig(max_iterations=1)).initial_collision
        offsets = np.where(np.isnan(offsets) & free, offset, offsets)
    offsets = np.nan_to_num(offsets, nan=0.15)
    poses[:, :3, 3] = points - poses[:, :3, 2] * offsets[:, None]
    return poses


def main() -> None:
    hand = KinematicHand()
    can = ObjectLibrary().load("cylinder").mesh
    mesh_10k = trimesh.creation.uv_sphere(radius=0.05, count=[50, 50])  # 9600 faces
    mesh_10k.vertices *= [1.2, 0.8, 1.5]  # an ellipsoid 12 x 8 x 15 cm

    print(f"sdf_build_can ({len(can.faces)} faces): "
          f"{median_seconds(lambda: ObjectSdf.from_mesh(can, cache=False)):.3f} s")
    print(f"sdf_build_{len(mesh_10k.faces)}_faces: "
          f"{median_seconds(lambda: ObjectSdf.from_mesh(mesh_10k, cache=False)):.3f} s")

    sdf = ObjectSdf.from_mesh(can)
    rng = np.random.default_rng(0)
    nominal = perturbed_poses(top_down(0.11), 1000, rng)
    seconds = median_seconds(lambda: hand.close(nominal, sdf))
    print(f"closings_per_second (can, top-down, batch 1000): {len(nominal) / seconds:.0f} 1/s")
    planner_like = planner_like_grasps(hand, can, sdf, 1000, rng)
    seconds = median_seconds(lambda: hand.close(planner_like, sdf))
    print(f"closings_per_second (can, surface-planner-like, batch 1000): {len(planner_like) / seconds:.0f} 1/s")

    uncertainty = PoseUncertainty(num_perturbations=10)
    for name, mesh in (("can", can), (f"{len(mesh_10k.faces)}_faces", mesh_10k)):
        object_sdf = ObjectSdf.from_mesh(mesh)
        grasps = planner_like_grasps(hand, mesh, object_sdf, 100, np.random.default_rng(1))
        seconds = median_seconds(lambda: grasp_quality_labels(grasps, object_sdf, np.random.default_rng(2),
                                                           uncertainty, hand=hand, table_z=None))
        labels = grasp_quality_labels(grasps, object_sdf, np.random.default_rng(2), uncertainty, hand=hand,
                                      table_z=None)
        print(f"labels_per_second_per_core ({name}, 10 perturbations, batch 100): {len(grasps) / seconds:.0f} 1/s")
        print(f"label_share_successful ({name}, surface-planner-like): {np.mean(labels >= 0.8):.2f}")


if __name__ == "__main__":
    main()
