"""Tests of vhgrasp.grasping.quality: friction cones, force closure, epsilon, P_G, poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from vhgrasp.grasping import quality
from vhgrasp.grasping.quality import (ContactModel, Contacts, InvalidContactsError, InvalidPoseError,
                                      as_rigid_transform, epsilon_quality, force_closure_batch,
                                      friction_cone_edges, grasp_wrench_space, is_force_closure,
                                      primitive_wrenches)
from vhgrasp.grasping.success import (SUCCESS_THRESHOLD, PoseUncertainty, grasp_success_probability,
                                      is_success, perturbed_poses, success_probability_from_contacts)

BOX_HALF_WIDTH = 0.03  # [m], a 6 cm wide box


def two_contacts_on_box(tilt_deg: float) -> Contacts:
    """Two fingers on opposite faces x = +-a of a box, both normals tilted by tilt_deg off
    the connecting line (the x axis) towards +y, mirror images of each other."""
    a = BOX_HALF_WIDTH
    tilt = np.deg2rad(tilt_deg)
    points = [[a, 0.0, 0.0], [-a, 0.0, 0.0]]
    normals = [[-np.cos(tilt), np.sin(tilt), 0.0], [np.cos(tilt), np.sin(tilt), 0.0]]
    return Contacts(points, normals, links=("thumb_distal", "index_distal"))


# --------------------------------------------------------------------------
# Contacts and cones
# --------------------------------------------------------------------------


def test_contacts_normalise_and_flip_outward_normals():
    contacts = Contacts.from_outward_normals([[0.1, 0, 0]], [[2.0, 0, 0]], links=["index"])
    np.testing.assert_allclose(contacts.normals, [[-1.0, 0, 0]])
    assert contacts.links == ("index",)
    assert len(Contacts.empty()) == 0


@pytest.mark.parametrize(
    "points, normals, links, message",
    [
        ([[0, 0, 0]], [[0, 0, 0]], None, "zero length"),
        ([[0, 0, 0], [1, 0, 0]], [[1, 0, 0]], None, "same shape"),
        ([[0, 0, np.nan]], [[1, 0, 0]], None, "NaN"),
        ([[0, 0]], [[1, 0]], None, r"\(K, 3\)"),
        ([[0, 0, 0]], [[1, 0, 0]], ["a", "b"], "label"),
    ],
)
def test_bad_contacts_raise_clear_errors(points, normals, links, message):
    with pytest.raises(InvalidContactsError, match=message):
        Contacts(points, normals, links)


def test_friction_cone_edges_lie_on_the_cone_surface():
    rng = np.random.default_rng(0)
    normals = rng.normal(size=(20, 3))
    unit = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    mu = 0.5
    edges = friction_cone_edges(normals, mu=mu, num_edges=8)
    assert edges.shape == (20, 8, 3)
    # Unit normal component and tangential part of length mu: on the cone.
    normal_part = np.einsum("kmi,ki->km", edges, unit)
    np.testing.assert_allclose(normal_part, 1.0, atol=1e-12)
    tangential = edges - normal_part[..., None] * unit[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=2), mu, atol=1e-12)
    # Evenly spread: neighbouring tangential directions are 45 degrees apart.
    cosines = np.einsum("kmi,kmi->km", tangential, np.roll(tangential, -1, axis=1)) / mu**2
    np.testing.assert_allclose(cosines, np.cos(np.pi / 4), atol=1e-12)


def test_contact_model_rejects_bad_parameters():
    with pytest.raises(ValueError, match="mu"):
        ContactModel(mu=-0.1)
    with pytest.raises(ValueError, match="num_edges"):
        ContactModel(num_edges=2)
    with pytest.raises(ValueError, match="patch_radius"):
        ContactModel(patch_radius=float("nan"))
    assert ContactModel().torsional_friction == pytest.approx(2 / 3 * 0.5 * 0.01)


# --------------------------------------------------------------------------
# Force closure (the must-show)
# --------------------------------------------------------------------------


def test_two_antipodal_contacts_on_a_box_with_mu_half_are_in_force_closure():
    contacts = two_contacts_on_box(tilt_deg=0.0)
    model = ContactModel(mu=0.5)  # soft fingers, the default model
    assert is_force_closure(contacts, model)
    gws = grasp_wrench_space(contacts, model)
    assert gws.force_closure and gws.epsilon > 0 and gws.volume > 0 and gws.reason == ""


def test_two_contacts_60_degrees_off_their_connecting_line_are_not_in_force_closure():
    contacts = two_contacts_on_box(tilt_deg=60.0)
    model = ContactModel(mu=0.5)
    assert not is_force_closure(contacts, model)
    gws = grasp_wrench_space(contacts, model)
    assert not gws.force_closure and gws.epsilon == 0.0 and gws.signed_epsilon < 0
    assert "hyperplane" in gws.reason


def test_two_contact_closure_switches_at_the_friction_angle():
    # Two soft fingers are in closure iff their connecting line lies inside both
    # cones. The inscribed octagon's half-angle lies between atan(mu cos(pi/8)) =
    # 24.8 degrees (between edges) and atan(mu) = 26.57 degrees (at an edge).
    model = ContactModel(mu=0.5)
    assert is_force_closure(two_contacts_on_box(23.0), model)
    assert not is_force_closure(two_contacts_on_box(28.0), model)
    # More friction widens the cone: atan(0.6 cos(pi/8)) = 29.0 degrees.
    assert is_force_closure(two_contacts_on_box(28.0), ContactModel(mu=0.6))


def test_hard_point_contacts_cannot_pinch_in_6d():
    contacts = two_contacts_on_box(0.0)
    model = ContactModel(mu=0.5, patch_radius=0.0)
    assert not is_force_closure(contacts, model)
    gws = grasp_wrench_space(contacts, model)
    assert gws.rank == 5 and "5 of 6" in gws.reason and gws.epsilon == 0.0


def test_empty_and_single_contact_sets_are_not_in_force_closure():
    assert not is_force_closure(Contacts.empty())
    single = Contacts([[0.0, 0.0, 0.03]], [[0.0, 0.0, -1.0]])
    assert not is_force_closure(single)
    gws = grasp_wrench_space(Contacts.empty())
    assert not gws.force_closure and gws.rank == 0 and gws.reason
    # None (an invalid pose) and empty contacts count as failures in a batch.
    closures = force_closure_batch([None, Contacts.empty(), two_contacts_on_box(0.0)])
    assert closures.tolist() == [False, False, True]


def test_coplanar_wrench_set_reports_degeneracy_instead_of_crashing():
    # Frictionless contacts all pushing along +-x through the x axis: rank 1.
    contacts = Contacts([[0.03, 0, 0], [-0.03, 0, 0], [0.02, 0, 0]], [[-1, 0, 0], [1, 0, 0], [-1, 0, 0]])
    gws = grasp_wrench_space(contacts, ContactModel(mu=0.0, num_edges=3))
    assert not gws.force_closure and gws.rank == 1 and "1 of 6" in gws.reason


def test_force_closure_is_frame_independent():
    contacts = two_contacts_on_box(10.0)
    X = np.eye(4)
    X[:3, :3] = Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix()
    X[:3, 3] = [0.5, -0.2, 0.8]
    moved = contacts.transformed(X)
    assert is_force_closure(moved) and is_force_closure(contacts)
    eps = epsilon_quality(contacts, reference_point=[0, 0, 0], characteristic_length=0.05)
    eps_moved = epsilon_quality(moved, reference_point=X[:3, 3], characteristic_length=0.05)
    # The octagonal cones turn with the world axes, not with the contacts, so a
    # rotation changes epsilon a little (within the octagon's cos(pi/8) = 92 %).
    assert eps_moved == pytest.approx(eps, rel=0.1)
    # A pure translation (with the reference point) changes nothing.
    shift = np.eye(4)
    shift[:3, 3] = X[:3, 3]
    eps_shifted = epsilon_quality(contacts.transformed(shift), reference_point=X[:3, 3], characteristic_length=0.05)
    assert eps_shifted == pytest.approx(eps, rel=1e-9)


def random_grasp(rng: np.random.Generator, num_contacts: int) -> Contacts:
    """Contacts on a unit-ish sphere with normals jittered around the inward direction."""
    directions = rng.normal(size=(num_contacts, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    if rng.random() < 0.5:  # half of the grasps on one hemisphere only: mostly not closure
        directions[:, 2] = np.abs(directions[:, 2])
    normals = -directions + 0.4 * rng.normal(size=(num_contacts, 3))
    return Contacts(0.04 * directions, normals)


def test_fast_force_closure_agrees_with_the_convex_hull():
    rng = np.random.default_rng(7)
    model = ContactModel()
    agreed = positives = negatives = 0
    for _ in range(150):
        contacts = random_grasp(rng, int(rng.integers(2, 6)))
        gws = grasp_wrench_space(contacts, model)
        if abs(gws.signed_epsilon) < 1e-6:  # on the boundary either answer is right
            continue
        hull_says = gws.signed_epsilon > 0
        assert is_force_closure(contacts, model) == hull_says
        agreed += 1
        positives += hull_says
        negatives += not hull_says
    # The sample exercised both outcomes.
    assert agreed > 100 and positives > 10 and negatives > 10


def test_batched_force_closure_equals_one_by_one():
    rng = np.random.default_rng(8)
    sets = []
    for i in range(60):
        contacts = random_grasp(rng, int(rng.integers(1, 7)))
        if i % 3 == 0:  # far from the world origin: the batch must stay well conditioned
            shift = np.eye(4)
            shift[:3, 3] = rng.uniform(-2.0, 2.0, 3)
            contacts = contacts.transformed(shift)
        sets.append(contacts)
    sets += [None, Contacts.empty(), two_contacts_on_box(0.0)]
    for model, min_closing in ((ContactModel(), 5), (ContactModel(mu=0.3, num_edges=5, patch_radius=0.0), 1)):
        one_by_one = [contacts is not None and is_force_closure(contacts, model) for contacts in sets]
        batched = force_closure_batch(sets, model)
        assert batched.tolist() == one_by_one
        assert min_closing <= sum(one_by_one) < len(sets) - 5
    with pytest.raises(TypeError, match="not a Contacts"):
        force_closure_batch([np.zeros((3, 3))])


# --------------------------------------------------------------------------
# Epsilon
# --------------------------------------------------------------------------


def cross_polytope_grasp(a: float, d: float) -> Contacts:
    """12 frictionless contacts, two on each face of a cube of half-size a.

    On the faces x = -a / +a the fingers push along +x / -x at heights z = +-d;
    the y and z faces are the cyclic permutations (x -> y -> z -> x).
    """
    points, normals = [], []
    for axis in range(3):
        lever_axis = (axis + 2) % 3  # for pushes along x the lever arm is along z
        for side in (-1.0, 1.0):  # face at coordinate side * a, pushing inwards
            for offset in (-d, d):
                p = np.zeros(3)
                p[axis] = side * a
                p[lever_axis] = offset
                n = np.zeros(3)
                n[axis] = -side
                points.append(p)
                normals.append(n)
    return Contacts(points, normals)


def test_epsilon_matches_hand_computed_cross_polytope():
    # Hand computation. A frictionless contact at p with inward normal n gives one
    # primitive wrench w = [n, (p x n) / L]. With the reference point at the cube
    # centre and L = d:
    #   push +x at (-a, 0, +d): p x n = (0, d, 0)  -> w = [ x,  y]   (unit force, unit torque)
    #   push -x at (+a, 0, +d): p x n = (0,-d, 0)  -> w = [-x, -y]
    #   push +x at (-a, 0, -d):                    -> w = [ x, -y]
    #   push -x at (+a, 0, -d):                    -> w = [-x,  y]
    # and cyclically [y, +-z], [z, +-x]. The six vectors u1 = [x, y], u2 = [x, -y],
    # u3 = [y, z], u4 = [y, -z], u5 = [z, x], u6 = [z, -x] are mutually orthogonal
    # (e.g. u1.u2 = 1 - 1 = 0, u1.u5 = x.z + y.x = 0), each of length sqrt(2), and the
    # 12 wrenches are +-u_i. Their hull is a 6D cross-polytope of circumradius
    # r = sqrt(2); its facets sum_i s_i c_i = r (in the orthonormal coordinates c_i
    # along u_i, signs s_i = +-1) lie at distance r / sqrt(6) from the origin, so
    #   epsilon = sqrt(2) / sqrt(6) = 1 / sqrt(3) = 0.57735.
    # Volume: 2^6 r^6 / 6! = 64 * 8 / 720 = 0.71111.
    a, d = 0.05, 0.02
    contacts = cross_polytope_grasp(a, d)
    model = ContactModel(mu=0.0, num_edges=3)  # frictionless (cone edges collapse to n)
    gws = grasp_wrench_space(contacts, model, reference_point=np.zeros(3), characteristic_length=d)
    assert gws.force_closure
    assert gws.epsilon == pytest.approx(1.0 / np.sqrt(3.0), rel=1e-9)
    assert gws.volume == pytest.approx(64 * 8 / 720, rel=1e-9)
    # epsilon scales as expected with L: the torque coordinates shrink by 2 when L doubles,
    # so the wrenches are [n, m / 2] and the hull becomes the image of the
    # cross-polytope under diag(1,1,1,1/2,1/2,1/2); its volume halves three times.
    doubled = grasp_wrench_space(contacts, model, reference_point=np.zeros(3), characteristic_length=2 * d)
    assert doubled.volume == pytest.approx(gws.volume / 8, rel=1e-9)
    assert doubled.epsilon < gws.epsilon


def test_epsilon_is_the_smallest_support_value():
    # Independent check: epsilon = min over unit directions u of max_i u.w_i; sample
    # directions never go below it, and its facet normal attains it.
    contacts = two_contacts_on_box(10.0)
    model = ContactModel()
    wrenches = primitive_wrenches(contacts, model, reference_point=np.zeros(3), characteristic_length=0.05)
    eps = epsilon_quality(contacts, model, reference_point=np.zeros(3), characteristic_length=0.05)
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(20000, 6))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    support = (directions @ wrenches.T).max(axis=1)
    assert support.min() >= eps - 1e-12

    # Descending from the best samples finds the minimum near epsilon (nonsmooth,
    # so Nelder-Mead stops slightly above it).
    def support_of(u):
        return (wrenches @ (u / np.linalg.norm(u))).max()

    local_minima = [
        minimize(support_of, directions[i], method="Nelder-Mead", options=dict(xatol=1e-10, fatol=1e-12, maxiter=20000)).fun
        for i in np.argsort(support)[:5]
    ]
    assert min(local_minima) >= eps - 1e-12
    assert min(local_minima) == pytest.approx(eps, rel=0.05)


def test_epsilon_grows_with_friction():
    contacts = two_contacts_on_box(0.0)
    values = [epsilon_quality(contacts, ContactModel(mu=mu), np.zeros(3), 0.05) for mu in (0.3, 0.5, 0.8)]
    assert values[0] < values[1] < values[2]


# --------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------


def nominal_pose() -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.5, 1.3]).as_matrix()
    X[:3, 3] = [0.4, -0.1, 0.25]
    return X


def test_perturbed_poses_follow_the_documented_distribution():
    X = nominal_pose()
    n = 4000
    sigma_position, sigma_angle = 0.01, np.deg2rad(5.0)
    poses = perturbed_poses(X, n, np.random.default_rng(3), sigma_position, sigma_angle)
    assert poses.shape == (n, 4, 4)
    for pose in poses[:50]:
        as_rigid_transform(pose, atol=1e-9)  # every one is rigid
    R = poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(poses[:, 3], np.broadcast_to([0, 0, 0, 1], (n, 4)))
    # Translation: mean X's position, std sigma per axis, uncorrelated.
    offsets = poses[:, :3, 3] - X[:3, 3]
    np.testing.assert_allclose(offsets.mean(axis=0), 0.0, atol=4 * sigma_position / np.sqrt(n))
    np.testing.assert_allclose(offsets.std(axis=0), sigma_position, rtol=0.05)
    assert np.abs(np.corrcoef(offsets.T) - np.eye(3)).max() < 0.06
    # Rotation: relative rotation vectors R_i R^T have isotropic directions and a
    # Gaussian angle: rms angle sigma, each component std sigma / sqrt(3), mean zero.
    rotvecs = Rotation.from_matrix(R @ X[:3, :3].T).as_rotvec()
    angles = np.linalg.norm(rotvecs, axis=1)
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(sigma_angle, rel=0.05)
    np.testing.assert_allclose(rotvecs.mean(axis=0), 0.0, atol=4 * sigma_angle / np.sqrt(3 * n))
    np.testing.assert_allclose(rotvecs.std(axis=0), sigma_angle / np.sqrt(3), rtol=0.06)
    # The mean rotation (chordal mean) is X's.
    mean_rotation = Rotation.from_matrix(R).mean().as_matrix()
    np.testing.assert_allclose(mean_rotation, X[:3, :3], atol=5e-3)


def test_perturbed_poses_are_reproducible_and_zero_sigma_gives_x():
    X = nominal_pose()
    first = perturbed_poses(X, 5, np.random.default_rng(11))
    second = perturbed_poses(X, 5, np.random.default_rng(11))
    np.testing.assert_array_equal(first, second)
    still = perturbed_poses(X, 3, np.random.default_rng(0), sigma_position=0.0, sigma_angle=0.0)
    np.testing.assert_allclose(still, np.broadcast_to(X, (3, 4, 4)), atol=1e-15)
    assert perturbed_poses(X, 0, np.random.default_rng(0)).shape == (0, 4, 4)


def bad_poses():
    scaled = np.eye(4)
    scaled[:3, :3] *= 1.1
    reflected = np.diag([1.0, 1.0, -1.0, 1.0])
    bottom = np.eye(4)
    bottom[3, 0] = 0.5
    not_finite = np.eye(4)
    not_finite[0, 3] = np.inf
    return [
        (np.eye(3), "4x4"),
        (scaled, "orthonormal"),
        (reflected, "reflection"),
        (bottom, "last row"),
        (not_finite, "NaN or infinite"),
        ("pose", "numeric"),
    ]


@pytest.mark.parametrize("pose, message", bad_poses())
def test_bad_poses_raise(pose, message):
    with pytest.raises(InvalidPoseError, match=message):
        as_rigid_transform(pose)
    with pytest.raises(InvalidPoseError):
        perturbed_poses(pose, 3, np.random.default_rng(0))
    with pytest.raises(InvalidPoseError):
        grasp_success_probability(lambda X: two_contacts_on_box(0.0), pose, np.random.default_rng(0))


def test_as_rigid_transform_accepts_drake_rigid_transform():
    from pydrake.math import RigidTransform

    X = nominal_pose()
    drake_pose = RigidTransform(X)
    np.testing.assert_allclose(as_rigid_transform(drake_pose), X, atol=1e-12)


def test_perturbation_parameters_are_validated():
    with pytest.raises(ValueError, match="sigma_position"):
        perturbed_poses(np.eye(4), 3, np.random.default_rng(0), sigma_position=-1.0)
    with pytest.raises(ValueError, match="n must"):
        perturbed_poses(np.eye(4), -1, np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        perturbed_poses(np.eye(4), 3, 42)
    with pytest.raises(ValueError, match="num_perturbations"):
        PoseUncertainty(num_perturbations=0)


# --------------------------------------------------------------------------
# Success probability
# --------------------------------------------------------------------------


def test_success_probability_is_one_for_always_closing_and_zero_for_never():
    X = nominal_pose()
    always = grasp_success_probability(lambda pose: two_contacts_on_box(0.0).transformed(pose), X, np.random.default_rng(0))
    never = grasp_success_probability(lambda pose: two_contacts_on_box(60.0).transformed(pose), X, np.random.default_rng(0))
    nothing = grasp_success_probability(lambda pose: Contacts.empty(), X, np.random.default_rng(0))
    assert always == 1.0 and never == 0.0 and nothing == 0.0
    assert is_success(always) and not is_success(never)


def test_success_probability_counts_the_share_of_closing_poses():
    # A contact function that closes only when the perturbed hand sits at x > x0:
    # P_G must equal the share of such poses among the same seeded perturbations.
    X = nominal_pose()
    uncertainty = PoseUncertainty(num_perturbations=40)

    def contacts_at_pose(pose):
        tilt = 0.0 if pose[0, 3] > X[0, 3] else 60.0
        return two_contacts_on_box(tilt)

    p_g = grasp_success_probability(contacts_at_pose, X, np.random.default_rng(5), uncertainty)
    poses = perturbed_poses(X, 40, np.random.default_rng(5))
    expected = np.mean(poses[:, 0, 3] > X[0, 3])
    assert p_g == pytest.approx(expected) and 0.2 < p_g < 0.8

    batched = grasp_success_probability(
        lambda many: [contacts_at_pose(pose) for pose in many],
        X, np.random.default_rng(5), uncertainty, vectorized=True,
    )
    assert batched == p_g


def test_invalid_poses_count_as_failures_or_are_left_out():
    good, bad = two_contacts_on_box(0.0), two_contacts_on_box(60.0)
    sets = [good, good, None, bad]
    assert success_probability_from_contacts(sets) == pytest.approx(0.5)
    assert success_probability_from_contacts(sets, exclude_invalid=True) == pytest.approx(2 / 3)
    assert success_probability_from_contacts([None, None], exclude_invalid=True) == 0.0


def test_contact_function_mistakes_raise():
    X = np.eye(4)
    with pytest.raises(TypeError, match="Contacts"):
        grasp_success_probability(lambda pose: np.zeros((2, 3)), X, np.random.default_rng(0))
    with pytest.raises(ValueError, match="one per pose"):
        grasp_success_probability(lambda poses: [Contacts.empty()], X, np.random.default_rng(0), vectorized=True)


def test_success_threshold():
    assert SUCCESS_THRESHOLD == 0.8
    assert is_success(0.8) and not is_success(0.79)
    with pytest.raises(ValueError, match="probability"):
        is_success(1.5)


def test_public_api_is_listed():
    for name in quality.__all__:
        assert hasattr(quality, name), name


def test_success_probabilities_count_or_leave_out_the_colliding_poses():
    from vhgrasp.grasping.success import success_probabilities

    closures = np.array([[True, True, False, False], [True, False, False, False], [False] * 4])
    valid = np.array([[True, True, True, True], [True, False, False, False], [False] * 4])
    np.testing.assert_allclose(success_probabilities(closures, valid), [0.5, 0.25, 0.0])
    # Simox's rule rests on the free poses only: 1 of 1 for the second grasp; none at all gives 0.
    np.testing.assert_allclose(success_probabilities(closures, valid, exclude_invalid=True), [0.5, 1.0, 0.0])
    # A closure reported at an invalid pose never counts.
    np.testing.assert_allclose(success_probabilities([[True, True]], [[True, False]]), [0.5])
