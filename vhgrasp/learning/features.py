"""S6 input: the grasp-aligned voxel grid and the pose code (paper section V, Fig. 3).

For a grasp hypothesis with hand pose X_WG (frame G of the hand in world W) the
network sees

* a cubic lattice of `grid_size`^3 voxel centres, `side` metres across, centred
  at the origin of G and aligned with G's axes (so the hand always sits in the
  centre and the grid turns with the hand). Voxel (i, j, k) lies at
  p_G = ((i, j, k) - (n - 1) / 2) * side / n, i along G's x axis, j along y,
  k along z; at each centre two channels are observed:

  - ``"isp"``: the Implicit Surface Potential of the GPIS (f > 0 inside,
    f = 0 on the surface, f < 0 outside, about -1 far away);
  - ``"observed_distance"``: the Euclidean distance from the voxel centre to
    the closest *observed* surface point (camera and touch), which tells the
    network where the estimate is backed by data and where it is a guess.

* the pose code: the top three rows of the grasp pose relative to the object
  centre, ``[R_WG | p_WG - p_WO]`` flattened row by row (12 values). The
  rotation is expressed in *world* axes (so "from above" stays "from above",
  which matters for a table-top grasp) and the translation is the world-frame
  vector from the object centre O to the hand origin, in metres.

Evaluating a GP afresh at 32^3 points for each of ~100 hypotheses (3.3 million
points) takes seconds to tens of seconds on a CPU, so :class:`FeatureExtractor`
samples the ISP and the distance field once per scene on a world-aligned cache
around the object and then builds the grids of all hypotheses at once by
trilinear interpolation. The interpolation is a compiled kernel
(:func:`_interpolate_affine_grids`, numba) that walks each grid's affine
lattice and gathers both channels of a voxel from one channel-last cache
entry: measured 3x faster on 2 cores than ``torch.nn.functional.grid_sample``
(whose 3D CPU kernel is not vectorised; used here before) and 25x faster than
``scipy.ndimage.map_coordinates``, which is kept as the reference it is tested
against (``benchmarks/bench_scorer.py``). The cache:

* evaluates the ISP every `cache_spacing` (12.5 mm) within `cache_near_margin`
  of the object's bounds and `cache_far_factor` times coarser (5 cm) out to
  `cache_margin` (20 cm), where the GPIS falls smoothly to its far field;
* upsamples both with separable cubic splines to a lattice of
  `cache_spacing / cache_upsample` (6.25 mm), on which the distance to the
  observed points is computed exactly (cKDTree);
* outside it, the ISP takes `isp_far_value` (-1) and the distance its clip
  value (exact, because the cache reaches at least `distance_clip` beyond
  every observed point).

About 6,000 ISP evaluations replace 3.3 million; the interpolation error
against direct evaluation is bounded in tests/test_features.py.

The returned grids are the network input, already normalised: the ISP is
scaled by `isp_scale` and clipped to [-isp_clip, isp_clip]; the distance is
clipped at `distance_clip` and divided by it, so it lies in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numba
import numpy as np
import torch
from scipy import ndimage
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from vhgrasp.learning.feature_config import (  # noqa: F401  (re-export: the settings live apart, without numba)
    CHANNEL_ISP,
    CHANNEL_OBSERVED_DISTANCE,
    KNOWN_CHANNELS,
    FeatureConfig,
    FeatureError,
)
from vhgrasp.grasping.quality import InvalidPoseError, as_rigid_transforms

POSE_CODE_SIZE = 12


class ImplicitSurface(Protocol):
    """What the features need of a GPIS: its mean ISP at query points."""

    def mean(self, points: np.ndarray) -> np.ndarray:  # (M, 3) -> (M,)
        ...


def grid_axis_G(config: FeatureConfig) -> np.ndarray:
    """Voxel-centre coordinates along each axis of G: (n,), the same for x, y and z."""
    n = config.grid_size
    return (np.arange(n) - (n - 1) / 2.0) * config.voxel_pitch


def grid_offsets_G(config: FeatureConfig) -> np.ndarray:
    """Voxel centres in the grasp frame G: (n, n, n, 3), index [i, j, k] -> p_G."""
    axis = grid_axis_G(config)
    gx, gy, gz = np.meshgrid(axis, axis, axis, indexing="ij")
    return np.stack([gx, gy, gz], axis=-1)


def voxel_centres_W(X_WG: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """World positions of the voxel centres of one or many grasp grids.

    Args:
        X_WG: (4, 4) or (N, 4, 4) grasp poses.
    Returns:
        (n, n, n, 3) or (N, n, n, n, 3) positions in metres.
    """
    poses = _as_poses(X_WG)
    p_G = grid_offsets_G(config)
    p_W = np.einsum("nab,ijkb->nijka", poses[:, :3, :3], p_G) + poses[:, None, None, None, :3, 3]
    return p_W[0] if np.ndim(X_WG) == 2 else p_W


def pose_encoding(X_WG: np.ndarray, object_centre: np.ndarray) -> np.ndarray:
    """The top three rows of the grasp pose relative to the object centre.

    ``[R_WG | p_WG - p_WO]`` flattened row by row: rotation in world axes,
    translation as the world-frame vector from the object centre to the hand.

    Args:
        X_WG: (4, 4) or (N, 4, 4) grasp poses in world.
        object_centre: (3,) p_WO in metres.
    Returns:
        (12,) or (N, 12) float32.
    """
    poses = _as_poses(X_WG)
    centre = np.asarray(object_centre, dtype=float)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise FeatureError(f"object_centre must be 3 finite numbers, got {object_centre!r}")
    top = poses[:, :3, :].copy()
    top[:, :, 3] -= centre
    codes = top.reshape(len(poses), POSE_CODE_SIZE).astype(np.float32)
    return codes[0] if np.ndim(X_WG) == 2 else codes


def _as_poses(X_WG: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rigid transforms from one (4, 4) or N, checked by `quality.as_rigid_transforms`
    (at 1e-4: poses stored as float32 in datasets keep their rotations orthonormal to ~1e-7)."""
    poses = np.asarray(X_WG, dtype=float)
    if poses.ndim == 2:
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise FeatureError(f"grasp poses must be (4, 4) or (N, 4, 4) matrices, got shape {np.shape(X_WG)}")
    try:
        return as_rigid_transforms(poses, atol=1e-4)
    except InvalidPoseError as error:
        raise FeatureError(f"grasp poses must be rigid transforms X_WG: {error}") from None


def _validate_points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
        raise FeatureError(f"{name} must be a non-empty (K, 3) array, got shape {np.shape(points)}")
    if not np.all(np.isfinite(array)):
        raise FeatureError(f"{name} contains NaN or inf; remove invalid points first")
    return array


def _lattice(lower: np.ndarray, spacing: float, shape) -> np.ndarray:
    """Nodes lower + spacing * (i, j, k) of a lattice, (prod(shape), 3), i slowest."""
    axes = [lower[d] + spacing * np.arange(shape[d]) for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _upsample_cubic(values: np.ndarray, factor: int) -> np.ndarray:
    """Refine a 3D lattice by an integer factor with separable cubic splines.

    The nodes are kept (the spline interpolates them, not-a-knot ends); axes
    shorter than 4 nodes fall back to the highest degree they allow. Along
    each axis the spline is a fixed linear map from coarse to fine samples, so
    it is built once (from the identity) and applied as one matrix product.
    """
    if factor == 1:
        return values
    for axis in range(values.ndim):
        count = values.shape[axis]
        if count < 2:
            continue
        coarse = np.arange(count, dtype=float)
        fine = np.arange((count - 1) * factor + 1, dtype=float) / factor
        refine = make_interp_spline(coarse, np.eye(count), k=min(3, count - 1))(fine)  # (fine, coarse)
        values = np.moveaxis(np.tensordot(refine, values, axes=(1, axis)), 0, axis)
    return np.ascontiguousarray(values)


@dataclass
class _Cache:
    lower: np.ndarray  # (3,) world position of lattice node [0, 0, 0]
    shape: tuple[int, int, int]
    spacing: float
    # (C, X, Y, Z) float32, each channel stored minus its value outside the
    # cache, so zero padding in the interpolation gives the far value.
    values: np.ndarray
    outside: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # (C,)
    # The same values as (X, Y, Z, C): one voxel's channels side by side, for
    # the compiled kernel's gathers.
    channels_last: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.channels_last = np.ascontiguousarray(np.moveaxis(self.values, 0, -1))

    @property
    def upper(self) -> np.ndarray:
        return self.lower + (np.array(self.shape) - 1) * self.spacing


class FeatureExtractor:
    """Grasp-aligned feature grids for many hypotheses on one GPIS.

    The ISP and the observed-distance field are sampled once at construction
    on a world-aligned cache covering the observed points (and `bounds`) plus
    `config.cache_margin` (see the module docstring for the two evaluation
    spacings); :meth:`extract` then interpolates all hypotheses' grids from it
    in one vectorised call. Build one extractor per GPIS (per scene).

    Args:
        isp: anything with ``mean(points (M, 3)) -> (M,)``, e.g. the GPIS.
        observed_points: (K, 3) observed surface points (camera and touch), m.
        config: the feature settings.
        bounds: optional (2, 3) [lower, upper] corners of the region where the
            ISP differs from its far field (e.g. the GPIS's reconstruction
            box); default: the bounding box of `observed_points`.
        object_centre: p_WO for the pose code; default: the centre of the
            bounding box of `observed_points`.
        interpolation: "compiled" (the numba kernel, as many threads as
            torch uses) or "scipy" (ndimage.map_coordinates, the reference);
            both trilinear with zero padding, the same values.
        isp_chunk: how many points to pass to ``isp.mean`` per call.
        max_cache_growths: how often the cache may grow (by 1, 2, 4, ...
            margins) on sides where the ISP is still inside the object at its
            boundary.
    """

    def __init__(
        self,
        isp: ImplicitSurface,
        observed_points: np.ndarray,
        config: FeatureConfig | None = None,
        *,
        bounds: np.ndarray | None = None,
        object_centre: np.ndarray | None = None,
        interpolation: str = "compiled",
        isp_chunk: int = 65536,
        max_cache_growths: int = 3,
    ) -> None:
        self.config = config or FeatureConfig()
        if not callable(getattr(isp, "mean", None)):
            raise FeatureError(f"isp must have a mean(points) method (a GPIS), got {type(isp).__name__}")
        if interpolation not in INTERPOLATIONS:
            raise FeatureError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
        self.isp = isp
        self.interpolation = interpolation
        self.isp_chunk = int(isp_chunk)
        self.observed_points = _validate_points(observed_points, "observed_points")
        self._tree = cKDTree(self.observed_points)
        lo, hi = self.observed_points.min(axis=0), self.observed_points.max(axis=0)
        self._observed_lower, self._observed_upper = lo, hi
        if object_centre is None:
            self.object_centre = (lo + hi) / 2.0
        else:
            self.object_centre = np.asarray(object_centre, dtype=float)
            if self.object_centre.shape != (3,) or not np.all(np.isfinite(self.object_centre)):
                raise FeatureError(f"object_centre must be 3 finite numbers, got {object_centre!r}")
        if bounds is not None:
            b = np.asarray(bounds, dtype=float)
            if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[1] < b[0]):
                raise FeatureError(f"bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {bounds!r}")
            # The distance channel is exact outside the cache only if the
            # cache also covers every observed point plus the clip.
            lo, hi = np.minimum(lo, b[0]), np.maximum(hi, b[1])
        margin = self.config.cache_margin
        self.cache_growths = 0
        self._cache = self._build_cache(lo, hi)
        for attempt in range(max_cache_growths):
            grow_lo, grow_hi = self._inside_at_boundary()
            if not (grow_lo.any() or grow_hi.any()):
                break
            # Geometric steps (1, 2, 4 margins) reach a large unseen part soon.
            step = margin * 2**attempt
            lo, hi = lo - step * grow_lo, hi + step * grow_hi
            self.cache_growths += 1
            self._cache = self._build_cache(lo, hi)

    # -- cache ---------------------------------------------------------------

    @property
    def cache_shape(self) -> tuple[int, int, int]:
        return self._cache.shape

    @property
    def cache_bounds(self) -> np.ndarray:
        """(2, 3) world corners of the cache lattice."""
        return np.stack([self._cache.lower, self._cache.upper])

    def _build_cache(self, core_lower: np.ndarray, core_upper: np.ndarray) -> _Cache:
        """Sample all channels on a lattice around the object box [core_lower, core_upper]."""
        cfg = self.config
        H, u, far = cfg.cache_spacing, int(cfg.cache_upsample), int(cfg.cache_far_factor)
        h = H / u  # spacing of the lattice the grids are interpolated from
        far_step = u * far  # fine-lattice nodes between far-field evaluations
        lower = core_lower - cfg.cache_margin
        far_shape = np.ceil((core_upper + cfg.cache_margin - lower) / (H * far) - 1e-9).astype(int) + 1
        shape = tuple(int(s) for s in (far_shape - 1) * far_step + 1)
        count = int(np.prod(shape))
        if count > cfg.max_cache_points:
            raise FeatureError(
                f"the feature cache would need {count} points ({shape}) for object bounds "
                f"{np.round(core_lower, 3).tolist()}..{np.round(core_upper, 3).tolist()} at {h} m "
                f"spacing, more than max_cache_points={cfg.max_cache_points}; are the observed points "
                "from one object? Otherwise raise cache_spacing or max_cache_points"
            )
        channels, outside = [], []
        for name in cfg.channels:
            if name == CHANNEL_ISP:
                far_value = float(np.clip(cfg.isp_far_value * cfg.isp_scale, -cfg.isp_clip, cfg.isp_clip))
                raw = self._evaluate_isp_lattice(lower, H * far, far_shape, far_step)
                if far > 1:
                    # Near the object: evaluate at the finer spacing, in a block
                    # whose nodes coincide with fine-lattice nodes.
                    start = np.floor((core_lower - cfg.cache_near_margin - lower) / H).astype(int)
                    stop = np.ceil((core_upper + cfg.cache_near_margin - lower) / H).astype(int)
                    start = np.maximum(start, 0)
                    stop = np.minimum(stop, (np.array(shape) - 1) // u)
                    near = self._evaluate_isp_lattice(lower + start * H, H, stop - start + 1, u)
                    a, b = start * u, stop * u + 1
                    raw[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = near
                # Scale and clip after upsampling: a spline through a clipped
                # field would overshoot at the kink.
                values = self._normalise_isp(raw)
            else:
                far_value = 1.0
                # Only nodes within the clip of an observed point need the
                # tree; everywhere else the clipped distance is exactly 1.
                values = np.ones(shape)
                reach = cfg.distance_clip + h
                start = np.maximum(np.floor((self._observed_lower - reach - lower) / h).astype(int), 0)
                stop = np.minimum(np.ceil((self._observed_upper + reach - lower) / h).astype(int), np.array(shape) - 1)
                block = stop - start + 1
                values[start[0] : stop[0] + 1, start[1] : stop[1] + 1, start[2] : stop[2] + 1] = (
                    self._normalised_distance(_lattice(lower + start * h, h, block)).reshape(block)
                )
            channels.append((values - far_value).astype(np.float32))
            outside.append(far_value)
        return _Cache(
            lower=np.asarray(lower, float),
            shape=shape,
            spacing=h,
            values=np.ascontiguousarray(np.stack(channels)),
            outside=np.asarray(outside, np.float32),
        )

    def _evaluate_isp_lattice(self, lower, spacing, shape, upsample) -> np.ndarray:
        """The ISP on a lattice, spline-upsampled by an integer factor."""
        shape = tuple(int(s) for s in shape)
        coarse = self._evaluate_isp(_lattice(lower, spacing, shape)).reshape(shape)
        return _upsample_cubic(coarse, upsample)

    def _evaluate_isp(self, points: np.ndarray) -> np.ndarray:
        out = np.empty(len(points))
        for start in range(0, len(points), self.isp_chunk):
            chunk = points[start : start + self.isp_chunk]
            values = np.asarray(self.isp.mean(chunk), dtype=float)
            if values.shape not in ((len(chunk),), (len(chunk), 1)):
                raise FeatureError(
                    f"isp.mean returned shape {values.shape} for {len(chunk)} points; expected ({len(chunk)},)"
                )
            out[start : start + len(chunk)] = values.reshape(-1)
        if not np.all(np.isfinite(out)):
            raise FeatureError(
                f"isp.mean returned NaN or inf at {int((~np.isfinite(out)).sum())} of {len(out)} "
                "cache points; the GPIS fit is broken (check its observations)"
            )
        return out

    def _normalise_isp(self, values: np.ndarray) -> np.ndarray:
        cfg = self.config
        return np.clip(values * cfg.isp_scale, -cfg.isp_clip, cfg.isp_clip)

    def _normalised_distance(self, points: np.ndarray) -> np.ndarray:
        clip = self.config.distance_clip
        # Beyond the upper bound the tree returns inf, which the clip maps to 1.
        distance, _ = self._tree.query(points, k=1, distance_upper_bound=clip, workers=-1)
        return np.minimum(distance, clip) / clip

    def _inside_at_boundary(self) -> tuple[np.ndarray, np.ndarray]:
        """Which cache faces (lower, upper per axis) still see the object inside."""
        grow_lo, grow_hi = np.zeros(3, bool), np.zeros(3, bool)
        if CHANNEL_ISP not in self.config.channels:
            return grow_lo, grow_hi
        c = self.config.channels.index(CHANNEL_ISP)
        isp = self._cache.values[c] + self._cache.outside[c]
        for axis in range(3):
            grow_lo[axis] = np.take(isp, 0, axis=axis).max() > 0
            grow_hi[axis] = np.take(isp, -1, axis=axis).max() > 0
        return grow_lo, grow_hi

    # -- extraction ----------------------------------------------------------

    def extract(self, X_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Network input for grasp poses.

        Args:
            X_WG: (N, 4, 4) (or one (4, 4)) grasp poses in world.
        Returns:
            grids: (N, C, n, n, n) float32, normalised channels in
                ``config.channels`` order, voxel [i, j, k] along G's x, y, z.
            pose_codes: (N, 12) float32, see :func:`pose_encoding`.
        """
        poses = _as_poses(X_WG)
        if len(poses) == 0:
            n = self.config.grid_size
            empty = np.zeros((0, self.config.num_channels, n, n, n), np.float32)
            return empty, np.zeros((0, POSE_CODE_SIZE), np.float32)
        if self.interpolation == "compiled":
            grids = self._interpolate_compiled(poses)
        else:
            grids = self._interpolate_scipy(poses)
        if not np.all(np.isfinite(grids)):  # cheap insurance; the cache was checked
            raise FeatureError("feature grids contain NaN or inf")
        return grids, pose_encoding(poses, self.object_centre)

    def sample(self, points_W: np.ndarray) -> np.ndarray:
        """Normalised channels interpolated from the cache at world points: (M, 3) -> (M, C)."""
        points = _validate_points(points_W, "points_W")
        index = ((points - self._cache.lower) / self._cache.spacing).T
        return self._map_coordinates(index).T

    def direct(self, points_W: np.ndarray) -> np.ndarray:
        """Normalised channels evaluated directly (no cache) at world points: (M, C).

        Slow (one ``isp.mean`` call on all points); for checking the cache.
        """
        points = _validate_points(points_W, "points_W")
        columns = []
        for name in self.config.channels:
            if name == CHANNEL_ISP:
                columns.append(self._normalise_isp(self._evaluate_isp(points)))
            else:
                columns.append(self._normalised_distance(points))
        return np.stack(columns, axis=-1).astype(np.float32)

    def _map_coordinates(self, index: np.ndarray) -> np.ndarray:
        out = np.empty((self.config.num_channels, index.shape[1]), np.float32)
        for c in range(self.config.num_channels):
            ndimage.map_coordinates(
                self._cache.values[c], index, output=out[c], order=1, mode="grid-constant", cval=0.0
            )
        return out + self._cache.outside[:, None]

    def _interpolate_scipy(self, poses: np.ndarray) -> np.ndarray:
        n, C = self.config.grid_size, self.config.num_channels
        p_G = grid_offsets_G(self.config).reshape(-1, 3)
        # Lattice index of every voxel centre of every grid, in one transform.
        scale = 1.0 / self._cache.spacing
        A = poses[:, :3, :3] * scale
        b = (poses[:, :3, 3] - self._cache.lower) * scale
        index = (np.einsum("nab,mb->anm", A, p_G) + b.T[:, :, None]).reshape(3, -1)
        values = self._map_coordinates(index)  # (C, N * n^3)
        return np.ascontiguousarray(values.reshape(C, len(poses), n, n, n).transpose(1, 0, 2, 3, 4))

    def _interpolate_compiled(self, poses: np.ndarray) -> np.ndarray:
        n, C = self.config.grid_size, self.config.num_channels
        cache = self._cache
        # Voxel (i, j, k) of pose p sits at lattice index b_p + A_p @ (s_i, s_j, s_k).
        steps = grid_axis_G(self.config)
        A = np.ascontiguousarray(poses[:, :3, :3] / cache.spacing)
        b = np.ascontiguousarray((poses[:, :3, 3] - cache.lower) / cache.spacing)
        # Written channel-last, the memory layout (torch's channels_last_3d)
        # that the network's convolutions take without a transposing copy.
        grids = np.empty((len(poses), n, n, n, C), np.float32)
        # One thread count for the process: the one torch was given.
        numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS, torch.get_num_threads())))
        _interpolate_affine_grids(cache.channels_last, cache.outside, A, b, steps, grids)
        return np.moveaxis(grids, -1, 1)  # (N, C, n, n, n), a view


def scene_extractor(gpis, observed_points: np.ndarray, feature_config: FeatureConfig,
                    object_centre: np.ndarray | None = None) -> FeatureExtractor:
    """The FeatureExtractor of one scene, the same way in training and evaluation.

    A GPIS fitted on one side of an object can stay "inside" (f > 0) far beyond the
    observations; the extractor then grows its cache, and in some scenes the grown cache
    exceeds `max_cache_points` (FeatureError). Those scenes fall back to the cache around
    the observed points and `cache_margin` only (no growth): beyond it the ISP takes its far
    value, which only touches grid voxels more than `cache_margin` (20 cm) from every
    observation, i.e. outside the hand's neighbourhood for grasps near the object.
    """
    try:
        return FeatureExtractor(gpis, observed_points, feature_config, object_centre=object_centre)
    except FeatureError as error:
        if "max_cache_points" not in str(error):
            raise
        return FeatureExtractor(gpis, observed_points, feature_config, object_centre=object_centre,
                                max_cache_growths=0)


INTERPOLATIONS = ("compiled", "scipy")


@numba.njit(parallel=True, cache=True)
def _interpolate_affine_grids(values, outside, A, b, steps, out):  # pragma: no cover (compiled)
    """Trilinear samples of `values` (X, Y, Z, C) on N affine n^3 lattices.

    Voxel (i, j, k) of grid p lies at lattice index x = b[p] + A[p] @ (steps[i],
    steps[j], steps[k]); out[p, i, j, k, c] = trilinear(values[..., c], x) +
    outside[c], where lattice nodes beyond the cache count as zero (what
    grid_sample's zero padding and map_coordinates' grid-constant mode do).
    """
    X, Y, Z, C = values.shape
    n = steps.shape[0]
    for p in numba.prange(A.shape[0]):
        for i in range(n):
            for j in range(n):
                row_x = b[p, 0] + A[p, 0, 0] * steps[i] + A[p, 0, 1] * steps[j]
                row_y = b[p, 1] + A[p, 1, 0] * steps[i] + A[p, 1, 1] * steps[j]
                row_z = b[p, 2] + A[p, 2, 0] * steps[i] + A[p, 2, 1] * steps[j]
                for k in range(n):
                    x = row_x + A[p, 0, 2] * steps[k]
                    y = row_y + A[p, 1, 2] * steps[k]
                    z = row_z + A[p, 2, 2] * steps[k]
                    x0, y0, z0 = np.floor(x), np.floor(y), np.floor(z)
                    ix, iy, iz = int(x0), int(y0), int(z0)
                    tx, ty, tz = x - x0, y - y0, z - z0
                    if 0 <= ix and 0 <= iy and 0 <= iz and ix + 1 < X and iy + 1 < Y and iz + 1 < Z:
                        # All eight corners inside: the common case, no tests.
                        for c in range(C):
                            v00 = values[ix, iy, iz, c] * (1 - tz) + values[ix, iy, iz + 1, c] * tz
                            v01 = values[ix, iy + 1, iz, c] * (1 - tz) + values[ix, iy + 1, iz + 1, c] * tz
                            v10 = values[ix + 1, iy, iz, c] * (1 - tz) + values[ix + 1, iy, iz + 1, c] * tz
                            v11 = values[ix + 1, iy + 1, iz, c] * (1 - tz) + values[ix + 1, iy + 1, iz + 1, c] * tz
                            v0 = v00 * (1 - ty) + v01 * ty
                            v1 = v10 * (1 - ty) + v11 * ty
                            out[p, i, j, k, c] = v0 * (1 - tx) + v1 * tx + outside[c]
                    else:
                        for c in range(C):
                            total = 0.0
                            for dx in range(2):
                                if ix + dx < 0 or ix + dx >= X:
                                    continue
                                wx = tx if dx else 1.0 - tx
                                for dy in range(2):
                                    if iy + dy < 0 or iy + dy >= Y:
                                        continue
                                    wy = ty if dy else 1.0 - ty
                                    for dz in range(2):
                                        if iz + dz < 0 or iz + dz >= Z:
                                            continue
                                        wz = tz if dz else 1.0 - tz
                                        total += wx * wy * wz * values[ix + dx, iy + dy, iz + dz, c]
                            out[p, i, j, k, c] = total + outside[c]
