"""The kinematic hand: FK against Drake, the signed distance grid, closing, P_G labels."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vhgrasp.robot import armar6
from vhgrasp.grasping.ground_truth import grasp_quality_details, grasp_quality_label, grasp_quality_labels
from vhgrasp.robot.hand import HAND_CONTACT_MODEL, HandError, KinematicHand
from vhgrasp.grasping.sdf import MeshError, ObjectSdf
from vhgrasp.scene.objects import ObjectLibrary
from vhgrasp.grasping.quality import InvalidPoseError, is_force_closure
from vhgrasp.grasping.success import PoseUncertainty

from grasp_frames import MILK_RICE_GRASP, PLUM_GRASP, top_down


@pytest.fixture(scope="module")
def hand():
    return KinematicHand()


@pytest.fixture(scope="module")
def can_sdf():
    return ObjectSdf.from_mesh(ObjectLibrary().load("cylinder").mesh)


# --- forward kinematics ---------------------------------------------------------------


def test_fk_equals_drake_for_random_joint_values(hand):
    from pydrake.multibody.plant import MultibodyPlant

    from vhgrasp.robot.kinematics import make_parser

    plant = MultibodyPlant(0.0)
    model = make_parser(plant).AddModelsFromUrl(armar6.HAND_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("palm", model))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q = rng.uniform(0.0, armar6.FINGER_CLOSED, size=(5, hand.num_joints))
    ours = hand.fk(q)  # batched: (5, 14, 4, 4)
    assert ours.shape == (5, 14, 4, 4)
    for i in range(len(q)):
        for name, value in zip(hand.joint_names, q[i]):
            plant.GetJointByName(name, model).set_angle(context, value)
        for k, link in enumerate(hand.link_names):
            X_drake = plant.GetFrameByName(link, model).CalcPoseInWorld(context).GetAsMatrix4()
            assert np.linalg.norm(ours[i, k, :3, 3] - X_drake[:3, 3]) < 1e-4, link
            assert np.abs(ours[i, k, :3, :3] - X_drake[:3, :3]).max() < 1e-5, link
        tip = plant.GetFrameByName(armar6.FINGERTIP_LINK, model).CalcPoseInWorld(context)
        assert np.linalg.norm(hand.fingertip_position(q[i]) - tip.multiply(armar6.FINGERTIP_IN_LINK)) < 1e-4
    gcp = plant.GetFrameByName("gcp", model).CalcPoseInWorld(context).GetAsMatrix4()
    assert np.abs(gcp - hand.X_PG).max() < 1e-4
    assert np.allclose(hand.X_PG @ hand.X_GP, np.eye(4))
    # G's z is the approach direction (palm -y), G's x runs along the fingers.
    assert np.allclose(hand.X_PG[:3, 2], armar6.APPROACH_IN_PALM)
    assert np.allclose(hand.X_PG[:3, 0], [1.0, 0.0, 0.0])


def test_bad_joint_vector_is_refused(hand):
    with pytest.raises(HandError, match="14"):
        hand.fk(np.zeros(13))
    with pytest.raises(HandError, match="preshape"):
        hand.close(np.eye(4), ObjectSdf.from_mesh(trimesh.creation.box((0.05, 0.05, 0.05))), preshape="pinch")


# --- signed distance grid ---------------------------------------------------------------


def test_sdf_of_a_box_is_exact_and_negative_inside():
    box = trimesh.creation.box((0.06, 0.04, 0.08))
    sdf = ObjectSdf.from_mesh(box, spacing=0.002, cache=False)
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, size=(3000, 3))
    half = np.array([0.03, 0.02, 0.04])
    outside = np.linalg.norm(np.maximum(np.abs(points) - half, 0.0), axis=1)
    inside = np.minimum(np.max(np.abs(points) - half, axis=1), 0.0)
    exact = outside + inside
    error = np.abs(sdf.distance(points) - exact)
    # Trilinear interpolation is exact on planes; only near edges and the medial axis
    # (where the true field has a kink) does it round off, by less than a grid step.
    assert np.median(error) < 1e-6
    near_faces = (np.abs(exact) < 0.004) & (np.sort(np.abs(np.abs(points) - half), axis=1)[:, 1] > 0.004)
    assert near_faces.sum() > 50 and error[near_faces].max() < 5e-4
    # Beyond the 1 cm band the field only sizes closing steps: close to exact (off by the
    # interpolation across the medial kinks), with the right sign.
    far = np.abs(exact) > 0.01
    assert np.all(np.sign(sdf.distance(points[far])) == np.sign(exact[far]))
    assert error[far].max() < 2e-3
    assert sdf.distance(np.zeros((1, 3)))[0] < -0.018  # the true -0.02, rounded at the medial kink
    normal = sdf.normal(np.array([[0.031, 0.0, 0.0], [0.0, 0.0, -0.041]]))
    assert np.allclose(normal, [[1, 0, 0], [0, 0, -1]], atol=1e-3)
    # Outside the grid: the distance to the bounding box, a lower bound of the truth.
    far = np.array([[0.5, 0.0, 0.0]])
    assert np.isclose(sdf.distance(far)[0], 0.47)


def test_sdf_of_the_can_matches_its_radius(can_sdf):
    # On the 32-section can, a point 1 cm outside a side face (at mid height).
    mesh = ObjectLibrary().load("cylinder").mesh
    radius_in = np.linalg.norm(mesh.vertices[:, :2], axis=1).max() * np.cos(np.pi / 32)  # face centre radius
    angle = np.pi / 32  # a side face's centre direction (vertices at multiples of 2 pi / 32)
    vertex_angles = np.arctan2(mesh.vertices[:, 1], mesh.vertices[:, 0])
    angle = np.sort(np.unique(np.round(vertex_angles, 6)))[:2].mean()
    direction = np.array([np.cos(angle), np.sin(angle), 0.0])
    for offset in (-0.01, -0.002, 0.0, 0.003, 0.01):
        p = direction * (radius_in + offset) + [0, 0, 0.05]
        assert abs(can_sdf.distance(p[None])[0] - offset) < 2e-4
    assert can_sdf.distance(np.array([[0, 0, 0.05]]))[0] < -0.03


def test_sdf_is_cached_per_mesh():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    assert ObjectSdf.from_mesh(box) is ObjectSdf.from_mesh(box.copy())


def test_empty_or_open_mesh_gets_a_clear_error():
    with pytest.raises(MeshError, match="empty"):
        ObjectSdf.from_mesh(trimesh.Trimesh())
    open_box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    with pytest.raises(MeshError, match="watertight"):
        ObjectSdf.from_mesh(open_box)
    with pytest.raises(MeshError, match="Trimesh"):
        ObjectSdf.from_mesh(np.zeros((3, 3)))


# --- closing ---------------------------------------------------------------------------


def palm_cylinder(hand):
    """A 3 cm radius cylinder across the fingers (axis along the palm z), touching the
    inner palm (0.2 mm gap) at palm x = 0.14, just beyond the open thumb (x ~ 0.08,
    hanging along -y: centred nearer the wrist the cylinder would cut the thumb).
    World = palm frame here."""
    radius = 0.03
    y = -armar6.PALM_BOX_SIZE[1] / 2 - radius - 0.0002
    cylinder = trimesh.creation.cylinder(radius=radius, height=0.2, sections=128)
    cylinder.apply_translation([0.14, y, 0.0])
    return cylinder, np.array([0.14, y]), radius


def test_closed_hand_wraps_a_cylinder_at_the_palm_with_all_fingers(hand):
    cylinder, centre, radius = palm_cylinder(hand)
    sdf = ObjectSdf.from_mesh(cylinder)
    result = hand.close(hand.X_PG, sdf, table_z=None)  # X_WP = identity
    assert not result.initial_collision[0]
    touching = {name.split("_")[0] for name in result.in_contact_links[0]}
    assert {"thumb", "index", "middle", "ring", "pinky"} <= touching
    contacts = result.contacts[0]
    # Contact points on the cylinder surface within 1 mm, normals pointing into it.
    radial = contacts.points[:, :2] - centre
    assert np.abs(np.linalg.norm(radial, axis=1) - radius).max() < 1e-3
    inward = -radial / np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", contacts.normals[:, :2], inward) > 0.95)
    # No phalanx went into the object by more than the contact tolerance.
    start, end, r = hand.capsules(result.q)
    t = np.linspace(0, 1, 30)[:, None, None]
    samples = (start + t * (end - start)).reshape(-1, 3)
    assert sdf.distance(samples).min() - r > -hand.params.contact_tolerance - 1e-4
    assert is_force_closure(contacts, HAND_CONTACT_MODEL)


def test_blocked_proximal_phalanx_lets_the_distal_joints_wrap_on(hand):
    # A thin bar under the middle finger's proximal phalanx only (the middle finger lies
    # along palm x at z = -0.0075; its neighbours are 3 cm to either side).
    bar = trimesh.creation.box((0.02, 0.01, 0.012))
    bar.apply_translation([0.175, -0.03, -0.0075])
    sdf = ObjectSdf.from_mesh(bar)
    result = hand.close(hand.X_PG, sdf, table_z=None)
    q = dict(zip(hand.joint_names, result.q[0]))
    assert "middle_link_1" in result.in_contact_links[0]
    assert "middle_link_2" not in result.in_contact_links[0]
    assert q["middle_joint_1"] < 0.6
    assert q["middle_joint_2"] == pytest.approx(armar6.FINGER_CLOSED)
    assert q["middle_joint_3"] == pytest.approx(armar6.FINGER_CLOSED)
    # The free fingers closed to their limits.
    assert q["pinky_joint_1"] == pytest.approx(armar6.FINGER_CLOSED)


def test_free_hand_closes_fully_and_batch_equals_single(hand, can_sdf):
    far = top_down(0.5, xy=(1.0, 0.0))
    result = hand.close(far, can_sdf)
    assert np.allclose(result.q, armar6.FINGER_CLOSED)
    assert result.in_contact_links == [[]] and len(result.contacts[0]) == 0
    poses = np.stack([top_down(0.11), far, top_down(0.11, xy=(0.005, 0.0))])
    batch = hand.close(poses, can_sdf)
    for i in range(3):
        single = hand.close(poses[i], can_sdf)
        assert np.allclose(single.q, batch.q[i])
        assert single.in_contact_links[0] == batch.in_contact_links[i]


def test_initial_collision_inside_the_object(hand, can_sdf):
    inside = top_down(0.05)  # the palm and fingers cut through the can
    above_table_cut = top_down(0.11, xy=(0.3, 0.0)) @ np.diag([1.0, 1.0, 1.0, 1.0])
    above_table_cut[2, 3] = 0.03  # far from the can, but the hanging thumb cuts the table
    result = hand.close(np.stack([inside, above_table_cut, top_down(0.11)]), can_sdf)
    assert result.initial_object_collision.tolist() == [True, False, False]
    assert result.initial_table_collision.tolist() == [True, True, False]
    assert result.initial_collision.tolist() == [True, True, False]
    assert result.in_contact_links[0] == [] and len(result.contacts[0]) == 0
    assert result.contact_sets()[0] is None and result.contact_sets()[2] is not None
    # Without a table, only the object counts.
    no_table = hand.close(above_table_cut, can_sdf, table_z=None)
    assert not no_table.initial_collision[0]


@pytest.mark.parametrize("shape, X_WG", [("ball", PLUM_GRASP), ("box", MILK_RICE_GRASP)])
def test_the_closing_fingers_slide_along_the_table_as_the_simulated_ones_do(hand, shape, X_WG):
    """Fingers that meet the table on their way slide on to the object: the wrap the
    simulated lift held is in force closure. Stopped at the table (the older rule), the same
    fingers end short of the object: no force closure. Either way the open hand is clear."""
    from vhgrasp.robot.hand import ClosingConfig

    if shape == "ball":
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.023)
        mesh.apply_translation([0.0, 0.0, 0.023])
    else:
        mesh = trimesh.creation.box([0.131, 0.108, 0.031])
        mesh.apply_translation([0.0, 0.0, 0.0155])
    sdf = ObjectSdf.from_mesh(mesh)
    sliding = hand.close(X_WG, sdf)
    stopped = KinematicHand(ClosingConfig(fingers_stop_at_table=True)).close(X_WG, sdf)
    assert not sliding.initial_collision[0] and not stopped.initial_collision[0]
    assert is_force_closure(sliding.contacts[0], HAND_CONTACT_MODEL)
    assert not is_force_closure(stopped.contacts[0], HAND_CONTACT_MODEL)
    # The wrap reaches the object with a link the stopped hand does not bring to it.
    assert set(sliding.in_contact_links[0]) > set(stopped.in_contact_links[0])
    # No contact lies below the table: the object rests on it.
    assert sliding.contacts[0].points[:, 2].min() >= -1e-3


def test_non_rigid_pose_raises(hand, can_sdf):
    scaled = top_down(0.11)
    scaled[:3, :3] *= 1.1
    with pytest.raises(InvalidPoseError, match="orthonormal"):
        hand.close(scaled, can_sdf)
    with pytest.raises(HandError, match="shape"):
        hand.close(np.eye(3), can_sdf)
    with pytest.raises(InvalidPoseError):
        grasp_quality_label(scaled, can_sdf, np.random.default_rng(0))


def test_hand_surface_points_lie_on_the_capsules_and_the_palm(hand):
    q = np.full(hand.num_joints, 0.7)
    X_WG = top_down(0.2)
    points = hand.hand_surface_points(q, X_WG)
    X_PW = np.linalg.inv(hand.palm_pose(X_WG))
    in_palm = points @ X_PW[:3, :3].T + X_PW[:3, 3]
    start, end, r = hand.capsules(q)
    # Distance of every point to the nearest capsule axis (minus r) or to the palm box.
    d_axis = []
    for a, b in zip(start, end):
        t = np.clip((in_palm - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
        d_axis.append(np.linalg.norm(in_palm - (a + t[:, None] * (b - a)), axis=1) - r)
    d_capsule = np.min(np.abs(d_axis), axis=0)
    offset = np.abs(in_palm - hand.palm_box_centre) - hand.palm_box_size / 2
    d_box = np.abs(np.linalg.norm(np.maximum(offset, 0), axis=1) + np.minimum(offset.max(axis=1), 0))
    assert np.minimum(d_capsule, d_box).max() < 1e-9
    # A table test agrees with the closing's table collision: lower the hand until it cuts.
    for height in (0.12, 0.03):
        X = top_down(height, xy=(0.5, 0.0))
        cuts = hand.hand_surface_points(hand.preshapes["power"], X)[:, 2].min() < 0.0
        sdf = ObjectSdf.from_mesh(ObjectLibrary().load("cylinder").mesh)
        assert cuts == bool(hand.close(X, sdf).initial_table_collision[0])
    batch = hand.hand_surface_points(np.zeros((2, 14)), np.stack([X_WG, X_WG]))
    assert batch.shape == (2,) + points.shape


# --- ground truth -------------------------------------------------------------------------


def test_centred_top_down_can_grasp_succeeds_and_beside_it_fails(hand, can_sdf):
    # The palm's inner face is 2.75 cm behind G (GCP_IN_PALM y = -0.07, the palm box
    # reaches y = -0.0425), so the open hand is clear of the 10 cm can only with G above
    # 7.25 cm; the open thumb hangs 7.5 cm along the approach 9 cm to the side, beside the
    # can. G 1 cm above the top: the fingers curl over the top and the thumb presses the
    # side. 10 cm beside the can the hand closes on nothing.
    X_WG = top_down(0.11)
    uncertainty = PoseUncertainty(num_perturbations=100)
    p_g = grasp_quality_label(X_WG, can_sdf, np.random.default_rng(0), uncertainty=uncertainty)
    assert p_g >= 0.8
    beside = top_down(0.11, xy=(0.10, 0.0))
    assert grasp_quality_label(beside, can_sdf, np.random.default_rng(0), uncertainty=uncertainty) == 0.0
    # Batched labels equal one-by-one labels drawn from the same stream.
    labels = grasp_quality_labels(np.stack([X_WG, beside]), can_sdf, np.random.default_rng(5))
    rng = np.random.default_rng(5)
    one_by_one = [grasp_quality_label(X, can_sdf, rng) for X in (X_WG, beside)]
    assert np.allclose(labels, one_by_one)


def test_quality_details_show_on_how_many_free_poses_a_label_rests(hand, can_sdf):
    # G at 11 cm: the open hand is free in every perturbation. At 7 cm the palm meets the can's
    # top in most of them. 5 cm: always colliding, P_G 0.
    uncertainty = PoseUncertainty(num_perturbations=100)
    poses = np.stack([top_down(0.11), top_down(0.07), top_down(0.05)])
    labels, free = grasp_quality_details(poses, can_sdf, np.random.default_rng(0), uncertainty=uncertainty)
    assert free[0] == 1.0 and 0.05 < free[1] < 0.5 and free[2] == 0.0
    assert np.allclose(labels, grasp_quality_labels(poses, can_sdf, np.random.default_rng(0), uncertainty=uncertainty))
    # The default counts colliding poses as failures: P_G is at most the free share, and the
    # palm-on-the-lid grasp fails. Simox's rule (colliding poses left out) rates it on the
    # few free draws, as a success.
    assert np.all(labels <= free + 1e-12) and labels[1] < 0.5 and labels[0] >= 0.8 and labels[2] == 0.0
    simox, _ = grasp_quality_details(poses, can_sdf, np.random.default_rng(0),
                                     uncertainty=PoseUncertainty(num_perturbations=100, exclude_invalid=True))
    assert simox[1] >= 0.8 and simox[2] == 0.0


def test_sdf_of_a_real_mesh_has_the_right_sign():
    from vhgrasp.paths import shared_objects_dir

    folder = shared_objects_dir()
    if folder is None:
        pytest.skip("no ../shared/objects")
    library = ObjectLibrary(folder)
    real = [name for name in library.names() if name.startswith("cob-")]
    if not real:
        pytest.skip("no real meshes in the folder")
    mesh = library.load(real[0]).mesh  # the folder's meshes are closed (ObjectLibrary checks)
    sdf = ObjectSdf.from_mesh(mesh)
    points = np.random.default_rng(0).uniform(mesh.bounds[0], mesh.bounds[1], size=(2000, 3))
    d = sdf.distance(points)
    clear = np.abs(d) > 1e-3  # away from the surface, where interpolation decides the sign
    assert clear.sum() > 1000
    assert np.array_equal(d[clear] < 0, mesh.contains(points[clear]))


def test_the_sdf_cache_holds_a_bounded_number_of_bytes(monkeypatch):
    """The per-process cache of distance grids drops the least recently used beyond its byte
    bound (an evaluation worker's cache of 64 large grids reached 11.6 GB), keeping the newest."""
    from vhgrasp.grasping import sdf as sdf_module

    monkeypatch.setattr(sdf_module, "_SDF_CACHE", sdf_module.OrderedDict())
    boxes = [trimesh.creation.box((0.04 + 0.01 * k, 0.05, 0.05)) for k in range(3)]
    first = ObjectSdf.from_mesh(boxes[0])
    size = first.values.nbytes + first.gradients.nbytes
    monkeypatch.setattr(sdf_module, "_SDF_CACHE_BYTES", int(2.5 * size))
    grids = [first] + [ObjectSdf.from_mesh(box) for box in boxes[1:]]
    held = list(sdf_module._SDF_CACHE.values())
    assert grids[-1] in held and grids[0] not in held  # the oldest went first
    assert sum(g.values.nbytes + g.gradients.nbytes for g in held) <= 2.5 * size * 1.5
    monkeypatch.setattr(sdf_module, "_SDF_CACHE_BYTES", 1)
    assert ObjectSdf.from_mesh(boxes[0]) is ObjectSdf.from_mesh(boxes[0])  # the newest stays
