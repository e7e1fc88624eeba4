"""S3 GPIS: kernel derivatives, recovery of known shapes, uncertainty, bad input."""

import numpy as np
import pytest
import trimesh

from vhgrasp.perception.exploration import plan_touches, simulate_touch
from vhgrasp.geometry import (
    chamfer_distance,
    ellipsoid_mesh,
    fibonacci_sphere,
    visible_surface_samples,
)
from vhgrasp.perception.gpis import Gpis, GpisConfig, GpisDataWarning, GpisError, closed_triangle_mesh

CENTRE = np.array([0.4, -0.1, 0.08])


def sphere_data(n=100, radius=0.05, noise=0.0, seed=0):
    directions = fibonacci_sphere(n)
    rng = np.random.default_rng(seed)
    return CENTRE + radius * directions + rng.normal(0, noise, (n, 3)), directions


@pytest.fixture(scope="module")
def sphere_gpis():
    points, normals = sphere_data(noise=0.0005)
    return Gpis.fit(points, normals)


@pytest.fixture(scope="module")
def front_view_ellipsoid():
    """An ellipsoid seen by a camera on -x only: 100 noisy points of its front."""
    truth = ellipsoid_mesh((0.06, 0.04, 0.03), (0.0, 0.0, 0.10))
    camera = np.array([-0.5, 0.0, 0.10])
    points, normals = visible_surface_samples(truth, camera, 100, noise=0.001, seed=3)
    return truth, camera, Gpis.fit(points, normals)


@pytest.mark.parametrize("kernel", ["thin_plate", "squared_exponential"])
def test_gradient_matches_finite_differences_of_mean(kernel):
    points, normals = sphere_data()
    gpis = Gpis.fit(points, normals, contacts=[CENTRE + [0, 0, 0.05]], config=GpisConfig(kernel=kernel))
    x = CENTRE + np.random.default_rng(1).normal(0, 0.03, (6, 3))
    eps = 1e-6
    numeric = np.stack(
        [(gpis.mean(x + eps * e) - gpis.mean(x - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1
    )
    np.testing.assert_allclose(gpis.gradient(x), numeric, rtol=1e-5, atol=1e-4)


def test_thin_plate_mean_near_and_beyond_the_support_matches_the_clamped_kernel(sphere_gpis):
    """Queries within the kernel's support and beyond it in one chunk: the closed form for the
    first, the clamped kernel for the others, each row the generic (clamped) value."""
    R = sphere_gpis._kernel.R * sphere_gpis.scale  # the support in metres
    rng = np.random.default_rng(4)
    near = CENTRE + rng.normal(0, 0.03, (50, 3))
    far = CENTRE + np.array([R, 0.0, 0.0]) + rng.normal(0, 0.01, (50, 3))
    queries = np.concatenate([near, far])[rng.permutation(100)]
    X = sphere_gpis._normalise_queries(queries)
    squared_distance = ((X[:, None, :] - sphere_gpis._U[None, :, :]) ** 2).sum(axis=2)
    beyond = squared_distance.max(axis=1) > sphere_gpis._kernel.R ** 2
    assert beyond.any() and not beyond.all()  # the chunk mixes both kinds of rows
    expected = sphere_gpis._mean_generic(X) + sphere_gpis.config.prior_mean
    np.testing.assert_allclose(sphere_gpis.mean(queries), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kernel", ["thin_plate", "squared_exponential"])
def test_joint_covariance_blocks_are_kernel_derivatives(kernel):
    """cov(f, grad f) and cov(grad f, grad f) equal finite differences of k(x, y)."""
    points, normals = sphere_data(n=8)
    gpis = Gpis.fit(points, normals, config=GpisConfig(kernel=kernel))
    rng = np.random.default_rng(2)
    V, G = rng.normal(0, 0.7, (2, 3)), rng.normal(0, 0.7, (2, 3))
    K = gpis._train_covariance(V, G)
    phi = gpis._kernel.phi
    k = lambda x, y: phi(np.linalg.norm(x - y))  # noqa: E731
    eps = 1e-5
    E = np.eye(3)
    for i in range(2):
        for j in range(2):
            # cov(f(v_i), d f(g_j) / d y_b)
            for b in range(3):
                numeric = (k(V[i], G[j] + eps * E[b]) - k(V[i], G[j] - eps * E[b])) / (2 * eps)
                assert K[i, 2 + 3 * j + b] == pytest.approx(numeric, rel=1e-5, abs=1e-6)
            # cov(d f(g_i)/d x_a, d f(g_j)/d y_b)
            for a in range(3):
                for b in range(3):
                    numeric = (
                        k(G[i] + eps * E[a], G[j] + eps * E[b])
                        - k(G[i] + eps * E[a], G[j] - eps * E[b])
                        - k(G[i] - eps * E[a], G[j] + eps * E[b])
                        + k(G[i] - eps * E[a], G[j] - eps * E[b])
                    ) / (4 * eps * eps)
                    assert K[2 + 3 * i + a, 2 + 3 * j + b] == pytest.approx(numeric, rel=1e-4, abs=1e-3)


def test_sign_convention_inside_positive_gradient_inward(sphere_gpis):
    points, normals = sphere_data()
    assert sphere_gpis.mean([CENTRE])[0] > 0.2  # inside
    assert np.all(sphere_gpis.mean(CENTRE + 0.15 * fibonacci_sphere(10)) < -0.5)  # far outside
    assert np.max(np.abs(sphere_gpis.mean(points))) < 0.05  # f = 0 on the data
    gradient = sphere_gpis.gradient(points)
    cosine = np.einsum("ij,ij->i", -gradient / np.linalg.norm(gradient, axis=1, keepdims=True), normals)
    assert np.min(cosine) > 0.99  # -grad f is the outward normal


def test_fully_observed_sphere_radius_error_below_2mm(sphere_gpis):
    mesh = sphere_gpis.surface_mesh(resolution=64)
    assert mesh.is_watertight and mesh.volume > 0
    radius = np.linalg.norm(mesh.vertices - CENTRE, axis=1)
    assert abs(radius.mean() - 0.05) < 0.002
    assert np.percentile(np.abs(radius - 0.05), 95) < 0.002


def test_fully_observed_box_volume_within_10_percent():
    extents = np.array([0.10, 0.06, 0.04])
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(CENTRE)
    samples, faces = trimesh.sample.sample_surface_even(box, 3000, seed=0)
    from vhgrasp.perception.surface import farthest_point_sampling

    chosen = farthest_point_sampling(samples, 100)
    gpis = Gpis.fit(samples[chosen], box.face_normals[faces[chosen]])
    mesh = gpis.surface_mesh(resolution=64)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(np.prod(extents), rel=0.10)


def test_squared_exponential_sphere_is_recovered_too():
    points, normals = sphere_data()
    mesh = Gpis.fit(points, normals, config=GpisConfig(kernel="squared_exponential")).surface_mesh(48)
    radius = np.linalg.norm(mesh.vertices - CENTRE, axis=1)
    assert abs(radius.mean() - 0.05) < 0.002


def test_front_view_ellipsoid_back_is_more_uncertain_than_front(front_view_ellipsoid):
    truth, camera, gpis = front_view_ellipsoid
    on_truth = truth.vertices
    outward = truth.vertex_normals
    facing = np.einsum("ij,ij->i", outward, camera - on_truth)
    front, back = on_truth[facing > 0.3 * np.abs(facing).max()], on_truth[facing < -0.3 * np.abs(facing).max()]
    assert np.min(gpis.variance(back)) > np.max(gpis.variance(front))


def test_one_touch_on_the_back_lowers_chamfer_by_20_percent(front_view_ellipsoid):
    truth, camera, gpis = front_view_ellipsoid
    (touch,) = plan_touches(gpis, camera, 1)
    assert touch.expected_contact[0] > 0.0  # on the back half (camera looks along +x)
    contact = simulate_touch(truth, touch)
    assert contact is not None
    before = chamfer_distance(gpis.surface_mesh(48), truth)
    after = chamfer_distance(gpis.add_contact(contact).surface_mesh(48), truth)
    assert after <= 0.8 * before


def test_add_contacts_returns_new_model_and_keeps_the_old(sphere_gpis):
    top = CENTRE + [0, 0, 0.06]
    touched = sphere_gpis.add_contacts([top])
    assert len(sphere_gpis.contact_points) == 0
    np.testing.assert_allclose(touched.contact_points, [top])
    assert abs(touched.mean([top])[0]) < 0.05
    assert touched.variance([top])[0] < 0.1 * sphere_gpis.variance([top])[0]
    assert len(touched.add_contact(CENTRE + [0, 0.06, 0]).contact_points) == 2


def test_variance_is_small_at_data_and_large_far_away(sphere_gpis):
    points, _ = sphere_data()
    far = CENTRE + 0.12 * fibonacci_sphere(5)
    assert np.max(sphere_gpis.variance(points)) < 1e-3
    assert np.min(sphere_gpis.variance(far)) > 100 * np.max(sphere_gpis.variance(points))


def test_chunked_evaluation_equals_single_block():
    points, normals = sphere_data()
    x = CENTRE + np.random.default_rng(4).normal(0, 0.05, (50, 3))
    small = Gpis.fit(points, normals, config=GpisConfig(chunk_size=7))
    large = Gpis.fit(points, normals, config=GpisConfig(chunk_size=10000))
    np.testing.assert_allclose(small.mean(x), large.mean(x), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(small.variance(x), large.variance(x), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(small.gradient(x), large.gradient(x), rtol=1e-10, atol=1e-10)


def test_sample_grid_matches_mean_at_grid_points(sphere_gpis):
    grid = sphere_gpis.sample_grid(resolution=(5, 6, 7))
    assert grid.values.shape == (5, 6, 7)
    np.testing.assert_allclose(grid.points()[0], sphere_gpis.bounds[0])
    np.testing.assert_allclose(grid.points()[-1], sphere_gpis.bounds[1])
    np.testing.assert_allclose(grid.values.ravel(), sphere_gpis.mean(grid.points()))


def test_too_few_points_is_a_clear_error():
    with pytest.raises(GpisError, match="at least 4"):
        Gpis.fit(CENTRE + np.eye(3) * 0.01, np.eye(3))


def test_duplicated_points_are_merged_and_reported():
    points, normals = sphere_data(n=30)
    with pytest.warns(GpisDataWarning, match="duplicated"):
        gpis = Gpis.fit(np.vstack([points, points[:5]]), np.vstack([normals, normals[:5]]))
    assert gpis.report.duplicate_surface_points_removed == 5
    assert len(gpis.surface_points) == 30
    with pytest.warns(GpisDataWarning, match="contacts"):
        touched = gpis.add_contacts(points[:2])
    assert len(touched.contact_points) == 0


def test_bad_normals_are_dropped_and_reported():
    points, normals = sphere_data(n=30)
    normals = normals.copy()
    normals[3] = np.nan
    normals[7] = 0.0
    with pytest.warns(GpisDataWarning, match="2 non-finite or zero normals"):
        gpis = Gpis.fit(points, normals)
    assert gpis.report.invalid_normals_dropped == 2
    assert gpis.report.n_gradient_observations == 28
    assert abs(gpis.mean(points[[3, 7]])).max() < 0.05  # the points still count


@pytest.mark.parametrize(
    "surface, normals, match",
    [
        (np.full((10, 3), np.nan), None, "non-finite"),
        (np.zeros((10, 2)), None, r"shape \(N, 3\)"),
        (np.zeros((10, 3)) + np.arange(10)[:, None], np.zeros((9, 3)), "normals must have the shape"),
    ],
)
def test_malformed_input_is_a_clear_error(surface, normals, match):
    with pytest.raises(GpisError, match=match):
        Gpis.fit(surface, normals)


def test_unknown_kernel_and_bad_queries_are_clear_errors(sphere_gpis):
    points, normals = sphere_data(n=10)
    with pytest.raises(GpisError, match="unknown kernel"):
        Gpis.fit(points, normals, config=GpisConfig(kernel="matern"))
    with pytest.raises(GpisError, match="NaN"):
        sphere_gpis.mean([[np.nan, 0, 0]])
    with pytest.raises(GpisError, match="no inside"):
        sphere_gpis.surface_mesh(8, bounds=[[1, 1, 1], [2, 2, 2]])


def test_chamfer_distance_of_known_shapes():
    a = CENTRE + 0.05 * fibonacci_sphere(2000)
    assert chamfer_distance(a, a) == 0.0
    b = CENTRE + 0.06 * fibonacci_sphere(2000)
    assert chamfer_distance(a, b) == pytest.approx(0.01, abs=1e-3)
    assert chamfer_distance(a, b) == pytest.approx(chamfer_distance(b, a))


def test_floor_z_closes_the_mesh_on_the_table():
    truth = ellipsoid_mesh((0.05, 0.04, 0.03), (0.0, 0.0, 0.03))
    camera = np.array([-0.5, 0.1, 0.35])
    points, normals = visible_surface_samples(truth, camera, 100, noise=0.001, seed=1)
    free = Gpis.fit(points, normals, config=GpisConfig(floor_z=None)).surface_mesh(40)
    floored = Gpis.fit(points, normals).surface_mesh(40)  # the default: the station's table top, z = 0
    assert GpisConfig().floor_z == 0.0
    assert free.bounds[0, 2] < -0.005  # without the table the estimate bulges below it
    assert floored.bounds[0, 2] >= -1e-5
    assert floored.is_watertight
    assert chamfer_distance(floored, truth) < chamfer_distance(free, truth)
    with pytest.raises(GpisError, match="floor_z"):
        Gpis.fit(points, normals, config=GpisConfig(floor_z=1.0)).bounds


def test_the_covariance_is_factorised_on_one_blas_thread(monkeypatch):
    """Small factorisations on one BLAS thread (the OpenMP threads of compiled kernels and torch
    would otherwise make OpenBLAS's second thread wait): the fit's Cholesky runs inside the limit."""
    from threadpoolctl import threadpool_info

    from vhgrasp.perception import gpis as gpis_module

    seen = []
    original = Gpis._cholesky

    def recording(K):
        seen.append({info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"})
        return original(K)

    monkeypatch.setattr(Gpis, "_cholesky", staticmethod(recording))
    points, normals = sphere_data()
    Gpis.fit(points, normals)
    assert seen == [{1}]
    assert gpis_module._BLAS_CONTROLLER is not None


def test_a_closed_surface_stays_closed_where_its_vertices_nearly_meet():
    # Two closed boxes 5e-9 m apart: trimesh's processing merges the vertices of the faces that
    # nearly meet, and each edge of that square is then shared by four faces (what a grid node
    # whose mean is within ~1e-8 of the level does to a marching-cubes surface).
    left = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    right = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    right.apply_translation((1.0 + 5e-9, 0.0, 0.0))
    vertices = np.vstack([left.vertices, right.vertices])
    faces = np.vstack([left.faces, right.faces + len(left.vertices)])
    assert not trimesh.Trimesh(vertices, faces, process=True).is_watertight
    mesh = closed_triangle_mesh(vertices, faces)
    assert mesh.is_watertight and mesh.volume == pytest.approx(2.0)
    # A mesh that processing leaves closed is the processed one (duplicate vertices merged).
    doubled = np.vstack([left.vertices, left.vertices])
    processed = closed_triangle_mesh(doubled, left.faces + len(left.vertices))
    assert len(processed.vertices) == 8 and processed.is_watertight


def test_posterior_covariance_has_the_variance_on_its_diagonal_and_drops_with_a_contact(sphere_gpis):
    rng = np.random.default_rng(3)
    # Within the data's box (a contact there leaves the GPIS's normalisation as it was).
    x = sphere_gpis.centre + rng.uniform(-0.04, 0.04, size=(7, 3))
    y = sphere_gpis.centre + rng.uniform(-0.03, 0.03, size=(5, 3))
    covariance = sphere_gpis.covariance(x, y)
    assert covariance.shape == (7, 5)
    assert np.allclose(np.diag(sphere_gpis.covariance(x, x)), sphere_gpis.variance(x), atol=1e-9)
    assert np.allclose(sphere_gpis.covariance(y, x), covariance.T, atol=1e-9)
    # A (noisy) observation at y[0] leaves x's variance lower by about cov^2 / (var(y0) + noise^2).
    noise = sphere_gpis.config.contact_noise ** 2
    expected = sphere_gpis.variance(x) - covariance[:, 0] ** 2 / (sphere_gpis.variance(y[:1])[0] + noise)
    after = sphere_gpis.add_contact(y[0]).variance(x)
    assert np.allclose(after, np.maximum(expected, 0.0), rtol=0.05, atol=1e-6)
