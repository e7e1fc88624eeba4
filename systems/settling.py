"""An object dropped on a compliant table: how a mesh settles in Drake contact.

`drop_on_table` builds a minimal plant (the object and a table, nothing of the station) and
simulates it, to check that a mesh of the object library rests where `resting_pose` puts it
(tests/test_objects.py, benchmarks/bench_objects.py). It lives with the systems because it
runs a Simulator; the object library itself (`vhgrasp.scene.objects`) is plain geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vhgrasp.scene.object_bodies import add_object_to_plant
from vhgrasp.scene.objects import GraspObject, resting_pose

__all__ = ["DropResult", "drop_on_table"]


@dataclass(frozen=True)
class DropResult:
    lowest_z: float  # lowest point of the mesh after the drop (m); below 0 is penetration
    max_speed: float  # fastest mesh point (m/s)
    wall_seconds: float  # wall-clock time of the simulation


def drop_on_table(obj: GraspObject, seconds: float = 1.0, xy=(0.05, -0.02), yaw: float = 0.3) -> DropResult:
    """Drops `obj` with `resting_pose` on a compliant table (a minimal plant: 1 ms, lagged SAP,
    hydroelastic with fallback) and reports how it lies after `seconds`."""
    import time

    from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                         DiscreteContactApproximation)
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from vhgrasp.grasping.friction import FrictionConfig

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kLagged)
    plant.set_contact_model(ContactModel.kHydroelasticWithFallback)
    # The station's friction table (vhgrasp/grasping/friction.py): the table's coefficient here, the
    # object's in add_object_to_plant, so that the object-table pair is the station's 0.8.
    mu_table = FrictionConfig().geometry_coefficients().table
    table = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(mu_table, mu_table), properties=table)
    AddCompliantHydroelasticProperties(0.1, 1e7, table)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]), Box(1.0, 1.0, 0.1),
                                    "table", table)
    body = add_object_to_plant(plant, obj)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetFreeBodyPose(plant_context, body, resting_pose(obj, xy=xy, yaw=yaw))
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(seconds)
    wall = time.perf_counter() - start
    X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
    V_WO = plant.EvalBodySpatialVelocityInWorld(plant_context, body)
    p_WV = X_WO.multiply(obj.mesh.vertices.T).T
    v_WV = V_WO.translational() + np.cross(V_WO.rotational(), p_WV - X_WO.translation())
    return DropResult(float(p_WV[:, 2].min()), float(np.linalg.norm(v_WV, axis=1).max()), wall)
