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

import numba
import numpy as np
import trimesh

from vhgrasp.grasping.quality import as_rigid_transform, as_rigid_transforms
from vhgrasp.grasping.sdf import BAND_STEPS, MeshError, ObjectSdf, distance_at

__all__ = [
    "GraspHypothesis",
    "PlannerInputError",
    "OpenHandGeometry",
    "object_distance_field",
    "distance_function",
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

    @classmethod
    def batch(cls, X_WG: np.ndarray, metadata: Sequence[dict], preshape: str = "power",
              planner: str = "") -> list["GraspHypothesis"]:
        """One hypothesis per pose of X_WG (N, 4, 4), with its metadata, the poses validated
        at once (`quality.as_rigid_transforms`) rather than one by one."""
        poses = as_rigid_transforms(X_WG)
        if len(metadata) != len(poses):
            raise PlannerInputError(f"{len(poses)} poses but {len(metadata)} metadata dicts")
        hypotheses = []
        for pose, info in zip(poses, metadata):
            hypothesis = cls.__new__(cls)
            hypothesis.X_WG, hypothesis.preshape, hypothesis.planner = pose, preshape, planner
            hypothesis.score, hypothesis.metadata = None, info
            hypotheses.append(hypothesis)
        return hypotheses

    @property
    def p_WG(self) -> np.ndarray:
        """Grasp centre point in the world."""
        return self.X_WG[:3, 3]

    @property
    def approach(self) -> np.ndarray:
        """Unit approach direction in the world (G's z axis)."""
        return self.X_WG[:3, 2]


def approach_angles_from_down(X_WG: np.ndarray) -> np.ndarray:
    """Angle [rad] between each pose's approach (G's z) and the world's -z."""
    approach = np.asarray(X_WG, float).reshape(-1, 4, 4)[:, :3, 2]
    return np.arccos(np.clip(-approach[:, 2], -1.0, 1.0))


def within_approach_cone(X_WG: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """S5's direction rule: per pose, whether its approach lies within `max_angle_deg` of
    straight down. The planners apply it to their start poses when asked (a back-off moves a
    pose along its approach and leaves the direction as it is, so what they skip is exactly
    what the filter would remove)."""
    return approach_angles_from_down(X_WG) <= np.deg2rad(max_angle_deg) + 1e-12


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
# The open hand as points in G, and the object's distance
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class OpenHandGeometry:
    """Points on the collision surfaces of the open (preshaped) hand, in the grasp frame G.

    The one source of the points is `vhgrasp.robot.hand.KinematicHand.hand_surface_points`
    (capsule rings and palm-box faces from the `vhgrasp.robot.armar6` tables the URDFs are
    generated from; tests/test_planners.py checks that they lie on the URDF's collision
    shapes), so planners, filter and the closing hand see the same open hand. Its shape
    is fixed in G, so a collision check of many poses is one transform of these points
    per pose plus one distance lookup.

    Attributes:
        points_G: (M, 3) surface points in G [m].
        links: (M,) link name of each point ("palm" for the palm box), or () if unknown.
    """

    points_G: np.ndarray
    links: tuple[str, ...] = ()

    @classmethod
    def from_hand(cls, hand=None, q_open=None, ring: int = 8, palm_spacing: float = 0.01) -> "OpenHandGeometry":
        """The open hand of a `vhgrasp.robot.hand.KinematicHand` at the identity grasp pose.

        Args:
            hand: the kinematic hand (default `vhgrasp.robot.hand.default_hand()`).
            q_open: the finger joints of the preshape (default: the hand's "power" preshape,
                all joints at 0 = open).
            ring: points around each phalanx capsule (default 8, ~7.5 mm apart on its
                9.5 mm radius; rings every radius along the axis, plus the caps).
            palm_spacing: sample spacing on the palm box faces [m] (default 1 cm).
        """
        from vhgrasp.robot.hand import default_hand

        hand = hand or default_hand()
        if not (0.0005 <= palm_spacing <= 0.05):
            raise PlannerInputError(f"palm_spacing must be in [0.5 mm, 5 cm], got {palm_spacing}")
        q_open = hand.preshape("power") if q_open is None else np.asarray(q_open, float)
        points = hand.hand_surface_points(q_open, np.eye(4), ring=ring, palm_spacing=palm_spacing)
        links = hand.hand_surface_links(ring=ring, palm_spacing=palm_spacing)
        points = np.array(points, float).reshape(-1, 3)
        points.setflags(write=False)  # shared (cached) instances must not be edited
        return cls(points, tuple(links))

    @classmethod
    def from_model(cls, spacing: float = 0.01) -> "OpenHandGeometry":
        """The default hand's open geometry, palm sampled every `spacing` [m] (`from_hand`)."""
        return _default_open_hand(float(spacing))

    def in_world(self, X_WG: np.ndarray) -> np.ndarray:
        """(N, M, 3) hand points at the N poses X_WG (N, 4, 4)."""
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        # Batched matmul (BLAS) is several times faster than einsum here.
        return np.matmul(self.points_G[None], X_WG[:, :3, :3].transpose(0, 2, 1)) + X_WG[:, None, :3, 3]


@lru_cache(maxsize=4)
def _default_open_hand(spacing: float) -> OpenHandGeometry:
    return OpenHandGeometry.from_hand(palm_spacing=spacing)


def object_distance_field(mesh: trimesh.Trimesh, resolution: float = 0.004, band_steps: int = BAND_STEPS):
    """The signed distance grid (`vhgrasp.grasping.sdf.ObjectSdf`, cached per mesh) the planners use.

    One distance for planners, baseline score and closing hand (exact within `band_steps`, by
    default five, grid steps of the surface, see `vhgrasp.grasping.sdf`). Outside the grid
    (15 mm beyond the mesh bounds) it returns the distance to the bounding box, a lower bound:
    far hand points count as free, as they are.
    """
    mesh = validate_mesh(mesh)
    if not (np.isfinite(resolution) and resolution > 0):
        raise PlannerInputError(f"distance resolution must be > 0 [m], got {resolution}")
    try:
        return ObjectSdf.from_mesh(mesh, spacing=float(resolution), margin=max(0.015, 2 * float(resolution)),
                                   band_steps=band_steps)
    except MeshError as error:
        raise PlannerInputError(str(error)) from None


def estimate_distance_field(estimate, spacing: float, error: type[Exception] = PlannerInputError):
    """The `ObjectSdf` of an estimated surface given as its watertight mesh (e.g. the GPIS
    0-level mesh: validated and built by `object_distance_field`, cached per mesh) or as the
    ObjectSdf itself; anything else raises `error` (the caller's input error class)."""
    if isinstance(estimate, ObjectSdf):
        return estimate
    if isinstance(estimate, trimesh.Trimesh):
        return object_distance_field(estimate, spacing)  # PlannerInputError says what is wrong with it
    raise error(f"the estimate must be a trimesh.Trimesh (the GPIS 0-level mesh) or its ObjectSdf, "
                f"got {type(estimate).__name__}")


def distance_function(distance_field) -> Callable[[np.ndarray], np.ndarray]:
    """A signed-distance callable (> 0 outside) from an `ObjectSdf` or a callable."""
    if hasattr(distance_field, "distance"):
        return distance_field.distance
    if not callable(distance_field):
        raise PlannerInputError(f"distance_field must be an ObjectSdf or a callable, got "
                                f"{type(distance_field).__name__}")
    return distance_field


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
    offsets = _back_off_offsets(step, max_distance)
    X = np.array(X_WG, float).reshape(-1, 4, 4)
    distances = np.zeros(len(X))
    free = np.zeros(len(X), bool)
    active = np.arange(len(X))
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


def _back_off_offsets(step: float, max_distance: float) -> np.ndarray:
    """The back-off distances tried, 0, step, ... up to max_distance (at least 0)."""
    if not (step > 0 and max_distance >= 0):
        raise PlannerInputError(f"back-off step must be > 0 and max >= 0, got {step}, {max_distance}")
    return np.arange(0.0, max_distance + 1e-12, step)


def hand_collision_check(hand_geometry: OpenHandGeometry, distance_field,
                         clearance: float = 0.0, table_z: float | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """A batch collision test of the open hand: any hand point closer than clearance to the object.

    Args:
        distance_field: an `ObjectSdf` or a signed-distance callable (> 0 outside).
        table_z: if given, hand points below table_z + clearance also count as collisions.
    """
    distance = distance_function(distance_field)
    coarse = OpenHandGeometry(hand_geometry.points_G[::8])

    def hits(geometry: OpenHandGeometry, X: np.ndarray) -> np.ndarray:
        points = geometry.in_world(X)
        hit = (distance(points) < clearance).any(axis=1)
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


def back_off_open_hand(start: np.ndarray, hand_geometry: OpenHandGeometry, distance_field, config):
    """`back_off_until_free` of the open hand against the object, with a planner config's
    `back_off_step`, `max_back_off` and `clearance`: (poses, distances, free).

    On an `ObjectSdf` all poses and back-off steps go through one compiled loop
    (`_first_free_offsets`: per pose, the steps in order, the hand points in the order of
    `hand_collision_check`, stopping at the first point closer than the clearance): the
    same test as `back_off_until_free` with `hand_collision_check`, without a numpy pass
    per step."""
    if not isinstance(distance_field, ObjectSdf):
        in_collision = hand_collision_check(hand_geometry, distance_field, config.clearance)
        return back_off_until_free(start, in_collision, config.back_off_step, config.max_back_off)
    offsets = _back_off_offsets(config.back_off_step, config.max_back_off)
    X = np.array(start, float).reshape(-1, 4, 4)
    points = hand_geometry.points_G
    # Every 8th point first (where most colliding trials are caught), then the others.
    order = np.concatenate([np.arange(0, len(points), 8), np.setdiff1d(np.arange(len(points)),
                                                                       np.arange(0, len(points), 8))])
    step = _first_free_offsets(np.ascontiguousarray(points[order]), np.ascontiguousarray(X), offsets,
                               float(config.clearance), distance_field.values, distance_field.origin,
                               distance_field.spacing, distance_field.bounds)
    free = step >= 0
    distances = np.where(free, offsets[np.maximum(step, 0)], offsets[-1])  # never free: the last tried
    X[:, :3, 3] -= distances[:, None] * X[:, :3, 2]
    return X, distances, free


@numba.njit(cache=True, inline="always")
def _hand_point_clear(X, i, offset, point, clearance, values, origin, spacing, bounds):  # pragma: no cover
    """Whether hand point `point` (hand frame) of pose i backed off by `offset` is >= clearance away."""
    tx = X[i, 0, 3] - offset * X[i, 0, 2]
    ty = X[i, 1, 3] - offset * X[i, 1, 2]
    tz = X[i, 2, 3] - offset * X[i, 2, 2]
    x = X[i, 0, 0] * point[0] + X[i, 0, 1] * point[1] + X[i, 0, 2] * point[2] + tx
    y = X[i, 1, 0] * point[0] + X[i, 1, 1] * point[1] + X[i, 1, 2] * point[2] + ty
    z = X[i, 2, 0] * point[0] + X[i, 2, 1] * point[1] + X[i, 2, 2] * point[2] + tz
    return not distance_at(values, origin, spacing, bounds, x, y, z) < clearance


@numba.njit(cache=True, parallel=True)
def _first_free_offsets(points_G, X, offsets, clearance, values, origin, spacing, bounds):  # pragma: no cover
    """Index of the first offset at which no hand point is closer than `clearance` (-1: none).

    Poses run in parallel. At each offset the point that collided at the previous one is
    tried first: a step of a few millimetres rarely frees it, so most colliding steps cost
    one lookup. Whether a step is free does not depend on the order the points are tried in,
    so the result is that of the plain scan."""
    n, m = X.shape[0], points_G.shape[0]
    result = np.full(n, -1, np.int64)
    for i in numba.prange(n):
        last = -1
        for k in range(offsets.shape[0]):
            hit = False
            if last >= 0 and not _hand_point_clear(X, i, offsets[k], points_G[last], clearance,
                                                   values, origin, spacing, bounds):
                hit = True
            else:
                for j in range(m):
                    if j != last and not _hand_point_clear(X, i, offsets[k], points_G[j], clearance,
                                                           values, origin, spacing, bounds):
                        hit = True
                        last = j
                        break
            if not hit:
                result[i] = k
                break
    return result


__all__ += ["hand_collision_check", "back_off_open_hand"]
