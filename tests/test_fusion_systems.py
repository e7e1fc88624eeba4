"""PerceptionSystem and FusionSystem in a small Diagram fed by ConstantValueSources."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.framework import DiagramBuilder
from pydrake.math import RigidTransform
from pydrake.systems.primitives import ConstantValueSource

from systems.fusion import FusionSystem
from systems.perception import PerceptionSystem
from vhgrasp.geometry import SyntheticCamera, ellipsoid_mesh, render_point_cloud
from vhgrasp.perception.gpis import Gpis, GpisConfig
from vhgrasp.perception.surface import ObservedSurface, PerceptionError, observe_surface

CAMERA = SyntheticCamera(position=(-0.45, 0.1, 0.40), target=(0.0, 0.0, 0.04))
TRUTH = ellipsoid_mesh((0.05, 0.035, 0.04), (0.0, 0.0, 0.04), subdivisions=3)


def drake_cloud(xyz: np.ndarray) -> PointCloud:
    cloud = PointCloud(xyz.shape[1])
    cloud.mutable_xyzs()[:] = xyz
    return cloud


@pytest.fixture(scope="module")
def rendered():
    return render_point_cloud(TRUTH, CAMERA, seed=0)


def build(cloud: PointCloud, contacts=None, camera_port=None):
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(cloud)))
    perception = builder.AddSystem(PerceptionSystem(CAMERA.position))
    fusion = builder.AddSystem(FusionSystem(GpisConfig()))
    builder.Connect(source.get_output_port(), perception.GetInputPort("camera.point_cloud"))
    builder.Connect(perception.GetOutputPort("observed_surface"), fusion.GetInputPort("observed_surface"))
    if contacts is not None:
        contact_source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(contacts)))
        builder.Connect(contact_source.get_output_port(), fusion.GetInputPort("contacts"))
    if camera_port is not None:
        camera = builder.AddSystem(ConstantValueSource(AbstractValue.Make(RigidTransform(np.asarray(camera_port)))))
        builder.Connect(camera.get_output_port(), perception.GetInputPort("camera.pose"))
    builder.ExportOutput(perception.GetOutputPort("observed_surface"), "observed_surface")
    builder.ExportOutput(fusion.GetOutputPort("gpis"), "gpis")
    diagram = builder.Build()
    return diagram, diagram.CreateDefaultContext()


def test_diagram_gives_the_same_surface_and_gpis_as_the_functions(rendered):
    diagram, context = build(drake_cloud(rendered))
    surface = diagram.GetOutputPort("observed_surface").Eval(context)
    expected = observe_surface(rendered, CAMERA.position)
    assert isinstance(surface, ObservedSurface)
    np.testing.assert_allclose(surface.points, expected.points, atol=1e-6)
    np.testing.assert_allclose(surface.camera_position, CAMERA.position)
    gpis = diagram.GetOutputPort("gpis").Eval(context)
    assert isinstance(gpis, Gpis)
    assert len(gpis.contact_points) == 0
    reference = Gpis.fit(surface.points, surface.normals)
    probe = surface.points.mean(axis=0) + np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.02]])
    np.testing.assert_allclose(gpis.mean(probe), reference.mean(probe))


def test_contacts_port_feeds_the_gpis(rendered):
    contacts = [np.array([0.05, 0.0, 0.04]), np.array([0.0, 0.035, 0.04])]
    diagram, context = build(drake_cloud(rendered), contacts=contacts)
    gpis = diagram.GetOutputPort("gpis").Eval(context)
    np.testing.assert_allclose(gpis.contact_points, np.array(contacts))
    assert np.all(np.abs(gpis.mean(np.array(contacts))) < 0.05)


def test_camera_pose_port_overrides_the_constructor_value(rendered):
    moved = np.array([-0.40, 0.12, 0.42])
    diagram, context = build(drake_cloud(rendered), camera_port=moved)
    surface = diagram.GetOutputPort("observed_surface").Eval(context)
    np.testing.assert_allclose(surface.camera_position, moved)


def test_no_object_error_propagates_out_of_the_diagram():
    empty = drake_cloud(np.full((3, 100), np.nan, dtype=np.float32))
    diagram, context = build(empty)
    with pytest.raises(PerceptionError, match="no object found"):
        diagram.GetOutputPort("gpis").Eval(context)


def test_missing_camera_position_is_a_clear_error(rendered):
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(drake_cloud(rendered))))
    perception = builder.AddSystem(PerceptionSystem())
    builder.Connect(source.get_output_port(), perception.GetInputPort("camera.point_cloud"))
    builder.ExportOutput(perception.GetOutputPort("observed_surface"), "observed_surface")
    diagram = builder.Build()
    with pytest.raises(ValueError, match="camera.pose"):
        diagram.GetOutputPort("observed_surface").Eval(diagram.CreateDefaultContext())
