"""The Fig. 7-style PNG of a pipeline run: what it knew (`systems.layers.RunKnowledge`) and the
ground truth of its best hypotheses on the true object where it lay when S7 selected.

Ground truth is the evaluation's: `ground_truth.grasp_quality_labels` on the true mesh's distance field
under `EvaluationConfig().ground_truth` (100 pose perturbations), success when P_G >= 0.8. The
perturbations come from a fixed seed, so one run gives one figure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vhgrasp.evaluation.figures import (DEFAULT_TOP, GraspFigure, drawn_hypotheses, grasp_figure,
                                        planning_estimate, selected_index)

GROUND_TRUTH_SEED = 7
# What S7 ranks by, per scorer (`RunKnowledge.hypothesis_scores`).
SCORE_NAMES = {"baseline": "baseline score", "dnn": "network P_G", "dnn+check": "network P_G x estimate-check P_G"}


@dataclass(frozen=True)
class RunFigure:
    """What `write_run_figure` wrote: the figure, and the ground truth of its drawn hypotheses."""

    figure: GraspFigure
    truth_quality: np.ndarray | None  # (D,) ground-truth P_G of figure.drawn; None without the truth
    success: np.ndarray | None  # (D,) truth_quality >= the success threshold

    @property
    def path(self) -> Path:
        return self.figure.path


def ground_truth_of(poses: np.ndarray, truth_mesh, seed: int = GROUND_TRUTH_SEED) -> tuple[np.ndarray, np.ndarray]:
    """(P_G (D,), success (D,)) of grasps `poses` (D, 4, 4) on the true mesh (world frame)."""
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.grasping.sdf import ObjectSdf

    config = EvaluationConfig()
    if not len(poses):
        return np.zeros(0), np.zeros(0, bool)
    p_g = grasp_quality_labels(np.asarray(poses, float), ObjectSdf.from_mesh(truth_mesh), np.random.default_rng(seed),
                               uncertainty=config.ground_truth)
    return p_g, p_g >= config.success_threshold


def write_run_figure(result, path, top: int = DEFAULT_TOP, object_name: str = "") -> RunFigure:
    """The run's figure at `path` (PNG): the estimate by posterior std, the camera's points, the
    touches, the best `top` hypotheses by score and the selected grasp; each drawn hypothesis
    marked by its ground truth where `result.truth_at_selection` is known.

    Args:
        result: a `systems.pipeline.PipelineResult`.
        object_name: named in the title (the result does not carry its configuration).
    """
    knowledge = result.report.knowledge
    if not knowledge.estimates:
        raise ValueError("the run ended before it had an estimate (no object seen): nothing to draw")
    poses = np.zeros((0, 4, 4)) if knowledge.hypothesis_poses is None else np.asarray(knowledge.hypothesis_poses, float)
    scores = np.zeros(0) if knowledge.hypothesis_scores is None else np.asarray(knowledge.hypothesis_scores, float)
    selected = selected_index(poses, knowledge.selected_pose)
    # Only the drawn hypotheses get a ground truth (each costs 100 closures of the hand).
    drawn = drawn_hypotheses(scores, top, selected) if len(poses) else np.zeros(0, int)
    ranks = np.argsort(np.argsort(-scores, kind="stable"), kind="stable") + 1
    truth_quality = success = None
    if result.truth_at_selection is not None and len(drawn):
        truth_quality, success = ground_truth_of(poses[drawn], result.truth_at_selection)

    touches = len(knowledge.touch_lines)
    contacts = 0 if knowledge.contacts is None else len(knowledge.contacts)
    scorer = knowledge.score_name or "score"
    title = (f"{object_name + ': ' if object_name else ''}{touches} touch{'es' if touches != 1 else ''} "
             f"({contacts} felt), scorer {scorer}; {result.outcome}")
    if success is not None:
        from vhgrasp.grasping.success import SUCCESS_THRESHOLD

        title += f"\nground truth (P_G >= {SUCCESS_THRESHOLD:g}) of the best {min(top, len(poses))}: {int(success[:top].sum())} succeed"
    figure = grasp_figure(path, planning_estimate(knowledge), points=knowledge.surface_points,
                          normals=knowledge.surface_normals, touch_lines=knowledge.touch_lines,
                          contacts=knowledge.contacts, poses=poses[drawn], scores=scores[drawn],
                          success=success, selected=None if selected is None else int(np.flatnonzero(drawn == selected)[0]),
                          top=top, title=title, score_name=SCORE_NAMES.get(scorer, scorer), ranks=ranks[drawn], hypothesis_count=len(poses))
    return RunFigure(figure=figure, truth_quality=truth_quality, success=success)
