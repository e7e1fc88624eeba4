"""vhgrasp/grasping/decision.py: S4 + S5 on a GPIS, and S6 + S7 of several scorers sharing what they can
(the network's scores, the IK answers), with the reasons of what was refused."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from vhgrasp.grasping.baseline import baseline_scores
from vhgrasp.grasping.decision import (
    ESTIMATE_KEY, SCORE_KEY, SELECTION_KEY, GraspDecision, PlannedGrasps, PlanningConfig, Selection,
    baseline_scores_or_failure, plan_grasps_on,
)
from vhgrasp.grasping.filtering import FilterConfig, FilterReport, plan_and_filter
from vhgrasp.grasping.planners import SurfacePlannerConfig, stack_poses
from vhgrasp.grasping.selection import EstimateCheck, score_order, select_best

from scoring_inputs import hypotheses_above, sphere_gpis

SMALL_PLANNING = PlanningConfig(surface=SurfacePlannerConfig(num_points=16, num_rolls=2),
                                filter=FilterConfig(reachability="none"), mesh_resolution=24)


class CountingNetwork:
    """A stand-in for `DnnScorer`: P_G by the pose's height (the lowest best), each call counted."""

    def __init__(self):
        self.calls = 0

    def score_poses(self, gpis, X_WG):
        self.calls += 1
        heights = np.asarray(X_WG)[:, 2, 3]
        return 1.0 - (heights - heights.min()) / (np.ptp(heights) + 0.1)


class FailingNetwork:
    def score_poses(self, gpis, X_WG):
        raise ValueError("no features on this estimate")


def pose_index(hypotheses):
    """X_WG -> the index of the hypothesis with that pose (the poses are distinct)."""
    poses = stack_poses(hypotheses)
    return lambda X: int(np.flatnonzero(np.all(np.isclose(poses, X).reshape(len(poses), -1), axis=1))[0])


@pytest.fixture(scope="module")
def gpis():
    return sphere_gpis()


def test_plan_grasps_on_is_the_planners_and_the_filter_on_the_gpis_mesh_with_the_baseline(gpis):
    planned = plan_grasps_on(gpis, SMALL_PLANNING)
    mesh = gpis.surface_mesh(SMALL_PLANNING.mesh_resolution)
    kept, report = plan_and_filter(mesh, SMALL_PLANNING.filter, SMALL_PLANNING.surface, SMALL_PLANNING.skeleton,
                                   seed=SMALL_PLANNING.seed)
    assert len(planned.hypotheses) == len(kept) > 3 and planned.report == report and report.removed_table > 0
    np.testing.assert_array_equal(planned.poses, stack_poses(kept))
    np.testing.assert_array_equal(planned.mesh.vertices, mesh.vertices)
    # The baseline is written into the hypotheses: the baseline scorer's values.
    expected = baseline_scores(kept, mesh, SMALL_PLANNING.baseline)
    np.testing.assert_array_equal([h.score for h in planned.hypotheses], expected)
    np.testing.assert_array_equal(GraspDecision(planned).decide("baseline").scores, expected)
    # Without it the scores stay None, and the baseline scored on its own gives the same values.
    unscored = plan_grasps_on(gpis, PlanningConfig(**{**SMALL_PLANNING.__dict__, "baseline": None}), mesh=mesh)
    assert all(h.score is None for h in unscored.hypotheses)
    np.testing.assert_array_equal(baseline_scores_or_failure(unscored), expected)
    # The evaluation caches it.
    again = pickle.loads(pickle.dumps(unscored))
    np.testing.assert_array_equal(again.poses, unscored.poses)
    assert again.report == unscored.report


def test_plan_grasps_on_refuses_what_is_not_a_gpis():
    with pytest.raises(TypeError, match="Gpis"):
        plan_grasps_on(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="mesh_resolution"):
        PlanningConfig(mesh_resolution=2)


def test_dnn_and_dnn_check_share_one_call_of_the_network(gpis):
    """The two differ in S7 alone: the same scores, the network asked once; dnn takes the
    network's best, dnn+check orders its best `top_k` by P_G x P_G on the estimate."""
    hypotheses = hypotheses_above()
    network = CountingNetwork()
    planned = PlannedGrasps(gpis.surface_mesh(32), hypotheses)
    decision = GraspDecision(planned, gpis, dnn=network, check=EstimateCheck(top_k=2, perturbations=10))
    dnn, checked = decision.decide("dnn"), decision.decide("dnn+check")
    assert network.calls == 1
    np.testing.assert_array_equal(dnn.scores, checked.scores)
    np.testing.assert_array_equal(dnn.scores, CountingNetwork().score_poses(gpis, stack_poses(hypotheses)))
    assert dnn.selected == int(np.argmax(dnn.scores)) == 0
    np.testing.assert_array_equal(dnn.selection_values, dnn.scores)
    assert np.isnan(dnn.estimate_p_g).all()
    on_estimate = np.isfinite(checked.estimate_p_g)
    assert set(np.flatnonzero(on_estimate)) == {0, 1}  # the network's best two
    np.testing.assert_allclose(checked.selection_values[on_estimate],
                               checked.scores[on_estimate] * checked.estimate_p_g[on_estimate])
    assert checked.selected == int(np.argmax(checked.selection_values))
    assert checked.selection_values[~on_estimate].max() < checked.selection_values[on_estimate].min()


def test_the_scorers_share_the_ik_answers_and_each_records_the_questions_it_asked():
    """Each grasp's eligibility (the evaluation's IK) is asked once, whichever scorer asks
    first; each decision lists the questions of its own S7, in the order it asked them."""
    hypotheses = hypotheses_above(scores=[0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    index_of = pose_index(hypotheses)
    asked = []

    def reachable(X):
        asked.append(index_of(X))
        return index_of(X) in (2, 4)

    oracle = [0.1, 0.95, 0.3, 0.9, 0.85, 0.0]  # its order: 1 (the baseline asked it too), 3, 4, ...
    decision = GraspDecision(PlannedGrasps(None, hypotheses), scores={"oracle": oracle}, eligible=reachable,
                             max_examined=4, eligible_means="reachable")
    by_baseline, by_oracle = decision.decide("baseline"), decision.decide("oracle")
    assert (by_baseline.selected, by_baseline.examined) == (2, 3)
    assert by_baseline.eligible_answers == ((0, False), (1, False), (2, True))
    assert (by_oracle.selected, by_oracle.examined) == (4, 3)
    assert by_oracle.eligible_answers == ((1, False), (3, False), (4, True))
    assert asked == [0, 1, 2, 3, 4]  # every pose once, across both scorers
    assert by_baseline.refused == (0, 1) and by_oracle.refused == (1, 3)
    # Asked again, the same decision, and the predicate is not asked again.
    assert decision.decide("baseline").eligible_answers == by_baseline.eligible_answers and len(asked) == 5


def test_the_selection_is_select_best_on_the_scores():
    """On known scores (ties among them), eligibility, S5's lazy reachability and a limit, the
    decision selects what `select_best` selects, and ranks the hypotheses in its order."""
    rng = np.random.default_rng(5)
    for _ in range(60):
        count = int(rng.integers(1, 16))
        scores = np.round(rng.uniform(size=count), 1)
        eligible = rng.uniform(size=count) < 0.4
        admissible = rng.uniform(size=count) < 0.7
        limit = [None, 1, 3][int(rng.integers(3))]
        hypotheses = hypotheses_above(count=count)
        index_of = pose_index(hypotheses)
        decided = GraspDecision(PlannedGrasps(None, hypotheses), scores={"oracle": scores},
                                eligible=lambda X: bool(eligible[index_of(X)]), max_examined=limit,
                                admissible=lambda X: bool(admissible[index_of(X)])).decide("oracle")
        expected = select_best(scores, lambda i: bool(eligible[i]), limit, admissible=lambda i: bool(admissible[i]))
        assert (decided.selected, decided.examined) == expected
        np.testing.assert_array_equal(decided.ranked, score_order(scores))
        assert all(admissible[i] for i, _ in decided.eligible_answers)  # the inadmissible are never examined
        assert [i for i, _ in decided.admissible_answers] == [i for i in score_order(scores)
                                                              ][:len(decided.admissible_answers)]
        if decided.selected is not None:
            assert decided.grasp is hypotheses[decided.selected] and decided.reason == ""


def test_a_deeper_look_only_where_the_best_are_all_refused(gpis):
    """`deeper_examined`: where every one of the best `max_examined` is refused, S7 asks on down
    the list; where one of them is eligible the decision is the one without it, dnn+check's
    check included (it compares the same eligible grasps)."""
    count = 10
    hypotheses = hypotheses_above(count=count)
    index_of = pose_index(hypotheses)
    scores = np.linspace(0.95, 0.05, count)  # hypothesis i is the (i+1)-th best
    planned = PlannedGrasps(gpis.surface_mesh(32), hypotheses)
    check = EstimateCheck(top_k=2, perturbations=10)

    def decide(scorer, eligible_indices, deeper):
        return GraspDecision(planned, gpis, scores={"dnn": scores, "oracle": scores}, check=check,
                             eligible=lambda X: index_of(X) in eligible_indices, max_examined=3,
                             deeper_examined=deeper, eligible_means="reachable").decide(scorer)

    for scorer in ("oracle", "dnn", "dnn+check"):
        stopped = decide(scorer, {6, 8}, None)
        assert stopped.selected is None and stopped.examined == 3
        assert stopped.reason == "none of the best 3 candidates is reachable"
        deeper = decide(scorer, {6, 8}, 8)
        assert deeper.selected == 6 and deeper.refused[:6] == (0, 1, 2, 3, 4, 5)
        if scorer == "dnn+check":  # the check looks for its two eligible down to the 8th best
            assert set(np.flatnonzero(np.isfinite(deeper.estimate_p_g))) == {6} and deeper.refused[6:] == (7,)
        assert decide(scorer, {6, 8}, 5).selected is None  # not deep enough: none within the best 5
        for eligible in ({1, 6}, {2}):
            plain, looked = decide(scorer, eligible, None), decide(scorer, eligible, 8)
            assert plain.selected == looked.selected == min(eligible) and plain.examined == looked.examined
            np.testing.assert_array_equal(plain.selection_values, looked.selection_values)


def test_the_reasons_of_what_was_refused():
    report = FilterReport(total=10, removed_table=4, kept=6)
    hypotheses = hypotheses_above()
    failing = "BaselineInputError: the estimate is not watertight"
    decision = GraspDecision(PlannedGrasps(None, hypotheses, report), scores={"baseline": failing,
                                                                            "oracle": np.linspace(0, 1, 6)},
                             eligible=lambda X: False, max_examined=2, eligible_means="reachable")
    failed = decision.decide("baseline")  # a scorer's failure: its own, not raised
    assert failed.selected is None and failed.grasp is None and failed.error is None
    assert failed.failure == failed.reason == failing and failed.filter_report is report
    refused = decision.decide("oracle")  # none of the examined is eligible
    assert refused.failure is None and refused.selected is None and refused.examined == 2
    assert refused.reason == "none of the best 2 candidates is reachable"
    assert refused.refused == (5, 4) and refused.filter_report is report
    # A network that fails on this scene fails its scorers alone; the error is kept for a
    # caller that raises it (the pipeline's scoring system).
    gpis = sphere_gpis()
    by_network = GraspDecision(PlannedGrasps(gpis.surface_mesh(32), hypotheses), gpis, dnn=FailingNetwork())
    for scorer in ("dnn", "dnn+check"):
        decided = by_network.decide(scorer)
        assert decided.failure == "ValueError: no features on this estimate" and isinstance(decided.error, ValueError)
    assert by_network.decide("baseline").selected is not None
    with pytest.raises(ValueError, match="no features"):
        by_network.scores("dnn")
    nothing = GraspDecision(PlannedGrasps(None, [], FilterReport(total=3, removed_table=3))).decide("baseline")
    assert nothing.selected is None and nothing.reason == "no hypothesis passed S5" and nothing.filter_report.total == 3


def test_a_decision_wired_wrong_raises_instead_of_failing_a_scorer():
    hypotheses = hypotheses_above()
    planned = PlannedGrasps(None, hypotheses)
    with pytest.raises(ValueError, match="scorer must be"):
        GraspDecision(planned).decide("random")
    with pytest.raises(ValueError, match="DnnScorer"):
        GraspDecision(planned, sphere_gpis()).decide("dnn")
    with pytest.raises(TypeError, match="Gpis"):
        GraspDecision(planned, np.zeros((4, 3)), dnn=CountingNetwork()).decide("dnn")
    with pytest.raises(ValueError, match="estimate_mesh"):
        GraspDecision(planned, sphere_gpis(), dnn=CountingNetwork()).decide("dnn+check")
    with pytest.raises(ValueError, match="scores="):
        GraspDecision(planned).decide("oracle")
    with pytest.raises(ValueError, match="one per hypothesis"):
        GraspDecision(planned, scores={"oracle": [0.5, 0.4]})
    with pytest.raises(TypeError, match="GraspHypothesis"):
        GraspDecision(PlannedGrasps(None, [np.eye(4)]))


def test_the_scored_hypotheses_are_copies_carrying_the_decision():
    hypotheses = hypotheses_above(scores=[0.1, 0.5, None, 0.7, 0.2, 0.7])
    decided = GraspDecision(PlannedGrasps(None, hypotheses)).decide("baseline")
    assert decided.selected == 3  # the first of the tied maxima; a hypothesis without a score ranks last
    scored, selection = decided.scored_and_selection()
    assert selection == Selection(scored[3], 1) and selection.grasp is scored[3]
    assert [h.metadata[SCORE_KEY] for h in scored] == [0.1, 0.5, -np.inf, 0.7, 0.2, 0.7]
    assert [h.metadata[SELECTION_KEY] for h in scored] == [0.1, 0.5, -np.inf, 0.7, 0.2, 0.7]
    assert all(np.isnan(h.metadata[ESTIMATE_KEY]) and h.metadata["scorer"] == "baseline" for h in scored)
    assert all(SCORE_KEY not in h.metadata for h in hypotheses)  # the inputs are left as they are
    np.testing.assert_array_equal(stack_poses(scored), stack_poses(hypotheses))
