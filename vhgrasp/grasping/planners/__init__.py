"""S4 grasp planners: surface-normal (Simox style) and curve-skeleton (Vahrenkamp et al. 2018).

Both return `GraspHypothesis` lists: a 6D pose X_WG of the hand's grasp frame G
(z = approach, x = along the fingers, y = across them) with a preshape name.

    from vhgrasp.grasping.planners import plan_grasps
    hypotheses = plan_grasps(mesh)            # both planners, one distance field
"""

from __future__ import annotations

import trimesh

from vhgrasp.grasping.planners.common import (
    GraspHypothesis,
    OpenHandGeometry,
    PlannerInputError,
    distance_function,
    object_distance_field,
    stack_poses,
    validate_mesh,
)
from vhgrasp.grasping.planners.skeleton import (
    Skeleton,
    SkeletonConfig,
    SkeletonPlannerConfig,
    curve_skeleton,
    plan_skeleton_grasps,
)
from vhgrasp.grasping.planners.surface import SurfacePlannerConfig, plan_surface_grasps

__all__ = [
    "GraspHypothesis",
    "OpenHandGeometry",
    "PlannerInputError",
    "Skeleton",
    "SkeletonConfig",
    "SkeletonPlannerConfig",
    "SurfacePlannerConfig",
    "curve_skeleton",
    "distance_function",
    "object_distance_field",
    "plan_grasps",
    "plan_skeleton_grasps",
    "plan_surface_grasps",
    "stack_poses",
    "validate_mesh",
]


def plan_grasps(
    mesh: trimesh.Trimesh,
    surface: SurfacePlannerConfig | None = SurfacePlannerConfig(),
    skeleton: SkeletonPlannerConfig | None = SkeletonPlannerConfig(),
    hand_geometry: OpenHandGeometry | None = None,
    seed: int = 0,
    max_approach_angle_deg: float | None = None,
) -> list[GraspHypothesis]:
    """Hypotheses of both planners on one mesh (surface first); None leaves a planner out.
    `max_approach_angle_deg`: S5's direction rule on the planners' start poses (see
    `plan_surface_grasps`); `vhgrasp.grasping.filtering.plan_and_filter` passes the filter's."""
    mesh = validate_mesh(mesh)
    hand_geometry = hand_geometry or OpenHandGeometry.from_model()
    resolution = min(c.distance_resolution for c in (surface, skeleton) if c is not None) \
        if (surface or skeleton) else 0.004
    distance_field = object_distance_field(mesh, resolution)
    hypotheses: list[GraspHypothesis] = []
    if surface is not None:
        hypotheses += plan_surface_grasps(mesh, surface, hand_geometry, distance_field, seed=seed,
                                          max_approach_angle_deg=max_approach_angle_deg)
    if skeleton is not None:
        hypotheses += plan_skeleton_grasps(mesh, skeleton, hand_geometry, distance_field,
                                           max_approach_angle_deg=max_approach_angle_deg)
    return hypotheses
