"""S7 (vhgrasp.grasping.selection): the paper's argmax with lazy reachability, and the estimate check
that re-ranks the network's best few by their P_G on the estimated surface."""

from __future__ import annotations

import numpy as np
import pytest

from vhgrasp.grasping.selection import (
    EstimateCheck,
    SelectionInputError,
    checked_selection_values,
    estimate_p_g,
    select_best,
)

from grasp_frames import top_down


@pytest.fixture(scope="module")
def can_grasps(can):
    """Top-down grasps of the can: G at 11 cm closes robustly, at 14 cm the fingers reach the
    top edge only (measured on the can: P_G 1.0 and 0.24 under 50 perturbations), at 15 cm nothing."""
    poses = np.stack([top_down(0.11), top_down(0.14), top_down(0.15)])
    return poses, estimate_p_g(poses, can)


def test_select_best_tries_the_scores_in_order_until_one_is_reachable():
    assert select_best(np.array([0.2, 0.9, 0.9, 0.1])) == (1, 1)
    # The best is unreachable: the next in score order is taken, two were checked.
    assert select_best(np.array([0.2, 0.9, 0.5]), reachable=lambda i: i != 1) == (2, 2)
    assert select_best(np.array([0.2, 0.9, 0.5]), reachable=lambda i: False, top_k=2) == (None, 2)
    assert select_best(np.zeros(0)) == (None, 0)


def test_lazy_admissibility_selects_what_filtering_first_would():
    # S5's reachability asked lazily (admissible) must give the selection of the list that
    # S5 filtered first, checked counts and top_k included.
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 30))
        scores = np.round(rng.uniform(size=n), 1)  # ties too
        admissible = rng.uniform(size=n) < 0.5
        executable = rng.uniform(size=n) < 0.4
        top_k = [None, 1, 3][int(rng.integers(3))]
        kept = np.flatnonzero(admissible)
        first, first_checked = select_best(scores[kept], lambda i: bool(executable[kept[i]]), top_k)
        asked = []
        lazy, lazy_checked = select_best(scores, lambda i: bool(executable[i]), top_k,
                                         admissible=lambda i: asked.append(i) or bool(admissible[i]))
        assert (None if first is None else int(kept[first])) == lazy and first_checked == lazy_checked
        assert len(set(asked)) == len(asked)  # each asked once, in score order


def test_the_check_passes_over_inadmissible_hypotheses_as_if_filtered(can, can_grasps):
    poses, _ = can_grasps
    scores = np.array([0.90, 0.95, 0.50])
    lazy, lazy_estimate = checked_selection_values(scores, poses, can, EstimateCheck(top_k=1), max_examined=1,
                                                   admissible=lambda i: i != 1)
    kept = [0, 2]
    first, first_estimate = checked_selection_values(scores[kept], poses[kept], can, EstimateCheck(top_k=1),
                                                     max_examined=1)
    np.testing.assert_array_equal(lazy[kept], first)
    np.testing.assert_array_equal(lazy_estimate[kept], first_estimate)
    assert np.isnan(lazy_estimate[1])


def test_estimate_p_g_tells_a_robust_grasp_from_one_on_the_edge(can_grasps):
    _, (p_g, free) = can_grasps
    assert p_g[0] >= 0.9 and p_g[1] <= 0.5 and p_g[2] <= 0.1
    np.testing.assert_array_equal(free, 1.0)  # nothing collides: the difference is the contacts


def test_the_check_prefers_the_robust_grasp_the_network_ranks_second(can, can_grasps):
    poses, _ = can_grasps
    scores = np.array([0.90, 0.95, 0.50])  # the network likes the edge grasp best
    assert select_best(scores)[0] == 1  # the paper's rule takes it
    values, on_estimate = checked_selection_values(scores, poses, can, EstimateCheck(top_k=2))
    assert select_best(values)[0] == 0
    # The checked ones are closed in score order, with the check's seed: the same draws here.
    np.testing.assert_allclose(on_estimate[[1, 0]], estimate_p_g(poses[[1, 0]], can)[0])
    assert np.isnan(on_estimate[2])  # not among the best two: not checked, ranked behind them
    assert values[2] < values[:2].min()
    # Checking only the best one changes nothing: it has no rival.
    values, _ = checked_selection_values(scores, poses, can, EstimateCheck(top_k=1))
    assert select_best(values)[0] == 1


def test_the_check_takes_the_best_eligible_ones(can, can_grasps):
    poses, _ = can_grasps
    scores = np.array([0.90, 0.95, 0.50])
    asked = []

    def reachable(index):
        asked.append(index)
        return index != 0  # the robust grasp is out of the arm's reach

    values, on_estimate = checked_selection_values(scores, poses, can, EstimateCheck(top_k=2), eligible=reachable)
    assert asked == [1, 0, 2]  # in score order, until two eligible ones were found
    assert np.isnan(on_estimate[0]) and np.isfinite(on_estimate[[1, 2]]).all()
    assert select_best(values, reachable)[0] == 1


def test_bad_input_is_refused_with_what_to_pass(can, can_grasps):
    poses, _ = can_grasps
    with pytest.raises(SelectionInputError, match="not a raw score"):
        checked_selection_values(np.array([0.1, 3.0, 0.2]), poses, can)
    with pytest.raises(SelectionInputError, match="one score per hypothesis"):
        checked_selection_values(np.array([0.1, 0.2]), poses, can)
    with pytest.raises(SelectionInputError, match="GPIS 0-level mesh"):
        estimate_p_g(poses, np.zeros((10, 3)))
    with pytest.raises(SelectionInputError, match="top_k"):
        EstimateCheck(top_k=0)
    values, on_estimate = checked_selection_values(np.zeros(0), np.zeros((0, 4, 4)), can)
    assert values.shape == on_estimate.shape == (0,)


def test_the_exclusion_passes_over_the_failed_grasp_and_its_neighbours_only():
    from vhgrasp.grasping.selection import GraspExclusion

    exclusion = GraspExclusion(distance=0.03, angle_deg=30.0)
    failed = top_down(0.1)
    assert exclusion.excludes(failed, [failed])
    assert not exclusion.excludes(failed, [])
    nearby = failed.copy()
    nearby[:3, 3] += [0.02, 0.0, 0.0]
    assert exclusion.excludes(nearby, [failed])
    elsewhere = failed.copy()
    elsewhere[:3, 3] += [0.04, 0.0, 0.0]
    assert not exclusion.excludes(elsewhere, [failed])
    # The same centre approached from the side (90 degrees) is another grasp.
    side = np.eye(4)
    side[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) @ failed[:3, :3]
    side[:3, 3] = failed[:3, 3]
    assert abs(side[:3, 2] @ failed[:3, 2]) < 1e-9
    assert not exclusion.excludes(side, [failed])
    assert exclusion.excludes(side, np.stack([failed, side]))


def test_grasp_contact_targets_are_the_best_grasps_finger_contacts_on_the_estimate(can, can_grasps):
    from vhgrasp.grasping.selection import grasp_contact_targets
    from vhgrasp.grasping.sdf import ObjectSdf

    poses, _ = can_grasps
    # The best-scored grasp is the robust one at 11 cm: its contacts lie on the can.
    targets = grasp_contact_targets(poses, np.array([0.9, 0.2, 0.1]), can, top_k=1)
    assert len(targets) >= 3
    assert np.abs(ObjectSdf.from_mesh(can).distance(targets)).max() < 0.002
    # The top two together: more contacts; the hand above the can (15 cm) meets its rim at most.
    assert len(grasp_contact_targets(poses, np.array([0.9, 0.8, 0.1]), can, top_k=2)) > len(targets)
    assert len(grasp_contact_targets(poses[2:], np.array([1.0]), can, top_k=1)) <= 1
    assert grasp_contact_targets(np.zeros((0, 4, 4)), np.zeros(0), can).shape == (0, 3)
