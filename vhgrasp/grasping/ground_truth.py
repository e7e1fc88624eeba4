"""The ground truth of a grasp: its P_G, the share of perturbed poses in which the kinematic hand
closes in force closure on the TRUE object.

As `success.grasp_success_probability` defines it: all perturbed poses (`success.perturbed_poses`,
`PoseUncertainty`) closed in one vectorised call of `hand.KinematicHand.close`; a perturbed pose
whose open hand collides with the object (or the table) is invalid and counts as a failure
(`PoseUncertainty.exclude_invalid`, default False; Simox leaves such poses out of the ratio, see
there why not here); the friction model is `hand.HAND_CONTACT_MODEL` (the pads' friction). The
training labels, the evaluation's judge, the oracle and S7's estimate check all call these.
"""

from __future__ import annotations

import numpy as np

from vhgrasp.robot.hand import HAND_CONTACT_MODEL, HandError, KinematicHand, as_pose_batch, default_hand
from vhgrasp.grasping.quality import ContactModel, force_closure_batch
from vhgrasp.grasping.success import PoseUncertainty, is_success, perturbed_poses, success_probabilities
from vhgrasp.grasping.sdf import ObjectSdf

__all__ = ["grasp_quality_label", "grasp_quality_details", "grasp_quality_labels", "is_success"]




def grasp_quality_labels(X_WG, sdf: ObjectSdf, rng: np.random.Generator,
                         uncertainty: PoseUncertainty = PoseUncertainty(),
                         model: ContactModel = HAND_CONTACT_MODEL, hand: KinematicHand | None = None,
                         preshape="power", table_z: float | None = 0.0) -> np.ndarray:
    """Ground-truth P_G of M grasps, (M,): all M x n perturbed poses closed in one call.

    The perturbations are `success.perturbed_poses` (drawn grasp by grasp from
    `rng`, in order), a pose whose open hand collides counts as a failure
    (or is left out with ``uncertainty.exclude_invalid``), and P_G is the share
    of the poses in force closure (`quality.force_closure_batch`).
    """
    return grasp_quality_details(X_WG, sdf, rng, uncertainty, model, hand, preshape, table_z)[0]


def grasp_quality_details(X_WG, sdf: ObjectSdf, rng: np.random.Generator,
                          uncertainty: PoseUncertainty = PoseUncertainty(),
                          model: ContactModel = HAND_CONTACT_MODEL, hand: KinematicHand | None = None,
                          preshape="power", table_z: float | None = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """`grasp_quality_labels` and, per grasp, the share of its perturbed poses whose open hand
    is free (M,). The P_G is at most that share; with ``exclude_invalid`` (Simox) it rests on
    that share of the draws only: a grasp whose hand collides in 98 of 100 perturbations can
    get P_G 1.0 from the 2 others."""
    hand = hand or default_hand()
    X, _ = as_pose_batch(X_WG)
    k = uncertainty.num_perturbations
    if len(X) == 0:
        return np.zeros(0), np.zeros(0)
    poses = np.concatenate([perturbed_poses(x, k, rng, uncertainty.sigma_position, uncertainty.sigma_angle)
                            for x in X])
    result = hand.close(poses, sdf, preshape=preshape, table_z=table_z)
    closures = force_closure_batch(result.contact_sets(), model).reshape(len(X), k)
    valid = ~result.initial_collision.reshape(len(X), k)
    return success_probabilities(closures, valid, uncertainty.exclude_invalid), valid.mean(axis=1)


def grasp_quality_label(X_WG, sdf: ObjectSdf, rng: np.random.Generator,
                        uncertainty: PoseUncertainty = PoseUncertainty(),
                        model: ContactModel = HAND_CONTACT_MODEL, hand: KinematicHand | None = None,
                        preshape="power", table_z: float | None = 0.0) -> float:
    """The paper's ground truth P_G of one grasp X_WG (4x4); success is `is_success(P_G)`."""
    X, single = as_pose_batch(X_WG)
    if not single:
        raise HandError(f"grasp_quality_label takes one (4, 4) pose; use grasp_quality_labels for {len(X)}")
    return float(grasp_quality_labels(X, sdf, rng, uncertainty, model, hand, preshape, table_z)[0])
