"""Grasp quality: friction cones, grasp wrench space, force closure, epsilon (P_G: `success`).

This module only needs contacts (points and normals); how they were found
(the kinematic hand closing on a mesh, a simulation, a test) is not its
business.

Conventions
-----------
* A contact normal points INTO the object: it is the direction in which the
  finger pushes (the direction of the normal contact force acting on the
  object). Surface normals of a mesh point outward; build such contacts with
  `Contacts.from_outward_normals`, which flips them.
* Units are SI. Wrenches are 6-vectors ``[force (3), torque / L (3)]`` acting
  on the object, torques taken about a reference point (the object's centre
  of mass where known) and divided by a characteristic length ``L`` so that
  force and torque coordinates are commensurable (Ferrari & Canny 1992;
  GraspIt! uses the object's largest radius). Force closure does not depend
  on the reference point nor on ``L`` (both change the wrench coordinates by
  an invertible linear map); the epsilon value does.

Contact model: soft finger with a linearised friction cone
----------------------------------------------------------
Each contact may exert a normal force ``f_n >= 0``, a tangential force
``|f_t| <= mu f_n`` (Coulomb) and a torsional moment about its normal
``|tau_n| <= gamma f_n`` (a soft finger: a rubber pad touches over a patch,
not a point). The combined limit ``|f_t| / mu + |tau_n| / gamma <= f_n`` is
linearised by ``num_edges`` cone edges ``n + mu (cos(a_k) t1 + sin(a_k) t2)``
(their tips lie on the friction circle, so the polygonal cone is inscribed
in the true one: conservative) plus two torsion generators: the normal
force ``n`` with a spin moment ``+-gamma n`` added to its torque. With unit normal force per generator, the convex hull of
all primitive wrenches is the Ferrari-Canny L1 grasp wrench space (the sum of
the normal forces is at most 1).

The torsional coefficient is ``gamma = (2/3) mu r`` for a circular patch of
radius ``r`` under uniform pressure (integrate the Coulomb shear
``mu f_n / (pi r^2)`` times the lever arm over the disc). Why model it: with
hard point contacts two fingers can never be in 6D force closure (the object
can always spin about the line through the two contacts), yet a pinch of two
rubber pads does hold a box. The issue's test "two antipodal contacts on a
box with mu = 0.5 are in force closure" is literally true only with soft
fingers; set ``patch_radius = 0`` for hard point contacts.

Defaults (`ContactModel`)
-------------------------
* ``mu = 0.5``: rubber-coated fingers against household objects (cardboard,
  plastic, painted metal) lie between about 0.5 and 1; 0.5 is the lower,
  conservative end and the value of the issue's box test. (Simox's
  `ContactConeGenerator` defaults to 0.25, a hard-plastic value.)
* ``num_edges = 8``: Simox's default; the inscribed octagon keeps
  ``cos(pi / 8) = 92 %`` of the friction circle's radius in the worst
  direction.
* ``patch_radius = 0.01`` m: about half the width of an ARMAR-6 finger pad,
  so ``gamma = (2/3)(0.5)(0.01) = 3.3 mm``.

Speed
-----
Force closure is decided without a convex hull: a wrench set W positively
spans R^6 (the origin is strictly inside its convex hull) if and only if W
has rank 6 and some strictly positive combination of its columns is zero.
The second condition is one non-negative least-squares problem,
``min ||W l + W 1|| s.t. l >= 0`` (then ``W (l + 1) = 0`` with ``l + 1 >= 1``),
which costs about 0.1-0.3 ms for ten contacts (80-100 wrenches), where
their 6D Qhull (thousands of facets) costs 15-50 ms. The hull is built only
for epsilon and volume; `force_closure_batch` builds the wrenches of many
sets in one vectorised pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

# scipy (optimize, spatial: about 0.6 s) is imported where it is used, so that importing this
# module (for `success.SUCCESS_THRESHOLD`, which the `vhgrasp` parser reads) stays light.

__all__ = [
    "ContactModel",
    "Contacts",
    "GraspWrenchSpace",
    "InvalidContactsError",
    "InvalidPoseError",
    "as_rigid_transform",
    "epsilon_quality",
    "force_closure_batch",
    "friction_cone_edges",
    "grasp_wrench_space",
    "is_force_closure",
    "primitive_wrenches",
    "tangent_bases",
]

# Relative tolerances of the force-closure test. The wrench coordinates are
# O(1) (unit normal forces, torques divided by L), so these are far above
# round-off and far below any physically meaningful margin.
_RANK_RTOL = 1e-6  # smallest / largest singular value of a full-rank set
_NNLS_RTOL = 1e-9


class InvalidContactsError(ValueError):
    """Contact arrays with the wrong shape, non-finite values or zero normals."""


class InvalidPoseError(ValueError):
    """A 4x4 matrix that is not a rigid transform."""


# --------------------------------------------------------------------------
# Contacts
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Contacts:
    """K contacts between the hand and the object, in one frame (usually world).

    Args:
        points: (K, 3) contact points p_WC [m].
        normals: (K, 3) contact normals pointing INTO the object (the direction
            the finger pushes). They are normalised on construction. For
            outward surface normals use `Contacts.from_outward_normals`.
        links: optional K names of the hand links that touch (for example
            "index_distal"); kept for diagnostics, not used by the metrics.

    K = 0 is allowed (the hand touched nothing): such a set is never in force
    closure.
    """

    points: np.ndarray
    normals: np.ndarray
    links: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        points = _as_vectors(self.points, "points")
        normals = _as_vectors(self.normals, "normals")
        if points.shape != normals.shape:
            raise InvalidContactsError(
                f"points {points.shape} and normals {normals.shape} must have the "
                "same shape (K, 3): one normal per contact point"
            )
        lengths = np.linalg.norm(normals, axis=1)
        if np.any(lengths < 1e-12):
            bad = np.flatnonzero(lengths < 1e-12).tolist()
            raise InvalidContactsError(
                f"normals {bad} have zero length; every contact needs a direction"
            )
        links = self.links
        if links is not None:
            links = tuple(str(name) for name in links)
            if len(links) != len(points):
                raise InvalidContactsError(
                    f"{len(links)} link labels for {len(points)} contacts; give one "
                    "label per contact or none"
                )
        normals = normals / lengths[:, None]
        points.setflags(write=False)
        normals.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "links", links)

    @classmethod
    def from_outward_normals(
        cls, points, outward_normals, links: Sequence[str] | None = None
    ) -> "Contacts":
        """Contacts from surface normals that point out of the object (mesh normals)."""
        return cls(points, -_as_vectors(outward_normals, "outward_normals"), links)

    @classmethod
    def from_validated(cls, points: np.ndarray, normals: np.ndarray, links: tuple[str, ...]) -> "Contacts":
        """Contacts from arrays already in the constructor's normal form, without its checks:
        finite float (K, 3) points, inward normals of unit length (as the constructor leaves
        them), one link name each. For producers of many sets (the kinematic hand's closing),
        which check their arrays once for all sets."""
        contacts = object.__new__(cls)
        object.__setattr__(contacts, "points", points)
        object.__setattr__(contacts, "normals", normals)
        object.__setattr__(contacts, "links", links)
        return contacts

    @classmethod
    def empty(cls) -> "Contacts":
        """No contact at all (never in force closure)."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), ())

    def __len__(self) -> int:
        return len(self.points)

    def transformed(self, X_AB) -> "Contacts":
        """These contacts, given in frame B, expressed in frame A (X_AB: 4x4)."""
        X = as_rigid_transform(X_AB)
        R, p = X[:3, :3], X[:3, 3]
        return Contacts(self.points @ R.T + p, self.normals @ R.T, self.links)


def _as_vectors(values, name: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidContactsError(f"{name} must be a numeric (K, 3) array: {error}") from None
    if array.ndim == 1 and array.size == 0:
        array = array.reshape(0, 3)
    if array.ndim == 1 and array.shape == (3,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidContactsError(f"{name} must have shape (K, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InvalidContactsError(f"{name} contains NaN or infinite values")
    return array


# --------------------------------------------------------------------------
# Friction cones and wrenches
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactModel:
    """How a finger contact can push on the object (see the module docstring).

    Args:
        mu: Coulomb friction coefficient (>= 0). Default 0.5, rubber pads on
            household objects, conservative end.
        num_edges: edges of the linearised friction cone (>= 3). Default 8,
            as Simox.
        patch_radius: radius [m] of the soft-finger contact patch; the
            torsional friction is ``gamma = (2/3) mu patch_radius`` times the
            normal force. 0 gives hard point contacts. Default 0.01 m.
    """

    mu: float = 0.5
    num_edges: int = 8
    patch_radius: float = 0.01

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu must be a finite number >= 0, got {self.mu}")
        if int(self.num_edges) != self.num_edges or self.num_edges < 3:
            raise ValueError(
                f"num_edges must be an integer >= 3 (a cone needs at least a triangle), "
                f"got {self.num_edges}"
            )
        if not (np.isfinite(self.patch_radius) and self.patch_radius >= 0):
            raise ValueError(f"patch_radius must be finite and >= 0 [m], got {self.patch_radius}")

    @property
    def torsional_friction(self) -> float:
        """gamma [m]: the largest torsional moment per unit normal force."""
        return 2.0 / 3.0 * self.mu * self.patch_radius


def tangent_bases(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (t1, t2), each (K, 3), with (t1, t2, n) right-handed.

    ``normals`` must be unit vectors (K, 3). Uses the branch-free orthonormal
    basis of Duff et al., "Building an Orthonormal Basis, Revisited" (JCGT
    2017): elementwise arithmetic only, continuous except across n_z = 0's
    sign flip, and exact to round-off for every direction.
    """
    n = np.asarray(normals, dtype=float)
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t1 = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    t2 = np.stack([b, sign + y * y * a, -y], axis=1)
    return t1, t2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (broadcasting); several times faster than np.cross on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unit_circle(num_edges: int) -> tuple[np.ndarray, np.ndarray]:
    angles = 2.0 * np.pi * np.arange(num_edges) / num_edges
    return np.cos(angles), np.sin(angles)


def _cone_edges(unit_normals: np.ndarray, mu: float, num_edges: int) -> np.ndarray:
    """`friction_cone_edges` without validation, for unit normals."""
    t1, t2 = tangent_bases(unit_normals)
    cos, sin = _unit_circle(num_edges)
    circle = cos[None, :, None] * t1[:, None, :] + sin[None, :, None] * t2[:, None, :]
    return unit_normals[:, None, :] + mu * circle


def friction_cone_edges(normals, mu: float = 0.5, num_edges: int = 8) -> np.ndarray:
    """Edges of the linearised friction cones, (K, num_edges, 3).

    Edge k of contact i is ``n_i + mu (cos(2 pi k / m) t1_i + sin(2 pi k / m) t2_i)``:
    unit normal component, tip on the friction circle (the polygon is
    inscribed in the true cone). ``normals`` (K, 3) point into the object and
    are normalised here. Defaults as `ContactModel` (mu 0.5, 8 edges).
    """
    ContactModel(mu=mu, num_edges=num_edges)  # validates both
    n = _as_vectors(normals, "normals")
    lengths = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(lengths < 1e-12):
        raise InvalidContactsError("normals must be non-zero vectors")
    return _cone_edges(n / lengths, float(mu), int(num_edges))


def _reference_and_length(
    contacts: Contacts, reference_point, characteristic_length
) -> tuple[np.ndarray, float]:
    if reference_point is None:
        reference = contacts.points.mean(axis=0) if len(contacts) else np.zeros(3)
    else:
        reference = np.asarray(reference_point, dtype=float).reshape(-1)
        if reference.shape != (3,) or not np.all(np.isfinite(reference)):
            raise ValueError(f"reference_point must be a finite 3-vector, got {reference_point!r}")
    if characteristic_length is None:
        radii = np.linalg.norm(contacts.points - reference, axis=1)
        length = float(radii.max()) if len(radii) and radii.max() > 1e-9 else 1.0
    else:
        length = float(characteristic_length)
        if not (np.isfinite(length) and length > 0):
            raise ValueError(
                f"characteristic_length must be a positive length [m], got {characteristic_length!r}"
            )
    return reference, length


def _wrenches(points, unit_normals, reference, length, model: ContactModel) -> np.ndarray:
    """Primitive wrenches (K, m + t, 6) of contacts; ``reference`` (3,) or (K, 3), ``length``
    a scalar or (K,), per contact so that many contact sets can be built at once."""
    n = unit_normals
    length = np.asarray(length, dtype=float)
    inverse_length = (1.0 / length)[..., None] if length.ndim else 1.0 / float(length)
    num_torsion = 2 if model.torsional_friction > 0 else 0
    # Edge k is n + mu (cos_k t1 + sin_k t2); its torque arm x edge expands the
    # same way, so three (K, 3) cross products serve all edges.
    t1, t2 = tangent_bases(n)
    arms = points - reference
    arm_n = _cross(arms, n) * inverse_length
    arm_t1 = _cross(arms, t1) * inverse_length
    arm_t2 = _cross(arms, t2) * inverse_length
    cos, sin = _unit_circle(model.num_edges)
    cos, sin = model.mu * cos[None, :, None], model.mu * sin[None, :, None]
    m = model.num_edges
    wrenches = np.empty((len(points), m + num_torsion, 6))
    wrenches[:, :m, :3] = n[:, None, :] + cos * t1[:, None, :] + sin * t2[:, None, :]
    wrenches[:, :m, 3:] = arm_n[:, None, :] + cos * arm_t1[:, None, :] + sin * arm_t2[:, None, :]
    if num_torsion:
        spin = model.torsional_friction * n * inverse_length
        wrenches[:, m:, :3] = n[:, None, :]
        wrenches[:, m, 3:] = arm_n + spin
        wrenches[:, m + 1, 3:] = arm_n - spin
    return wrenches


def primitive_wrenches(
    contacts: Contacts,
    model: ContactModel = ContactModel(),
    reference_point=None,
    characteristic_length: float | None = None,
) -> np.ndarray:
    """The primitive contact wrenches, (K * (num_edges + t), 6), rows ``[f, tau / L]``.

    ``t = 2`` torsion generators per contact when the model has torsional
    friction, else 0.

    Args:
        contacts: the contact set.
        model: friction model.
        reference_point: the point torques are taken about [m]; pass the
            object's centre of mass. None: the centroid of the contact points.
        characteristic_length: L [m], torques are divided by it; pass the
            object's radius (largest distance of its surface from the
            reference point) for values comparable across grasps. None: the
            largest distance of a contact from the reference point (1 m if
            all coincide with it).
    """
    if not isinstance(contacts, Contacts):
        raise TypeError(f"contacts must be a Contacts, got {type(contacts).__name__}")
    reference, length = _reference_and_length(contacts, reference_point, characteristic_length)
    if len(contacts) == 0:
        return np.zeros((0, 6))
    return _wrenches(contacts.points, contacts.normals, reference, length, model).reshape(-1, 6)


# --------------------------------------------------------------------------
# Force closure, epsilon, volume
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspWrenchSpace:
    """Quality of one contact set.

    Attributes:
        force_closure: the origin lies strictly inside the grasp wrench space.
        epsilon: Ferrari-Canny L1 quality, the distance from the origin to the
            nearest hull facet (the largest wrench of any direction the grasp
            resists with unit total normal force); 0 when not in force closure.
        signed_epsilon: the smallest signed facet distance: equals epsilon in
            force closure, negative (how far the origin lies beyond the most
            violated facet) or 0 otherwise; useful to rank failing grasps.
        volume: 6D volume of the grasp wrench space (0 when degenerate).
        rank: dimension of the span of the primitive wrenches.
        reason: why the set is not in force closure ("" when it is).
    """

    force_closure: bool
    epsilon: float
    signed_epsilon: float
    volume: float
    rank: int
    reason: str = ""


def _rank_from_gram(gram: np.ndarray) -> np.ndarray:
    """Numerical rank(s) from 6x6 Gram matrices W^T W, (..., 6, 6) -> (...,).

    Cheaper than an SVD of the N x 6 set, and batches. The eigenvalues are the
    squared singular values; round-off in forming the Gram matrix puts exactly
    degenerate directions near sqrt(machine eps) ~ 1e-8 relative singular
    value, safely below the 1e-6 threshold.
    """
    eigenvalues = np.linalg.eigvalsh(gram)
    largest = np.maximum(eigenvalues[..., -1:], 1e-300)
    return np.sum(eigenvalues > (_RANK_RTOL**2) * largest, axis=-1)


def _wrench_rank(wrenches: np.ndarray) -> int:
    if len(wrenches) == 0:
        return 0
    return int(_rank_from_gram(wrenches.T @ wrenches))


_TOO_FEW = "only {} primitive wrenches; at least 7 are needed to enclose the origin in 6D"
_LOW_RANK = (
    "the primitive wrenches span only {} of 6 dimensions (for example two hard point "
    "contacts cannot resist a spin about their connecting line)"
)
_ONE_SIDED = (
    "the primitive wrenches lie on one side of a hyperplane through the origin: some "
    "external wrench cannot be resisted"
)


def _zero_has_positive_combination(wrenches: np.ndarray) -> bool:
    """Some strictly positive combination of the rows is zero (one NNLS, module docstring)."""
    from scipy.optimize import nnls

    columns = wrenches.T
    target = -columns.sum(axis=1)
    _, residual = nnls(columns, target)
    scale = 1.0 + np.linalg.norm(target) + np.abs(columns).max()
    return bool(residual <= _NNLS_RTOL * scale)


def _positively_spans(wrenches: np.ndarray) -> tuple[bool, int, str]:
    """The fast force-closure test on rows of ``wrenches``: (closure, rank, reason)."""
    rank = _wrench_rank(wrenches)
    if len(wrenches) < 7:
        return False, rank, _TOO_FEW.format(len(wrenches))
    if rank < 6:
        return False, rank, _LOW_RANK.format(rank)
    if not _zero_has_positive_combination(wrenches):
        return False, rank, _ONE_SIDED
    return True, rank, ""


def is_force_closure(
    contacts: Contacts,
    model: ContactModel = ContactModel(),
) -> bool:
    """Whether the contacts can resist any external wrench (origin strictly inside the GWS).

    Independent of the reference point and of the torque scaling. Costs about
    0.1-0.3 ms (no convex hull; see the module docstring).
    """
    return _positively_spans(primitive_wrenches(contacts, model))[0]


def force_closure_batch(
    contact_sets: Sequence[Contacts | None],
    model: ContactModel = ContactModel(),
) -> np.ndarray:
    """`is_force_closure` for many contact sets at once: (B,) bool.

    None (an invalid pose) and empty sets are not in force closure. The
    wrenches of all sets are built in one vectorised pass (torques about each
    set's centroid, scaled by its radius, which keeps the rank test well
    conditioned wherever the sets lie) and the ranks come from one batched
    eigenvalue call; only the NNLS runs per set.
    """
    closures = np.zeros(len(contact_sets), dtype=bool)
    indices = [i for i, contacts in enumerate(contact_sets) if contacts is not None and len(contacts)]
    for i in indices:
        if not isinstance(contact_sets[i], Contacts):
            raise TypeError(f"contact set {i} is a {type(contact_sets[i]).__name__}, not a Contacts")
    if not indices:
        return closures
    sets = [contact_sets[i] for i in indices]
    counts = np.array([len(contacts) for contacts in sets])
    points = np.concatenate([contacts.points for contacts in sets])
    normals = np.concatenate([contacts.normals for contacts in sets])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    centroids = np.add.reduceat(points, starts, axis=0) / counts[:, None]
    reference = np.repeat(centroids, counts, axis=0)
    radii = np.linalg.norm(points - reference, axis=1)
    set_radius = np.maximum.reduceat(radii, starts)
    set_radius = np.where(set_radius > 1e-9, set_radius, 1.0)
    wrenches = _wrenches(points, normals, reference, np.repeat(set_radius, counts), model)
    per_contact = wrenches.shape[1]
    wrenches = wrenches.reshape(-1, 6)
    gram_per_contact = np.einsum("kgi,kgj->kij", wrenches.reshape(-1, per_contact, 6), wrenches.reshape(-1, per_contact, 6))
    ranks = _rank_from_gram(np.add.reduceat(gram_per_contact, starts, axis=0))
    row_starts = starts * per_contact
    for set_index, (index, count) in enumerate(zip(indices, counts)):
        if ranks[set_index] < 6 or count * per_contact < 7:
            continue
        rows = wrenches[row_starts[set_index] : row_starts[set_index] + count * per_contact]
        closures[index] = _zero_has_positive_combination(rows)
    return closures


def grasp_wrench_space(
    contacts: Contacts,
    model: ContactModel = ContactModel(),
    reference_point=None,
    characteristic_length: float | None = None,
) -> GraspWrenchSpace:
    """Force closure, Ferrari-Canny epsilon and volume of one contact set.

    Builds the 6D convex hull of the primitive wrenches with Qhull (15-50 ms
    for ten contacts with 8 edges, about 4x less with 4; use
    `is_force_closure` where only the yes/no is needed). Arguments as `primitive_wrenches`.
    """
    from scipy.spatial import ConvexHull, QhullError

    wrenches = primitive_wrenches(contacts, model, reference_point, characteristic_length)
    closure, rank, reason = _positively_spans(wrenches)
    if rank < 6:
        return GraspWrenchSpace(False, 0.0, 0.0, 0.0, rank, reason)
    try:
        hull = ConvexHull(wrenches)
    except QhullError as error:  # nearly flat sets the rank test let through
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else "QhullError"
        return GraspWrenchSpace(False, 0.0, 0.0, 0.0, rank, f"Qhull failed: {first_line}")
    # Qhull facets: unit outward normal a and offset b with a.x + b <= 0 inside,
    # so -b is the signed distance of the origin from each facet plane.
    signed_epsilon = float(np.min(-hull.equations[:, -1]))
    if closure and signed_epsilon <= 0:
        # The two tests disagree only at the boundary, within round-off.
        closure, reason = False, "the origin lies on the boundary of the grasp wrench space"
    if not closure:
        signed_epsilon = min(signed_epsilon, 0.0)
    epsilon = signed_epsilon if closure else 0.0
    return GraspWrenchSpace(closure, epsilon, signed_epsilon, float(hull.volume), rank, reason)


def epsilon_quality(
    contacts: Contacts,
    model: ContactModel = ContactModel(),
    reference_point=None,
    characteristic_length: float | None = None,
) -> float:
    """Ferrari-Canny L1 epsilon (0 when not in force closure); see `grasp_wrench_space`."""
    return grasp_wrench_space(contacts, model, reference_point, characteristic_length).epsilon


# --------------------------------------------------------------------------
# Poses and their perturbation
# --------------------------------------------------------------------------


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_IDENTITY3 = np.eye(3)


def as_rigid_transform(X, atol: float = 1e-6) -> np.ndarray:
    """A validated copy of a 4x4 homogeneous rigid transform (float64).

    Accepts a (4, 4) array-like or anything with ``GetAsMatrix4()`` (a Drake
    RigidTransform). Raises `InvalidPoseError` when the matrix is not 4x4, has
    NaN/inf, a last row other than [0, 0, 0, 1], or a rotation block that is
    not orthonormal with determinant +1 (within ``atol``).
    """
    if hasattr(X, "GetAsMatrix4"):
        X = X.GetAsMatrix4()
    try:
        matrix = np.array(X, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidPoseError(f"a pose must be a numeric 4x4 matrix: {error}") from None
    if matrix.shape != (4, 4):
        raise InvalidPoseError(f"a pose must be a 4x4 homogeneous matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise InvalidPoseError("the pose contains NaN or infinite values")
    if np.abs(matrix[3] - _LAST_ROW).max() > atol:
        raise InvalidPoseError(f"the last row of a pose must be [0, 0, 0, 1], got {matrix[3].tolist()}")
    rotation = matrix[:3, :3]
    orthogonality_error = np.abs(rotation.T @ rotation - _IDENTITY3).max()
    if orthogonality_error > atol:
        raise InvalidPoseError(
            f"the rotation block is not orthonormal (|R^T R - I| = {orthogonality_error:.2e} > "
            f"{atol:g}); a scaled or sheared matrix is not a rigid transform"
        )
    # The scalar triple product r0 . (r1 x r2): the determinant without a LAPACK call.
    (a, b, c), (d, e, f), (g, h, i) = rotation.tolist()
    determinant = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if determinant < 0:
        raise InvalidPoseError(
            f"the rotation block has determinant {determinant:.3f}: a reflection, not a rotation"
        )
    matrix[3] = [0.0, 0.0, 0.0, 1.0]
    return matrix


def as_rigid_transforms(X, atol: float = 1e-6) -> np.ndarray:
    """A validated (N, 4, 4) float64 copy of N rigid transforms, all checked at once.

    The tests of `as_rigid_transform`, vectorised; the first bad pose goes through
    `as_rigid_transform`, whose `InvalidPoseError` says what is wrong with it."""
    array = np.asarray(X, dtype=float)
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        raise InvalidPoseError(f"poses must have shape (N, 4, 4), got {array.shape}")
    if len(array) == 0:
        return array.copy()
    rotations = array[:, :3, :3]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(array).all(axis=(1, 2))
        bad |= np.abs(array[:, 3] - _LAST_ROW).max(axis=1) > atol
        bad |= np.abs(np.matmul(rotations.transpose(0, 2, 1), rotations) - _IDENTITY3).max(axis=(1, 2)) > atol
        bad |= np.einsum("ni,ni->n", rotations[:, 0], np.cross(rotations[:, 1], rotations[:, 2])) < 0
    if bad.any():
        as_rigid_transform(array[np.flatnonzero(bad)[0]], atol)
    poses = array.copy()
    poses[:, 3] = _LAST_ROW
    return poses
