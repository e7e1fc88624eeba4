"""The baseline score: the planner's own wrench-space quality on the ESTIMATED shape.

The paper compares its network with "a grasp score computed on the estimated
GPIS model by the employed grasp planner from Simox": the hand is closed on
the model, not on the (unknown) true object, and the contacts' grasp wrench
space is scored. Here that is:

1. close the kinematic hand (`vhgrasp.robot.hand.KinematicHand.close`, all grasps in
   one vectorised call) against the signed distance grid (`ObjectSdf`) of the
   estimated mesh (the GPIS 0-level mesh), from the grasp's preshape, the open hand
   clear of the table (`BaselineConfig.table_z`; the closing fingers slide along it, as
   the ground truth's do);
2. score the contacts with the Ferrari-Canny L1 epsilon (`quality.grasp_wrench_space`);
   the score is 0 where the open hand already collides with the estimate (or the
   table) and where the contacts are not in force closure.

Epsilon's torques are taken about the centre of the estimate's bounding box and
divided by its half diagonal, so scores are comparable across the grasps of one
object (Simox normalises by the object wrench space instead; the ranking within
one object is what the comparison needs).

Speed: a 6D Qhull of the full contact model (8 cone edges) costs 15-50 ms a
grasp. Two things make ~200 grasps a scene cheap: the exact, hull-free force
closure test (`quality.force_closure_batch`) runs first and the hull is built
only for grasps in force closure, and the baseline's friction cone has 4 edges
(`BaselineConfig.model`; an inscribed square keeps 71 % of the friction circle in
its worst direction; its edges are 4 of the 8-edge cone's, so its grasp wrench space
lies inside the 8-edge one and the 4-edge epsilon never exceeds the 8-edge epsilon of the
same contacts; tests/test_baseline.py checks this). Measured (benchmarks/bench_planners.py,
one core): ~650 hypotheses of a GPIS can estimate scored in 0.25 s (4 edges; 0.31 s
with 8), the estimate's 2 mm grid built once before in 0.2-0.9 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import trimesh

from vhgrasp.grasping.friction import PAD_OBJECT_FRICTION
from vhgrasp.robot.hand import KinematicHand, as_pose_batch, default_hand
from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.grasping.planners.common import GraspHypothesis, estimate_distance_field, stack_poses
from vhgrasp.grasping.quality import ContactModel, force_closure_batch, grasp_wrench_space

__all__ = ["BaselineConfig", "BaselineInputError", "baseline_scores", "score_with_baseline"]


class BaselineInputError(ValueError):
    """Unusable input to the baseline score; the message says what to pass instead."""


def _baseline_contact_model() -> ContactModel:
    return ContactModel(mu=PAD_OBJECT_FRICTION, num_edges=4)


@dataclass(frozen=True)
class BaselineConfig:
    """Args:
        model: the friction model of the score. Default: the pad-object friction of the
            friction table (friction.PAD_OBJECT_FRICTION = 1.0, as the ground truth's `HAND_CONTACT_MODEL`),
            4 cone edges (for speed, see the module docstring), 1 cm soft-finger patch.
        sdf_spacing: grid spacing of the estimate's signed distance [m] when a mesh is
            given. Default 2 mm (the closing hand's contact accuracy, as for ground truth).
        table_z: height of the table top, a collision for the open hand (the closing
            fingers slide along it: `vhgrasp.robot.hand`); None: no table. Default 0.
    """

    model: ContactModel = field(default_factory=_baseline_contact_model)
    sdf_spacing: float = 0.002
    table_z: float | None = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.model, ContactModel):
            raise BaselineInputError(f"model must be a quality.ContactModel, got {type(self.model).__name__}")
        if not (np.isfinite(self.sdf_spacing) and self.sdf_spacing > 0):
            raise BaselineInputError(f"sdf_spacing must be a positive length [m], got {self.sdf_spacing}")
        if self.table_z is not None and not np.isfinite(self.table_z):
            raise BaselineInputError(f"table_z must be a finite height [m] or None, got {self.table_z}")


def _poses_and_preshapes(grasps) -> tuple[np.ndarray, list[str]]:
    """(N, 4, 4) validated poses and N preshape names from hypotheses or poses."""
    if isinstance(grasps, np.ndarray) and grasps.dtype != object:
        if grasps.shape[-2:] != (4, 4) or grasps.ndim not in (2, 3):
            raise BaselineInputError(f"poses must have shape (N, 4, 4) or (4, 4), got {grasps.shape}")
        # InvalidPoseError (a ValueError) says why a matrix is not a rigid transform.
        poses, _ = as_pose_batch(grasps)
        return poses, ["power"] * len(poses)
    grasps = list(grasps)
    for index, hypothesis in enumerate(grasps):
        if not isinstance(hypothesis, GraspHypothesis):
            raise BaselineInputError(f"grasp {index} is a {type(hypothesis).__name__}; pass GraspHypothesis "
                                     "objects or an (N, 4, 4) array of poses")
    # Poses may have been edited since construction: validate again.
    poses, _ = as_pose_batch(stack_poses(grasps))
    return poses, [h.preshape for h in grasps]


def baseline_scores(grasps: Sequence[GraspHypothesis] | np.ndarray, estimate: trimesh.Trimesh | ObjectSdf,
                    config: BaselineConfig = BaselineConfig(), hand: KinematicHand | None = None) -> np.ndarray:
    """The baseline score (Ferrari-Canny epsilon on the estimate) of N grasps, (N,) >= 0.

    Args:
        grasps: `GraspHypothesis` list (each closed from its preshape) or (N, 4, 4) poses
            X_WG (power preshape), in the estimate's frame (the world).
        estimate: the estimated object surface (a watertight mesh, e.g.
            `Gpis.surface_mesh()`) or its `ObjectSdf`.
        config: friction model, grid spacing, table.
        hand: the kinematic hand (default `vhgrasp.robot.hand.default_hand()`).
    Returns:
        epsilon per grasp; 0 where the open hand collides or the contacts are not in
        force closure. An empty input gives an empty array.
    Raises:
        BaselineInputError / InvalidPoseError / PlannerInputError (all ValueError): a bad
        grasp, a pose that is not a rigid transform, an empty or open mesh.
    """
    poses, preshapes = _poses_and_preshapes(grasps)
    sdf = estimate_distance_field(estimate, config.sdf_spacing, BaselineInputError)
    hand = hand or default_hand()
    scores = np.zeros(len(poses))
    if len(poses) == 0:
        return scores
    reference = sdf.bounds.mean(axis=0)
    length = float(np.linalg.norm(sdf.bounds[1] - sdf.bounds[0]) / 2)
    for preshape in sorted(set(preshapes)):
        rows = np.flatnonzero(np.array(preshapes) == preshape)
        contact_sets = hand.close(poses[rows], sdf, preshape=preshape, table_z=config.table_z).contact_sets()
        closure = force_closure_batch(contact_sets, config.model)
        for row, contacts, closed in zip(rows, contact_sets, closure):
            if closed:  # only these need the hull; the others score 0
                scores[row] = grasp_wrench_space(contacts, config.model, reference, length).epsilon
    return scores


def score_with_baseline(hypotheses: Sequence[GraspHypothesis], estimate: trimesh.Trimesh | ObjectSdf,
                        config: BaselineConfig = BaselineConfig(),
                        hand: KinematicHand | None = None) -> list[GraspHypothesis]:
    """Set each hypothesis' `score` to its `baseline_scores` value; returns the same objects."""
    hypotheses = list(hypotheses)
    if isinstance(estimate, np.ndarray) or not all(isinstance(h, GraspHypothesis) for h in hypotheses):
        raise BaselineInputError("score_with_baseline takes GraspHypothesis objects and an estimated mesh "
                                 "or ObjectSdf; for bare poses use baseline_scores")
    for hypothesis, score in zip(hypotheses, baseline_scores(hypotheses, estimate, config, hand)):
        hypothesis.score = float(score)
    return hypotheses
