"""What the grasp planners share: the hypothesis type, mesh checks, the open hand, distances, back-off.

Frames: a hypothesis is the pose X_WG of the hand's grasp frame G (the `gcp`
frame of `models/armar6/armar6_hand.urdf`) in the world W: G's z axis is the
approach direction (out of the inner palm), G's x axis runs along the open
fingers, so the fingers curl in G's x-z plane and an object part to be wrapped
should lie along G's y axis (across the fingers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Sequence

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from vhgrasp.quality import InvalidPoseError, as_rigid_transform

__all__ = [
    "GraspHypothesis",
    "PlannerInputError",
    "OpenHandGeometry",
    "MeshDistanceField",
    "validate_mesh",
    "stack_poses",
    "frames_from_approach_and_axis",
    "back_off_until_free",
]


class PlannerInputError(ValueError):
    """A planner got unusable input (an empty or open mesh, a bad parameter); the message says what to do."""


@dataclass
class GraspHypothesis:
    """One 6D hand pose with a preshape, as a planner proposed it.

    Attributes:
        X_WG: 4x4 pose of the grasp frame G in the world (validated as a rigid transform).
        preshape: name of the hand preshape to close from ("power": the only one ARMAR-6 uses here).
        planner: which planner made it ("surface", "skeleton").
        score: the planner's own quality, if it computed one (None: not scored).
        metadata: planner details, e.g. the source surface point and normal, the skeleton
            segment and its local radius, the back-off distance.
    """

    X_WG: np.ndarray
    preshape: str = "power"
    planner: str = ""
    score: float | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.X_WG = as_rigid_transform(self.X_WG)

    @property
    def p_WG(self) -> np.ndarray:
        """Grasp centre point in the world."""
        return self.X_WG[:3, 3]

    @property
    def approach(self) -> np.ndarray:
        """Unit approach direction in the world (G's z axis)."""
        return self.X_WG[:3, 2]


def stack_poses(hypotheses: Sequence[GraspHypothesis]) -> np.ndarray:
    """The hypotheses' X_WG as one (N, 4, 4) array (N may be 0)."""
    if len(hypotheses) == 0:
        return np.zeros((0, 4, 4))
    return np.stack([h.X_WG for h in hypotheses])


def validate_mesh(mesh, name: str = "mesh") -> trimesh.Trimesh:
    """The mesh if it can be planned on: a non-empty, watertight triangle mesh with volume.

    Raises `PlannerInputError` otherwise (a GPIS marching-cubes mesh that touches
    the sampling box is open: enlarge the box or close it with
    `trimesh.repair.fill_holes`).
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise PlannerInputError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise PlannerInputError(f"{name} is empty (no faces): nothing to plan grasps on; "
                                "check the GPIS surface extraction (is the level set inside the box?)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise PlannerInputError(f"{name} has NaN or infinite vertices")
    if not mesh.is_watertight:
        raise PlannerInputError(
            f"{name} is not watertight ({len(mesh.faces)} faces): outward normals and inside/outside "
            "are undefined on an open surface; close it (trimesh.repair.fill_holes, or extract the "
            "GPIS level set in a box that encloses the whole object)")
    if abs(mesh.volume) < 1e-9:
        raise PlannerInputError(f"{name} encloses no volume ({mesh.volume:.3g} m^3)")
    if mesh.volume < 0:
        mesh = mesh.copy()
        mesh.invert()  # inward-facing winding: flip so normals point out
    return mesh


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def frames_from_approach_and_axis(approach: np.ndarray, y_axis: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses with G's z = approach, G's y = y_axis made orthogonal to it, at positions.

    Rows where y_axis is (nearly) parallel to the approach get an arbitrary perpendicular y.
    """
    z = _unit(np.asarray(approach, float).reshape(-1, 3))
    y = np.asarray(y_axis, float).reshape(-1, 3)
    y = y - (y * z).sum(1, keepdims=True) * z
    degenerate = np.linalg.norm(y, axis=1) < 1e-6
    if np.any(degenerate):
        helper = np.where(np.abs(z[degenerate, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        y[degenerate] = np.cross(z[degenerate], helper)
    y = _unit(y)
    x = np.cross(y, z)
    X = np.tile(np.eye(4), (len(z), 1, 1))
    X[:, :3, 0], X[:, :3, 1], X[:, :3, 2] = x, y, z
    X[:, :3, 3] = np.asarray(positions, float).reshape(-1, 3)
    return X


# --------------------------------------------------------------------------
# The open hand as points in G
# --------------------------------------------------------------------------


def _sample_box(size: np.ndarray, spacing: float) -> np.ndarray:
    """A regular grid of points on each face of a box centred at the origin."""
    half = np.asarray(size, float) / 2
    points = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(np.ceil(2 * half[a] / spacing)) + 1) for a in (u, v))
        gu, gv = np.meshgrid(np.linspace(-half[u], half[u], nu), np.linspace(-half[v], half[v], nv))
        for sign in (-1.0, 1.0):
            face = np.zeros((gu.size, 3))
            face[:, u], face[:, v], face[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            points.append(face)
    return np.unique(np.concatenate(points).round(9), axis=0)


def _sample_capsule(radius: float, length: float, spacing: float) -> np.ndarray:
    """Rings on a capsule's cylinder (axis z, centred) and Fibonacci points on its end caps."""
    n_around = max(6, int(np.ceil(2 * np.pi * radius / spacing)))
    n_along = max(2, int(np.ceil(length / spacing)) + 1)
    theta = np.arange(n_around) * 2 * np.pi / n_around
    z = np.linspace(-length / 2, length / 2, n_along)
    tt, zz = np.meshgrid(theta, z)
    side = np.column_stack([radius * np.cos(tt.ravel()), radius * np.sin(tt.ravel()), zz.ravel()])
    n_cap = max(6, int(np.ceil(2 * np.pi * radius**2 / spacing**2)))
    from vhgrasp.geometry import fibonacci_sphere
    sphere = fibonacci_sphere(2 * n_cap) * radius
    top = sphere[sphere[:, 2] > 0] + [0, 0, length / 2]
    bottom = sphere[sphere[:, 2] < 0] - [0, 0, length / 2]
    return np.concatenate([side, top, bottom])


@lru_cache(maxsize=4)
def _model_open_hand_points(spacing: float) -> tuple[np.ndarray, tuple[str, ...]]:
    """Surface samples of the hand URDF's collision shapes at all finger joints 0, in G."""
    from pydrake.geometry import Box, Capsule
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from vhgrasp import armar6
    from vhgrasp.robot import make_parser

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    hand = make_parser(plant).AddModelsFromUrl(armar6.HAND_URL)[0]
    plant.Finalize()
    diagram = builder.Build()
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    inspector = scene_graph.model_inspector()
    frame_G = plant.GetFrameByName("gcp", hand)
    points, links = [], []
    for body_index in plant.GetBodyIndices(hand):
        body = plant.get_body(body_index)
        X_GB = plant.CalcRelativeTransform(context, frame_G, body.body_frame()).GetAsMatrix4()
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry_id)
            X_BS = inspector.GetPoseInFrame(geometry_id).GetAsMatrix4()
            if isinstance(shape, Box):
                local = _sample_box(np.array([shape.width(), shape.depth(), shape.height()]), spacing)
            elif isinstance(shape, Capsule):
                local = _sample_capsule(shape.radius(), shape.length(), spacing)
            else:  # the generated hand has only boxes and capsules
                raise NotImplementedError(f"hand collision shape {type(shape).__name__} is not sampled")
            X_GS = X_GB @ X_BS
            points.append(local @ X_GS[:3, :3].T + X_GS[:3, 3])
            links.extend([body.name()] * len(local))
    return np.concatenate(points), tuple(links)


@dataclass(frozen=True)
class OpenHandGeometry:
    """Points on the collision surfaces of the open (preshaped) hand, in the grasp frame G.

    The open hand's shape is fixed in G, so a collision check of many poses is one
    transform of these points per pose plus one distance-field lookup.

    Attributes:
        points_G: (M, 3) surface points in G [m].
        links: (M,) link name of each point.
    """

    points_G: np.ndarray
    links: tuple[str, ...] = ()

    @classmethod
    def from_model(cls, spacing: float = 0.01) -> "OpenHandGeometry":
        """From the hand URDF's collision shapes (palm box, phalanx capsules), joints at 0 (open).

        Args:
            spacing: approximate distance between surface samples [m].
        """
        if not (0.0005 <= spacing <= 0.05):
            raise PlannerInputError(f"spacing must be in [0.5 mm, 5 cm], got {spacing}")
        points, links = _model_open_hand_points(float(spacing))
        return cls(points.copy(), links)

    @classmethod
    def from_hand(cls, hand, q_open=None) -> "OpenHandGeometry":
        """From a kinematic hand's `hand_surface_points(q, X_WG)` at the identity pose.

        Args:
            hand: an object with `hand_surface_points(q (14,), X_WG (1, 4, 4))`, e.g.
                `vhgrasp.hand.KinematicHand`.
            q_open: the finger joints of the preshape (default: the hand's `q_open` or
                `preshape("power")` if it has one, else all 14 joints at 0 = open).
        """
        if q_open is None:
            if hasattr(hand, "preshape"):
                q_open = hand.preshape("power")
            else:
                q_open = getattr(hand, "q_open", np.zeros(14))
        points = np.asarray(hand.hand_surface_points(np.asarray(q_open, float), np.eye(4)[None]), float)
        return cls(points.reshape(-1, 3))

    def in_world(self, X_WG: np.ndarray) -> np.ndarray:
        """(N, M, 3) hand points at the N poses X_WG (N, 4, 4)."""
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        # Batched matmul (BLAS) is several times faster than einsum here.
        return np.matmul(self.points_G[None], X_WG[:, :3, :3].transpose(0, 2, 1)) + X_WG[:, None, :3, 3]


# --------------------------------------------------------------------------
# Distance to the object
# --------------------------------------------------------------------------


class MeshDistanceField:
    """Signed distance to a watertight mesh, positive outside, on a regular grid (trilinear lookup).

    Built once per object: grid node distances are nearest distances to a dense,
    even surface sampling (scipy cKDTree), signed by the face normal at that sample
    (99.9 % agreement with ray-cast inside tests on the drill, ~10x faster).
    Outside the grid the distance is extrapolated as the distance to the grid box
    plus the border value, which is exact enough for collision checks (far = free).

    Args:
        mesh: watertight mesh (checked by `validate_mesh`).
        resolution: grid spacing [m]; errors are about half of it near edges.
        margin: how far the grid extends beyond the mesh bounds [m].
        surface_samples: number of surface samples for the nearest-point search.
    """

    def __init__(self, mesh: trimesh.Trimesh, resolution: float = 0.004, margin: float = 0.03,
                 surface_samples: int = 20000, seed: int = 0):
        mesh = validate_mesh(mesh)
        if not (resolution > 0 and margin >= 0):
            raise PlannerInputError(f"resolution must be > 0 and margin >= 0, got {resolution}, {margin}")
        lo, hi = mesh.bounds[0] - margin, mesh.bounds[1] + margin
        shape = np.maximum(np.ceil((hi - lo) / resolution).astype(int) + 1, 2)
        if np.prod(shape) > 8_000_000:
            raise PlannerInputError(f"distance grid {shape.tolist()} is too large; raise the resolution "
                                    f"(now {resolution} m) for an object of extents {mesh.extents.round(3)}")
        self.origin, self.resolution, self.shape = lo, float(resolution), shape
        samples, face_index = trimesh.sample.sample_surface_even(mesh, surface_samples, seed=seed)
        self._normals = mesh.face_normals[face_index]
        self._samples = samples
        self._tree = cKDTree(samples)
        axes = [lo[i] + resolution * np.arange(shape[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        self.values = self._exact(grid).reshape(shape)

    def _exact(self, points: np.ndarray) -> np.ndarray:
        distance, index = self._tree.query(points, workers=1)
        side = np.einsum("ij,ij->i", points - self._samples[index], self._normals[index])
        return np.where(side < 0, -distance, distance)

    def __call__(self, points) -> np.ndarray:
        """Signed distance [m] at points (..., 3); > 0 outside, < 0 inside."""
        points = np.asarray(points, float)
        coords = (points.reshape(-1, 3) - self.origin) / self.resolution
        upper = self.shape - 1.000001
        inside_box = np.all((coords >= 0) & (coords <= upper), axis=1)
        # Outside the grid box: border value plus the distance to the box (cheap, and
        # most points of a hand pose are there).
        result = np.empty(len(coords))
        far = ~inside_box
        if np.any(far):
            clamped = np.clip(coords[far], 0, upper)
            beyond = (coords[far] - clamped) * self.resolution
            result[far] = self._trilinear(clamped) + np.sqrt(np.einsum("ij,ij->i", beyond, beyond))
        result[inside_box] = self._trilinear(coords[inside_box])
        return result.reshape(points.shape[:-1])

    def _trilinear(self, coords: np.ndarray) -> np.ndarray:
        # By hand on the raveled grid: ~3x faster than ndimage.map_coordinates.
        corner = coords.astype(np.int64)
        t = coords - corner
        ny, nz = self.shape[1], self.shape[2]
        base = (corner[:, 0] * ny + corner[:, 1]) * nz + corner[:, 2]
        v = self.values.ravel()
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        sx, sy = ny * nz, nz
        c00 = v[base] * (1 - tx) + v[base + sx] * tx
        c10 = v[base + sy] * (1 - tx) + v[base + sx + sy] * tx
        c01 = v[base + 1] * (1 - tx) + v[base + sx + 1] * tx
        c11 = v[base + sy + 1] * (1 - tx) + v[base + sx + sy + 1] * tx
        return (c00 * (1 - ty) + c10 * ty) * (1 - tz) + (c01 * (1 - ty) + c11 * ty) * tz


# --------------------------------------------------------------------------
# Back-off
# --------------------------------------------------------------------------


def back_off_until_free(
    X_WG: np.ndarray,
    in_collision: Callable[[np.ndarray], np.ndarray],
    step: float,
    max_distance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move each pose back along its -approach (-G z) in steps until it is collision free.

    Args:
        X_WG: (N, 4, 4) start poses.
        in_collision: maps (K, 4, 4) poses to a (K,) bool array (True: the open hand collides).
        step: back-off step [m] (> 0).
        max_distance: give up beyond this distance [m].
    Returns:
        (poses (N, 4, 4) at the first free distance, distances (N,), free (N,) bool); poses
        that never became free keep their last tried pose and free False.
    """
    if not (step > 0 and max_distance >= 0):
        raise PlannerInputError(f"back-off step must be > 0 and max >= 0, got {step}, {max_distance}")
    X = np.array(X_WG, float).reshape(-1, 4, 4)
    distances = np.zeros(len(X))
    free = np.zeros(len(X), bool)
    active = np.arange(len(X))
    offsets = np.arange(0.0, max_distance + 1e-12, step)
    start = X.copy()
    for offset in offsets:
        if len(active) == 0:
            break
        trial = start[active].copy()
        trial[:, :3, 3] -= offset * trial[:, :3, 2]
        colliding = np.asarray(in_collision(trial), bool)
        X[active] = trial
        distances[active] = offset
        free[active[~colliding]] = True
        active = active[colliding]
    return X, distances, free


def hand_collision_check(hand_geometry: OpenHandGeometry, distance_field: Callable,
                         clearance: float = 0.0, table_z: float | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """A batch collision test of the open hand: any hand point closer than clearance to the object.

    With table_z, hand points below table_z + clearance also count as collisions.
    """
    coarse = OpenHandGeometry(hand_geometry.points_G[::8])

    def hits(geometry: OpenHandGeometry, X: np.ndarray) -> np.ndarray:
        points = geometry.in_world(X)
        hit = (distance_field(points) < clearance).any(axis=1)
        if table_z is not None:
            hit |= (points[..., 2] < table_z + clearance).any(axis=1)
        return hit

    def in_collision(X_WG: np.ndarray) -> np.ndarray:
        # Every 8th point first: a pose that collides there collides; only the others
        # need all points (most back-off trials collide, so this saves most lookups).
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        hit = hits(coarse, X_WG)
        rest = np.flatnonzero(~hit)
        if len(rest):
            hit[rest] = hits(hand_geometry, X_WG[rest])
        return hit
    return in_collision


__all__.append("hand_collision_check")
