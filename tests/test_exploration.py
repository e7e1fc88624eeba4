"""S2 next-best-touch: feasibility, spreading of a touch sequence, simulated touches."""

import numpy as np
import pytest
import trimesh

from vhgrasp.perception.exploration import (
    ExplorationConfig,
    TouchCandidate,
    leading_link,
    plan_touches,
    simulate_touch,
    touch_candidates,
    true_touch_contacts,
)
from vhgrasp.geometry import ellipsoid_mesh, visible_surface_samples
from vhgrasp.perception.gpis import Gpis

CAMERA = np.array([-0.5, 0.1, 0.35])


@pytest.fixture(scope="module")
def object_on_table():
    """An ellipsoid resting on the table, seen from the front and above."""
    truth = ellipsoid_mesh((0.05, 0.04, 0.035), (0.0, 0.0, 0.035), subdivisions=3)
    points, normals = visible_surface_samples(truth, CAMERA, 100, noise=0.001, seed=1)
    return truth, Gpis.fit(points, normals)


def test_zero_touches_and_negative_count(object_on_table):
    _, gpis = object_on_table
    assert plan_touches(gpis, CAMERA, 0) == []
    with pytest.raises(ValueError, match=">= 0"):
        plan_touches(gpis, CAMERA, -1)


def test_five_touches_are_feasible_distinct_and_on_the_unseen_side(object_on_table):
    _, gpis = object_on_table
    params = ExplorationConfig()
    touches = plan_touches(gpis, CAMERA, 5, params)
    assert len(touches) == 5
    contacts = np.array([t.expected_contact for t in touches])
    for touch in touches:
        assert isinstance(touch, TouchCandidate)
        assert np.linalg.norm(touch.direction) == pytest.approx(1.0)
        np.testing.assert_allclose(
            touch.start, touch.expected_contact - params.standoff * touch.direction, atol=1e-9
        )
        outward = -gpis.gradient(touch.expected_contact[None])[0]
        assert outward @ (CAMERA - touch.expected_contact) < 0  # unseen side
        assert -outward @ touch.direction > 0  # the approach enters the estimate
        assert touch.expected_contact[2] > params.table_z + params.min_contact_height
        assert touch.direction[2] <= params.max_upward_direction
        assert touch.start[2] > params.table_z
    gaps = np.linalg.norm(contacts[:, None] - contacts[None], axis=2)[np.triu_indices(5, 1)]
    assert gaps.min() > 0.01  # conditioning on each touch moves the next one away


def test_first_touch_goes_to_the_most_uncertain_candidate(object_on_table):
    _, gpis = object_on_table
    params = ExplorationConfig(motion_cost_weight=0.0)
    (touch,) = plan_touches(gpis, CAMERA, 1, params)
    points, _, _ = touch_candidates(gpis, CAMERA, params)
    assert touch.variance == pytest.approx(gpis.variance(points).max())


def test_motion_cost_pulls_the_touch_towards_the_hand(object_on_table):
    _, gpis = object_on_table
    home = np.array([0.2, 0.0, 0.05])
    free = plan_touches(gpis, CAMERA, 1, ExplorationConfig(motion_cost_weight=0.0), home)[0]
    costly = plan_touches(gpis, CAMERA, 1, ExplorationConfig(motion_cost_weight=1000.0), home)[0]
    assert costly.motion_cost < free.motion_cost
    points, _, directions = touch_candidates(gpis, CAMERA, ExplorationConfig())
    nearest = np.linalg.norm(points - 0.05 * directions - home, axis=1).min()
    assert costly.motion_cost == pytest.approx(nearest, abs=1e-3)


def test_touches_never_come_from_under_the_table(object_on_table):
    _, gpis = object_on_table
    params = ExplorationConfig(unseen_only=False, n_candidates=300)
    points, normals, directions = touch_candidates(gpis, CAMERA, params)
    assert len(points) > 50
    assert np.all(points[:, 2] > params.min_contact_height)
    assert np.all(directions[:, 2] <= params.max_upward_direction)
    # Every approach enters the estimate at its point, within the allowed angle of -n.
    cosine = np.einsum("ij,ij->i", directions, -normals)
    assert np.all(cosine >= np.cos(np.radians(params.max_normal_angle_deg)) - 1e-12)


def test_more_touches_than_candidates_gives_the_candidates_there_are(object_on_table):
    _, gpis = object_on_table
    few = ExplorationConfig(n_candidates=3)
    feasible, _, _ = touch_candidates(gpis, CAMERA, few)
    touches = plan_touches(gpis, CAMERA, 5, few)
    assert 0 < len(touches) == len(feasible) < 5
    # Nothing feasible (every contact would have to lie 1 m above the table): no touch, no error.
    assert plan_touches(gpis, CAMERA, 2, ExplorationConfig(min_contact_height=1.0)) == []


def test_simulate_touch_hits_the_true_surface_or_reports_a_miss():
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    hit = simulate_touch(sphere, TouchCandidate(np.array([0.2, 0, 0]), np.array([-1.0, 0, 0]), np.zeros(3), 0.0))
    assert hit == pytest.approx([0.05, 0, 0], abs=2e-3)
    miss = TouchCandidate(np.array([0.2, 0.2, 0]), np.array([-1.0, 0, 0]), np.zeros(3), 0.0)
    assert simulate_touch(sphere, miss) is None
    far = TouchCandidate(np.array([0.2, 0, 0]), np.array([-1.0, 0, 0]), np.zeros(3), 0.0)
    assert simulate_touch(sphere, far, max_travel=0.1) is None
    inside = TouchCandidate(np.array([0.01, 0, 0]), np.array([-1.0, 0, 0]), np.zeros(3), 0.0)
    assert simulate_touch(sphere, inside) is None


def test_each_touch_carries_the_rules_score_of_the_candidates_it_was_chosen_among(object_on_table):
    _, gpis = object_on_table
    first, second = plan_touches(gpis, CAMERA, 2)
    points, _, _ = touch_candidates(gpis, CAMERA)
    assert len(first.considered) == len(first.considered_scores) == len(points)
    best = int(np.argmax(first.considered_scores))
    assert first.considered_scores[best] == pytest.approx(first.score)
    np.testing.assert_allclose(first.considered[best], first.expected_contact)
    assert len(second.considered) == len(points) - 1  # the first touch's candidate is taken
    assert not np.isclose(second.considered, first.expected_contact).all(axis=1).any()
    assert np.all(np.isfinite(second.considered_scores))


def test_infeasible_touches_are_passed_over(object_on_table):
    _, gpis = object_on_table
    free = plan_touches(gpis, CAMERA, 2)
    # Forbid touches that approach along +y (say, out of the arm's reach): the planner takes the
    # best remaining ones, and returns fewer when none is left.
    constrained = plan_touches(gpis, CAMERA, 2, feasible=lambda t: t.direction[1] < 0.0)
    assert len(constrained) == 2 and all(t.direction[1] < 0.0 for t in constrained)
    if free[0].direction[1] < 0.0:
        np.testing.assert_allclose(constrained[0].start, free[0].start)
    assert plan_touches(gpis, CAMERA, 3, feasible=lambda t: False) == []


def _flat_box_seen_by_the_camera(dims, yaw):
    box = trimesh.creation.box(dims)
    pose = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    pose[2, 3] = dims[2] / 2
    box.apply_transform(pose)
    points, normals = visible_surface_samples(box, CAMERA, 100, noise=0.001, seed=1)
    return box, Gpis.fit(points, normals)


@pytest.mark.parametrize("dims, yaw", [((0.16, 0.09, 0.04), 0.5), ((0.2, 0.06, 0.05), 1.0)])
def test_touches_aimed_behind_the_seen_surface_meet_a_flat_box(dims, yaw):
    """Behind a flat box the estimate bulges out; touches along its normals pass beside the
    box (0 and 1 of 3 here), touches aimed behind the observed surface all meet it."""
    box, gpis = _flat_box_seen_by_the_camera(dims, yaw)

    def hits(params):
        touches = plan_touches(gpis, CAMERA, 3, params)
        assert len(touches) == 3
        return sum(simulate_touch(box, t, max_travel=params.max_travel) is not None for t in touches)

    assert hits(ExplorationConfig(aim_at_observed_surface=False)) <= 1
    assert hits(ExplorationConfig()) == 3


def test_a_touch_the_arm_cannot_make_level_is_made_from_above_and_meets_the_object():
    """A 3 cm box: its unseen side is touched along near-level lines, which an arm that keeps
    the hand off the table cannot make (here: nothing flatter than 35 degrees down). The pitched
    fallback touches keep their headings, meet the box itself (not the table in front of it)
    near the expected contact, and without the fallback there is no touch at all."""
    box, gpis = _flat_box_seen_by_the_camera((0.12, 0.07, 0.03), 0.3)
    arm_allows = lambda touch: touch.direction[2] <= -np.sin(np.radians(35.0))  # noqa: E731
    level = plan_touches(gpis, CAMERA, 3, ExplorationConfig(fallback_pitches_deg=()))
    assert level and not any(arm_allows(t) for t in level)  # the paper's lines are near level here
    assert plan_touches(gpis, CAMERA, 3, ExplorationConfig(fallback_pitches_deg=()), feasible=arm_allows) == []
    pitched = plan_touches(gpis, CAMERA, 3, feasible=arm_allows)
    assert len(pitched) == 3
    for touch in pitched:
        assert arm_allows(touch) and np.linalg.norm(touch.direction) == pytest.approx(1.0)
        np.testing.assert_allclose(touch.start, touch.expected_contact - 0.05 * touch.direction, atol=1e-9)
        assert abs(gpis.mean(touch.expected_contact[None])[0]) < 1e-3  # on the estimate's 0-level
        contact = simulate_touch(box, touch)
        assert contact is not None and contact[2] > 0.005  # the box, not the table
        assert np.linalg.norm(contact - touch.expected_contact) < 0.03
        assert len(touch.considered) == len(touch.considered_scores) > 0  # why it went there, for the replay


def test_the_pitched_fallback_also_takes_candidates_too_low_for_a_level_touch():
    """A 1.5 cm box: its unseen side has one candidate above the table margins (a 2.4 cm box in
    the station has none); the pitched pass takes the lower ones too, whose pitched lines start
    and meet the object above the margins."""
    box, gpis = _flat_box_seen_by_the_camera((0.11, 0.08, 0.015), 0.3)
    assert len(touch_candidates(gpis, CAMERA)[0]) <= 1
    arm_allows = lambda touch: touch.direction[2] <= -np.sin(np.radians(25.0))  # noqa: E731
    pitched = plan_touches(gpis, CAMERA, 2, feasible=arm_allows)
    assert len(pitched) == 2
    for touch in pitched:
        assert arm_allows(touch) and touch.start[2] > 0.01 and touch.expected_contact[2] > 0.01
        contact = simulate_touch(box, touch)
        assert contact is not None and contact[2] > 0.004  # the box, not the table
    assert plan_touches(gpis, CAMERA, 2, ExplorationConfig(fallback_pitches_deg=()), feasible=arm_allows) == []


def test_touches_improve_the_estimate_of_a_flat_box():
    from vhgrasp.geometry import chamfer_distance

    truth, gpis = _flat_box_seen_by_the_camera((0.16, 0.09, 0.04), 0.5)
    before = chamfer_distance(gpis.surface_mesh(40), truth)
    model = gpis
    for touch in plan_touches(gpis, CAMERA, 3):
        contact = simulate_touch(truth, touch)
        if contact is not None:
            model = model.add_contact(contact)
    assert len(model.contact_points) == 3
    # Measured: 22.2 mm with the camera only, 9.7 mm with the three contacts.
    assert chamfer_distance(model.surface_mesh(40), truth) < 0.6 * before


def test_candidates_lie_on_the_gpis_surface_not_on_the_cut_at_the_table(object_on_table):
    """The support plane closes the estimate's mesh with a flat face at the table; S2 samples its
    candidates on the GPIS's own 0-level surface, so they are those of a GPIS without the plane."""
    import dataclasses

    _, gpis = object_on_table
    assert gpis.config.floor_z == 0.0 and gpis.surface_mesh(40).bounds[0, 2] >= -1e-6  # the mesh is cut
    unfloored = Gpis.fit(gpis.surface_points, gpis.surface_normals, config=dataclasses.replace(gpis.config,
                                                                                                floor_z=None))
    assert gpis.unfloored_bounds[0, 2] < 0.0
    for a, b in zip(touch_candidates(gpis, CAMERA), touch_candidates(unfloored, CAMERA)):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_the_link_that_meets_the_estimate_before_the_fingertip_is_named():
    """A touch straight down onto a 5 cm ball: a point 2 cm beside the tip and 1 cm below it
    comes within the clearance before the tip meets the ball; 2 cm above the tip it does not.
    Points of the touching link itself may meet it; a touch that misses checks its whole travel."""
    def ball(points):
        return np.linalg.norm(points, axis=1) - 0.05

    tip = np.array([0.0, 0.0, 0.08])  # meets the ball after 3 cm
    down = np.array([0.0, 0.0, -2.0])  # normalised inside
    below = np.array([[0.03, 0.0, 0.07], [0.0, 0.0, 0.09]])
    assert leading_link(below, ["ring", "tip"], tip, down, ball, 0.15, touching_link="tip") == "ring"
    above = np.array([[0.03, 0.0, 0.10], [0.0, 0.0, 0.09]])
    assert leading_link(above, ["ring", "tip"], tip, down, ball, 0.15, touching_link="tip") is None
    assert leading_link(below, ["tip", "tip"], tip, down, ball, 0.15, touching_link="tip") is None
    # The tip passes beside the ball (it misses): a finger whose line crosses it is named.
    beside = np.array([0.07, 0.0, 0.08])
    assert leading_link(np.array([[0.0, 0.0, 0.09]]), ["ring"], beside, down, ball, 0.15, touching_link="tip") == "ring"
    assert leading_link(np.array([[0.0, 0.0, 0.09]]), ["ring"], beside, down, ball, 0.01, touching_link="tip") is None


def test_the_exploration_system_puts_what_it_refused_on_its_own_port(object_on_table):
    """S2's refusals travel on `refused_touches`, from the same computation as `touches`: the
    candidates approaching along +y are refused with a reason, the touches are the planner's
    with that rule."""
    from pydrake.systems.framework import DiagramBuilder

    from systems.exploration import ExplorationSystem
    from vhgrasp.perception.surface import ObservedSurface

    _, gpis = object_on_table
    system = ExplorationSystem(2, refusal=lambda touch, estimate: None if touch.direction[1] < 0.0 else "led by ring")
    builder = DiagramBuilder()
    builder.AddSystem(system)
    diagram = builder.Build()
    context = system.GetMyContextFromRoot(diagram.CreateDefaultContext())
    system.GetInputPort("gpis").FixValue(context, gpis)
    system.GetInputPort("observed_surface").FixValue(
        context, ObservedSurface(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), CAMERA))
    touches = system.GetOutputPort("touches").Eval(context)
    refused = system.GetOutputPort("refused_touches").Eval(context)
    expected = plan_touches(gpis, CAMERA, 2, feasible=lambda t: t.direction[1] < 0.0)
    assert len(touches) == 2 and all(t.direction[1] < 0.0 for t in touches)
    np.testing.assert_allclose([t.start for t in touches], [t.start for t in expected])
    assert refused and set(refused) == {"led by ring"}
    assert ExplorationSystem(0).GetOutputPort("refused_touches") is not None


def test_a_touch_aimed_at_grasp_contacts_goes_near_them_and_tells_most_about_them(object_on_table):
    """Rule "grasp_contacts": the touch whose contact tells most of f at the targets (the best
    grasps' finger contacts), near them on the unseen side, not the most uncertain one."""
    from vhgrasp.perception.exploration import target_information

    _, gpis = object_on_table
    points, _, _ = touch_candidates(gpis, CAMERA, ExplorationConfig())
    paper = plan_touches(gpis, CAMERA, 1, ExplorationConfig(motion_cost_weight=0.0))[0]
    # Targets at the candidate farthest from the paper's choice (another part of the unseen side).
    far = points[np.argmax(np.linalg.norm(points - paper.expected_contact, axis=1))]
    targets = far + np.array([[0.0, 0.0, 0.005], [0.0, 0.005, 0.0]])
    aimed_rule = ExplorationConfig(motion_cost_weight=0.0, rule="grasp_contacts")
    aimed = plan_touches(gpis, CAMERA, 1, aimed_rule, targets=targets)[0]
    assert np.linalg.norm(aimed.expected_contact - far) < 0.02
    assert np.linalg.norm(paper.expected_contact - far) > 0.05
    noise = gpis.config.contact_noise ** 2
    information = target_information(gpis, points, targets, noise)
    assert np.argmax(information) == np.argmin(np.linalg.norm(points - aimed.expected_contact, axis=1))
    assert np.all(information >= 0.0)
    # Without targets the rule is the paper's.
    assert np.allclose(plan_touches(gpis, CAMERA, 1, aimed_rule)[0].expected_contact, paper.expected_contact)


def test_random_touches_are_feasible_reproducible_and_not_the_papers(object_on_table):
    _, gpis = object_on_table
    rule = ExplorationConfig(rule="random", seed=4)
    first = plan_touches(gpis, CAMERA, 3, rule)
    again = plan_touches(gpis, CAMERA, 3, rule)
    assert [t.expected_contact.tolist() for t in first] == [t.expected_contact.tolist() for t in again]
    points, _, _ = touch_candidates(gpis, CAMERA, rule)
    assert all(np.min(np.linalg.norm(points - t.expected_contact, axis=1)) < 1e-12 for t in first)
    paper = plan_touches(gpis, CAMERA, 3, ExplorationConfig(seed=4))
    assert [t.expected_contact.tolist() for t in first] != [t.expected_contact.tolist() for t in paper]
    with pytest.raises(ValueError, match="exploration.rule must be one of"):
        ExplorationConfig(rule="best")


def test_true_touch_contacts_are_simulate_touch_at_once():
    """Hits, misses, a touch beyond max_travel and one from inside, as simulate_touch gives each."""
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    starts = np.array([[0.2, 0, 0], [0.2, 0.2, 0], [0.3, 0, 0], [0.01, 0, 0], [0, 0.12, 0.01]])
    directions = np.array([[-1.0, 0, 0], [-1, 0, 0], [-1, 0, 0], [-1, 0, 0], [0, -1, 0]])
    contacts = true_touch_contacts(sphere, starts, directions, max_travel=0.2)
    for start, direction, contact in zip(starts, directions, contacts):
        one = simulate_touch(sphere, TouchCandidate(start, direction, np.zeros(3), 0.0), max_travel=0.2)
        if one is None:
            assert np.isnan(contact).all()
        else:
            np.testing.assert_allclose(contact, one, atol=1e-12)
    assert np.isfinite(contacts[:, 0]).tolist() == [True, False, False, False, True]


def test_the_oracle_touches_where_the_estimate_misses_the_true_object_most():
    """Rule "oracle": the first touch meets the true box where the camera's estimate is farthest
    from it (the largest |f| among the candidates that hit), every touch meets the box, three
    such touches leave a closer estimate than the paper's rule's three (measured: 3.2 and
    4.1 mm Chamfer from 7.8), and without the truth the rule is refused."""
    from vhgrasp.geometry import chamfer_distance

    truth, gpis = _flat_box_seen_by_the_camera((0.16, 0.09, 0.04), 0.5)
    rule = ExplorationConfig(rule="oracle")
    with pytest.raises(ValueError, match="'oracle' chooses with the true surface"):
        plan_touches(gpis, CAMERA, 1, rule)
    points, _, directions = touch_candidates(gpis, CAMERA, rule)
    contacts = true_touch_contacts(truth, points - rule.standoff * directions, directions, rule.max_travel)
    hits = np.isfinite(contacts[:, 0])
    first = plan_touches(gpis, CAMERA, 1, rule, truth=truth)[0]
    chosen = int(np.argmin(np.linalg.norm(points - first.expected_contact, axis=1)))
    assert hits[chosen]
    assert abs(gpis.mean(contacts[chosen:chosen + 1])[0]) == pytest.approx(np.abs(gpis.mean(contacts[hits])).max())

    def after(touches):
        model = gpis
        for touch in touches:
            contact = simulate_touch(truth, touch, max_travel=rule.max_travel)
            assert contact is not None
            model = model.add_contact(contact)
        return chamfer_distance(model.surface_mesh(40), truth)

    oracle = after(plan_touches(gpis, CAMERA, 3, rule, truth=truth))
    paper = after(plan_touches(gpis, CAMERA, 3))
    assert oracle < 0.9 * paper


def test_the_exploration_system_aims_at_the_scored_hypotheses_with_the_rule_grasp_contacts(object_on_table):
    """With rule "grasp_contacts" the system's touches are the planner's aimed at the fingers of
    the best-scored input hypothesis on the input estimate; with the paper's rule the scores
    change nothing."""
    from pydrake.systems.framework import DiagramBuilder

    from grasp_frames import top_down
    from systems.exploration import ExplorationSystem
    from vhgrasp.grasping.planners.common import GraspHypothesis
    from vhgrasp.grasping.selection import grasp_contact_targets
    from vhgrasp.perception.surface import ObservedSurface

    _, gpis = object_on_table
    mesh = gpis.surface_mesh(48)
    hypotheses = [GraspHypothesis(top_down(0.1, xy=(x, 0.0)), metadata={"p_g": p})
                  for x, p in ((0.0, 0.9), (0.03, 0.2))]

    def touches_of(rule):
        system = ExplorationSystem(1, ExplorationConfig(rule=rule))
        builder = DiagramBuilder()
        builder.AddSystem(system)
        context = system.GetMyContextFromRoot(builder.Build().CreateDefaultContext())
        system.GetInputPort("gpis").FixValue(context, gpis)
        system.GetInputPort("observed_surface").FixValue(
            context, ObservedSurface(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), CAMERA))
        system.GetInputPort("scored_hypotheses").FixValue(context, hypotheses)
        system.GetInputPort("estimate_mesh").FixValue(context, mesh)
        return system.GetOutputPort("touches").Eval(context)

    targets = grasp_contact_targets(np.stack([h.X_WG for h in hypotheses]), np.array([0.9, 0.2]), mesh)
    assert len(targets) > 0
    aimed = plan_touches(gpis, CAMERA, 1, ExplorationConfig(rule="grasp_contacts"), targets=targets)
    paper = plan_touches(gpis, CAMERA, 1)
    assert np.linalg.norm(aimed[0].start - paper[0].start) > 0.01  # the aim moved the touch
    np.testing.assert_allclose(touches_of("grasp_contacts")[0].start, aimed[0].start)
    np.testing.assert_allclose(touches_of("variance")[0].start, paper[0].start)
