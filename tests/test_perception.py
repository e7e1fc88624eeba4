"""S1 perception on synthetic renders: accuracy, table removal, bad input."""

import numpy as np
import pytest
import trimesh
from pydrake.perception import PointCloud

from vhgrasp.geometry import SyntheticCamera, ellipsoid_mesh, render_point_cloud
from vhgrasp.perception.surface import (
    ObservedSurface,
    PerceptionError,
    PerceptionConfig,
    farthest_point_sampling,
    measure_perception_accuracy,
    observe_surface,
    observe_surface_with_report,
)

CAMERA = SyntheticCamera(position=(-0.45, 0.1, 0.40), target=(0.0, 0.0, 0.04))


def box_on_table(extents=(0.08, 0.06, 0.05), xy=(0.0, 0.0), yaw=0.4):
    box = trimesh.creation.box(extents=extents)
    box.apply_transform(trimesh.transformations.rotation_matrix(yaw, [0, 0, 1]))
    box.apply_translation([xy[0], xy[1], extents[2] / 2])
    return box


@pytest.fixture(scope="module")
def ellipsoid_scene():
    truth = ellipsoid_mesh((0.05, 0.035, 0.04), (0.0, 0.0, 0.04), subdivisions=3)
    return truth, render_point_cloud(truth, CAMERA, seed=1)


@pytest.fixture(scope="module")
def box_scene():
    truth = box_on_table()
    return truth, render_point_cloud(truth, CAMERA, seed=2)


@pytest.mark.parametrize("scene", ["ellipsoid_scene", "box_scene"])
def test_points_lie_on_the_object_with_true_normals(scene, request):
    """The synthetic version of the station-render check (same function)."""
    truth, cloud = request.getfixturevalue(scene)
    assert cloud.shape == (3, 640 * 480) and np.isnan(cloud).any()
    accuracy = measure_perception_accuracy(cloud, CAMERA.position, truth)
    assert accuracy.n_points == 100
    assert accuracy.distance_p95 < 0.003
    assert accuracy.n_far_points == 0  # no table points, no outliers
    assert accuracy.normal_angle_median_deg < 20.0


def test_no_table_points_remain_and_plane_is_found(box_scene):
    _, cloud = box_scene
    surface, report = observe_surface_with_report(cloud, CAMERA.position)
    assert surface.points[:, 2].min() > 0.004
    assert report.plane_normal[2] > 0.999 and abs(report.plane_offset) < 0.001
    assert report.counts["above_plane"] < 0.1 * report.counts["roi"]


def test_normals_are_unit_and_face_the_camera(ellipsoid_scene):
    _, cloud = ellipsoid_scene
    surface = observe_surface(cloud, CAMERA.position)
    assert isinstance(surface, ObservedSurface)
    np.testing.assert_allclose(np.linalg.norm(surface.normals, axis=1), 1.0, atol=1e-6)
    to_camera = surface.camera_position - surface.points
    assert np.all(np.einsum("ij,ij->i", surface.normals, to_camera) > 0)


def test_layouts_and_drake_point_cloud_give_the_same_surface(ellipsoid_scene):
    _, cloud = ellipsoid_scene
    drake_cloud = PointCloud(cloud.shape[1])
    drake_cloud.mutable_xyzs()[:] = cloud
    a = observe_surface(cloud, CAMERA.position)
    b = observe_surface(cloud.T, CAMERA.position)
    c = observe_surface(drake_cloud, CAMERA.position)
    np.testing.assert_allclose(a.points, b.points)
    np.testing.assert_allclose(a.points, c.points, atol=1e-6)


def test_largest_cluster_is_kept_and_roi_crops():
    big = box_on_table((0.08, 0.06, 0.06), xy=(0.0, -0.05))
    small = box_on_table((0.025, 0.025, 0.025), xy=(0.05, 0.12))
    cloud = render_point_cloud([big, small], CAMERA, seed=3)
    surface = observe_surface(cloud, CAMERA.position)
    distance_big = np.abs(trimesh.proximity.signed_distance(big, surface.points))
    assert distance_big.max() < 0.005
    # With the ROI around the small box only, that one is found instead.
    params = PerceptionConfig(roi_lower=(0.0, 0.08, -0.05), roi_upper=(0.1, 0.2, 0.2))
    surface = observe_surface(cloud, CAMERA.position, params)
    assert np.abs(trimesh.proximity.signed_distance(small, surface.points)).max() < 0.005


@pytest.mark.parametrize(
    "cloud",
    [
        np.zeros((3, 0), dtype=np.float32),
        np.full((3, 1000), np.nan, dtype=np.float32),
    ],
    ids=["empty", "all_nan"],
)
def test_empty_clouds_say_no_object_found_with_counts(cloud):
    with pytest.raises(PerceptionError, match="no object found") as info:
        observe_surface(cloud, CAMERA.position)
    assert "finite 0" in str(info.value)
    assert info.value.counts["finite"] == 0


def test_table_only_cloud_says_no_object_found():
    cloud = render_point_cloud([], CAMERA, seed=4)  # nothing on the table
    with pytest.raises(PerceptionError, match="no object found") as info:
        observe_surface(cloud, CAMERA.position)
    counts = info.value.counts
    assert counts["roi"] > 100000 and counts["above_plane"] < 30
    assert "above_plane" in str(info.value)


def test_bad_shapes_and_roi_are_clear_errors():
    with pytest.raises(ValueError, match=r"\(3, N\) or \(N, 3\)"):
        observe_surface(np.zeros((4, 5)), CAMERA.position)
    with pytest.raises(ValueError, match="roi_lower"):
        observe_surface(np.zeros((3, 5)), CAMERA.position, PerceptionConfig(roi_lower=(1, 1, 1), roi_upper=(0, 0, 0)))


def test_farthest_point_sampling_spreads_evenly():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 1, (3000, 3))
    chosen = farthest_point_sampling(points, 50)
    assert len(set(chosen.tolist())) == 50

    def min_gap(p):
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        return d[np.triu_indices(len(p), 1)].min()

    random_pick = rng.choice(len(points), 50, replace=False)
    assert min_gap(points[chosen]) > 2 * min_gap(points[random_pick])


REAL_OBJECTS = [
    "cob-bakingsoda",
    "ele-YcbMustardBottle",
    "gag-ddg-ycb_014_lemon",
    "gag-mujoco-Threshold_Porcelain_Teapot_White",
]


@pytest.mark.objects
@pytest.mark.parametrize("name", REAL_OBJECTS)
def test_real_object_render_meets_the_s1_accuracy_targets(name):
    from vhgrasp.paths import shared_objects_dir

    folder = shared_objects_dir()
    if folder is None or not (folder / f"{name}.ply").is_file():
        pytest.skip("real object meshes (../shared/objects) are not available")
    mesh = trimesh.load(folder / f"{name}.ply", force="mesh")
    lower, upper = mesh.bounds
    mesh.apply_translation([-(lower[0] + upper[0]) / 2, -(lower[1] + upper[1]) / 2, -lower[2]])
    cloud = render_point_cloud(mesh, CAMERA, seed=5)
    accuracy = measure_perception_accuracy(cloud, CAMERA.position, mesh)
    assert accuracy.distance_p95 < 0.003
    assert accuracy.n_far_points == 0
    assert accuracy.normal_angle_median_deg < 20.0


def station_render(object_name=None, objects_dir=None, depth_noise=False):
    """The settled station's head-camera cloud, the camera position and the true mesh."""
    import dataclasses

    from apps.reconstruct import settle
    from systems.perception import perception_config_for
    from systems.station import StationConfig, build_station

    config = StationConfig()
    config = dataclasses.replace(config, camera=dataclasses.replace(
        config.camera, depth_noise=dataclasses.replace(config.camera.depth_noise, enabled=depth_noise)))
    if object_name is not None:
        config = dataclasses.replace(config, object_name=object_name, objects_dir=objects_dir)
    station = build_station(config)
    context = settle(station)
    cloud = station.diagram.GetOutputPort("camera.point_cloud").Eval(context)
    p_WC = station.diagram.GetOutputPort("camera.pose").Eval(context).translation()
    return cloud, p_WC, station.object_mesh_in_world(context), perception_config_for(config)


@pytest.mark.parametrize("depth_noise", [False, True], ids=["rendering", "sensor_noise"])
@pytest.mark.parametrize("object_name", [None, "cob-bakingsoda"], ids=["default_object", "real_object"])
def test_station_render_meets_the_s1_accuracy_targets(object_name, depth_noise):
    """Issue 3's check on the Drake station's RGB-D camera (VTK render, DepthImageToPointCloud)."""
    from vhgrasp.paths import shared_objects_dir

    objects_dir = None
    if object_name is not None:
        folder = shared_objects_dir()
        if folder is None or not (folder / f"{object_name}.ply").is_file():
            pytest.skip("real object meshes (../shared/objects) are not available")
        objects_dir = str(folder)
    cloud, p_WC, truth, params = station_render(object_name, objects_dir, depth_noise)
    assert isinstance(cloud, PointCloud) and cloud.size() == 640 * 480
    accuracy = measure_perception_accuracy(cloud, p_WC, truth, params)
    assert accuracy.distance_p95 < 0.003
    assert accuracy.n_far_points == 0  # no table points remain
    assert accuracy.normal_angle_median_deg < 20.0


def test_surface_shift_is_the_centroid_displacement_and_refuses_empty_views():
    from vhgrasp.perception.surface import ObservedSurface, surface_shift

    points = np.random.default_rng(1).normal(size=(50, 3))
    a = ObservedSurface(points, points, np.zeros(3))
    b = ObservedSurface(points + [0.0, 0.03, 0.04], points, np.zeros(3))
    assert surface_shift(a, a) == 0.0
    assert surface_shift(a, b) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="non-empty"):
        surface_shift(a, ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3)))


def test_surface_motion_carries_a_rolled_ball_a_slid_and_a_turned_box_and_refuses_a_tipped_one():
    """Two views of the same object from the same camera, sampled apart, with 1 mm noise: a ball
    moved 5 cm (turned about its centre too: the same seen shape), a box slid as far, and the box
    slid and turned 20 degrees about the vertical give their motions (a point of the object, here
    a corner, carried to where it went); the box tipped onto its side gives none."""
    import trimesh

    from vhgrasp.geometry import visible_surface_samples
    from vhgrasp.perception.surface import ObservedSurface, surface_motion

    camera = np.array([-0.5, 0.1, 0.45])

    def view(mesh, seed):
        points, normals = visible_surface_samples(mesh, camera, 100, noise=0.001, seed=seed)
        return ObservedSurface(points, normals, camera)

    def carried(X, point):
        return X[:3, :3] @ point + X[:3, 3]

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.037)
    ball.apply_translation([0.0, 0.0, 0.037])
    slide = trimesh.transformations.translation_matrix([0.04, -0.03, 0.0])
    rolled = ball.copy()
    rolled.apply_transform(trimesh.transformations.rotation_matrix(0.9, [1.0, 1.0, 0.0], [0.0, 0.0, 0.037]))
    rolled.apply_translation([0.04, -0.03, 0.0])
    found = surface_motion(view(ball, 1), view(rolled, 2))
    on_ball = np.array([0.037, 0.0, 0.037])  # where a touch met it: still on its surface after
    assert found is not None
    assert abs(np.linalg.norm(carried(found, on_ball) - [0.04, -0.03, 0.037]) - 0.037) < 0.003

    box = trimesh.creation.box((0.12, 0.08, 0.05))
    box.apply_translation([0.0, 0.0, 0.025])
    corner = np.array([0.06, 0.04, 0.05])
    for motion in (slide, slide @ trimesh.transformations.rotation_matrix(np.radians(20.0), [0, 0, 1])):
        moved = box.copy()
        moved.apply_transform(motion)
        found = surface_motion(view(box, 1), view(moved, 2))
        assert found is not None
        assert np.linalg.norm(carried(found, corner) - carried(motion, corner)) < 0.004
    tipped = box.copy()
    tipped.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0], [0.0, 0.04, 0.0]))
    tipped.apply_translation([0.03, 0.0, 0.0])
    assert surface_motion(view(box, 1), view(tipped, 2)) is None
