"""A `GraspObject` as a Drake body: `add_object_to_plant`.

The body has the object's real mass (`vhgrasp.scene.masses`) and the inertia of its mesh as a solid
of uniform density (`objects.mass_properties`), the object coefficient of the friction table
(`vhgrasp.grasping.friction`), visual and collision geometry from an `.obj` copy of the mesh
(`objects.obj_path`; Drake's `Mesh` does not read `.ply`), rigid hydroelastic contact where the
mesh is watertight, point contact otherwise. Apart from `vhgrasp.scene.objects` because the mass
table is built on the objects (their categories and volumes).
"""

from __future__ import annotations

import numpy as np

from vhgrasp.grasping.friction import FrictionConfig
from vhgrasp.scene.masses import object_mass
from vhgrasp.scene.objects import GraspObject, ObjectError, mass_properties, obj_path

__all__ = ["add_object_to_plant"]

_CATEGORY_COLOURS = {
    "ball": (0.85, 0.45, 0.15, 1.0),
    "cylinder": (0.75, 0.15, 0.15, 1.0),
    "box": (0.20, 0.45, 0.80, 1.0),
    "complex": (0.95, 0.75, 0.10, 1.0),
    "other": (0.35, 0.65, 0.35, 1.0),
}


def add_object_to_plant(plant, obj: GraspObject, *, density: float | None = None, friction: float | None = None,
                        name: str | None = None, hydroelastic_modulus: float | None = None,
                        resolution_hint: float = 0.01, hunt_crossley_dissipation: float | None = None,
                        color: tuple[float, float, float, float] | None = None):
    """Add `obj` to `plant` (before Finalize) as a free body in its own model instance.

    The body frame is the object frame O. Model instance and body are named `name`
    (default obj.name). Mass and inertia come from `mass_properties(obj.mesh, density)`, a
    solid of uniform density; `density` None (default) is the one that gives the object its
    real mass, `masses.object_mass(obj)` (the published mass of a YCB object, else a density of
    its category; x scale^3 for a scaled variant), a number (kg/m^3) is used as given.
    Visual and collision geometry are the mesh itself (`obj_path`).

    Contact:
        - watertight mesh, hydroelastic_modulus None (default): rigid hydroelastic. A rigid
          hydroelastic Mesh uses the true (non-convex) surface, so it makes real contact
          patches against the compliant table and compliant finger pads. Against other
          rigid geometry (and for plants without hydroelastic contact) Drake falls back to
          point contact, which treats a Mesh as its convex hull.
        - watertight mesh, hydroelastic_modulus given (Pa): compliant hydroelastic with that
          modulus and `resolution_hint`; Drake builds the compliant field of an .obj Mesh
          on its convex hull, so use it for (nearly) convex objects.
        - not watertight: point contact only (no hydroelastic properties): a hydroelastic
          representation needs a closed surface to tell inside from outside.
    Friction is CoulombFriction(friction, friction), the object's own coefficient, which Drake
    combines with the other geometry's as 2 mu1 mu2 / (mu1 + mu2); None (default) is the
    object coefficient of the default friction table (`friction.FrictionConfig`: 1.0, so that
    the hand's pads, 1.0, give the ground truth's pad-object 1.0 and the table, 2/3, the
    object-table 0.8). `hunt_crossley_dissipation` (s/m) defaults to the plant's.

    Returns the RigidBody.
    """
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial,
                                  AddRigidHydroelasticProperties, Mesh,
                                  ProximityProperties)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import RotationalInertia, SpatialInertia

    if friction is None:
        friction = FrictionConfig().geometry_coefficients().object
    if plant.is_finalized():
        raise ObjectError(f"add_object_to_plant({obj.name!r}): the plant is already finalized; "
                          "add objects before plant.Finalize()")
    if not (np.isfinite(friction) and friction >= 0.0):
        raise ObjectError(f"add_object_to_plant({obj.name!r}): friction must be >= 0, got {friction}")
    instance_name = name or obj.name
    if plant.HasModelInstanceNamed(instance_name):
        raise ObjectError(f"add_object_to_plant: a model instance named {instance_name!r} already "
                          "exists; pass a different name=")

    if density is None:
        volume, _, _ = mass_properties(obj.mesh, 1.0)
        density = object_mass(obj) / volume
    mass, p_OBcm, I_Bcm_O = mass_properties(obj.mesh, density)
    rotational = RotationalInertia(I_Bcm_O[0, 0], I_Bcm_O[1, 1], I_Bcm_O[2, 2],
                                   I_Bcm_O[0, 1], I_Bcm_O[0, 2], I_Bcm_O[1, 2])
    M_BBo_B = SpatialInertia.MakeFromCentralInertia(mass, p_OBcm, rotational)
    instance = plant.AddModelInstance(instance_name)
    body = plant.AddRigidBody(instance_name, instance, M_BBo_B)

    shape = Mesh(str(obj_path(obj)))
    X_BG = RigidTransform()
    if plant.geometry_source_is_registered():
        rgba = color or _CATEGORY_COLOURS.get(obj.category, (0.6, 0.6, 0.6, 1.0))
        plant.RegisterVisualGeometry(body, X_BG, shape, f"{instance_name}_visual", np.asarray(rgba, dtype=float))

        proximity = ProximityProperties()
        AddContactMaterial(dissipation=hunt_crossley_dissipation, friction=CoulombFriction(friction, friction),
                           properties=proximity)
        if obj.is_watertight:
            if hydroelastic_modulus is None:
                AddRigidHydroelasticProperties(resolution_hint, proximity)
            else:
                AddCompliantHydroelasticProperties(resolution_hint, hydroelastic_modulus, proximity)
        plant.RegisterCollisionGeometry(body, X_BG, shape, f"{instance_name}_collision", proximity)
    return body
