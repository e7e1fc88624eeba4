"""S6 + S7 LeafSystem: the DNN and the baseline select the maximum; an empty list gives None."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.systems.framework import DiagramBuilder

from vhgrasp.features import FeatureConfig
from vhgrasp.gpis import Gpis
from vhgrasp.planners import GraspHypothesis
from vhgrasp.scorer import CheckpointNotFoundError, GraspScorer, ScorerConfig, save_checkpoint

from systems.scoring import ScoringSystem, Selection, score_and_select

TINY_FEATURES = FeatureConfig(grid_size=16, cache_spacing=0.02, cache_margin=0.12, cache_far_factor=2)


def sphere_gpis(centre=(0.66, -0.2, 0.04), radius=0.04, count=80, seed=0) -> Gpis:
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(count, 3))
    directions[:, 2] = np.abs(directions[:, 2])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return Gpis.fit(np.asarray(centre) + radius * directions, directions)


def tiny_checkpoint(path, seed=0):
    torch.manual_seed(seed)
    model = GraspScorer(ScorerConfig.for_features(TINY_FEATURES))
    return save_checkpoint(path, model, TINY_FEATURES, extra={"note": "random weights for tests"})


def hypotheses_above(centre=(0.66, -0.2, 0.04), count=6, scores=None):
    out = []
    for i in range(count):
        X = np.eye(4)
        X[:3, :3] = np.diag([1.0, -1.0, -1.0])
        X[:3, 3] = np.asarray(centre) + [0.01 * i - 0.025, 0.0, 0.06 + 0.005 * i]
        out.append(GraspHypothesis(X, planner="surface", score=None if scores is None else scores[i]))
    return out


def evaluate_system(system, gpis, hypotheses):
    builder = DiagramBuilder()
    builder.AddSystem(system)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    system_context = system.GetMyContextFromRoot(context)
    system.GetInputPort("gpis").FixValue(system_context, gpis)
    system.GetInputPort("hypotheses").FixValue(system_context, hypotheses)
    scored = system.GetOutputPort("scored_hypotheses").Eval(system_context)
    selection = system.GetOutputPort("selected_grasp").Eval(system_context)
    assert selection.examined == (0 if selection.grasp is None else 1)  # nothing refused: the first is taken
    return scored, selection.grasp


def test_dnn_scoring_system_selects_the_highest_p_g(tmp_path):
    path = tiny_checkpoint(tmp_path / "tiny.pt")
    system = ScoringSystem("dnn", checkpoint=path, device="cpu")
    gpis = sphere_gpis()
    hypotheses = hypotheses_above()
    scored, selected = evaluate_system(system, gpis, hypotheses)
    values = np.array([h.metadata["p_g"] for h in scored])
    assert len(scored) == len(hypotheses) and np.all((values >= 0) & (values <= 1))
    assert len(set(np.round(values, 6))) > 1  # distinct poses, distinct P_G
    assert selected is scored[int(np.argmax(values))]
    # The values are the network's, computed independently here.
    from vhgrasp.scorer import DnnScorer

    direct = DnnScorer(path, device="cpu").score_hypotheses(gpis, hypotheses)
    np.testing.assert_allclose(values, direct, atol=1e-6)
    assert all("p_g" not in h.metadata for h in hypotheses)  # inputs untouched


def test_baseline_scoring_selects_the_highest_score_and_empty_gives_none():
    gpis = sphere_gpis()
    hypotheses = hypotheses_above(scores=[0.1, 0.5, None, 0.7, 0.2, 0.7])
    scored, selected = evaluate_system(ScoringSystem("baseline"), gpis, hypotheses)
    assert selected is scored[3]  # the first of the tied maxima; None ranks last
    assert scored[2].metadata["p_g"] == -np.inf
    scored, selected = evaluate_system(ScoringSystem("baseline"), gpis, [])
    assert scored == [] and selected is None
    assert score_and_select(gpis, [], "baseline") == ([], Selection(None, 0))


def test_empty_list_with_the_dnn_and_bad_input(tmp_path):
    path = tiny_checkpoint(tmp_path / "tiny.pt")
    scored, selected = evaluate_system(ScoringSystem("dnn", checkpoint=path, device="cpu"), sphere_gpis(), [])
    assert scored == [] and selected is None
    with pytest.raises(CheckpointNotFoundError, match="vhgrasp train"):
        ScoringSystem("dnn", checkpoint=tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="scorer must be"):
        ScoringSystem("random")
    with pytest.raises(TypeError, match="GraspHypothesis"):
        score_and_select(sphere_gpis(), [np.eye(4)], "baseline")


def test_dnn_check_orders_the_networks_best_by_their_p_g_on_the_estimate(tmp_path):
    """ "dnn+check": metadata p_g stays the network's; the selection value of the best
    `top_k` is p_g x estimate_p_g (closed on the estimate mesh), the others rank behind them;
    without the estimate_mesh input it says what to connect."""
    from vhgrasp.scorer import DnnScorer
    from vhgrasp.selection import EstimateCheck

    path = tiny_checkpoint(tmp_path / "tiny.pt")
    gpis = sphere_gpis()
    mesh = gpis.surface_mesh(32)
    hypotheses = hypotheses_above()
    system = ScoringSystem("dnn+check", checkpoint=path, device="cpu", check=EstimateCheck(top_k=3))
    builder = DiagramBuilder()
    builder.AddSystem(system)
    context = system.GetMyContextFromRoot(builder.Build().CreateDefaultContext())
    system.GetInputPort("gpis").FixValue(context, gpis)
    system.GetInputPort("hypotheses").FixValue(context, hypotheses)
    with pytest.raises(ValueError, match="estimate_mesh"):
        system.GetOutputPort("selected_grasp").Eval(context)
    system.GetInputPort("estimate_mesh").FixValue(context, mesh)
    scored = system.GetOutputPort("scored_hypotheses").Eval(context)
    selected = system.GetOutputPort("selected_grasp").Eval(context).grasp
    p_g = np.array([h.metadata["p_g"] for h in scored])
    np.testing.assert_allclose(p_g, DnnScorer(path, device="cpu").score_hypotheses(gpis, hypotheses), atol=1e-6)
    on_estimate = np.array([h.metadata["estimate_p_g"] for h in scored])
    checked = np.isfinite(on_estimate)
    assert set(np.flatnonzero(checked)) == set(np.argsort(-p_g)[:3])
    values = np.array([h.metadata["selection_value"] for h in scored])
    np.testing.assert_allclose(values[checked], p_g[checked] * on_estimate[checked])
    assert values[~checked].max() < values[checked].min()
    assert selected is scored[int(np.argmax(values))]


def test_dnn_check_compares_only_the_eligible_grasps(tmp_path):
    """With `eligible` (the pipeline passes the controller's can_execute) the check skips the
    grasps S7 could not choose and takes the next best by network P_G instead."""
    from vhgrasp.selection import EstimateCheck

    path = tiny_checkpoint(tmp_path / "tiny.pt")
    gpis = sphere_gpis()
    mesh = gpis.surface_mesh(32)
    hypotheses = hypotheses_above()
    scored, _ = score_and_select(gpis, hypotheses, "dnn+check", dnn_scorer(path), mesh, EstimateCheck(top_k=2))
    p_g = np.array([h.metadata["p_g"] for h in scored])
    first, second, third = np.argsort(-p_g)[:3]
    refused = hypotheses[first].X_WG
    scored, selected = score_and_select(gpis, hypotheses, "dnn+check", dnn_scorer(path), mesh,
                                        EstimateCheck(top_k=2),
                                        eligible=lambda X: not np.allclose(X, refused))
    checked = {i for i, h in enumerate(scored) if np.isfinite(h.metadata["estimate_p_g"])}
    assert checked == {second, third}
    assert selected.grasp is not scored[first]


def test_s7_takes_the_best_grasp_the_arm_can_execute_among_the_best_examined():
    """S7 (one place: the scoring system) walks the selection values best first, passes over
    what S5's lazy reachability rejects without counting it, asks `eligible` (the pipeline: the
    controller's motion planning) about at most `max_examined`, and takes the first it accepts."""
    gpis = sphere_gpis()
    scores = [0.9, 0.8, 0.7, 0.6, 0.5, 0.4]
    hypotheses = hypotheses_above(scores=scores)
    poses = [h.X_WG for h in hypotheses]

    def index_of(X):
        return next(i for i, P in enumerate(poses) if np.array_equal(P, X))

    asked = []

    def executable(X):
        asked.append(index_of(X))
        return index_of(X) in (3, 5)

    def admissible(X):
        return index_of(X) != 1

    scored, selection = score_and_select(gpis, hypotheses, "baseline", eligible=executable, admissible=admissible)
    assert selection.grasp is scored[3] and selection.examined == 3 and asked == [0, 2, 3]
    asked.clear()
    _, selection = score_and_select(gpis, hypotheses, "baseline", eligible=executable, max_examined=2,
                                    admissible=admissible)
    assert selection == Selection(None, 2) and asked == [0, 2]  # 3 is executable but beyond the two examined
    # The system's port gives the same choice.
    system = ScoringSystem("baseline", eligible=executable, admissible=admissible)
    context = system.CreateDefaultContext()
    system.GetInputPort("gpis").FixValue(context, gpis)
    system.GetInputPort("hypotheses").FixValue(context, hypotheses)
    scored = system.GetOutputPort("scored_hypotheses").Eval(context)
    assert system.GetOutputPort("selected_grasp").Eval(context).grasp is scored[3]


def dnn_scorer(path):
    from vhgrasp.scorer import DnnScorer

    return DnnScorer(path, device="cpu")
