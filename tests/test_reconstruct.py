"""S1..S3 on the station's own camera: perception accuracy, touches, the `reconstruct` command."""

import dataclasses

import numpy as np
import pytest
import trimesh

from apps.cli import main
from apps.reconstruct import camera_view, reconstruct, settle
from systems.perception import perception_config_for
from systems.station import StationConfig, build_station
from vhgrasp.paths import shared_objects_dir
from vhgrasp.perception.surface import PerceptionError, measure_perception_accuracy, observe_surface

REAL_OBJECTS = ["cob-pringles", "ele-YcbBanana", "gag-ddg-ycb_003_cracker_box"]


def station_render(config):
    station = build_station(config)
    context = settle(station)
    cloud, camera = camera_view(station, context)
    return station, context, cloud, camera


def check_s1(config):
    station, context, cloud, camera = station_render(config)
    truth = station.object_mesh_in_world(context)
    accuracy = measure_perception_accuracy(cloud, camera, truth, perception_config_for(config))
    assert accuracy.distance_p95 < 0.003, f"S1 points {accuracy.distance_p95 * 1000:.1f} mm off the surface"
    assert accuracy.n_far_points == 0, "table points remain"
    assert accuracy.normal_angle_median_deg < 20.0
    assert 60 <= accuracy.n_points <= 140


def test_s1_on_a_station_render_of_a_procedural_object():
    check_s1(dataclasses.replace(StationConfig(), object_name="spray_bottle", object_seed=1))


@pytest.mark.skipif(shared_objects_dir() is None, reason="../shared/objects is absent")
@pytest.mark.parametrize("name", REAL_OBJECTS)
def test_s1_on_a_station_render_of_a_real_object(name):
    check_s1(dataclasses.replace(StationConfig(), object_name=name, objects_dir=str(shared_objects_dir())))


def test_empty_table_says_no_object_found():
    config = dataclasses.replace(StationConfig(), object_name=None)
    _, _, cloud, camera = station_render(config)
    with pytest.raises(PerceptionError, match="no object found"):
        observe_surface(cloud, camera, perception_config_for(config))


# The noisy view is farther from the box (chamfer 8.9 mm against 5.4 mm with perfect depth), and
# a touch takes less of that away (16 % against 26 %).
@pytest.mark.parametrize("depth_noise, ratio", [(True, 0.9), (False, 0.8)], ids=["sensor_noise", "perfect_depth"])
def test_one_touch_improves_the_estimate_of_a_box(depth_noise, ratio):
    config = dataclasses.replace(StationConfig(), object_name="box")
    config = dataclasses.replace(config, camera=dataclasses.replace(
        config.camera, depth_noise=dataclasses.replace(config.camera.depth_noise, enabled=depth_noise)))
    result = reconstruct(config, touches=1)
    assert len(result.contacts) == 1
    # The contact lies on the true surface: it comes from the fingertip against the mesh.
    _, distance, _ = trimesh.proximity.closest_point(result.truth, result.contacts)
    assert distance.max() < 1e-3
    assert result.chamfer < ratio * result.chamfer_without_touches


def test_cli_reconstruct_writes_meshes_and_figure(tmp_path, capsys):
    assert main(["reconstruct", "--object", "cylinder", "--touches", "1", "--seed", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "chamfer_distance:" in out
    estimate, truth = trimesh.load(tmp_path / "estimate.ply"), trimesh.load(tmp_path / "truth.ply")
    # Same world frame: the two meshes overlap.
    assert np.linalg.norm(estimate.centroid - truth.centroid) < 0.02
    assert (tmp_path / "reconstruction.png").stat().st_size > 10_000
    assert (tmp_path / "figure.png").stat().st_size > 10_000
    assert str(tmp_path / "figure.png") in out


def test_write_reconstruction_writes_the_estimate_figure(tmp_path):
    """From stored data alone (no simulation): a sphere seen from one side, one touch on the back."""
    from matplotlib.image import imread

    from apps.reconstruct import Reconstruction, write_reconstruction
    from vhgrasp.geometry import fibonacci_sphere
    from vhgrasp.perception.gpis import Gpis
    from vhgrasp.perception.surface import ObservedSurface

    centre, radius = np.array([0.6, -0.2, 0.05]), 0.04
    directions = fibonacci_sphere(150)
    seen = directions[directions[:, 0] < 0.2]
    contact = centre + [radius, 0.0, 0.0]
    surface = ObservedSurface(centre + radius * seen, seen, centre + [-0.5, 0.0, 0.2])
    gpis = Gpis.fit(surface.points, surface.normals, contacts=[contact])
    truth = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    truth.apply_translation(centre)
    result = Reconstruction(surface=surface, gpis=gpis, contacts=contact[None], truth=truth,
                            estimate=gpis.surface_mesh(32), chamfer=0.002, chamfer_without_touches=0.004,
                            touch_lines=((contact + [0.08, 0.0, 0.0], contact - [0.02, 0.0, 0.0]),),
                            object_name="sphere")
    paths = write_reconstruction(result, tmp_path)
    assert paths["figure"] == tmp_path / "figure.png"
    assert set(paths) == {"estimate", "truth", "comparison", "figure"}
    image = imread(paths["figure"])
    assert image.shape[0] > 500 and np.any(image[:, :, :3] < 0.9, axis=2).mean() > 0.05


def test_perception_and_fusion_systems_in_a_diagram_with_the_station_camera():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from systems.fusion import FusionSystem
    from systems.perception import PerceptionSystem

    config = StationConfig()
    builder = DiagramBuilder()
    station = build_station(config)
    builder.AddSystem(station.diagram)
    perception = builder.AddSystem(PerceptionSystem(params=perception_config_for(config)))
    fusion = builder.AddSystem(FusionSystem())
    builder.Connect(station.diagram.GetOutputPort("camera.point_cloud"), perception.GetInputPort("camera.point_cloud"))
    builder.Connect(station.diagram.GetOutputPort("camera.pose"), perception.GetInputPort("camera.pose"))
    builder.Connect(perception.GetOutputPort("observed_surface"), fusion.GetInputPort("observed_surface"))
    builder.ExportInput(station.diagram.GetInputPort("arm.position_command"), "arm.position_command")
    builder.ExportInput(station.diagram.GetInputPort("hand.motor_command"), "hand.motor_command")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("arm.position_command").FixValue(context, np.asarray(config.robot.arm_home))
    diagram.GetInputPort("hand.motor_command").FixValue(context, np.zeros(2))
    Simulator(diagram, context).AdvanceTo(0.3)
    gpis = fusion.GetOutputPort("gpis").Eval(fusion.GetMyContextFromRoot(context))
    truth = station.object_mesh_in_world(context)
    # The GPIS is zero on the true surface where the camera saw it, positive inside.
    surface = perception.GetOutputPort("observed_surface").Eval(perception.GetMyContextFromRoot(context))
    _, distance, _ = trimesh.proximity.closest_point(truth, surface.points)
    assert np.percentile(distance, 95) < 0.003
    assert gpis.mean(truth.centroid[None, :])[0] > 0
    assert np.abs(gpis.mean(surface.points)).max() < 0.05


def test_the_first_k_touches_of_one_observation_are_the_k_touch_observation():
    """Table I's touch counts come from one touch sequence per trial (`Observation.after_touches`):
    for the same seed, the first k touches of a 3-touch observation give the GPIS, the touches
    and the contacts that observing with k touches gives, number for number."""
    from apps.reconstruct import observe

    config = dataclasses.replace(StationConfig(), object_name="spray_bottle", object_seed=4)
    sequence = observe(config, 3, seed=4)
    assert len(sequence.touches) == 3 and len(sequence.gpis_after) == 4
    low, high = sequence.truth.bounds
    probes = np.random.default_rng(0).uniform(low - 0.02, high + 0.02, size=(200, 3))
    for k in range(4):
        alone, nested = observe(config, k, seed=4), sequence.after_touches(k)
        assert [t.expected_contact.tolist() for t in nested.touches] == \
            [t.expected_contact.tolist() for t in alone.touches]
        assert np.array_equal(nested.contacts, alone.contacts)
        assert np.array_equal(nested.gpis.observed_points, alone.gpis.observed_points)
        assert np.array_equal(nested.gpis.mean(probes), alone.gpis.mean(probes))
        assert np.array_equal(nested.gpis.variance(probes), alone.gpis.variance(probes))
    assert len(sequence.contacts) >= 2  # the touches met the object: the refits are compared
    with pytest.raises(ValueError, match="outside 0..3"):
        sequence.after_touches(4)
