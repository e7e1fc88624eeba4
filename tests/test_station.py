"""The grasping station: wrist sensor, resting objects, the head camera."""

import dataclasses

import numpy as np
import pytest
import trimesh
from pydrake.systems.analysis import Simulator

from pydrake.multibody.plant import CalcContactFrictionFromSurfaceProperties, CoulombFriction

from systems.station import StationConfig, build_station
from vhgrasp.config import load_config
from vhgrasp.robot import armar6
from vhgrasp.grasping.friction import FrictionConfig
from vhgrasp.robot.hand import HAND_CONTACT_MODEL
from vhgrasp.scene.masses import CATEGORY_DENSITY, object_mass
from vhgrasp.scene.objects import ObjectLibrary, mass_properties
from vhgrasp.paths import shared_objects_dir

G = 9.81


def start(config: StationConfig):
    station = build_station(config)
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("arm.position_command").FixValue(context, np.asarray(config.robot.arm_home))
    station.diagram.GetInputPort("hand.motor_command").FixValue(context, np.zeros(2))
    return station, context, Simulator(station.diagram, context)


@pytest.fixture(scope="module")
def settled():
    """The default station with perfect depth (the rendering's geometry) after 1 s: the can
    resting, the arm still at home."""
    station, context, simulator = start(with_depth_noise(StationConfig(), enabled=False))
    simulator.AdvanceTo(1.0)
    return station, context


def assert_at_rest(station, context):
    speed = np.linalg.norm(station.diagram.GetOutputPort("object.state").Eval(context)[7:10])
    lowest = station.object_mesh_in_world(context).vertices[:, 2].min()
    assert speed < 1e-3, f"object still moving at {speed * 1000:.2f} mm/s"
    assert lowest > -0.002, f"object sinks {-lowest * 1000:.2f} mm into the table"
    return speed, lowest


def test_wrist_sensor_reads_the_hand_weight(settled):
    station, context = settled
    wrench = station.diagram.GetOutputPort("wrist.force_torque").Eval(context)
    weight = armar6.hand_mass() * G
    assert np.linalg.norm(wrench[3:]) == pytest.approx(weight, rel=0.02)
    # ... and it points down in the world: the hand hangs on the arm.
    R_WP = station.frame_pose(context, "palm").rotation().matrix()
    force_W = R_WP @ wrench[3:]
    assert force_W[2] == pytest.approx(-weight, rel=0.02)


def test_arm_holds_its_commanded_pose(settled):
    station, context = settled
    np.testing.assert_allclose(station.arm_positions(context), station.config.robot.arm_home, atol=2e-3)


def test_object_comes_to_rest_on_the_table(settled):
    station, context = settled
    assert_at_rest(station, context)


def test_camera_sees_the_object_on_its_surface(settled):
    station, context = settled
    depth = station.diagram.GetOutputPort("camera.depth_image").Eval(context).data.squeeze()
    assert depth.shape == (480, 640)
    cloud = station.diagram.GetOutputPort("camera.point_cloud").Eval(context).xyzs().T
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    mesh = station.object_mesh_in_world(context)
    lo, hi = mesh.bounds
    # Points above the table inside the object's footprint come from the object.
    on_object = cloud[(cloud[:, 2] > 0.004) & np.all(cloud[:, :2] > lo[:2] - 0.01, axis=1)
                      & np.all(cloud[:, :2] < hi[:2] + 0.01, axis=1)]
    assert len(on_object) > 500, "the camera should see the object with many finite depth pixels"
    _, distance, _ = trimesh.proximity.closest_point(mesh, on_object)
    assert np.percentile(distance, 99) < 0.005, f"back-projection off the surface: {np.max(distance) * 1000:.1f} mm"
    # And the table top is seen where it is, z = 0 (away from its edges and the object).
    cx, cy = station.config.table.centre_xy
    sx, sy, _ = station.config.table.size
    top = cloud[(np.abs(cloud[:, 0] - cx) < sx / 2 - 0.02) & (np.abs(cloud[:, 1] - cy) < sy / 2 - 0.02)
                & (np.linalg.norm(cloud[:, :2] - mesh.centroid[:2], axis=1) > 0.1)]
    assert len(top) > 10000 and np.percentile(np.abs(top[:, 2]), 99) < 0.003


def with_depth_noise(config: StationConfig, enabled: bool = True) -> StationConfig:
    return dataclasses.replace(config, camera=dataclasses.replace(
        config.camera, depth_noise=dataclasses.replace(config.camera.depth_noise, enabled=enabled)))


def test_with_depth_noise_the_camera_reads_as_the_sensor_and_without_the_rendering():
    """The perfect rendering back-projected: the table top at z = 0 within 3 mm; with the
    sensor's noise, unbiased, within its spread at 0.6-1.4 m, and of its size."""
    quiet = with_depth_noise(StationConfig(), enabled=False)
    config = with_depth_noise(StationConfig(), enabled=True)
    station, context, simulator = start(quiet)
    simulator.AdvanceTo(0.2)
    cloud = station.diagram.GetOutputPort("camera.point_cloud").Eval(context).xyzs().T
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    cx, cy = config.table.centre_xy
    sx, sy, _ = config.table.size
    mesh = station.object_mesh_in_world(context)
    top = cloud[(np.abs(cloud[:, 0] - cx) < sx / 2 - 0.02) & (np.abs(cloud[:, 1] - cy) < sy / 2 - 0.02)
                & (np.linalg.norm(cloud[:, :2] - mesh.centroid[:2], axis=1) > 0.1)]
    assert len(top) > 10000 and np.percentile(np.abs(top[:, 2]), 99) < 0.003
    noisy_station, noisy_context, noisy_simulator = start(config)
    noisy_simulator.AdvanceTo(0.2)
    noisy_cloud = noisy_station.diagram.GetOutputPort("camera.point_cloud").Eval(noisy_context).xyzs().T
    noisy_cloud = noisy_cloud[np.all(np.isfinite(noisy_cloud), axis=1)]
    noisy_top = noisy_cloud[(np.abs(noisy_cloud[:, 0] - cx) < sx / 2 - 0.02)
                            & (np.abs(noisy_cloud[:, 1] - cy) < sy / 2 - 0.02)
                            & (np.linalg.norm(noisy_cloud[:, :2] - mesh.centroid[:2], axis=1) > 0.1)]
    assert len(noisy_top) > 10000 and abs(np.median(noisy_top[:, 2])) < 0.001
    assert 0.003 < np.percentile(np.abs(noisy_top[:, 2]), 99) < 0.008
    rendered = station.diagram.GetOutputPort("camera.depth_image").Eval(context).data
    read = noisy_station.diagram.GetOutputPort("camera.depth_image").Eval(noisy_context).data
    both = np.isfinite(rendered) & np.isfinite(read)
    assert 0.0005 < np.std(read[both] - rendered[both]) < 0.01  # the noise is there, and of its size


def test_a_held_object_stays_where_it_is_put_turned_as_its_variant():
    """object_orientation "any": the turned variant welded at its spot (its lowest vertex on the
    table top), unmoved after a second of simulation, the same mesh as `load_object` gives (and
    so the labels and the judge), and seen by the camera."""
    from apps.reconstruct import camera_view

    config = StationConfig(object_name="drill", object_seed=5, object_orientation="any")
    station, context, simulator = start(config)
    X_WO = station.object_pose(context).GetAsMatrix4()
    simulator.AdvanceTo(1.0)
    np.testing.assert_array_equal(station.object_pose(context).GetAsMatrix4(), X_WO)
    np.testing.assert_array_equal(station.grasp_object.mesh.vertices, config.load_object().mesh.vertices)
    assert station.grasp_object.orientation == "any"
    assert station.diagram.GetOutputPort("object.state").Eval(context).size == 0
    assert station.object_mesh_in_world(context).vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    cloud, _ = camera_view(station, context)
    truth = station.object_mesh_in_world(context)
    points = cloud.T[np.isfinite(cloud.T).all(axis=1)]
    on_object = points[points[:, 2] > 0.005]
    assert len(on_object) > 200
    assert np.median(np.abs(trimesh.proximity.signed_distance(truth, on_object[::10]))) < 0.004
    free = StationConfig(object_name="drill", object_seed=5)
    assert free.observation_key() == repr(free) and config.observation_key() != repr(config)


def test_every_robot_actuator_has_its_port(settled):
    station, _ = settled
    for name in ("arm.position_command", "hand.motor_command"):
        assert station.diagram.HasInputPort(name)
    for name in ("arm.position_measured", "wrist.force_torque", "camera.depth_image", "camera.point_cloud",
                 "camera.rgb_image", "hand.joint_positions", "object.state", "plant.contact_results"):
        assert station.diagram.HasOutputPort(name)


def test_procedural_objects_settle_in_the_station():
    for name in ("box", "drill"):
        station, context, simulator = start(dataclasses.replace(StationConfig(), object_name=name, object_seed=3))
        simulator.AdvanceTo(1.0)
        assert_at_rest(station, context)


@pytest.mark.skipif(shared_objects_dir() is None, reason="../shared/objects is absent")
def test_shared_mesh_settles_in_the_station():
    config = dataclasses.replace(StationConfig(), object_name="cob-pringles", objects_dir=str(shared_objects_dir()))
    station, context, simulator = start(config)
    simulator.AdvanceTo(1.0)
    assert_at_rest(station, context)


def _registered_friction(station, body) -> list[CoulombFriction]:
    inspector = station.scene_graph.model_inspector()
    return [inspector.GetProximityProperties(geometry).GetProperty("material", "coulomb_friction")
            for geometry in station.plant.GetCollisionGeometriesForBody(body)]


@pytest.mark.parametrize("friction", [FrictionConfig(), FrictionConfig(object_table=0.6, pad_table=0.9)])
def test_the_plants_combined_friction_is_the_ground_truths(friction):
    """Read back from the built plant: every hand geometry (palm, phalanges) against the object
    combines, as Drake combines them, to the ground truth's mu; object-table and pad-table to
    the friction table's. The second table needs other pad coefficients than the URDF's."""
    station = build_station(dataclasses.replace(StationConfig(), friction=friction))
    plant = station.plant
    hand = [mu for index in plant.GetBodyIndices(station.hand)
            for mu in _registered_friction(station, plant.get_body(index))]
    (obj,) = _registered_friction(station, station.object_body)
    (table,) = _registered_friction(station, plant.GetBodyByName("table"))
    assert len(hand) == 1 + sum(len(finger.segments) for finger in armar6.FINGERS)
    for pad in hand:
        for other, expected in ((obj, HAND_CONTACT_MODEL.mu), (table, friction.pad_table)):
            combined = CalcContactFrictionFromSurfaceProperties(pad, other)
            assert combined.static_friction() == pytest.approx(expected, rel=1e-12)
            assert combined.dynamic_friction() == pytest.approx(expected, rel=1e-12)
    combined = CalcContactFrictionFromSurfaceProperties(obj, table)
    assert (combined.static_friction(), combined.dynamic_friction()) == pytest.approx((friction.object_table,) * 2)


def test_the_station_object_has_its_real_mass():
    station = build_station(dataclasses.replace(StationConfig(), object_seed=3))
    can = ObjectLibrary().load("cylinder", seed=3)
    assert station.object_body.default_mass() == pytest.approx(object_mass(can), rel=1e-9)
    assert station.object_body.default_mass() == pytest.approx(
        CATEGORY_DENSITY["cylinder"] * mass_properties(can.mesh, 1.0)[0], rel=1e-9)
    uniform = build_station(dataclasses.replace(StationConfig(), object_seed=3, object_density=500.0))
    assert uniform.object_body.default_mass() == pytest.approx(500.0 * mass_properties(can.mesh, 1.0)[0], rel=1e-9)


def test_yaml_overrides_reach_the_station(tmp_path):
    path = tmp_path / "station.yaml"
    path.write_text("object_name: box\nobject_xy: [0.6, -0.25]\nfriction:\n  object_table: 0.5\n")
    config = load_config(StationConfig, filename=path)
    assert config.object_name == "box" and config.object_xy == (0.6, -0.25) and config.friction.object_table == 0.5
    bad = tmp_path / "bad.yaml"
    bad.write_text("objekt_name: box\n")
    with pytest.raises(ValueError, match="unknown setting 'objekt_name'"):
        load_config(StationConfig, filename=bad)


def test_the_camera_filters_the_robot_out_of_its_point_cloud():
    """A hand beside the object (where a touch leaves it) must not become part of the seen
    object: S1 on the cloud gives the same surface as with the arm at home."""
    from systems.perception import perception_config_for
    from systems.station import station_obstacles
    from vhgrasp.perception.surface import observe_surface, surface_shift
    from vhgrasp.robot.kinematics import ArmKinematics

    config = StationConfig()
    station, context, _ = start(config)
    params = perception_config_for(config)

    def seen(ctx):
        cloud = station.diagram.GetOutputPort("camera.point_cloud").Eval(ctx)
        camera = station.diagram.GetOutputPort("camera.pose").Eval(ctx).translation()
        return observe_surface(cloud, camera, params)

    at_home = seen(context)
    # The middle fingertip 3 cm off the can's far side, at half its height, pointing at it
    # (a touch of the unseen side, as S2 plans them).
    mesh = station.object_mesh_in_world(context)
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    direction = np.array([-0.7, 0.7, 0.0]) / np.sqrt(0.98)
    tip = centre - direction * ((hi - lo)[0] / 2 + 0.03)
    kinematics = ArmKinematics(config.robot, station_obstacles(config))
    solution = kinematics.solve_pointing(tip, direction, q_seed=np.asarray(config.robot.arm_home),
                                         angle_tolerance=0.9, restarts=10)
    assert solution.success
    plant = station.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    q = plant.GetPositions(plant_context)
    for name, value in zip(armar6.ARM_JOINT_NAMES, solution.q_arm):
        q[plant.GetJointByName(name, station.robot).position_start()] = value
    plant.SetPositions(plant_context, q)

    labels = station.diagram.GetOutputPort("camera.label_image").Eval(context).data
    robot_labels = [int(i) for i in plant.GetBodyIndices(station.robot) + plant.GetBodyIndices(station.hand)]
    assert np.isin(labels, robot_labels).sum() > 1000, "the hand should be in the camera's view"
    beside = seen(context)
    assert surface_shift(at_home, beside) < 0.005
    assert np.max(np.linalg.norm(beside.points - centre, axis=1)) < np.linalg.norm(hi - lo)
