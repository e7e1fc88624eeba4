"""P_G, the ground truth of a grasp (paper, sections V and VI): the share of perturbed hand poses
whose contacts are in force closure (`vhgrasp.grasping.quality`).

``P_G`` is the share of randomly perturbed hand poses whose contacts are in
force closure; a grasp succeeds when ``P_G >= SUCCESS_THRESHOLD = 0.8``. The
perturbation distribution is documented in `perturbed_poses`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from vhgrasp.grasping.quality import ContactModel, Contacts, as_rigid_transform, force_closure_batch

__all__ = ["SUCCESS_THRESHOLD", "PoseUncertainty", "grasp_success_probability", "is_success", "perturbed_poses",
           "success_probabilities", "success_probability_from_contacts"]

SUCCESS_THRESHOLD = 0.8
"""A grasp succeeds when P_G >= 0.8 (paper, section VI)."""


@dataclass(frozen=True)
class PoseUncertainty:
    """The pose perturbation of the ground truth P_G (see `perturbed_poses`).

    The defaults are Simox's `GraspEvaluationPoseUncertainty`, the evaluation the
    paper's P_G comes from: each of x, y, z, roll, pitch, yaw drawn as
    ``delta * N(0, 0.5^2)`` with delta = 10 mm and 5 degrees (std 5 mm and 2.5
    degrees). Simox's `forceClosureRate` leaves the poses whose open hand already
    collides out of the ratio; here they count as failures (``exclude_invalid``
    False), because a P_G resting on the few free draws of a grasp whose hand
    penetrates the object rewards grasps that cannot be executed. Measured on the
    1-touch evaluation: the DNN's selected drill grasp had 1 free pose of
    100 and P_G 1.0 under Simox's rule, and 3 of its 48 selections were free in
    fewer than half of their poses (the baseline's: none); on the 10 cm cylinder, G
    at 7 cm (palm on the lid in 83 % of the poses) gets 0.94 under Simox's rule.

    Args:
        sigma_position: standard deviation [m] of the translation per axis.
            Default 0.005 m.
        sigma_angle: standard deviation [rad] of the rotation angle. Default
            2.5 degrees.
        num_perturbations: perturbed poses per grasp (>= 1). Default 10.
        exclude_invalid: how poses whose contact function returns None (the open
            hand already penetrating the object or the table) count: False
            (default) counts them as failures; True leaves them out of the
            ratio, as Simox does. When every pose is invalid P_G is 0.
    """

    sigma_position: float = 0.005
    sigma_angle: float = float(np.deg2rad(2.5))
    num_perturbations: int = 10
    exclude_invalid: bool = False

    def __post_init__(self) -> None:
        for name in ("sigma_position", "sigma_angle"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if int(self.num_perturbations) != self.num_perturbations or self.num_perturbations < 1:
            raise ValueError(f"num_perturbations must be an integer >= 1, got {self.num_perturbations}")


def perturbed_poses(
    X,
    n: int,
    rng: np.random.Generator,
    sigma_position: float = 0.005,
    sigma_angle: float = float(np.deg2rad(2.5)),
) -> np.ndarray:
    """n random perturbations of the hand pose X (4x4), as an (n, 4, 4) array.

    The distribution: ``X_i = [R_i R, p + t_i]`` for ``X = [R, p]``, where
    * the translation ``t_i ~ N(0, sigma_position^2 I_3)``: isotropic Gaussian,
      standard deviation ``sigma_position`` [m] along every axis;
    * the rotation ``R_i = exp(theta_i [a_i]x)`` turns about the frame origin
      of X (the grasp centre point) around an axis ``a_i`` uniform on the unit
      sphere by an angle ``theta_i ~ N(0, sigma_angle^2)`` [rad].
    Both are isotropic, so the distribution is the same whether read in the
    world or in the hand frame. Defaults: 5 mm and 2.5 degrees, Simox's spread
    (see `PoseUncertainty`).

    Args:
        X: the nominal pose, validated by `as_rigid_transform`.
        n: number of poses (>= 0).
        rng: a numpy Generator (explicit seed).
        sigma_position: translation std per axis [m] (>= 0).
        sigma_angle: rotation angle std [rad] (>= 0).
    """
    from scipy.spatial.transform import Rotation

    X = as_rigid_transform(X)
    PoseUncertainty(sigma_position, sigma_angle)  # validates the sigmas
    if int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(seed)")
    n = int(n)
    translations = rng.normal(0.0, 1.0, size=(n, 3)) * sigma_position
    axes = rng.normal(size=(n, 3))
    axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-300)
    angles = rng.normal(0.0, 1.0, size=n) * sigma_angle
    rotations = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = rotations @ X[:3, :3]
    poses[:, :3, 3] = X[:3, 3] + translations
    return poses


# --------------------------------------------------------------------------
# Ground-truth success probability
# --------------------------------------------------------------------------


def success_probability_from_contacts(
    contact_sets: Sequence[Contacts | None],
    model: ContactModel = ContactModel(),
    exclude_invalid: bool = False,
) -> float:
    """P_G from the contacts at already perturbed poses.

    None marks an invalid pose (counted as a failure, or left out with
    ``exclude_invalid``); an empty `Contacts` is a valid pose without force
    closure. Returns 0 when no pose counts.
    """
    contact_sets = list(contact_sets)
    if not contact_sets:
        return 0.0
    closures = force_closure_batch(contact_sets, model)
    valid = np.array([contacts is not None for contacts in contact_sets], dtype=bool)
    return float(success_probabilities(closures[None], valid[None], exclude_invalid)[0])


def success_probabilities(closures: np.ndarray, valid: np.ndarray, exclude_invalid: bool = False) -> np.ndarray:
    """P_G of M grasps from their k perturbed poses each: force closure (M, k) and whether the
    open hand was free there (M, k). An invalid pose is a failure, or, with ``exclude_invalid``
    (Simox), left out; a grasp with no pose that counts gets 0."""
    valid = np.asarray(valid, dtype=bool)
    closures = np.asarray(closures, dtype=bool) & valid
    if exclude_invalid:
        counts = valid.sum(axis=1)
        return np.where(counts > 0, closures.sum(axis=1) / np.maximum(counts, 1), 0.0)
    return closures.mean(axis=1)


def grasp_success_probability(
    contacts_at_pose: Callable[[np.ndarray], Contacts | None],
    X,
    rng: np.random.Generator,
    uncertainty: PoseUncertainty = PoseUncertainty(),
    model: ContactModel = ContactModel(),
    vectorized: bool = False,
) -> float:
    """The paper's ground truth P_G: share of perturbed hand poses in force closure.

    Args:
        contacts_at_pose: closes the hand at a pose and returns its contacts
            with the object (None: the pose is invalid, see
            `PoseUncertainty.exclude_invalid`). Called with one (4, 4) pose
            per perturbation, or, with ``vectorized=True``, once with all
            (n, 4, 4) poses, returning a sequence of n contact sets.
        X: the nominal hand pose (4x4 rigid transform).
        rng: numpy Generator (explicit seed).
        uncertainty: perturbation distribution and count (`perturbed_poses`).
        model: friction model.
    Returns:
        P_G in [0, 1]; the grasp succeeds when ``is_success(P_G)``.
    """
    poses = perturbed_poses(
        X, uncertainty.num_perturbations, rng, uncertainty.sigma_position, uncertainty.sigma_angle
    )
    if vectorized:
        contact_sets = list(contacts_at_pose(poses))
        if len(contact_sets) != len(poses):
            raise ValueError(
                f"the vectorized contact function returned {len(contact_sets)} contact sets "
                f"for {len(poses)} poses; it must return one per pose"
            )
    else:
        contact_sets = [contacts_at_pose(pose) for pose in poses]
    for index, contacts in enumerate(contact_sets):
        if contacts is not None and not isinstance(contacts, Contacts):
            raise TypeError(
                f"the contact function returned a {type(contacts).__name__} for pose {index}; "
                "it must return a Contacts (or None for an invalid pose)"
            )
    return success_probability_from_contacts(contact_sets, model, uncertainty.exclude_invalid)


def is_success(p_g: float, threshold: float = SUCCESS_THRESHOLD) -> bool:
    """The paper's success criterion: P_G >= 0.8."""
    if not (0.0 <= p_g <= 1.0):
        raise ValueError(f"P_G must be a probability in [0, 1], got {p_g}")
    return bool(p_g >= threshold)
