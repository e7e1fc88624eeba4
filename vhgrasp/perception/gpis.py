"""S3: Gaussian Process Implicit Surface (GPIS) with gradient observations.

The model of the paper (section III, eqs. 1-4): a GP over the implicit surface
potential (ISP) f: R^3 -> R with f = 0 on the surface, f > 0 inside and f < 0
outside. Observations:

* observed surface points and tactile contacts: f(p) = 0;
* added points far outside the object: f(p) = -1;
* surface normals: gradient observations of f at the surface points.

Sign of the gradient observations. Since f grows towards the inside, the
gradient of f points INTO the object. S1 gives OUTWARD unit normals n, so each
becomes the observation grad f(p) = -n (the paper writes eq. 4 with the
normal that makes this consistent).

Units. Internally all positions are normalised: x_n = (x - centre) / scale,
where centre and scale are the centre and half diagonal of the bounding box of
the surface points and contacts. The outside points lie on a sphere of radius
`outside_radius` (default 2) around the centre, so f falls from 0 to -1 over
about one normalised unit, and a unit normal is a gradient of the same size:
|grad f| = 1 per normalised unit. `gradient` returns world units (1/m), i.e.
the normalised gradient divided by `scale`. Variances are in units of f^2.
Because the normalisation follows the data, a contact outside the data's box
grows `scale`, so values and variances of two models are comparable in sign
and order, not in absolute size.

Kernels, as functions of r = |x - y| in normalised units:

* thin plate (Williams and Fitzgibbon 2006, the default):
  k(r) = 2 r^3 - 3 R r^2 + R^3, with R the largest distance in the modelled
  space (training points and the default sampling box; r is clamped to R,
  where k and k' vanish);
* squared exponential: k(r) = s^2 exp(-r^2 / (2 l^2)).

The joint covariance of values and gradients follows from derivatives of
k(x, y) = phi(|x - y|). With d = x - y, psi = phi'(r) / r, chi = psi'(r) / r:
cov(f(x), f(y)) = phi; cov(f(x), grad f(y)) = -psi d;
cov(grad f(x), f(y)) = psi d; cov(grad f(x), grad f(y)) = -(psi I + chi d d^T).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import trimesh
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from vhgrasp.geometry import chamfer_distance, fibonacci_sphere  # noqa: F401  (re-export)



_BLAS_CONTROLLER = None


def _one_blas_thread():
    """A context in which BLAS and LAPACK run on one thread.

    The covariance factorisation is small (a few hundred rows): a second BLAS thread saves
    little even on an idle core, and right after a compiled or torch parallel region, whose
    OpenMP threads still spin on both cores, OpenBLAS's threads wait on them: a 2 ms Cholesky
    then takes up to 150 ms (measured in training-data generation)."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _BLAS_CONTROLLER = ThreadpoolController()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


def closed_triangle_mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A marching-cubes surface as a trimesh, closed as marching cubes made it.

    trimesh's processing merges vertices closer than 1e-8 m. Where the mean at a grid node is
    within about 1e-8 of the level, the vertices on the node's edges lie that close, and merged
    they can leave an edge shared by four faces: an open mesh the planners refuse. The
    unprocessed mesh (marching cubes shares the vertices already, and closes the surface by
    construction) is kept then."""
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    if not mesh.is_watertight:
        unmerged = trimesh.Trimesh(vertices, faces, process=False)
        if unmerged.is_watertight:
            return unmerged
    return mesh


class GpisError(ValueError):
    """The GPIS cannot be built or queried from the given data."""


class GpisDataWarning(UserWarning):
    """Some input data was dropped or merged while fitting a GPIS (see `Gpis.report`)."""


@dataclass(frozen=True)
class GpisConfig:
    """GPIS parameters. Lengths are in normalised units (1 = half the data's box diagonal).

    Args:
        kernel: "thin_plate" (default, as in the paper's GPIS references) or
            "squared_exponential".
        thin_plate_radius: R of the thin-plate kernel; None = the largest
            distance between training points (outside points included) and
            the corners of the default sampling box `Gpis.bounds`.
        length_scale, signal_variance: squared-exponential kernel parameters.
        surface_noise: std of the f = 0 observations of visual surface points.
        contact_noise: std of the f = 0 observations of tactile contacts.
        outside_noise: std of the f = -1 observations of the outside points.
        normal_noise: std of each gradient component of a normal observation.
        prior_mean: constant prior mean of f.
        n_outside_points: points with f = -1, spread on a sphere.
        outside_radius: radius of that sphere around the data's box centre.
        bounds_margin: `Gpis.bounds` is the data's box grown by this on each side.
        floor_z: world height of the supporting plane (metres) or None. When
            set, `Gpis.bounds` stops there, so the surface mesh is closed by a
            flat bottom on the table instead of bulging below it: the object
            rests on the table, so nothing of it lies below. The GPIS itself
            (its mean, variance and so the network's features) is unchanged.
            Default 0.0, the station's table top (world z = 0). On the 12
            objects of configs/paper_kinds.csv (2 poses each, one touch) it
            takes the mesh's symmetric Chamfer distance to the truth from
            11.3 mm to 5.3 mm (scripts/reconstruction_study.py); None for an
            object that rests on nothing.
        min_points: fewer distinct surface points plus contacts is an error.
        duplicate_tolerance: points closer than this (metres) are one point.
        chunk_size: query points per block in batch evaluation (memory bound).
    """

    kernel: str = "thin_plate"
    thin_plate_radius: float | None = None
    length_scale: float = 0.6
    signal_variance: float = 1.0
    surface_noise: float = 0.01
    contact_noise: float = 0.01
    outside_noise: float = 0.05
    normal_noise: float = 0.1
    prior_mean: float = 0.0
    n_outside_points: int = 20
    outside_radius: float = 2.0
    bounds_margin: float = 1.0
    floor_z: float | None = 0.0
    min_points: int = 4
    duplicate_tolerance: float = 1e-5
    chunk_size: int = 4096


@dataclass
class FitReport:
    """What `Gpis.fit` did with its input."""

    n_surface_points: int = 0
    n_contacts: int = 0
    n_outside_points: int = 0
    n_gradient_observations: int = 0
    duplicate_surface_points_removed: int = 0
    duplicate_contacts_removed: int = 0
    invalid_normals_dropped: int = 0
    jitter: float = 0.0
    messages: list[str] = field(default_factory=list)


@dataclass
class GridSample:
    """f sampled on a regular grid: values[i, j, k] at origin + (i, j, k) * spacing."""

    origin: np.ndarray
    spacing: np.ndarray
    values: np.ndarray

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(
            self.origin[a] + self.spacing[a] * np.arange(self.values.shape[a])
            for a in range(3)
        )

    def points(self) -> np.ndarray:
        """(nx*ny*nz, 3) grid points in the order of values.ravel()."""
        grids = np.meshgrid(*self.axes(), indexing="ij")
        return np.column_stack([g.ravel() for g in grids])


class _ThinPlate:
    def __init__(self, radius: float):
        self.R = float(radius)

    def phi(self, r):
        r = np.minimum(r, self.R)
        return r * r * (2.0 * r - 3.0 * self.R) + self.R**3

    def psi(self, r):  # phi'(r) / r
        return 6.0 * (np.minimum(r, self.R) - self.R)

    def chi(self, r):  # psi'(r) / r; only ever multiplied by d d^T, which is 0 at r = 0
        with np.errstate(divide="ignore"):
            return np.where((r > 0) & (r < self.R), 6.0 / np.where(r > 0, r, 1.0), 0.0)

    def phi0(self):
        return self.R**3


class _SquaredExponential:
    def __init__(self, length_scale: float, signal_variance: float):
        self.l2 = float(length_scale) ** 2
        self.s2 = float(signal_variance)

    def phi(self, r):
        return self.s2 * np.exp(-0.5 * r * r / self.l2)

    def psi(self, r):
        return -self.phi(r) / self.l2

    def chi(self, r):
        return self.phi(r) / (self.l2 * self.l2)

    def phi0(self):
        return self.s2


def _check_points(name: str, points, allow_empty: bool = False) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.size == 0 and allow_empty:
        return np.zeros((0, 3))
    array = array.reshape(-1, 3) if array.ndim == 1 and array.size == 3 else array
    if array.ndim != 2 or array.shape[1] != 3:
        raise GpisError(f"{name} must have shape (N, 3), got {np.shape(points)}")
    bad = ~np.all(np.isfinite(array), axis=1)
    if np.any(bad):
        raise GpisError(
            f"{name} has {int(bad.sum())} non-finite rows (first at index "
            f"{int(np.flatnonzero(bad)[0])}); drop NaN/inf points before fitting"
        )
    return array


def _duplicates(points: np.ndarray, tolerance: float, against: np.ndarray | None = None):
    """Boolean mask: True where a point repeats an earlier one (or any of `against`)."""
    duplicate = np.zeros(len(points), dtype=bool)
    if len(points) == 0:
        return duplicate
    if against is not None and len(against):
        distance, _ = cKDTree(against).query(points)
        duplicate |= distance <= tolerance
    for i, j in sorted(cKDTree(points).query_pairs(tolerance)):
        if not duplicate[i]:
            duplicate[j] = True
    return duplicate


class Gpis:
    """A fitted GPIS. Build with `Gpis.fit`; add touches with `add_contacts`.

    Query methods take world-frame (M, 3) points and evaluate in chunks.
    """

    def __init__(self):
        raise TypeError("use Gpis.fit(surface_points, normals, contacts, config)")

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        surface_points,
        normals=None,
        contacts=(),
        config: GpisConfig = GpisConfig(),
    ) -> "Gpis":
        """Fit the GPIS to visual surface points (f = 0, with outward normals) and contacts.

        Args:
            surface_points: (N, 3) world points on the surface.
            normals: (N, 3) outward normals (normalised here), or None for
                none. Rows that are non-finite or of zero length lose their
                gradient observation (the point stays) and are reported.
            contacts: (K, 3) tactile contact points (f = 0, no normal).
            config: see `GpisConfig`.

        Raises:
            GpisError: malformed or non-finite points, or fewer than
                `config.min_points` distinct points.
        """
        self = object.__new__(cls)
        if not isinstance(config, GpisConfig):
            raise GpisError(f"config must be a GpisConfig, got {type(config).__name__}")
        self.config = dataclasses.replace(config)  # a private copy: later edits cannot change a fitted model
        report = FitReport()
        surface = _check_points("surface_points", surface_points, allow_empty=True)
        contact = _check_points("contacts", contacts, allow_empty=True)
        if normals is None:
            normal = np.full_like(surface, np.nan)
        else:
            normal = np.asarray(normals, dtype=float)
            if normal.shape != surface.shape:
                raise GpisError(
                    f"normals must have the shape of surface_points {surface.shape}, "
                    f"got {normal.shape}"
                )

        duplicate = _duplicates(surface, config.duplicate_tolerance)
        if np.any(duplicate):
            report.duplicate_surface_points_removed = int(duplicate.sum())
            report.messages.append(
                f"merged {int(duplicate.sum())} duplicated surface points "
                f"(closer than {config.duplicate_tolerance} m)"
            )
            surface, normal = surface[~duplicate], normal[~duplicate]
        duplicate = _duplicates(contact, config.duplicate_tolerance, against=surface)
        if np.any(duplicate):
            report.duplicate_contacts_removed = int(duplicate.sum())
            report.messages.append(
                f"dropped {int(duplicate.sum())} contacts that repeat a surface point or contact"
            )
            contact = contact[~duplicate]

        with np.errstate(invalid="ignore"):
            length = np.linalg.norm(normal, axis=1)
        valid_normal = np.isfinite(length) & (length > 1e-9)
        if normals is not None and not np.all(valid_normal):
            report.invalid_normals_dropped = int((~valid_normal).sum())
            report.messages.append(
                f"dropped {report.invalid_normals_dropped} non-finite or zero normals "
                "(their points are kept as f = 0 observations)"
            )

        n_points = len(surface) + len(contact)
        if n_points < config.min_points:
            raise GpisError(
                f"a GPIS needs at least {config.min_points} distinct surface points "
                f"or contacts, got {len(surface)} surface points and {len(contact)} "
                "contacts after removing duplicates"
            )
        for message in report.messages:
            warnings.warn(message, GpisDataWarning, stacklevel=2)

        self._surface = surface
        self._normals = np.where(valid_normal[:, None], normal, np.nan)
        self._contacts = contact
        data = np.vstack([surface, contact])
        lower, upper = data.min(axis=0), data.max(axis=0)
        self.centre = 0.5 * (lower + upper)
        # Guard a flat or tiny data set: at least 1 mm of scale.
        self.scale = max(0.5 * float(np.linalg.norm(upper - lower)), 1e-3)
        self._data_box = np.stack([lower, upper])
        self._outside = self.centre + config.outside_radius * self.scale * fibonacci_sphere(
            config.n_outside_points
        )

        # Normalised observations: values at V, gradients at G.
        V = (np.vstack([surface, contact, self._outside]) - self.centre) / self.scale
        y_v = np.concatenate(
            [np.zeros(len(surface) + len(contact)), -np.ones(len(self._outside))]
        ) - config.prior_mean
        noise_v = np.concatenate(
            [
                np.full(len(surface), config.surface_noise**2),
                np.full(len(contact), config.contact_noise**2),
                np.full(len(self._outside), config.outside_noise**2),
            ]
        )
        G = (surface[valid_normal] - self.centre) / self.scale
        unit = normal[valid_normal] / length[valid_normal, None]
        y_g = -unit  # f > 0 inside: its gradient points inwards, against the outward normal
        noise_g = np.full(3 * len(G), config.normal_noise**2)

        if config.kernel == "thin_plate":
            if config.thin_plate_radius is not None:
                radius = float(config.thin_plate_radius)
            else:
                # The largest distance in the modelled space: between training
                # points, and from them to the corners of the default sampling
                # box, so that grid queries stay inside the kernel's support.
                margin = config.bounds_margin * self.scale
                box = (self._data_box + np.array([[-margin], [margin]]) - self.centre) / self.scale
                corners = np.array(np.meshgrid(*box.T, indexing="ij")).reshape(3, -1).T
                span = np.vstack([V, corners])
                radius = float(np.max(np.linalg.norm(span[:, None, :] - span[None, :, :], axis=2)))
            self._kernel = _ThinPlate(radius)
        elif config.kernel == "squared_exponential":
            self._kernel = _SquaredExponential(config.length_scale, config.signal_variance)
        else:
            raise GpisError(
                f"unknown kernel {config.kernel!r}; use 'thin_plate' or 'squared_exponential'"
            )

        K = self._train_covariance(V, G)
        K[np.diag_indices_from(K)] += np.concatenate([noise_v, noise_g])
        y = np.concatenate([y_v, y_g.ravel()])
        with _one_blas_thread():
            L, report.jitter = self._cholesky(K)
            alpha = scipy.linalg.cho_solve((L, True), y)
        if report.jitter > 0:
            message = f"covariance needed jitter {report.jitter:.3g} for the Cholesky factor"
            report.messages.append(message)
            warnings.warn(message, GpisDataWarning, stacklevel=2)
        self._L = L
        self._V, self._G = V, G
        self._alpha_v = alpha[: len(V)]
        self._alpha_g = alpha[len(V) :].reshape(-1, 3)

        # Mean-evaluation form: every distinct location u carries a value weight a_u
        # and a gradient weight b_u (surface points have both), so one distance
        # matrix serves both: mean(x) = m + sum_u phi(r) a_u - psi(r) (x - u) . b_u.
        U = np.vstack([V, G])
        weights_a = np.concatenate([self._alpha_v, np.zeros(len(G))])
        weights_b = np.vstack([np.zeros((len(V), 3)), self._alpha_g])
        U, inverse = np.unique(U, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        self._U = U
        self._a = np.bincount(inverse, weights_a, minlength=len(U))
        self._b = np.stack(
            [np.bincount(inverse, weights_b[:, c], minlength=len(U)) for c in range(3)], axis=1
        )
        self._u_dot_b = np.einsum("ij,ij->i", U, self._b)
        self._U_sq = np.einsum("ij,ij->i", U, U)
        if isinstance(self._kernel, _ThinPlate):
            self._prepare_thin_plate_mean()

        report.n_surface_points = len(surface)
        report.n_contacts = len(contact)
        report.n_outside_points = len(self._outside)
        report.n_gradient_observations = len(G)
        self.report = report
        return self

    def _train_covariance(self, V: np.ndarray, G: np.ndarray) -> np.ndarray:
        k = self._kernel
        d_vv = V[:, None, :] - V[None, :, :]
        K_vv = k.phi(np.linalg.norm(d_vv, axis=2))
        d_vg = V[:, None, :] - G[None, :, :]
        r_vg = np.linalg.norm(d_vg, axis=2)
        K_vg = (-k.psi(r_vg)[:, :, None] * d_vg).reshape(len(V), 3 * len(G))
        d_gg = G[:, None, :] - G[None, :, :]
        r_gg = np.linalg.norm(d_gg, axis=2)
        block = -(
            k.psi(r_gg)[:, :, None, None] * np.eye(3)
            + k.chi(r_gg)[:, :, None, None] * d_gg[:, :, :, None] * d_gg[:, :, None, :]
        )
        K_gg = block.transpose(0, 2, 1, 3).reshape(3 * len(G), 3 * len(G))
        return np.block([[K_vv, K_vg], [K_vg.T, K_gg]])

    @staticmethod
    def _cholesky(K: np.ndarray) -> tuple[np.ndarray, float]:
        jitter = 0.0
        base = 1e-12 * float(np.mean(np.diag(K)))
        for attempt in range(6):
            try:
                L = scipy.linalg.cholesky(
                    K + jitter * np.eye(len(K)) if jitter else K, lower=True, check_finite=False
                )
                return L, jitter
            except np.linalg.LinAlgError:
                jitter = base * 100.0**attempt
        raise GpisError(
            "the GPIS covariance is not positive definite even with jitter; "
            "increase GpisConfig noise levels or remove near-duplicate points"
        )

    @classmethod
    def from_observed_surface(cls, surface, contacts=(), config: GpisConfig = GpisConfig()) -> "Gpis":
        """`fit` on an S1 `ObservedSurface` (its points and outward normals)."""
        return cls.fit(surface.points, surface.normals, contacts, config)

    def add_contacts(self, points) -> "Gpis":
        """A new GPIS with `points` (K, 3) added as tactile contacts (f = 0); self is unchanged."""
        new = _check_points("contacts", points, allow_empty=True)
        return Gpis.fit(
            self._surface,
            self._normals,
            np.vstack([self._contacts, new]),
            self.config,
        )

    def add_contact(self, point) -> "Gpis":
        """`add_contacts` for a single (3,) point."""
        return self.add_contacts(np.asarray(point, dtype=float).reshape(1, 3))

    # ------------------------------------------------------------- properties
    @property
    def surface_points(self) -> np.ndarray:
        """(N, 3) visual surface points used (after removing duplicates)."""
        return self._surface.copy()

    @property
    def surface_normals(self) -> np.ndarray:
        """(N, 3) outward normals as given (NaN rows: gradient observation dropped)."""
        return self._normals.copy()

    @property
    def contact_points(self) -> np.ndarray:
        """(K, 3) tactile contacts used."""
        return self._contacts.copy()

    @property
    def outside_points(self) -> np.ndarray:
        """(P, 3) the added f = -1 points."""
        return self._outside.copy()

    @property
    def observed_points(self) -> np.ndarray:
        """Surface points and contacts together, (N + K, 3)."""
        return np.vstack([self._surface, self._contacts])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) lower and upper corner of the default sampling box (world, metres), cut at
        the support plane (`GpisConfig.floor_z`) when there is one."""
        bounds = self.unfloored_bounds
        if self.config.floor_z is not None:
            if self.config.floor_z >= bounds[1, 2]:
                raise GpisError(
                    f"GpisConfig.floor_z {self.config.floor_z} m lies above all the data "
                    f"(top of the sampling box {bounds[1, 2]:.4f} m)"
                )
            bounds[0, 2] = max(bounds[0, 2], self.config.floor_z)
        return bounds

    @property
    def unfloored_bounds(self) -> np.ndarray:
        """`bounds` without the support plane: the box around the whole 0-level surface of the
        GPIS (S2 samples its touch candidates there: the flat cut on the table is no part of it)."""
        margin = self.config.bounds_margin * self.scale
        return self._data_box + np.array([[-margin], [margin]])

    # ---------------------------------------------------------------- queries
    def _normalise_queries(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 1 and x.size == 3:
            x = x.reshape(1, 3)
        if x.ndim != 2 or x.shape[1] != 3:
            raise GpisError(f"query points must have shape (M, 3), got {np.shape(x)}")
        if not np.all(np.isfinite(x)):
            raise GpisError("query points contain NaN or inf")
        return (x - self.centre) / self.scale

    def _chunks(self, n: int):
        step = max(1, int(self.config.chunk_size))
        for start in range(0, n, step):
            yield slice(start, min(n, start + step))

    def _prepare_thin_plate_mean(self):
        """Weights for the thin-plate mean as two matrix products per chunk.

        With phi = 2 r^3 - 3 R r^2 + R^3 and psi = 6 (r - R), for r <= R:
        sum_u a_u phi - psi p_u (p_u = (x - u) . b_u) =
        sum_u r T_u + (terms without r) with T_u = 2 a_u r^2 - 6 p_u.
        Both r^2 and T_u are linear in the features [x, |x|^2, 1], and the
        terms without r sum to a closed form in x, so each chunk needs one
        matrix product, a square root and one row-wise dot product.
        """
        R, U, a, b = self._kernel.R, self._U, self._a, self._b
        w_d2 = np.vstack([-2.0 * U.T, np.ones(len(U)), self._U_sq])
        w_t = np.vstack([(-4.0 * a[:, None] * U - 6.0 * b).T, 2.0 * a, 2.0 * a * self._U_sq + 6.0 * self._u_dot_b])
        self._tp_weights = np.hstack([w_d2, w_t])
        sum_a = a.sum()
        # Closed form of sum_u (-3 R a_u r_u^2 + 6 R p_u + R^3 a_u) = c_x . x + c_sq |x|^2 + c_0
        self._tp_linear = 6.0 * R * a @ U + 6.0 * R * b.sum(axis=0)
        self._tp_square = -3.0 * R * sum_a
        self._tp_constant = -3.0 * R * (a @ self._U_sq) - 6.0 * R * self._u_dot_b.sum() + R**3 * sum_a

    def _mean_generic(self, Xc: np.ndarray) -> np.ndarray:
        k = self._kernel
        # Squared distances by one matrix product (queries and data are
        # normalised around the origin, so the cancellation is harmless).
        D2 = np.einsum("ij,ij->i", Xc, Xc)[:, None] + self._U_sq[None, :] - 2.0 * (Xc @ self._U.T)
        np.maximum(D2, 0.0, out=D2)
        r = np.sqrt(D2, out=D2)
        projection = Xc @ self._b.T
        projection -= self._u_dot_b[None, :]
        return k.phi(r) @ self._a - np.einsum("ij,ij->i", k.psi(r), projection)

    def _mean_thin_plate(self, Xc: np.ndarray) -> np.ndarray:
        squared = np.einsum("ij,ij->i", Xc, Xc)
        features = np.column_stack([Xc, squared, np.ones(len(Xc))])
        product = features @ self._tp_weights
        n = len(self._U)
        D2, T = product[:, :n], product[:, n:]
        if D2.max() > self._kernel.R ** 2:  # beyond the kernel's support: clamp exactly
            return self._mean_generic(Xc)
        np.maximum(D2, 0.0, out=D2)
        r = np.sqrt(D2, out=D2)
        return (
            np.einsum("ij,ij->i", r, T)
            + Xc @ self._tp_linear
            + self._tp_square * squared
            + self._tp_constant
        )

    def mean(self, x) -> np.ndarray:
        """Posterior mean of f at (M, 3) world points -> (M,). f > 0 inside."""
        X = self._normalise_queries(x)
        out = np.empty(len(X))
        evaluate = self._mean_thin_plate if isinstance(self._kernel, _ThinPlate) else self._mean_generic
        for s in self._chunks(len(X)):
            out[s] = evaluate(X[s])
        return out + self.config.prior_mean

    def gradient(self, x) -> np.ndarray:
        """Gradient of the posterior mean at (M, 3) world points -> (M, 3), in 1/m.

        It points inwards; -gradient / |gradient| is the outward surface normal.
        """
        X = self._normalise_queries(x)
        out = np.empty((len(X), 3))
        k = self._kernel
        for s in self._chunks(len(X)):
            d = X[s, None, :] - self._U[None, :, :]
            r = np.linalg.norm(d, axis=2)
            psi, chi = k.psi(r), k.chi(r)
            d_dot_b = np.einsum("mua,ua->mu", d, self._b)
            out[s] = (
                np.einsum("mu,mua->ma", psi * self._a[None, :], d)
                - psi @ self._b
                - np.einsum("mu,mua->ma", chi * d_dot_b, d)
            )
        return out / self.scale

    def _cross_covariance(self, X: np.ndarray) -> np.ndarray:
        """(M, n_obs) covariance between f at X and every training observation."""
        k = self._kernel
        K_v = k.phi(np.linalg.norm(X[:, None, :] - self._V[None, :, :], axis=2))
        d = X[:, None, :] - self._G[None, :, :]
        K_g = (-k.psi(np.linalg.norm(d, axis=2))[:, :, None] * d).reshape(len(X), -1)
        return np.hstack([K_v, K_g])

    def variance(self, x) -> np.ndarray:
        """Posterior variance of f at (M, 3) world points -> (M,), in units of f^2."""
        X = self._normalise_queries(x)
        out = np.empty(len(X))
        prior = self._kernel.phi0()
        for s in self._chunks(len(X)):
            v = scipy.linalg.solve_triangular(
                self._L, self._cross_covariance(X[s]).T, lower=True, check_finite=False
            )
            out[s] = prior - np.einsum("ij,ij->j", v, v)
        return np.maximum(out, 0.0)

    def covariance(self, x, y) -> np.ndarray:
        """Posterior covariance of f between (M, 3) and (N, 3) world points -> (M, N), in units
        of f^2 (`variance` is its diagonal for y = x): how much observing f at y tells of f at x."""
        X, Y = self._normalise_queries(x), self._normalise_queries(y)
        prior = self._kernel.phi(np.linalg.norm(X[:, None, :] - Y[None, :, :], axis=2))
        v_x = scipy.linalg.solve_triangular(self._L, self._cross_covariance(X).T, lower=True, check_finite=False)
        v_y = scipy.linalg.solve_triangular(self._L, self._cross_covariance(Y).T, lower=True, check_finite=False)
        return prior - v_x.T @ v_y

    # ------------------------------------------------------- grids and meshes
    def sample_grid(self, bounds=None, resolution=64) -> GridSample:
        """The posterior mean on a regular grid spanning `bounds` (default `self.bounds`).

        Args:
            bounds: (2, 3) lower and upper corners in the world frame.
            resolution: points per axis, an int or three ints (each >= 2).
        """
        bounds = self.bounds if bounds is None else np.asarray(bounds, dtype=float)
        if bounds.shape != (2, 3) or not np.all(bounds[1] > bounds[0]):
            raise GpisError(f"bounds must be [[lower xyz], [upper xyz]] with lower < upper, got {bounds}")
        shape = np.broadcast_to(np.asarray(resolution, dtype=int), (3,))
        if np.any(shape < 2):
            raise GpisError(f"resolution must be >= 2 per axis, got {resolution}")
        spacing = (bounds[1] - bounds[0]) / (shape - 1)
        grid = GridSample(bounds[0].copy(), spacing, np.empty(tuple(shape)))
        grid.values = self.mean(grid.points()).reshape(tuple(shape))
        return grid

    def surface_mesh(self, resolution=64, bounds=None) -> trimesh.Trimesh:
        """The 0-level set of the posterior mean as a closed triangle mesh (world frame).

        The grid is padded with an outside layer, so where the estimate reaches
        the box the mesh is closed by the box face (a visible flat cut: grow
        `GpisConfig.bounds_margin` if that happens). Faces are wound outwards.
        """
        grid = self.sample_grid(bounds, resolution)
        if not np.any(grid.values > 0):
            raise GpisError(
                "the GPIS mean has no inside (f > 0) in the sampling box; "
                "check the data or widen the bounds"
            )
        # A strongly negative outside layer puts the closing faces (where f > 0
        # reaches the box) within 1/1000 of a cell of the box face.
        outside = -1000.0 * (1.0 + float(np.abs(grid.values).max()))
        padded = np.pad(grid.values, 1, constant_values=outside)
        vertices, faces, _, _ = marching_cubes(padded, level=0.0, spacing=tuple(grid.spacing))
        vertices += grid.origin - grid.spacing  # undo the one-cell padding
        mesh = closed_triangle_mesh(vertices, faces)
        if mesh.volume < 0:
            mesh.invert()
        return mesh

    def __repr__(self) -> str:
        r = self.report
        return (
            f"Gpis(kernel={self.config.kernel}, surface={r.n_surface_points}, "
            f"contacts={r.n_contacts}, outside={r.n_outside_points}, "
            f"gradients={r.n_gradient_observations}, scale={self.scale:.4f} m)"
        )

