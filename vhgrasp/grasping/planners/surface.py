"""Surface grasp planner (S4), Simox style (`ApproachMovementSurfaceNormal`).

For evenly spread surface points of the (GPIS) mesh: approach against the
outward normal (G's z = -n), a set of rolls about the approach axis, start with
the grasp centre point (GCP) on the surface and back off along -approach until
the open hand is free of collision with the object; keep that pose. Closing the
hand and judging the grasp is the scorer's job, not the planner's.

Beyond Simox, every pose is also tried with its approach tilted about G's y axis
(across the fingers) through the surface point (`SurfacePlannerConfig.tilts_deg`).
Flat faces give only normal approaches that are vertical or horizontal; a low box
lying on the table then has almost no grasp, because the open thumb hangs 7.5 cm
along a vertical approach into the table and horizontal approaches fail S5's
from-above rule. On the six one-touch validation scenes of the sugar box, tilts of
+-30 degrees raised the scenes with a ground-truth P_G >= 0.8 hypothesis from 3 to 6
(5 to 78 such hypotheses each instead of 0 or 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from vhgrasp.grasping.planners.common import (
    GraspHypothesis,
    OpenHandGeometry,
    PlannerInputError,
    back_off_open_hand,
    frames_from_approach_and_axis,
    object_distance_field,
    validate_mesh,
    within_approach_cone,
)

__all__ = ["SurfacePlannerConfig", "plan_surface_grasps"]


@dataclass(frozen=True)
class SurfacePlannerConfig:
    """Args:
        num_points: surface points, spread evenly (Poisson-disc-like, `sample_surface_even`).
            Default 128: on 24 validation scenes the share with at least one hypothesis of
            P_G >= 0.8 (after S5's cheap rules) was 75 % with 64 points and 83 % with 160.
        num_rolls: rolls about the approach axis per point, evenly over 360 degrees. Default 8.
        back_off_step: distance per back-off step [m]. Default 5 mm.
        max_back_off: largest back-off [m]; poses still in collision there are dropped.
            Default 0.15 m (longer than the open thumb reaches beyond the GCP).
        clearance: the open hand counts as free when all its surface points are at least
            this far outside the object [m]. Default 3 mm (about half the hand sample spacing).
        distance_resolution: grid spacing of the object's distance field [m]. Default 4 mm.
        tilts_deg: tilts of the approach about G's y axis through the surface point [deg], each
            applied to every point and roll; 0 is the plain normal approach. Default (0, -30, 30):
            3x the poses to back off and label (see the module docstring for why).
    """

    num_points: int = 128
    num_rolls: int = 8
    back_off_step: float = 0.005
    max_back_off: float = 0.15
    clearance: float = 0.003
    distance_resolution: float = 0.004
    tilts_deg: tuple[float, ...] = (0.0, -30.0, 30.0)

    def __post_init__(self) -> None:
        if int(self.num_points) != self.num_points or self.num_points < 1:
            raise PlannerInputError(f"num_points must be an integer >= 1, got {self.num_points}")
        if int(self.num_rolls) != self.num_rolls or self.num_rolls < 1:
            raise PlannerInputError(f"num_rolls must be an integer >= 1, got {self.num_rolls}")
        if not (self.back_off_step > 0 and self.max_back_off >= 0 and self.clearance >= 0
                and self.distance_resolution > 0):
            raise PlannerInputError("back_off_step and distance_resolution must be > 0, "
                                    "max_back_off and clearance >= 0")
        tilts = tuple(float(t) for t in self.tilts_deg)
        if not tilts or len(set(tilts)) != len(tilts) or not all(np.isfinite(tilts)) \
                or any(abs(t) >= 90.0 for t in tilts):
            raise PlannerInputError(f"tilts_deg must be distinct finite angles in (-90, 90) degrees, "
                                    f"at least one (0 is the normal approach), got {self.tilts_deg}")
        object.__setattr__(self, "tilts_deg", tilts)


def _even_surface_points(mesh: trimesh.Trimesh, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """count points spread evenly over the surface, with the outward normals of their faces."""
    # sample_surface_even rejects points closer than a radius and may return fewer than
    # asked; oversample, then thin by farthest-point selection to exactly `count`.
    points, faces = trimesh.sample.sample_surface_even(mesh, count * 4, seed=seed)
    if len(points) < count:
        points, faces = trimesh.sample.sample_surface(mesh, count * 4, seed=seed)
    chosen = [0]
    nearest = np.linalg.norm(points - points[0], axis=1)
    for _ in range(min(count, len(points)) - 1):
        index = int(np.argmax(nearest))
        chosen.append(index)
        nearest = np.minimum(nearest, np.linalg.norm(points - points[index], axis=1))
    chosen = np.array(chosen)
    return points[chosen], mesh.face_normals[faces[chosen]]


def _turns_about(axis: int, angles: np.ndarray) -> np.ndarray:
    """(n, 4, 4) rotations by `angles` [rad] about G's axis `axis` (0 x, 1 y, 2 z) through its
    origin; right-multiplied onto X_WG they turn the hand about its own axis."""
    turns = np.tile(np.eye(4), (len(angles), 1, 1))
    turns[:, :3, :3] = Rotation.from_rotvec(np.outer(angles, np.eye(3)[axis])).as_matrix()
    return turns


def plan_surface_grasps(
    mesh: trimesh.Trimesh,
    config: SurfacePlannerConfig = SurfacePlannerConfig(),
    hand_geometry: OpenHandGeometry | None = None,
    distance_field=None,
    seed: int = 0,
    max_approach_angle_deg: float | None = None,
) -> list[GraspHypothesis]:
    """Surface-normal power-grasp hypotheses on a watertight mesh (world frame).

    Args:
        mesh: the (estimated) object surface, watertight (`validate_mesh`).
        config: sampling and back-off parameters.
        hand_geometry: the open hand's collision surface in G (default
            `OpenHandGeometry.from_model()`, the kinematic hand's).
        distance_field: an `ObjectSdf` or a signed distance (> 0 outside) callable on (..., 3)
            points; default `object_distance_field(mesh, config.distance_resolution)` (pass one
            to reuse it across planners).
        seed: seed of the surface sampling.
        max_approach_angle_deg: when given, S5's direction rule on the start poses
            (`within_approach_cone`): those approaching farther from straight down are not
            backed off nor returned, the rest come out as without it.
    Returns:
        Hypotheses (planner "surface", preshape "power") in point, roll, tilt order (tilt
        fastest); metadata: surface_point, surface_normal, roll [rad], tilt [rad], back_off [m].
        Poses still colliding at `max_back_off` are left out.
    """
    mesh = validate_mesh(mesh)
    hand_geometry = hand_geometry or OpenHandGeometry.from_model()
    distance_field = distance_field or object_distance_field(mesh, config.distance_resolution)
    points, normals = _even_surface_points(mesh, config.num_points, seed)

    rolls = np.arange(config.num_rolls) * (2 * np.pi / config.num_rolls)
    approach = np.repeat(-normals, len(rolls), axis=0)
    # Roll 0 puts G's y along the projection of world z (or of world x for horizontal
    # surfaces' normals along z); the rolls turn it about the approach axis.
    reference = np.where(np.abs(normals[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    base = frames_from_approach_and_axis(-normals, reference, points)
    rolled = np.einsum("pij,rjk->prik", base, _turns_about(2, rolls))
    assert np.allclose(rolled[..., :3, 2].reshape(-1, 3), approach)
    # A tilt turns about G's y through the GCP (the surface point), so it leaves the point fixed.
    tilts = np.radians(np.asarray(config.tilts_deg))
    start = np.einsum("prij,tjk->prtik", rolled, _turns_about(1, tilts)).reshape(-1, 4, 4)

    candidates = np.arange(len(start)) if max_approach_angle_deg is None else \
        np.flatnonzero(within_approach_cone(start, max_approach_angle_deg))
    poses, distances, free = back_off_open_hand(start[candidates], hand_geometry, distance_field, config)

    kept_rows = np.flatnonzero(free)
    kept = candidates[kept_rows]
    metadata = []
    for row, index in zip(kept_rows, kept):
        point_index, rest = divmod(int(index), len(rolls) * len(tilts))
        roll_index, tilt_index = divmod(rest, len(tilts))
        metadata.append({"surface_point": points[point_index].copy(), "surface_normal": normals[point_index].copy(),
                         "roll": float(rolls[roll_index]), "tilt": float(tilts[tilt_index]),
                         "back_off": float(distances[row])})
    return GraspHypothesis.batch(poses[kept_rows], metadata, preshape="power", planner="surface")
