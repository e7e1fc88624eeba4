"""S7: which of the scored hypotheses to execute.

The paper executes the hypothesis of the highest score (`select_best`, with the arm's
reachability checked lazily in score order). With a learned score that rule suffers from
the winner's curse: of some hundred hypotheses whose scores carry the network's error, the
highest is most often one whose score is too high. Measured here (`models/scorer/MODEL_CARD.md`),
the network's failures are near misses: a grasp of true P_G 0.6-0.75 picked over a better
one ranked 2nd to 5th.

`EstimateCheck` is a second, independent opinion on the few best: each of the best `top_k`
by score that the arm can reach is closed on the ESTIMATED surface (the GPIS 0-level mesh) under the ground
truth's pose perturbations (`ground_truth.grasp_quality_details`, the function that labels the
training data, applied to the estimate instead of the true mesh). Its share in force
closure, P_G on the estimate, multiplies the score: a grasp the network likes but whose
contacts slip off an edge or whose open hand grazes the estimate under a few millimetres
of error falls behind one that is robust on what was seen. The rest keep their score
order behind the checked ones. `checked_selection_values` gives the values that
`select_best` turns into this order; the paper's rule is `select_best` on the scores.

Cost: `top_k` x `perturbations` closings (5 x 50: 0.35 s, benchmarks/bench_selection.py) and the estimate's distance grid,
which the baseline score builds anyway (`planners.object_distance_field`, cached per mesh).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from vhgrasp.config import check_ranges, counted

__all__ = ["EstimateCheck", "GraspExclusion", "SelectionInputError", "estimate_p_g", "checked_selection_values",
           "grasp_contact_targets", "score_order", "select_best"]


class SelectionInputError(ValueError):
    """Unusable input to S7; the message says what to pass instead."""


def select_best(scores: np.ndarray, reachable: Callable[[int], bool] | None = None,
                top_k: int | None = None, admissible: Callable[[int], bool] | None = None) -> tuple[int | None, int]:
    """Index of the highest score that is reachable (S7), and how many were checked.

    Candidates are tried in descending score order (ties: lower index first); at most
    `top_k` are checked (None: all). `admissible` is S5's reachability asked lazily
    (`filtering.ik_reachability`, mode "lazy"): a candidate it rejects is passed over
    without being checked or counted, as if S5 had removed it. Returns (None, checked)
    when none qualifies.
    """
    checked = 0
    for index in admissible_order(scores, admissible, top_k):
        checked += 1
        if reachable is None or reachable(index):
            return index, checked
    return None, checked


def score_order(scores: np.ndarray) -> np.ndarray:
    """Indices by descending score, ties to the lower index, NaN last: S7's order."""
    scores = np.asarray(scores, float)
    return np.lexsort((np.arange(scores.size), -np.nan_to_num(scores, nan=-np.inf)))


def admissible_order(scores: np.ndarray, admissible: Callable[[int], bool] | None = None,
                     limit: int | None = None):
    """The indices in S7's order (`score_order`) that `admissible` accepts (None: all), at most
    `limit` (None: all), yielded lazily: `admissible` is asked about a candidate only when
    the caller wants the next one."""
    taken = 0
    for index in score_order(scores):
        if limit is not None and taken >= limit:
            return
        if admissible is None or admissible(int(index)):
            taken += 1
            yield int(index)


@dataclass(frozen=True)
class GraspExclusion:
    """The neighbourhood of grasps that failed, which S7 of a second attempt passes over.

    A grasp is excluded when its centre lies within `distance` (m) of a failed grasp's and its
    approach within `angle_deg` of that grasp's approach: the same grasp again, to within what
    the estimate's refit and the planners' sampling move it, would fail as it did. A grasp
    from another side, or at another place on the object, stays eligible.
    """

    distance: float = 0.03
    angle_deg: float = 30.0

    def excludes(self, X_WG, failed) -> bool:
        """Whether the grasp X_WG (4 x 4) is near one of the `failed` grasps ((K, 4, 4) or a list)."""
        failed = np.asarray(failed, float).reshape(-1, 4, 4)
        if not len(failed):
            return False
        X_WG = np.asarray(X_WG, float)
        near = np.linalg.norm(failed[:, :3, 3] - X_WG[:3, 3], axis=1) <= self.distance
        aligned = failed[:, :3, 2] @ X_WG[:3, 2] >= np.cos(np.radians(self.angle_deg))
        return bool(np.any(near & aligned))


@dataclass(frozen=True)
class EstimateCheck:
    """Args:
        top_k: how many of the best-scored hypotheses are checked on the estimate.
        perturbations: perturbed poses per checked grasp (the ground truth's std 5 mm and
            2.5 degrees, `success.PoseUncertainty`).
        sdf_spacing: grid spacing of the estimate's signed distance [m] (the baseline's, so
            both share one cached grid).
        table_z: the table top, a collision for the open hand (the closing fingers slide
            along it: `vhgrasp.robot.hand`); None: none.
        seed: the perturbations' seed (the same hypotheses get the same check).
    """

    top_k: int = counted(5, 1, 100)  # each checked grasp costs its perturbed closings
    perturbations: int = counted(50, 1, 10_000)
    sdf_spacing: float = 0.002
    table_z: float | None = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        check_ranges(self, SelectionInputError)
        if int(self.top_k) != self.top_k or self.top_k < 1:
            raise SelectionInputError(f"top_k must be an integer >= 1, got {self.top_k}")
        if int(self.perturbations) != self.perturbations or self.perturbations < 1:
            raise SelectionInputError(f"perturbations must be an integer >= 1, got {self.perturbations}")
        if not (np.isfinite(self.sdf_spacing) and self.sdf_spacing > 0):
            raise SelectionInputError(f"sdf_spacing must be a positive length [m], got {self.sdf_spacing}")


def estimate_p_g(X_WG: np.ndarray, estimate, check: EstimateCheck = EstimateCheck()
                 ) -> tuple[np.ndarray, np.ndarray]:
    """P_G on the estimate and the free share of the open hand, (N,) each, of (N, 4, 4) poses.

    `estimate` is the GPIS 0-level mesh (a watertight trimesh) or its `hand.ObjectSdf`.
    """
    from vhgrasp.grasping.ground_truth import grasp_quality_details
    from vhgrasp.grasping.planners.common import estimate_distance_field
    from vhgrasp.grasping.success import PoseUncertainty

    sdf = estimate_distance_field(estimate, check.sdf_spacing, SelectionInputError)
    X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
    rng = np.random.default_rng([int(check.seed), 7])
    return grasp_quality_details(X_WG, sdf, rng, PoseUncertainty(num_perturbations=int(check.perturbations)),
                                 table_z=check.table_z)


def grasp_contact_targets(X_WG: np.ndarray, scores: np.ndarray, estimate, top_k: int = 5,
                          sdf_spacing: float = 0.002, table_z: float | None = 0.0) -> np.ndarray:
    """Where the fingers of the `top_k` best-scored grasps meet the estimate: (T, 3) contact
    points of the kinematic hand closed at each on the GPIS 0-level mesh `estimate` (or its
    ObjectSdf). What S2's rule "grasp_contacts" aims its touches at: the estimate there decides
    whether those grasps hold. Grasps whose open hand cuts the estimate give none."""
    from vhgrasp.grasping.planners.common import estimate_distance_field
    from vhgrasp.robot.hand import default_hand

    X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
    if not len(X_WG):
        return np.zeros((0, 3))
    best = score_order(scores)[:int(top_k)]
    closed = default_hand().close(X_WG[best], estimate_distance_field(estimate, sdf_spacing, SelectionInputError),
                                  table_z=table_z)
    points = [np.asarray(c.points, float).reshape(-1, 3) for c in closed.contacts]
    return np.concatenate(points) if points else np.zeros((0, 3))


def checked_selection_values(scores: np.ndarray, X_WG: np.ndarray, estimate,
                             check: EstimateCheck = EstimateCheck(),
                             eligible: Callable[[int], bool] | None = None,
                             max_examined: int | None = None,
                             admissible: Callable[[int], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Selection values for `select_best` and the estimate's P_G of the checked hypotheses.

    Args:
        scores: (N,) predicted P_G in [0, 1] (the network's).
        X_WG: (N, 4, 4) the hypotheses' poses, in the estimate's frame.
        estimate: the GPIS 0-level mesh or its ObjectSdf.
        check: how many to check and how.
        eligible: which hypotheses may be checked (e.g. the arm's lazy IK); the best
            `check.top_k` eligible ones by score are checked. None: all are eligible (the
            hypotheses already passed S5's reachability).
        max_examined: ask `eligible` about at most this many, best first (None: all).
        admissible: S5's lazy reachability (as in `select_best`): hypotheses it rejects are
            passed over without being examined or counted.
    Returns:
        values (N,): score x P_G on the estimate for the checked hypotheses; every other
        hypothesis keeps its score order, below all checked ones (score - 2);
        estimate (N,): P_G on the estimate of the checked hypotheses, NaN for the others.
    """
    scores = np.asarray(scores, float).reshape(-1)
    X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
    if len(scores) != len(X_WG):
        raise SelectionInputError(f"{len(scores)} scores for {len(X_WG)} poses: pass one score per hypothesis")
    if not np.all(np.isfinite(scores)) or scores.min(initial=0.0) < 0 or scores.max(initial=0.0) > 1:
        raise SelectionInputError("the estimate check multiplies probabilities: scores must be finite and in "
                                  "[0, 1] (the network's P_G), not a raw score such as the baseline's epsilon")
    values = scores - 2.0
    on_estimate = np.full(len(scores), np.nan)
    chosen = []
    for index in admissible_order(scores, admissible, max_examined):
        if eligible is None or eligible(index):
            chosen.append(index)
            if len(chosen) == check.top_k:
                break
    if chosen:
        p_g, _ = estimate_p_g(X_WG[chosen], estimate, check)
        on_estimate[chosen] = p_g
        values[chosen] = scores[chosen] * p_g
    return values, on_estimate
