"""The baseline score: the planner's wrench-space quality of grasps closed on the ESTIMATED mesh."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from vhgrasp.grasping.baseline import BaselineConfig, BaselineInputError, baseline_scores, score_with_baseline
from vhgrasp.grasping.filtering import FilterConfig, filter_hypotheses
from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.grasping.planners import GraspHypothesis, PlannerInputError, plan_grasps, stack_poses
from vhgrasp.grasping.quality import ContactModel, InvalidPoseError

from grasp_frames import top_down


@pytest.fixture(scope="module")
def estimate():
    """The GPIS estimate of the station's can after one touch, its 0-level mesh and filtered grasps."""
    from apps.reconstruct import observe
    from systems.station import StationConfig

    observation = observe(StationConfig(), touches=1)
    mesh = observation.gpis.surface_mesh()
    kept, report = filter_hypotheses(plan_grasps(mesh), FilterConfig(reachability="none"))
    return mesh, kept, report


def test_centred_top_down_can_grasp_scores_and_beside_it_does_not(can):
    scores = baseline_scores(np.stack([top_down(0.11), top_down(0.11, xy=(0.10, 0.0))]), can)
    assert scores[0] > 0.01  # force closure with a margin (measured 0.049)
    assert scores[1] == 0.0  # 10 cm beside the can: nothing touched


def test_open_hand_in_collision_scores_zero(can):
    # G 5 cm above the table: the open palm and fingers cut through the can.
    assert baseline_scores(top_down(0.05), can)[0] == 0.0


def test_sdf_and_mesh_give_the_same_score(can):
    poses = np.stack([top_down(0.11), top_down(0.115, xy=(0.004, 0.0))])
    sdf = ObjectSdf.from_mesh(can, spacing=BaselineConfig().sdf_spacing)
    np.testing.assert_array_equal(baseline_scores(poses, can), baseline_scores(poses, sdf))


def test_baseline_is_finite_for_all_filtered_hypotheses_of_a_gpis_estimate(estimate):
    mesh, kept, report = estimate
    assert len(kept) >= 10, report
    scores = baseline_scores(kept, mesh)
    assert scores.shape == (len(kept),)
    assert np.all(np.isfinite(scores)) and np.all(scores >= 0)
    assert (scores > 0).any()  # some grasps of the estimate are in force closure


def test_four_edge_score_never_exceeds_the_eight_edge_score(estimate):
    """The 4 cone edges are 4 of the 8: the 4-edge wrench space lies inside the 8-edge one."""
    mesh, kept, _ = estimate
    four = baseline_scores(kept, mesh)
    eight = baseline_scores(kept, mesh, BaselineConfig(model=ContactModel(mu=1.0, num_edges=8)))
    assert np.all(four <= eight + 1e-12)
    assert (eight > four).any()  # and the model parameter is used


def test_score_with_baseline_fills_the_hypotheses_scores(can):
    hypotheses = [GraspHypothesis(top_down(0.11), planner="test"), GraspHypothesis(top_down(0.11, xy=(0.1, 0)))]
    returned = score_with_baseline(hypotheses, can)
    assert returned[0] is hypotheses[0]
    np.testing.assert_array_equal([h.score for h in hypotheses], baseline_scores(stack_poses(hypotheses), can))


def test_table_as_an_obstacle_is_configurable(can):
    # The open thumb hangs 7.5 cm ahead of G, down to 3.5 cm for G at 11 cm: a table top at
    # 5 cm cuts the open hand (score 0); without a table the grasp scores.
    raised = BaselineConfig(table_z=0.05)
    assert baseline_scores(top_down(0.11), can, raised)[0] == 0.0
    assert baseline_scores(top_down(0.11), can, dataclasses.replace(raised, table_z=None))[0] > 0


def test_empty_input_gives_an_empty_array(can):
    assert baseline_scores([], can).shape == (0,)
    assert baseline_scores(np.zeros((0, 4, 4)), can).shape == (0,)


def test_bad_input_is_refused_with_a_reason(can):
    with pytest.raises(PlannerInputError, match="empty"):
        baseline_scores(top_down(0.11), trimesh.Trimesh())
    open_can = can.copy()
    open_can.update_faces(np.arange(len(open_can.faces)) > 3)
    with pytest.raises(PlannerInputError, match="watertight"):
        baseline_scores(top_down(0.11), open_can)
    with pytest.raises(InvalidPoseError):
        baseline_scores(np.diag([2.0, 1.0, 1.0, 1.0]), can)
    with pytest.raises(BaselineInputError, match=r"\(N, 4, 4\)"):
        baseline_scores(np.zeros((3, 3)), can)
    with pytest.raises(BaselineInputError, match="GraspHypothesis"):
        baseline_scores(["not a grasp"], can)
    with pytest.raises(BaselineInputError, match="trimesh"):
        baseline_scores(top_down(0.11), "can.ply")
    with pytest.raises(BaselineInputError):
        BaselineConfig(sdf_spacing=0.0)
