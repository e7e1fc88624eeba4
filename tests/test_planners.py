"""S4 planners: surface (Simox style) and curve skeleton (Vahrenkamp et al. 2018)."""

from __future__ import annotations


import numpy as np
import pytest
import trimesh

from vhgrasp.scene.objects import ObjectLibrary
from vhgrasp.grasping.planners import (
    GraspHypothesis,
    OpenHandGeometry,
    PlannerInputError,
    SkeletonPlannerConfig,
    SurfacePlannerConfig,
    curve_skeleton,
    object_distance_field,
    plan_grasps,
    plan_skeleton_grasps,
    plan_surface_grasps,
    stack_poses,
    validate_mesh,
)
from vhgrasp.grasping.planners.common import back_off_until_free
from vhgrasp.grasping.planners.skeleton import contract_mesh, cotangent_laplacian
from vhgrasp.grasping.quality import InvalidPoseError


@pytest.fixture(scope="module")
def meshes():
    library = ObjectLibrary()
    return {name: library.load(name).mesh for name in ("cylinder", "box")}


@pytest.fixture(scope="module")
def fields(meshes):
    return {name: object_distance_field(mesh) for name, mesh in meshes.items()}


@pytest.fixture(scope="module")
def surface_hypotheses(meshes, hand_geometry, fields):
    return {name: plan_surface_grasps(mesh, hand_geometry=hand_geometry, distance_field=fields[name])
            for name, mesh in meshes.items()}


@pytest.fixture(scope="module")
def skeletons(meshes):
    return {name: curve_skeleton(mesh) for name, mesh in meshes.items()}


@pytest.fixture(scope="module")
def skeleton_hypotheses(meshes, hand_geometry, fields, skeletons):
    return {name: plan_skeleton_grasps(mesh, hand_geometry=hand_geometry, distance_field=fields[name],
                                       skeleton=skeletons[name])
            for name, mesh in meshes.items()}


def _min_hand_distance(hypotheses, hand_geometry, field):
    return field.distance(hand_geometry.in_world(stack_poses(hypotheses))).min(axis=1)


# --------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------


def test_open_hand_geometry_matches_the_urdf_layout(hand_geometry):
    points, links = hand_geometry.points_G, np.array(hand_geometry.links)
    # The open thumb points along the approach (+z of G) about 9 cm behind the GCP along x,
    # the open fingers along +x, behind the GCP (palm side, z < 0), their tips 12 cm beyond
    # it (GCP_IN_PALM x = 0.17): the layout armar6.py describes.
    thumb = points[links == "thumb_link_2"]
    assert thumb[:, 2].max() > 0.06 and np.all(thumb[:, 0] < -0.07)
    assert points[links == "middle_link_3", 0].max() == pytest.approx(0.29 - 0.17, abs=0.005)
    assert np.all(points[links == "middle_link_3", 2] < -0.05)
    # The inner palm face is the box face nearest to the GCP, 7 cm - 4.25 cm in front of it.
    assert points[links == "palm", 2].max() == pytest.approx(-(0.07 - 0.0425), abs=1e-6)


def test_distance_field_sign_and_value_on_a_box():
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    field = object_distance_field(box, resolution=0.002)
    queries = np.array([[0, 0, 0], [0.0, 0.0, 0.05], [0.2, 0, 0], [0.049, 0, 0]])
    distances = field.distance(queries)
    assert distances[0] == pytest.approx(-0.02, abs=0.002)   # centre: 2 cm inside (half the height)
    assert distances[1] == pytest.approx(0.03, abs=0.002)    # 3 cm above the top face
    assert distances[2] == pytest.approx(0.15, abs=0.003)    # beyond the grid: extrapolated
    assert distances[3] == pytest.approx(-0.001, abs=0.002)


def test_back_off_moves_along_minus_approach_until_free():
    start = np.eye(4)[None].repeat(2, axis=0)
    start[1, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach -z
    # "Collision" while the origin's z is within 2 cm of 0 (a slab), free beyond.
    poses, distances, free = back_off_until_free(start, lambda X: np.abs(X[:, 2, 3]) < 0.02, 0.005, 0.1)
    assert free.all()
    np.testing.assert_allclose(distances, 0.02)
    np.testing.assert_allclose(poses[0, :3, 3], [0, 0, -0.02])  # backed off against +z
    np.testing.assert_allclose(poses[1, :3, 3], [0, 0, 0.02])   # against -z: upwards
    _, _, never = back_off_until_free(start, lambda X: np.ones(len(X), bool), 0.005, 0.03)
    assert not never.any()


def test_compiled_back_off_on_an_sdf_equals_the_generic_loop(meshes):
    from dataclasses import dataclass

    from vhgrasp.grasping.planners.common import (OpenHandGeometry, back_off_open_hand,
                                                  frames_from_approach_and_axis)

    @dataclass(frozen=True)
    class Settings:
        back_off_step: float = 0.005
        max_back_off: float = 0.08
        clearance: float = 0.003

    field = object_distance_field(meshes["cylinder"], resolution=0.004)
    hand = OpenHandGeometry.from_model()
    rng = np.random.default_rng(4)
    # Poses around and inside the can, approaching from random directions.
    approach = rng.normal(size=(200, 3))
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    start = frames_from_approach_and_axis(approach, rng.normal(size=(200, 3)),
                                          rng.uniform([-0.05, -0.05, 0.0], [0.05, 0.05, 0.12], size=(200, 3)))
    compiled = back_off_open_hand(start, hand, field, Settings())
    generic = back_off_open_hand(start, hand, lambda p: field.distance(p), Settings())
    assert 0 < compiled[2].sum() < 200  # some never free within 8 cm, most free
    np.testing.assert_array_equal(compiled[2], generic[2])
    np.testing.assert_array_equal(compiled[1], generic[1])
    np.testing.assert_allclose(compiled[0], generic[0], atol=1e-15)


def test_empty_mesh_is_refused():
    with pytest.raises(PlannerInputError, match="empty"):
        plan_surface_grasps(trimesh.Trimesh())
    with pytest.raises(PlannerInputError, match="empty"):
        plan_skeleton_grasps(trimesh.Trimesh())


def test_open_mesh_is_refused_with_advice(meshes):
    open_mesh = meshes["cylinder"].copy()
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) > 3)
    with pytest.raises(PlannerInputError, match="watertight"):
        plan_surface_grasps(open_mesh)
    with pytest.raises(PlannerInputError, match="fill_holes"):
        curve_skeleton(open_mesh)


def test_hypothesis_refuses_a_pose_that_is_not_rigid():
    scaled = np.diag([2.0, 1.0, 1.0, 1.0])
    with pytest.raises(InvalidPoseError, match="orthonormal"):
        GraspHypothesis(scaled)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidPoseError, match="reflection"):
        GraspHypothesis(mirrored)
    with pytest.raises(InvalidPoseError, match="4x4"):
        GraspHypothesis(np.eye(3))


def test_a_batch_of_hypotheses_is_validated_as_one_by_one():
    good = np.stack([np.eye(4), np.eye(4)])
    good[1, :3, 3] = [0.1, 0.2, 0.3]
    batch = GraspHypothesis.batch(good, [{"a": 1}, {"a": 2}], planner="surface")
    assert [h.metadata["a"] for h in batch] == [1, 2] and all(h.planner == "surface" for h in batch)
    np.testing.assert_array_equal(batch[1].X_WG, GraspHypothesis(good[1]).X_WG)
    assert batch[1].X_WG is not good[1]  # a copy, as the constructor's
    bad = good.copy()
    bad[1] = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidPoseError, match="reflection"):
        GraspHypothesis.batch(bad, [{}, {}])
    with pytest.raises(PlannerInputError, match="metadata"):
        GraspHypothesis.batch(good, [{}])


def test_bad_planner_config_is_refused():
    with pytest.raises(PlannerInputError):
        SurfacePlannerConfig(num_rolls=0)
    with pytest.raises(PlannerInputError, match="tilts_deg"):
        SurfacePlannerConfig(tilts_deg=(0.0, 90.0))
    with pytest.raises(PlannerInputError, match="tilts_deg"):
        SurfacePlannerConfig(tilts_deg=())
    with pytest.raises(PlannerInputError):
        SkeletonPlannerConfig(position_step=0.0)


# --------------------------------------------------------------------------
# Surface planner
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cylinder", "box"])
def test_surface_planner_gives_many_collision_free_normal_approaches(name, surface_hypotheses, hand_geometry,
                                                                      fields):
    hypotheses = surface_hypotheses[name]
    assert len(hypotheses) >= 50
    assert {h.planner for h in hypotheses} == {"surface"} and {h.preshape for h in hypotheses} == {"power"}
    assert {round(np.degrees(h.metadata["tilt"])) for h in hypotheses} == {0, -30, 30}
    for h in hypotheses:
        point, normal = h.metadata["surface_point"], h.metadata["surface_normal"]
        # Against the outward normal, tilted by the pose's tilt (about G's y, which stays
        # perpendicular to the normal).
        np.testing.assert_allclose(h.approach @ -normal, np.cos(h.metadata["tilt"]), atol=1e-9)
        assert abs(h.X_WG[:3, 1] @ normal) < 1e-9
        if h.metadata["tilt"] == 0.0:
            np.testing.assert_allclose(h.approach, -normal, atol=1e-9)
        np.testing.assert_allclose(h.p_WG, point - h.metadata["back_off"] * h.approach, atol=1e-9)
    # The kept, backed-off poses leave the open hand outside the object (up to grid error).
    assert _min_hand_distance(hypotheses, hand_geometry, fields[name]).min() >= 0.003 - 1e-9
    # ... and the first step back is the first free one: one step less would still collide.
    backed = [h for h in hypotheses if h.metadata["back_off"] > 0]
    assert backed
    closer = stack_poses(backed)
    closer[:, :3, 3] += 0.005 * closer[:, :3, 2]
    assert (fields[name].distance(hand_geometry.in_world(closer)).min(axis=1) < 0.003).all()


def test_surface_points_are_spread_and_rolls_are_even(surface_hypotheses):
    hypotheses = surface_hypotheses["cylinder"]
    points = np.unique(np.array([h.metadata["surface_point"] for h in hypotheses]).round(9), axis=0)
    assert len(points) >= 40
    # Even spread: no two sample points closer than a quarter of the mean spacing for 64 on
    # a can's 0.028 m^2 (~2.1 cm).
    distances = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(len(points))
    assert distances.min() > 0.005
    first_point = hypotheses[0].metadata["surface_point"]
    same = [h for h in hypotheses if np.allclose(h.metadata["surface_point"], first_point)
            and h.metadata["tilt"] == 0.0]
    rolls = sorted(h.metadata["roll"] for h in same)
    np.testing.assert_allclose(np.diff(rolls) % (np.pi / 4), 0, atol=1e-9)
    y_axes = np.array([h.X_WG[:3, 1] for h in same])
    assert len(np.unique(y_axes.round(6), axis=0)) == len(same)


def test_tilted_approaches_give_a_low_box_on_the_table_its_grasps():
    """A 16 x 9 x 4 cm box lying flat: the vertical approach to its top puts the open thumb into
    the table and its side faces fail the from-above rule, so normal approaches alone leave no
    grasp with ground-truth P_G >= 0.8; tilted ones do."""
    from vhgrasp.grasping.filtering import FilterConfig, filter_hypotheses
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.grasping.sdf import ObjectSdf

    box = trimesh.creation.box(extents=(0.16, 0.09, 0.04))
    box.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0, 0, 1]))
    box.apply_translation([0.65, -0.2, 0.02])
    truth = ObjectSdf.from_mesh(box)
    good = {}
    for tilts in [(0.0,), (0.0, -30.0, 30.0)]:
        hypotheses = plan_surface_grasps(box, SurfacePlannerConfig(num_points=32, tilts_deg=tilts))
        kept, _ = filter_hypotheses(hypotheses, FilterConfig(reachability="none"))
        labels = grasp_quality_labels(stack_poses(kept), truth, np.random.default_rng(0)) if kept else np.zeros(0)
        good[tilts] = int((labels >= 0.8).sum())
    assert good[(0.0,)] == 0
    assert good[(0.0, -30.0, 30.0)] >= 5


def test_surface_planner_is_reproducible(meshes, hand_geometry, fields):
    config = SurfacePlannerConfig(num_points=10, num_rolls=2)
    a = plan_surface_grasps(meshes["box"], config, hand_geometry, fields["box"], seed=3)
    b = plan_surface_grasps(meshes["box"], config, hand_geometry, fields["box"], seed=3)
    np.testing.assert_array_equal(stack_poses(a), stack_poses(b))


# --------------------------------------------------------------------------
# Skeleton
# --------------------------------------------------------------------------


def test_cotangent_laplacian_is_symmetric_with_zero_rows_and_vanishes_on_a_plane():
    plane = trimesh.creation.box(extents=(1, 1, 1)).subdivide().subdivide()
    L = cotangent_laplacian(plane.vertices, plane.faces)
    assert abs(L - L.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0, atol=1e-12)
    # Vertices in the middle of a flat face have zero mean curvature: L V = 0 there.
    vertices = plane.vertices
    face_interior = (np.abs(vertices[:, 2] - 0.5) < 1e-9) & (np.abs(vertices[:, :2]).max(axis=1) < 0.49)
    assert face_interior.any()
    np.testing.assert_allclose((L @ vertices)[face_interior], 0, atol=1e-9)
    # On a sphere L V points along the normal (inwards for this sign convention: L = off - diag).
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    LV = cotangent_laplacian(sphere.vertices, sphere.faces) @ sphere.vertices
    cosine = (LV * sphere.vertices).sum(1) / np.linalg.norm(LV, axis=1)
    assert np.all(cosine < -0.99)


def test_contraction_shrinks_a_cylinder_onto_its_axis(meshes):
    remeshed = trimesh.creation.cylinder(radius=0.03, height=0.15, sections=24).subdivide_to_size(0.01)
    contracted = contract_mesh(np.asarray(remeshed.vertices), np.asarray(remeshed.faces))
    assert np.abs(contracted[:, :2]).max() < 0.01 and np.ptp(contracted[:, 2]) > 0.06


def test_contraction_solve_equals_a_general_sparse_solve():
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from vhgrasp.grasping.planners.skeleton import _solve_spd

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    L = cotangent_laplacian(sphere.vertices, sphere.faces)
    lhs = (L.T @ L) * 30.0**2 + sp.diags(np.linspace(0.5, 2.0, len(sphere.vertices)))
    rhs = np.asarray(sphere.vertices) * 2.0
    expected = np.column_stack([spsolve(lhs.tocsc(), rhs[:, c]) for c in range(3)])
    np.testing.assert_allclose(_solve_spd(lhs, rhs), expected, atol=1e-10, rtol=0)


def test_skeleton_of_a_can_is_its_axis(skeletons):
    skeleton = skeletons["cylinder"]  # radius 3.38 cm, height 10 cm, standing at x = y = 0
    assert len(skeleton.segments) == 1 and len(skeleton.nodes) >= 3
    assert np.abs(skeleton.nodes[:, :2]).max() < 0.005
    assert np.ptp(skeleton.nodes[:, 2]) > 0.04
    np.testing.assert_allclose(skeleton.radii, 0.0338, atol=0.006)
    assert len(skeleton.edges) == len(skeleton.nodes) - 1  # a tree


def test_skeleton_of_a_box_runs_along_its_longest_side(skeletons):
    skeleton = skeletons["box"]  # 10 x 6 x 4 cm
    longest = max(skeleton.segments, key=skeleton.segment_length)
    points = skeleton.nodes[longest]
    axis = np.linalg.svd(points - points.mean(0))[2][0]
    assert abs(axis[0]) > 0.9
    assert skeleton.segment_length(longest) > 0.04
    assert np.all(np.abs(skeleton.nodes) <= np.array([0.05, 0.03, 0.04]) + 1e-3) and np.all(
        skeleton.nodes[:, 2] >= -1e-3)  # inside the box


def test_skeleton_of_a_ball_is_one_point():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.035)
    skeleton = curve_skeleton(ball)
    assert len(skeleton.nodes) <= 2
    np.testing.assert_allclose(skeleton.nodes.mean(0), 0, atol=0.005)


@pytest.mark.parametrize("name", ["cylinder", "box"])
def test_skeleton_planner_wraps_segments(name, skeleton_hypotheses, hand_geometry, fields):
    hypotheses = skeleton_hypotheses[name]
    assert len(hypotheses) >= 50
    across = [h for h in hypotheses if h.metadata["kind"] == "across"]
    assert across
    for h in across:
        axis = h.metadata["axis"]
        assert abs(np.dot(h.X_WG[:3, 1], axis)) == pytest.approx(1.0, abs=1e-9)  # segment across the fingers
        assert abs(np.dot(h.approach, axis)) < 1e-9                            # approach perpendicular
        np.testing.assert_allclose(h.p_WG, h.metadata["skeleton_point"] - h.metadata["back_off"] * h.approach,
                                   atol=1e-9)
    assert _min_hand_distance(hypotheses, hand_geometry, fields[name]).min() >= 0.003 - 1e-9


def test_skeleton_planner_has_a_top_down_end_grasp_on_the_can(skeleton_hypotheses):
    ends = [h for h in skeleton_hypotheses["cylinder"] if h.metadata["kind"] == "end"]
    assert any(h.approach[2] < -0.99 for h in ends)  # the cap from above


def test_skeleton_planner_skips_segments_thicker_than_the_hand(meshes, hand_geometry, fields, skeletons):
    thin_only = SkeletonPlannerConfig(max_radius=0.02, end_grasps=False)
    assert plan_skeleton_grasps(meshes["cylinder"], thin_only, hand_geometry, fields["cylinder"],
                                skeletons["cylinder"]) == []


def test_plan_grasps_runs_both_planners(meshes, hand_geometry):
    config = SurfacePlannerConfig(num_points=8, num_rolls=2)
    hypotheses = plan_grasps(meshes["box"], config, SkeletonPlannerConfig(num_approach_angles=2),
                             hand_geometry=hand_geometry)
    assert {h.planner for h in hypotheses} == {"surface", "skeleton"}


def test_validate_mesh_flips_inverted_winding(meshes):
    inverted = meshes["box"].copy()
    inverted.invert()
    assert validate_mesh(inverted).volume > 0


# --------------------------------------------------------------------------
# Against the kinematic hand (vhgrasp/robot/hand.py)
# --------------------------------------------------------------------------


def _urdf_hand_collision_distances(points_G: np.ndarray) -> tuple[np.ndarray, set[str]]:
    """Smallest |signed distance| of each point (in G) to the hand URDF's collision shapes
    (joints at 0), by Drake's SceneGraph, and the bodies those shapes belong to."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from vhgrasp.robot import armar6
    from vhgrasp.robot.kinematics import make_parser

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    hand = make_parser(plant).AddModelsFromUrl(armar6.HAND_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("gcp", hand), RigidTransform())
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    nearest, bodies = np.full(len(points_G), np.inf), set()
    for index, p in enumerate(points_G):
        for result in query.ComputeSignedDistanceToPoint(p, threshold=0.01):
            if abs(result.distance) < nearest[index]:
                nearest[index] = abs(result.distance)
    for body_index in plant.GetBodyIndices(hand):
        if plant.GetCollisionGeometriesForBody(plant.get_body(body_index)):
            bodies.add(plant.get_body(body_index).name())
    del inspector
    return nearest, bodies


def test_open_hand_points_lie_on_the_urdf_collision_shapes(hand_geometry):
    """One source of truth: the planners' open hand is the kinematic hand's, and it is the URDF's."""
    distances, bodies = _urdf_hand_collision_distances(hand_geometry.points_G)
    assert distances.max() < 1e-5  # every sample on some collision shape's surface
    assert bodies <= set(hand_geometry.links)  # every collision body is sampled


def test_planned_open_hands_are_collision_free_for_the_kinematic_hand(meshes, surface_hypotheses,
                                                                      skeleton_hypotheses):
    from vhgrasp.robot.hand import KinematicHand
    from vhgrasp.grasping.sdf import ObjectSdf

    hand = KinematicHand()
    for name, mesh in meshes.items():
        sdf = ObjectSdf.from_mesh(mesh)
        for hypotheses in (surface_hypotheses[name], skeleton_hypotheses[name]):
            result = hand.close(stack_poses(hypotheses), sdf, table_z=None)
            # Two distance grids and two samplings of the same shapes: ~1 % borderline cases.
            assert result.initial_object_collision.mean() <= 0.03


def test_at_least_30_percent_of_the_cans_filtered_hypotheses_succeed(meshes, hand_geometry, surface_hypotheses,
                                                                    skeleton_hypotheses):
    """The can's S4 hypotheses that S5 passes (from above, clear of the table), on the true mesh."""
    from vhgrasp.grasping.filtering import FilterConfig, filter_hypotheses
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.grasping.sdf import ObjectSdf

    sdf = ObjectSdf.from_mesh(meshes["cylinder"])
    for hypotheses in (surface_hypotheses["cylinder"], skeleton_hypotheses["cylinder"]):
        kept, _ = filter_hypotheses(hypotheses, FilterConfig(reachability="none"), hand_geometry)
        assert len(kept) >= 5
        labels = grasp_quality_labels(stack_poses(kept), sdf, np.random.default_rng(0), table_z=0.0)
        assert (labels >= 0.8).mean() >= 0.3, hypotheses[0].planner


def test_across_grasps_wrap_a_thin_cylinder(hand_geometry):
    """Across-segment power grasps work when the part fits the hand (2 cm radius, no table)."""
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.grasping.sdf import ObjectSdf

    rod = trimesh.creation.cylinder(radius=0.02, height=0.12, sections=48).apply_translation([0, 0, 0.06])
    hypotheses = [h for h in plan_skeleton_grasps(rod, hand_geometry=hand_geometry) if h.metadata["kind"] == "across"]
    labels = grasp_quality_labels(stack_poses(hypotheses), ObjectSdf.from_mesh(rod), np.random.default_rng(0),
                                  table_z=None)
    assert (labels >= 0.8).mean() >= 0.3


def test_planners_can_back_off_with_the_kinematic_hand_and_its_sdf(meshes):
    from vhgrasp.robot.hand import KinematicHand
    from vhgrasp.grasping.sdf import ObjectSdf

    hand = KinematicHand()
    geometry = OpenHandGeometry.from_hand(hand)
    sdf = ObjectSdf.from_mesh(meshes["cylinder"])
    config = SurfacePlannerConfig(num_points=16, num_rolls=4)
    hypotheses = plan_surface_grasps(meshes["cylinder"], config, geometry, sdf.distance)
    hypotheses += plan_skeleton_grasps(meshes["cylinder"], SkeletonPlannerConfig(num_approach_angles=4),
                                       geometry, sdf.distance)
    assert len(hypotheses) >= 50
    result = hand.close(stack_poses(hypotheses), sdf, table_z=None)
    assert not result.initial_object_collision.any()  # the same points and distances: exact agreement


@pytest.mark.parametrize("size, share", [((0.09, 0.07, 0.03), 0.3), ((0.12, 0.07, 0.02), 0.0)])
def test_a_box_lying_flat_gets_a_hypothesis_in_force_closure(size, share):
    """The paper's jello box and candy tin kinds, lying flat on the table: S4 + S5 on the true
    mesh give hypotheses with ground-truth P_G >= 0.8 (on the 3 cm box two thirds of them), the
    fingers sliding along the table as the simulated ones do; with the fingers stopped at the
    table neither box gets one."""
    from vhgrasp.grasping.filtering import FilterConfig, plan_and_filter
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.robot.hand import ClosingConfig, KinematicHand
    from vhgrasp.grasping.sdf import ObjectSdf

    box = trimesh.creation.box(size)
    box.apply_translation([0.66, -0.2, size[2] / 2])
    kept, _ = plan_and_filter(box, FilterConfig(reachability="none"), seed=0)
    poses = stack_poses(kept)
    sdf = ObjectSdf.from_mesh(box)
    sliding = grasp_quality_labels(poses, sdf, np.random.default_rng(0), table_z=0.0)
    assert sliding.max() >= 0.8 and (sliding >= 0.8).mean() >= share
    stopping = grasp_quality_labels(poses, sdf, np.random.default_rng(0), table_z=0.0,
                                    hand=KinematicHand(ClosingConfig(fingers_stop_at_table=True)))
    assert stopping.max() < 0.8
