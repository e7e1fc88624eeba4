"""Grasp-aligned voxel features (vhgrasp.learning.features) on analytic stand-ins for a GPIS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vhgrasp.learning.features import (
    FeatureConfig,
    FeatureError,
    FeatureExtractor,
    grid_offsets_G,
    pose_encoding,
    voxel_centres_W,
)

CENTRE = np.array([0.02, -0.01, 0.10])
RADIUS = 0.06


class SphereIsp:
    """A saturated signed distance: f = tanh((r - |x - c|) / width).

    Positive inside, zero on the sphere, negative outside, about -1 far away
    and smooth, as a GPIS mean is. The default 5 cm width gives a slope of
    20 per metre at the surface, like the thin-plate GPIS of vhgrasp.perception.gpis on a
    ~10 cm object (which falls from 0 to -1 over about its half-diagonal).
    """

    def __init__(self, centre=CENTRE, radius=RADIUS, width=0.05):
        self.centre = np.asarray(centre, float)
        self.radius = radius
        self.width = width
        self.calls = 0

    def mean(self, points):
        self.calls += 1
        return np.tanh((self.radius - np.linalg.norm(points - self.centre, axis=1)) / self.width)


class BlobIsp:
    """A GP-like mean: -1 plus Gaussian bumps (length scale 4 cm), peaking near +1."""

    def __init__(self, seed=0, length_scale=0.04):
        rng = np.random.default_rng(seed)
        self.length_scale = length_scale
        self.centres = CENTRE + rng.normal(scale=0.03, size=(30, 3))
        self.weights = rng.uniform(0.5, 1.0, size=30)
        self.weights *= 2.0 / self._bumps(self.centres).max()

    def _bumps(self, points):
        sq = ((points[:, None, :] - self.centres[None]) ** 2).sum(-1)
        return np.exp(-sq / (2 * self.length_scale**2)) @ self.weights

    def mean(self, points):
        return -1.0 + self._bumps(points)


def sphere_points(count=2000, centre=CENTRE, radius=RADIUS):
    """Nearly uniform (Fibonacci) points on a sphere; spacing about 4.7 mm here."""
    i = np.arange(count) + 0.5
    polar = np.arccos(1 - 2 * i / count)
    azimuth = np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1)
    return centre + radius * unit


def pose(rotation=None, translation=(0, 0, 0)):
    X = np.eye(4)
    if rotation is not None:
        X[:3, :3] = rotation
    X[:3, 3] = translation
    return X


def random_poses(count, seed, spread=0.04):
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = Rotation.random(count, random_state=seed).as_matrix()
    poses[:, :3, 3] = CENTRE + rng.normal(scale=spread, size=(count, 3))
    return poses


@pytest.fixture(scope="module")
def sphere_extractor():
    return FeatureExtractor(SphereIsp(), sphere_points(), FeatureConfig())


def test_grid_is_centred_on_the_hand_and_spans_the_side():
    config = FeatureConfig()
    offsets = grid_offsets_G(config)
    assert offsets.shape == (32, 32, 32, 3)
    np.testing.assert_allclose(offsets.reshape(-1, 3).mean(axis=0), 0, atol=1e-12)
    # Outermost voxel centres sit half a voxel inside the 30 cm cube.
    np.testing.assert_allclose(offsets[-1, 0, 0], [0.15 - 0.3 / 64, -(0.15 - 0.3 / 64), -(0.15 - 0.3 / 64)])
    # Index i runs along G's x axis, j along y, k along z.
    assert offsets[1, 0, 0, 0] - offsets[0, 0, 0, 0] == pytest.approx(0.3 / 32)
    assert offsets[0, 1, 0, 1] - offsets[0, 0, 0, 1] == pytest.approx(0.3 / 32)


def test_sphere_sign_pattern_inside_positive_outside_negative(sphere_extractor):
    config = sphere_extractor.config
    X_WG = pose(Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix(), CENTRE + [0.03, 0.01, -0.02])
    grids, _ = sphere_extractor.extract(X_WG[None])
    isp = grids[0, config.channels.index("isp")]
    radial = np.linalg.norm(voxel_centres_W(X_WG, config) - CENTRE, axis=-1)
    inside, outside = radial < RADIUS - 0.002, radial > RADIUS + 0.002
    assert inside.sum() > 500 and outside.sum() > 10000
    assert np.all(isp[inside] > 0)
    assert np.all(isp[outside] < 0)
    # The ISP peaks at the voxel nearest the sphere's centre and falls
    # towards -1 far outside.
    assert np.argmax(isp) == np.argmin(radial)
    far = radial > RADIUS + 0.15
    assert far.sum() > 100
    assert np.all(isp[far] < -0.98)


def test_distance_channel_is_distance_to_observed_points_on_the_sphere(sphere_extractor):
    config = sphere_extractor.config
    X_WG = pose(Rotation.from_euler("z", 0.7).as_matrix(), CENTRE + [0.05, 0.0, 0.0])
    grids, _ = sphere_extractor.extract(X_WG[None])
    distance = grids[0, config.channels.index("observed_distance")] * config.distance_clip
    to_sphere = np.abs(np.linalg.norm(voxel_centres_W(X_WG, config) - CENTRE, axis=-1) - RADIUS)
    within = to_sphere < 0.9 * config.distance_clip
    assert within.sum() > 5000
    # Points 4.7 mm apart on the sphere plus interpolation: within 4 mm.
    assert np.abs(distance[within] - to_sphere[within]).max() < 0.004
    # Beyond the clip the channel saturates at 1 (normalised).
    # (one interpolation cell, 6.25 mm * sqrt(3), beyond the clip).
    beyond = to_sphere > config.distance_clip + 0.011
    assert beyond.sum() > 1000
    np.testing.assert_allclose(grids[0, 1][beyond], 1.0, atol=1e-6)
    assert grids.min() >= -1.0 - 1e-6 and grids[:, 1].min() >= 0.0


@pytest.mark.parametrize(
    "isp_factory, config",
    [
        (SphereIsp, FeatureConfig()),
        (BlobIsp, FeatureConfig()),
        # A steeper ISP (slope 50 / m) needs the far field evaluated finely too.
        (lambda: SphereIsp(width=0.02), FeatureConfig(cache_far_factor=1)),
        (BlobIsp, FeatureConfig(grid_size=24)),
    ],
    ids=["sphere", "gp_like_blob", "steep_sphere_fine_far_field", "gp_like_blob_grid24"],
)
def test_interpolated_grid_matches_direct_evaluation(isp_factory, config):
    """Stated tolerance, for ISPs like the project's GPIS: ISP within 0.03 (max)
    and 0.015 (99th percentile), i.e. the zero level set moves by well under
    1 mm at a slope of 20 / m; distance within 6 mm (max, bounded by half a
    6.25 mm lattice-cell diagonal at an observed point) and 1.5 mm (99th
    percentile). Measured: sphere 0.016 / 0.007, blob 0.019 / 0.009, steep
    sphere 0.018 / 0.011; distance 4.4 / 1.0 mm. (The thin-plate GPIS of
    vhgrasp.perception.gpis on a 12 x 8 x 16 cm ellipsoid: 0.007 / 0.004.)
    """
    observed = sphere_points(400)
    extractor = FeatureExtractor(isp_factory(), observed, config)
    poses = random_poses(3, seed=1)
    grids, _ = extractor.extract(poses)
    centres = voxel_centres_W(poses, extractor.config).reshape(-1, 3)
    direct = extractor.direct(centres)
    cached = grids.transpose(0, 2, 3, 4, 1).reshape(-1, 2)
    isp_error = np.abs(cached[:, 0] - direct[:, 0])
    assert isp_error.max() < 0.03
    assert np.quantile(isp_error, 0.99) < 0.015
    distance_error = np.abs(cached[:, 1] - direct[:, 1]) * extractor.config.distance_clip
    assert distance_error.max() < 0.006
    assert np.quantile(distance_error, 0.99) < 0.0015
    # The exact distance really is the nearest observed point (the reference is right).
    exact, _ = cKDTree(observed).query(centres[:1000])
    np.testing.assert_allclose(
        direct[:1000, 1], np.minimum(exact, extractor.config.distance_clip) / extractor.config.distance_clip, atol=1e-6
    )


def test_cache_is_evaluated_once_not_per_grasp():
    isp = SphereIsp()
    extractor = FeatureExtractor(isp, sphere_points(300), FeatureConfig())
    calls_after_build = isp.calls
    extractor.extract(random_poses(20, seed=2))
    assert isp.calls == calls_after_build


@pytest.mark.parametrize(
    "poses",
    [
        random_poses(4, seed=3),
        # Hands 25-40 cm from the sphere: their grids cross the cache's faces
        # and corners, where the kernel leaves its all-corners-inside path.
        np.stack([pose(Rotation.random(random_state=s).as_matrix(), CENTRE + offset)
                  for s, offset in enumerate([(0.35, 0, 0), (0, -0.3, 0.1), (-0.25, 0.25, -0.25), (0, 0, 0.4)])]),
    ],
    ids=["near", "across_the_cache_boundary"],
)
def test_compiled_and_scipy_interpolation_agree(sphere_extractor, poses, request):
    compiled_grids, codes = sphere_extractor.extract(poses)
    sphere_extractor.interpolation = "scipy"
    try:
        scipy_grids, codes2 = sphere_extractor.extract(poses)
    finally:
        sphere_extractor.interpolation = "compiled"
    np.testing.assert_allclose(compiled_grids, scipy_grids, atol=1e-5)
    np.testing.assert_array_equal(codes, codes2)
    lower, upper = sphere_extractor.cache_bounds
    centres = voxel_centres_W(poses, sphere_extractor.config).reshape(-1, 3)
    # Voxels more than one cache cell beyond a face have no corner inside.
    beyond = np.any((centres < lower - 0.01) | (centres > upper + 0.01), axis=1)
    if "boundary" in request.node.callspec.id:
        assert 0.05 < beyond.mean() < 0.95, "the poses no longer cross the cache's faces"
    # There every channel takes its far value (the scaled ISP far value, distance 1).
    far = sphere_extractor._cache.outside
    values = np.moveaxis(compiled_grids, 1, -1).reshape(-1, len(far))
    np.testing.assert_allclose(values[beyond], np.broadcast_to(far, values[beyond].shape), atol=1e-6)


def test_unknown_interpolation_is_refused():
    with pytest.raises(FeatureError, match="interpolation must be one of"):
        FeatureExtractor(SphereIsp(), sphere_points(300), FeatureConfig(), interpolation="torch")


def test_pose_encoding_is_top_three_rows_relative_to_centre():
    R = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    X_WG = pose(R, [0.4, -0.2, 0.3])
    centre = np.array([0.1, 0.1, 0.1])
    code = pose_encoding(X_WG, centre)
    assert code.shape == (12,) and code.dtype == np.float32
    expected = np.hstack([R, (X_WG[:3, 3] - centre)[:, None]]).reshape(-1)
    np.testing.assert_allclose(code, expected, atol=1e-7)
    np.testing.assert_allclose(code.reshape(3, 4)[:, :3], R, atol=1e-7)  # world-axes rotation
    batch = pose_encoding(np.stack([X_WG, np.eye(4)]), centre)
    assert batch.shape == (2, 12)
    np.testing.assert_allclose(batch[1], [1, 0, 0, -0.1, 0, 1, 0, -0.1, 0, 0, 1, -0.1], atol=1e-7)


def test_extract_pose_codes_use_the_object_centre(sphere_extractor):
    poses = random_poses(2, seed=4)
    _, codes = sphere_extractor.extract(poses)
    np.testing.assert_allclose(codes, pose_encoding(poses, sphere_extractor.object_centre), atol=1e-7)
    # Default centre: middle of the observed points' bounding box (the sphere centre here).
    np.testing.assert_allclose(sphere_extractor.object_centre, CENTRE, atol=1e-3)


def test_grid_rotates_with_the_pose():
    # An asymmetric scene: the sphere off the hand's axis, observed only on one side.
    observed = sphere_points(1500)
    observed = observed[observed[:, 0] > CENTRE[0] - 0.02]
    extractor = FeatureExtractor(SphereIsp(), observed, FeatureConfig())
    R = Rotation.from_euler("xyz", [0.2, 0.1, -0.4]).as_matrix()
    X_WG = pose(R, CENTRE + [0.04, 0.02, 0.0])
    X_WG_turned = X_WG.copy()
    X_WG_turned[:3, :3] = R @ Rotation.from_euler("z", 90, degrees=True).as_matrix()
    grids, _ = extractor.extract(np.stack([X_WG, X_WG_turned]))
    n = extractor.config.grid_size
    i, j, k = np.indices((n, n, n))
    # Voxel (i, j, k) of the turned grid lies at p_G = Rz(90) p_G' = (-y', x', z'),
    # i.e. at voxel (n - 1 - j, i, k) of the original one.
    expected = grids[0][:, n - 1 - j, i, k]
    np.testing.assert_allclose(grids[1], expected, atol=1e-4)
    assert np.abs(grids[1] - grids[0]).max() > 0.5  # the rotation did change the grid


def test_sample_matches_the_grids_and_no_poses_give_empty_output(sphere_extractor):
    X_WG = random_poses(1, seed=8)[0]
    grids, _ = sphere_extractor.extract(X_WG)
    centres = voxel_centres_W(X_WG, sphere_extractor.config)
    sampled = sphere_extractor.sample(centres.reshape(-1, 3)).reshape(32, 32, 32, 2)
    np.testing.assert_allclose(sampled.transpose(3, 0, 1, 2), grids[0], atol=1e-5)
    empty, codes = sphere_extractor.extract(np.zeros((0, 4, 4)))
    assert empty.shape == (0, 2, 32, 32, 32) and codes.shape == (0, 12)


def test_far_away_grasp_sees_far_field_values(sphere_extractor):
    grids, _ = sphere_extractor.extract(pose(translation=CENTRE + [2.0, 0, 0])[None])
    np.testing.assert_allclose(grids[0, 0], -1.0, atol=1e-6)
    np.testing.assert_allclose(grids[0, 1], 1.0, atol=1e-6)


def test_cache_grows_where_the_object_extends_beyond_the_observed_points():
    big = SphereIsp(radius=0.15)
    cap = sphere_points(2000, radius=0.15)
    cap = cap[cap[:, 2] > CENTRE[2] + 0.13]  # only the top cap was seen
    config = FeatureConfig(cache_margin=0.05, distance_clip=0.05)
    extractor = FeatureExtractor(big, cap, config)
    assert extractor.cache_growths >= 1
    grids, _ = extractor.extract(pose(translation=CENTRE)[None])
    radial = np.linalg.norm(voxel_centres_W(pose(translation=CENTRE), config) - CENTRE, axis=-1)
    assert np.all(grids[0, 0][radial < 0.14] > 0)


def test_given_bounds_extend_the_cache():
    observed = sphere_points(500)
    bounds = np.array([CENTRE - 0.2, CENTRE + 0.1])
    config = FeatureConfig()
    extractor = FeatureExtractor(SphereIsp(), observed, config, bounds=bounds)
    cache = extractor.cache_bounds
    assert np.all(cache[0] <= bounds[0] - config.cache_margin + 1e-9)
    assert np.all(cache[1] >= bounds[1] + config.cache_margin - 1e-9)
    with pytest.raises(FeatureError, match="bounds"):
        FeatureExtractor(SphereIsp(), observed, config, bounds=bounds[::-1])


def test_single_channel_and_reordered_channels():
    observed = sphere_points(500)
    both = FeatureExtractor(SphereIsp(), observed, FeatureConfig())
    swapped = FeatureExtractor(SphereIsp(), observed, FeatureConfig(channels=("observed_distance", "isp")))
    only_isp = FeatureExtractor(SphereIsp(), observed, FeatureConfig(channels=("isp",)))
    poses = random_poses(2, seed=5)
    g_both, _ = both.extract(poses)
    g_swapped, _ = swapped.extract(poses)
    g_isp, _ = only_isp.extract(poses)
    np.testing.assert_allclose(g_swapped[:, ::-1], g_both, atol=1e-6)
    assert g_isp.shape == (2, 1, 32, 32, 32)
    np.testing.assert_allclose(g_isp[:, 0], g_both[:, 0], atol=1e-6)


def test_a_24_grid_spans_the_same_extent_in_larger_voxels():
    """configs/networks/grid24.yaml: 24^3 voxels over the default 0.30 m."""
    config = FeatureConfig(grid_size=24)
    offsets = grid_offsets_G(config)
    assert offsets.shape == (24, 24, 24, 3) and config.voxel_pitch == pytest.approx(0.0125)
    # The outermost voxel centres sit half a (12.5 mm) voxel inside the same 30 cm cube.
    np.testing.assert_allclose(offsets[-1, -1, -1], 3 * [0.15 - 0.30 / 48])
    np.testing.assert_allclose(offsets.reshape(-1, 3).mean(axis=0), 0, atol=1e-12)
    grids, codes = FeatureExtractor(SphereIsp(), sphere_points(300), config).extract(random_poses(3, seed=6))
    assert grids.shape == (3, 2, 24, 24, 24) and codes.shape == (3, 12)


def test_smaller_grid_size_from_config():
    extractor = FeatureExtractor(SphereIsp(), sphere_points(300), FeatureConfig(grid_size=16, side=0.2))
    grids, codes = extractor.extract(random_poses(3, seed=6))
    assert grids.shape == (3, 2, 16, 16, 16) and grids.dtype == np.float32
    assert codes.shape == (3, 12) and codes.dtype == np.float32


class NanIsp:
    def mean(self, points):
        values = 1.0 - ((points - CENTRE) ** 2).sum(axis=1) / RADIUS**2
        values[::97] = np.nan
        return values


class WrongShapeIsp:
    def mean(self, points):
        return np.zeros((len(points), 2))


def test_bad_input_gives_clear_errors():
    observed = sphere_points(200)
    with pytest.raises(FeatureError, match="NaN"):
        FeatureExtractor(NanIsp(), observed)
    with pytest.raises(FeatureError, match="shape"):
        FeatureExtractor(WrongShapeIsp(), observed)
    with pytest.raises(FeatureError, match="mean"):
        FeatureExtractor(object(), observed)
    with pytest.raises(FeatureError, match=r"\(K, 3\)"):
        FeatureExtractor(SphereIsp(), observed[:, :2])
    bad_points = observed.copy()
    bad_points[3, 1] = np.inf
    with pytest.raises(FeatureError, match="NaN or inf"):
        FeatureExtractor(SphereIsp(), bad_points)
    with pytest.raises(FeatureError, match="max_cache_points"):
        FeatureExtractor(SphereIsp(), np.vstack([observed, [[50.0, 0, 0]]]))
    extractor = FeatureExtractor(SphereIsp(), observed, FeatureConfig(grid_size=8))
    with pytest.raises(FeatureError, match=r"\(N, 4, 4\)"):
        extractor.extract(np.eye(3))
    with pytest.raises(FeatureError, match="rotation"):
        extractor.extract(np.diag([2.0, 1.0, 1.0, 1.0]))
    nan_pose = np.eye(4)
    nan_pose[0, 3] = np.nan
    with pytest.raises(FeatureError, match="NaN"):
        extractor.extract(nan_pose)


def test_config_validation_and_round_trip():
    with pytest.raises(FeatureError, match="cache_margin"):
        FeatureConfig(cache_margin=0.02, distance_clip=0.05)
    with pytest.raises(FeatureError, match="channels"):
        FeatureConfig(channels=("isp", "colour"))
    with pytest.raises(FeatureError, match="side"):
        FeatureConfig(side=-1.0)
    config = FeatureConfig(grid_size=24, channels=["isp"])
    assert config.channels == ("isp",)
    assert FeatureConfig.from_dict(config.to_dict()) == config
    assert config.differences(FeatureConfig()) == {
        "grid_size": (24, 32),
        "channels": (["isp"], ["isp", "observed_distance"]),
    }
    with pytest.raises(FeatureError, match="unknown"):
        FeatureConfig.from_dict({"grid_size": 32, "voxels": 3})
