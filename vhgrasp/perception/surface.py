"""S1 visual perception: world-frame point cloud -> observed object surface.

The paper (section IV, S1): the object rests on a flat supporting plane, which
RANSAC removes; after denoising, normals are computed, giving points with
normals on the front and top of the object; the cloud is reduced to about 100
points so that the GPIS stays cheap.

Pipeline of `observe_surface` (each step's point count is kept in
`PerceptionReport` and quoted in `PerceptionError`):

1. finite: drop NaN/inf (no-return pixels of Drake's DepthImageToPointCloud).
2. roi: crop to an axis-aligned box (numpy mask; Drake's `PointCloud.Crop`
   was measured ~15x slower on a 640x480 cloud).
3. plane: RANSAC for a near-horizontal supporting plane on a random subset,
   refined by least squares; every point on or below it is removed.
4. voxel: `PointCloud.VoxelizedDownSample` of what is left (small by then).
5. cluster: the largest Euclidean cluster (cKDTree pairs + connected
   components).
6. outliers: statistical outlier removal (mean k-NN distance).
7. normals: `PointCloud.EstimateNormals` (local PCA) flipped towards the
   camera with `FlipNormalsTowardPoint`: the seen side faces the camera, so
   this is the outward direction.
8. reduce: farthest point sampling to `n_output_points` evenly spread points.
9. smooth: each output point moved along its normal onto the plane through the centroid of
   its `smooth_neighbors` nearest cloud points: the depth sensor's axial noise (1-2 mm at the
   table, `vhgrasp.perception.depth_noise`) averages out; on a 3 cm radius the plane of 10 points lies
   0.2 mm inside the surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pydrake.perception import BaseField, Fields, PointCloud


class PerceptionError(ValueError):
    """S1 could not find an object; `counts` holds the points left after each step."""

    def __init__(self, message: str, counts: dict[str, int]):
        steps = ", ".join(f"{name} {n}" for name, n in counts.items())
        super().__init__(f"{message} (points after each step: {steps})")
        self.counts = dict(counts)


@dataclass
class ObservedSurface:
    """What the camera saw of the object: points with outward unit normals.

    Args:
        points: (N, 3) surface points in the world frame [m].
        normals: (N, 3) outward unit normals.
        camera_position: (3,) p_WC, the camera centre the points were seen from.
    """

    points: np.ndarray
    normals: np.ndarray
    camera_position: np.ndarray

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=float).reshape(-1, 3)
        self.normals = np.asarray(self.normals, dtype=float).reshape(-1, 3)
        self.camera_position = np.asarray(self.camera_position, dtype=float).reshape(3)
        if len(self.points) != len(self.normals):
            raise ValueError(
                f"ObservedSurface: {len(self.points)} points but {len(self.normals)} normals"
            )

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of S1 (`observe_surface`).

    Args:
        roi_lower, roi_upper: corners of the axis-aligned region of interest in
            the world frame [m]. The default is generous (the whole table area
            in front of the robot); a station should narrow it.
        plane_distance: RANSAC inlier distance; points closer than this to the
            plane, or below it, are removed [m].
        plane_iterations: RANSAC hypotheses.
        plane_sample_size: points used to score hypotheses (a random subset
            keeps RANSAC cheap on a 640x480 cloud).
        plane_max_tilt_deg: the supporting plane's normal must be within this
            angle of +z.
        plane_min_inlier_fraction: below this share of the cropped points the
            plane is taken as absent and nothing is removed.
        voxel_size: voxel edge of the downsampling after plane removal [m].
        cluster_radius: neighbours closer than this join one cluster [m].
        min_cluster_points: smaller largest cluster -> "no object found".
        outlier_neighbors, outlier_std_ratio: statistical outlier removal: a
            point whose mean distance to its k neighbours exceeds
            mean + ratio * std over the cluster is dropped.
        normal_radius, normal_neighbors: local PCA support of the normals.
        n_output_points: size of the reduced surface (the paper: about 100).
        smooth_neighbors: cloud points whose centroid each output point is projected to
            along its normal (step 9; 0 or 1: not smoothed).
        seed: RANSAC and sampling seed.
    """

    roi_lower: tuple = (-1.5, -1.5, -0.05)
    roi_upper: tuple = (1.5, 1.5, 0.8)
    plane_distance: float = 0.005
    plane_iterations: int = 100
    plane_sample_size: int = 3000
    plane_max_tilt_deg: float = 20.0
    plane_min_inlier_fraction: float = 0.1
    voxel_size: float = 0.003
    cluster_radius: float = 0.01
    min_cluster_points: int = 30
    outlier_neighbors: int = 8
    outlier_std_ratio: float = 2.0
    normal_radius: float = 0.012
    normal_neighbors: int = 30
    n_output_points: int = 100
    smooth_neighbors: int = 10
    seed: int = 0


@dataclass
class PerceptionReport:
    """Point counts after each S1 step and the supporting plane found (n . x = d)."""

    counts: dict[str, int] = field(default_factory=dict)
    plane_normal: np.ndarray | None = None
    plane_offset: float | None = None


def cloud_to_points(cloud) -> np.ndarray:
    """(N, 3) float64 array from a pydrake PointCloud, a (3, N) or an (N, 3) array.

    A (3, N) array (Drake's layout) is assumed whenever the first dimension is
    3, so a (3, 3) array is read as three column points.
    """
    if isinstance(cloud, PointCloud):
        return np.asarray(cloud.xyzs(), dtype=float).T.copy()
    array = np.asarray(cloud, dtype=float)
    if array.ndim != 2 or 3 not in array.shape:
        raise ValueError(
            f"point cloud must have shape (3, N) or (N, 3), got {array.shape}"
        )
    return array.T.copy() if array.shape[0] == 3 else array.copy()


def fit_supporting_plane(
    points: np.ndarray, params: PerceptionConfig, rng: np.random.Generator
) -> tuple[np.ndarray, float, int] | None:
    """RANSAC plane (unit normal with n_z > 0, offset d: n . x = d) and its inlier count.

    None when no near-horizontal plane holds `plane_min_inlier_fraction` of the
    points.
    """
    n = len(points)
    if n < 3:
        return None
    # Sampling with replacement: a permutation of a 640x480 cloud costs more than RANSAC.
    sample = points[rng.integers(0, n, size=min(n, params.plane_sample_size))]
    triples = sample[rng.integers(0, len(sample), size=(params.plane_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 1e-12
    if not np.any(ok):
        return None
    normals = normals[ok] / lengths[ok, None]
    normals *= np.sign(normals[:, 2:3] + 1e-300)  # +z side up
    offsets = np.einsum("ij,ij->i", normals, triples[ok, 0])
    min_cos = np.cos(np.radians(params.plane_max_tilt_deg))
    horizontal = normals[:, 2] >= min_cos
    if not np.any(horizontal):
        return None
    normals, offsets = normals[horizontal], offsets[horizontal]
    distances = np.abs(sample @ normals.T - offsets[None, :])
    best = int(np.argmax((distances < params.plane_distance).sum(axis=0)))
    normal, offset = normals[best], offsets[best]

    # Least-squares refinement on all inliers of the best hypothesis.
    inliers = np.abs(points @ normal - offset) < params.plane_distance
    if inliers.sum() < max(3, params.plane_min_inlier_fraction * n):
        return None
    inlier_points = points[inliers]
    centroid = inlier_points.mean(axis=0)
    scatter = inlier_points.T @ inlier_points / len(inlier_points) - np.outer(centroid, centroid)
    _, eigenvectors = np.linalg.eigh(scatter)  # smallest eigenvalue first: the normal
    refined = eigenvectors[:, 0] * np.sign(eigenvectors[2, 0] + 1e-300)
    if refined[2] >= min_cos:
        normal, offset = refined, float(refined @ centroid)
    inliers = np.abs(points @ normal - offset) < params.plane_distance
    return normal, float(offset), int(inliers.sum())


def largest_cluster(points: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the largest Euclidean cluster (points linked by gaps < radius)."""
    if len(points) == 0:
        return np.zeros(0, dtype=int)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2
    )
    _, labels = connected_components(graph, directed=False)
    return np.flatnonzero(labels == np.argmax(np.bincount(labels)))


def remove_statistical_outliers(
    points: np.ndarray, k: int, std_ratio: float
) -> np.ndarray:
    """Boolean mask of the points kept by statistical outlier removal."""
    if len(points) <= k:
        return np.ones(len(points), dtype=bool)
    distances, _ = cKDTree(points).query(points, k=k + 1)  # first is the point itself
    mean_distance = distances[:, 1:].mean(axis=1)
    limit = mean_distance.mean() + std_ratio * mean_distance.std()
    return mean_distance <= limit


def farthest_point_sampling(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of n evenly spread points (greedy farthest point sampling).

    Deterministic: starts from the point farthest from the centroid.
    """
    if n >= len(points):
        return np.arange(len(points))
    chosen = np.empty(n, dtype=int)
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(nearest))
        nearest = np.minimum(nearest, np.linalg.norm(points - points[chosen[i]], axis=1))
    return chosen


def _drake_cloud(points: np.ndarray, with_normals: bool = False) -> PointCloud:
    fields = Fields(BaseField.kXYZs | BaseField.kNormals) if with_normals else Fields(BaseField.kXYZs)
    cloud = PointCloud(len(points), fields)
    cloud.mutable_xyzs()[:] = points.T
    return cloud


def observe_surface_with_report(
    cloud, camera_position, params: PerceptionConfig = PerceptionConfig()
) -> tuple[ObservedSurface, PerceptionReport]:
    """`observe_surface` that also returns the per-step counts and the plane."""
    report = PerceptionReport()
    counts = report.counts
    camera_position = np.asarray(camera_position, dtype=float).reshape(3)
    if not np.all(np.isfinite(camera_position)):
        raise ValueError(f"camera_position must be finite, got {camera_position}")
    rng = np.random.default_rng(params.seed)

    def fail_if_fewer(n_min: int, points: np.ndarray):
        if len(points) < n_min:
            raise PerceptionError(
                "no object found: check that the object is in view and inside "
                "PerceptionConfig.roi_lower/roi_upper",
                counts,
            )

    points = cloud_to_points(cloud)
    counts["input"] = len(points)
    points = points[np.all(np.isfinite(points), axis=1)]
    counts["finite"] = len(points)
    lower = np.asarray(params.roi_lower, dtype=float)
    upper = np.asarray(params.roi_upper, dtype=float)
    if np.any(lower > upper):
        raise ValueError(f"roi_lower {lower} must be <= roi_upper {upper} elementwise")
    points = points[np.all((points >= lower) & (points <= upper), axis=1)]
    counts["roi"] = len(points)
    fail_if_fewer(params.min_cluster_points, points)

    plane = fit_supporting_plane(points, params, rng)
    if plane is not None:
        normal, offset, _ = plane
        report.plane_normal, report.plane_offset = normal, offset
        points = points[points @ normal - offset >= params.plane_distance]
    counts["above_plane"] = len(points)
    fail_if_fewer(params.min_cluster_points, points)

    points = cloud_to_points(_drake_cloud(points).VoxelizedDownSample(params.voxel_size))
    counts["voxel"] = len(points)
    points = points[largest_cluster(points, params.cluster_radius)]
    counts["cluster"] = len(points)
    fail_if_fewer(params.min_cluster_points, points)

    points = points[
        remove_statistical_outliers(points, params.outlier_neighbors, params.outlier_std_ratio)
    ]
    counts["outliers_removed"] = len(points)

    drake_cloud = _drake_cloud(points, with_normals=True)
    drake_cloud.EstimateNormals(params.normal_radius, params.normal_neighbors)
    drake_cloud.FlipNormalsTowardPoint(camera_position.astype(np.float32))
    normals = np.asarray(drake_cloud.normals(), dtype=float).T
    lengths = np.linalg.norm(normals, axis=1)
    good = np.all(np.isfinite(normals), axis=1) & (lengths > 0.5)
    points, normals = points[good], normals[good] / lengths[good, None]
    counts["normals"] = len(points)
    fail_if_fewer(params.min_cluster_points, points)

    chosen = farthest_point_sampling(points, params.n_output_points)
    counts["output"] = len(chosen)
    surface = ObservedSurface(smoothed_along_normals(points, points[chosen], normals[chosen],
                                                     params.smooth_neighbors),
                              normals[chosen], camera_position)
    return surface, report


def smoothed_along_normals(cloud: np.ndarray, points: np.ndarray, normals: np.ndarray,
                           neighbors: int) -> np.ndarray:
    """`points` each moved along its unit normal onto the plane through the centroid of its
    `neighbors` nearest `cloud` points (step 9 of `observe_surface`)."""
    if neighbors <= 1 or len(cloud) < neighbors:
        return points.copy()
    from scipy.spatial import cKDTree

    _, index = cKDTree(cloud).query(points, k=neighbors)
    offset = np.einsum("ij,ij->i", points - cloud[index].mean(axis=1), normals)
    return points - offset[:, None] * normals


def observe_surface(
    cloud, camera_position, params: PerceptionConfig = PerceptionConfig()
) -> ObservedSurface:
    """S1: segment the object from a world-frame cloud and return ~100 points with normals.

    Args:
        cloud: a pydrake PointCloud, or a (3, N) / (N, 3) array in the world
            frame; NaN rows (no return) are allowed.
        camera_position: p_WC, where the cloud was seen from (orients normals).
        params: see `PerceptionConfig`.

    Raises:
        PerceptionError: "no object found", with the point count after each step.
    """
    return observe_surface_with_report(cloud, camera_position, params)[0]


def surface_shift(before: ObservedSurface, after: ObservedSurface) -> float:
    """How far (m) the seen surface moved between two views: the distance of their centroids.

    Each view is an even spread of points over what the camera sees (farthest-point
    sampling), so an object at rest gives the same centroid to a few millimetres, and one that
    a touch pushed or rolled away shows its displacement.
    """
    if len(before) == 0 or len(after) == 0:
        raise ValueError("surface_shift needs two non-empty views")
    return float(np.linalg.norm(np.mean(after.points, axis=0) - np.mean(before.points, axis=0)))


def surface_motion(before: ObservedSurface, after: ObservedSurface, tolerance: float = 0.004,
                   iterations: int = 20, max_turn_deg: float = 60.0) -> np.ndarray | None:
    """The motion on the table X (4, 4) (world frame: a point p of the object seen in `before`
    is at X p in `after`) that carries the view `before` onto the view `after`: a turn about the
    vertical through `before`'s centroid and a level translation (an object that slid, turned or
    rolled on the table keeps its height). None when no such motion does: the object tipped
    over, or what is seen changed shape.

    From the centroids' level difference and no turn, refined by Gauss-Newton point-to-plane
    steps (each `before` point against its nearest `after` point's tangent plane) in the turn and
    the level translation; a motion when then 90 % of the points lie within `tolerance` of their
    planes and the turn is within `max_turn_deg`. Measured on 100-point views with 1 mm noise
    (tests/test_perception.py): at the 90 %, a rolled ball (its turn about its centre keeps its
    shape) 2.2-2.4 mm, a slid box 2.8-2.9 mm, the box slid and turned 20 degrees 2.8-3.0 mm (the
    turn found within 1 degree, a corner carried within 2 mm), the box tipped onto its side
    50 mm (refused).
    """
    if len(before) == 0 or len(after) == 0:
        raise ValueError("surface_motion needs two non-empty views")
    tree = cKDTree(after.points)
    centre = np.mean(before.points, axis=0)
    arm = before.points - centre
    turn, t = 0.0, (np.mean(after.points, axis=0) - centre) * [1.0, 1.0, 0.0]

    def turned_about_vertical(turn):
        c, s = np.cos(turn), np.sin(turn)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def moved(turn, t):
        turned = arm @ turned_about_vertical(turn).T
        return centre + turned + t, turned

    def plane_gaps(turn, t):
        points, turned = moved(turn, t)
        _, nearest = tree.query(points)
        normals = after.normals[nearest]
        return normals, turned, np.einsum("ij,ij->i", after.points[nearest] - points, normals)

    for _ in range(iterations):
        normals, turned, gap = plane_gaps(turn, t)
        d_turn = np.einsum("ij,ij->i", normals, np.cross([0.0, 0.0, 1.0], turned))  # d(n . p)/d turn
        step, *_ = np.linalg.lstsq(np.column_stack([d_turn, normals[:, :2]]), gap, rcond=None)
        turn, t = turn + step[0], t + [step[1], step[2], 0.0]
        if abs(step[0]) < 1e-5 and np.linalg.norm(step[1:]) < 1e-5:
            break
    _, _, gap = plane_gaps(turn, t)
    if float(np.percentile(np.abs(gap), 90)) > tolerance or abs(np.degrees(turn)) > max_turn_deg:
        return None
    X = np.eye(4)
    X[:3, :3] = turned_about_vertical(turn)
    X[:3, 3] = centre + t - X[:3, :3] @ centre
    return X


@dataclass
class PerceptionAccuracy:
    """How well an `ObservedSurface` matches the true object mesh.

    distance_p95: 95th percentile of the point-to-mesh distance [m].
    normal_angle_median_deg: median angle between estimated and true normals.
    n_far_points: points farther than `far_distance` from the object (table
        remnants and outliers).
    """

    distance_p95: float
    normal_angle_median_deg: float
    n_far_points: int
    n_points: int


def measure_perception_accuracy(
    cloud,
    camera_position,
    truth_mesh: trimesh.Trimesh,
    params: PerceptionConfig = PerceptionConfig(),
    far_distance: float = 0.005,
) -> PerceptionAccuracy:
    """Run S1 on `cloud` and compare the result with `truth_mesh` (same frame).

    Meant for both the synthetic-render tests and the station-render test
    (a DepthImageToPointCloud output and the object's posed mesh).
    """
    surface = observe_surface(cloud, camera_position, params)
    closest, distance, triangle = trimesh.proximity.closest_point(truth_mesh, surface.points)
    true_normals = truth_mesh.face_normals[triangle]
    cosines = np.clip(np.einsum("ij,ij->i", surface.normals, true_normals), -1.0, 1.0)
    return PerceptionAccuracy(
        distance_p95=float(np.percentile(distance, 95)),
        normal_angle_median_deg=float(np.degrees(np.median(np.arccos(cosines)))),
        n_far_points=int(np.sum(distance > far_distance)),
        n_points=len(surface),
    )
