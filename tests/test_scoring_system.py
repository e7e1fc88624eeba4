"""S6 + S7 LeafSystem: the DNN and the baseline select the maximum; an empty list gives None."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from vhgrasp.learning.scorer import CheckpointNotFoundError

from systems.scoring import ScoringSystem

from scoring_inputs import hypotheses_above, sphere_gpis, tiny_checkpoint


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
    from vhgrasp.learning.scorer import DnnScorer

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


def test_empty_list_with_the_dnn_and_bad_input(tmp_path):
    path = tiny_checkpoint(tmp_path / "tiny.pt")
    scored, selected = evaluate_system(ScoringSystem("dnn", checkpoint=path, device="cpu"), sphere_gpis(), [])
    assert scored == [] and selected is None
    with pytest.raises(CheckpointNotFoundError, match="vhgrasp train"):
        ScoringSystem("dnn", checkpoint=tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="scorer must be"):
        ScoringSystem("random")
    system = ScoringSystem("baseline")
    context = system.CreateDefaultContext()
    system.GetInputPort("gpis").FixValue(context, sphere_gpis())
    system.GetInputPort("hypotheses").FixValue(context, [np.eye(4)])
    with pytest.raises(TypeError, match="GraspHypothesis"):
        system.GetOutputPort("selected_grasp").Eval(context)


def test_a_scorers_failure_is_raised_by_the_system(tmp_path, monkeypatch):
    """The decision keeps a scorer's failure; in the Diagram it is the error of the outputs (the
    pipeline's sequencer fails the run with it)."""
    from vhgrasp.learning.scorer import DnnScorer

    def no_features(self, gpis, X_WG):
        raise ValueError("no features on this estimate")

    system = ScoringSystem("dnn", checkpoint=tiny_checkpoint(tmp_path / "tiny.pt"), device="cpu")
    monkeypatch.setattr(DnnScorer, "score_poses", no_features)
    context = system.CreateDefaultContext()
    system.GetInputPort("gpis").FixValue(context, sphere_gpis())
    system.GetInputPort("hypotheses").FixValue(context, hypotheses_above())
    with pytest.raises(ValueError, match="^no features on this estimate$"):
        system.GetOutputPort("scored_hypotheses").Eval(context)


def test_dnn_check_orders_the_networks_best_by_their_p_g_on_the_estimate(tmp_path):
    """ "dnn+check": metadata p_g stays the network's; the selection value of the best
    `top_k` is p_g x estimate_p_g (closed on the estimate mesh), the others rank behind them;
    without the estimate_mesh input it says what to connect."""
    from vhgrasp.learning.scorer import DnnScorer
    from vhgrasp.grasping.selection import EstimateCheck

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
    from vhgrasp.grasping.selection import EstimateCheck

    path = tiny_checkpoint(tmp_path / "tiny.pt")
    gpis = sphere_gpis()
    mesh = gpis.surface_mesh(32)
    hypotheses = hypotheses_above()

    def outputs(eligible=None):
        system = ScoringSystem("dnn+check", checkpoint=path, device="cpu", check=EstimateCheck(top_k=2),
                               eligible=eligible)
        context = system.CreateDefaultContext()
        for name, value in (("gpis", gpis), ("hypotheses", hypotheses), ("estimate_mesh", mesh)):
            system.GetInputPort(name).FixValue(context, value)
        return (system.GetOutputPort("scored_hypotheses").Eval(context),
                system.GetOutputPort("selected_grasp").Eval(context))

    scored, _ = outputs()
    p_g = np.array([h.metadata["p_g"] for h in scored])
    first, second, third = np.argsort(-p_g)[:3]
    refused = hypotheses[first].X_WG
    scored, selected = outputs(eligible=lambda X: not np.allclose(X, refused))
    checked = {i for i, h in enumerate(scored) if np.isfinite(h.metadata["estimate_p_g"])}
    assert checked == {second, third}
    assert selected.grasp is not scored[first]


def test_s7_takes_the_best_grasp_the_arm_can_execute_among_the_best_examined():
    """S7 (one place of the Diagram: the scoring system) walks the selection values best first,
    passes over what S5's lazy reachability rejects without counting it, asks `eligible` (the
    pipeline: the controller's motion planning) about at most `max_examined`, and takes the
    first it accepts."""
    gpis = sphere_gpis()
    hypotheses = hypotheses_above(scores=[0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    poses = [h.X_WG for h in hypotheses]

    def index_of(X):
        return next(i for i, P in enumerate(poses) if np.array_equal(P, X))

    asked = []

    def executable(X):
        asked.append(index_of(X))
        return index_of(X) in (3, 5)

    def admissible(X):
        return index_of(X) != 1

    def selection(**limits):
        system = ScoringSystem("baseline", eligible=executable, admissible=admissible, **limits)
        context = system.CreateDefaultContext()
        system.GetInputPort("gpis").FixValue(context, gpis)
        system.GetInputPort("hypotheses").FixValue(context, hypotheses)
        return system.GetOutputPort("scored_hypotheses").Eval(context), \
            system.GetOutputPort("selected_grasp").Eval(context)

    scored, selected = selection()
    assert selected.grasp is scored[3] and selected.examined == 3 and asked == [0, 2, 3]
    asked.clear()
    _, selected = selection(max_examined=2)
    assert selected.grasp is None and selected.examined == 2 and asked == [0, 2]  # 3 is beyond the two examined
