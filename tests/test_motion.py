"""Motion planning of the controller's tasks (vhgrasp/robot/motion.py), without a Simulator."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from systems.station import StationConfig, station_kinematics
from vhgrasp.robot.motion import ControllerConfig, GraspTask, MotionPlanner, Phase, TouchTask
from vhgrasp.robot.kinematics import ArmKinematics, ObstacleBox

STATION = StationConfig()
# The can of the default station: radius 3.38 cm, 10 cm high, at STATION.object_xy; its
# keep-out box 1 cm larger, as the closed-loop tests give it.
CAN_BOX = ObstacleBox((0.0776, 0.0776, 0.11), (*STATION.object_xy, 0.05))
FAR_AWAY = ObstacleBox((0.01, 0.01, 0.01), (2.0, 2.0, 2.0))


@pytest.fixture(scope="module")
def planner():
    """The station's arm (its table) with the can's keep-out box."""
    return MotionPlanner(station_kinematics(STATION, extra_obstacles=(CAN_BOX,)))


@pytest.fixture(scope="module")
def at_the_table():
    """The station's arm with its table only."""
    return MotionPlanner(station_kinematics(STATION))


@pytest.fixture(scope="module")
def no_table():
    """The same arm with nothing near it: what the table changes."""
    return MotionPlanner(ArmKinematics(STATION.robot, (FAR_AWAY,)))


def top_down_grasp_of_the_can() -> np.ndarray:
    """X_WG of a top-down grasp at 60 % of the can's height, approach (z) straight down."""
    X = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [*STATION.object_xy, 0.06])
    return X.GetAsMatrix4()


def test_an_arm_that_does_not_know_the_table_is_refused():
    with pytest.raises(ValueError, match="know the table"):
        MotionPlanner(ArmKinematics(STATION.robot, ()))


def test_a_move_lasts_long_enough_for_the_joint_speed(planner):
    q = planner.home
    long_move = planner.move(q, q + [0.9, 0, 0, 0, 0, 0, 0, -0.3], Phase.MOVE, 2)
    assert long_move.kind == "move" and long_move.task_index == 2
    assert long_move.duration == pytest.approx(1.5 * 0.9 / ControllerConfig().joint_speed)
    np.testing.assert_allclose(long_move.q_target, q + [0.9, 0, 0, 0, 0, 0, 0, -0.3])
    assert planner.move(q, q + 0.01, Phase.MOVE, 0).duration == ControllerConfig().min_move_time


def test_a_cartesian_step_moves_the_frame_by_velocity_times_dt(planner):
    k = planner.kinematics
    velocity = np.array([0.0, 0.03, -0.04])  # 5 cm/s
    q_next, moved = planner.cartesian_step(planner.home, velocity, 0.1)
    displacement = k.frame_pose(q_next).translation() - k.frame_pose(planner.home).translation()
    np.testing.assert_allclose(displacement, velocity * 0.1, atol=2e-4)
    assert moved == pytest.approx(0.005, rel=0.05)
    # The hand's orientation is held while it translates.
    rotation = k.frame_pose(q_next).rotation().InvertAndCompose(k.frame_pose(planner.home).rotation())
    assert rotation.ToAngleAxis().angle() < 1e-3


def test_a_cartesian_path_that_takes_the_arm_into_the_table_is_refused(at_the_table, no_table):
    """Forward, left and down from home: the grasp centre stays above the table top for 0.7 m,
    but by then the arm's links are in the table. The same path is feasible for an arm with
    nothing near it, and its first 0.45 m are feasible at the station."""
    velocity = np.array([0.05, 0.05, -0.03])
    assert at_the_table.cartesian_path_is_feasible(at_the_table.home, [(velocity, 0.45)])
    assert not at_the_table.cartesian_path_is_feasible(at_the_table.home, [(velocity, 0.70)])
    assert no_table.cartesian_path_is_feasible(no_table.home, [(velocity, 0.70)])
    # Where the path ends: the gcp above the table top, an arm link in the table.
    q, travelled = at_the_table.home, 0.0
    while travelled < 0.70:
        q, moved = at_the_table.cartesian_step(q, velocity, 0.01 / np.linalg.norm(velocity))
        travelled += moved
    k = at_the_table.kinematics
    assert k.frame_pose(q).translation()[2] > 0.0 > k.arm_clearance_at(q)


def test_a_cartesian_path_beyond_the_arms_reach_is_refused(no_table):
    home = no_table.home
    assert no_table.cartesian_path_is_feasible(home, [(np.array([0.0, 0.0, 0.05]), 0.05)])
    # Two metres out along x: stuck at the joint limits on the way.
    assert not no_table.cartesian_path_is_feasible(home, [(np.array([0.1, 0.0, 0.0]), 2.0)])


def test_the_path_check_takes_the_controllers_steps_to_a_joint_limit(no_table):
    """Near a joint limit the differential IK's progress shrinks step by step: the controller's
    steps (its period at the leg's speed) get stuck 0.61 m along this diagonal, 1 cm steps only
    after 0.71 m. The check answers as the controller's steps do."""
    velocity = np.array([0.04, 0.04, -0.04])
    dt = no_table.config.period
    q, travelled = no_table.home, 0.0
    while (moved := no_table.cartesian_step(q, velocity, dt)) is not None and moved[1] >= 0.5 * np.linalg.norm(velocity) * dt:
        q, achieved = moved
        travelled += achieved
    assert 0.58 < travelled < 0.64
    assert no_table.cartesian_path_is_feasible(no_table.home, [(velocity, travelled - 0.02)])
    assert not no_table.cartesian_path_is_feasible(no_table.home, [(velocity, travelled + 0.06)])


def test_the_hand_may_enter_a_keep_out_box_the_forearm_may_not():
    """The straight-path check keeps the arm's links clear of the obstacles (a forearm on the
    table would trigger the approach's force threshold short of the grasp); the hand itself
    goes where it is sent, into an object's keep-out box."""
    down = [(np.array([0.0, 0.0, -0.05]), 0.30)]  # the gcp 30 cm straight down from home
    probe = MotionPlanner(ArmKinematics(STATION.robot, (FAR_AWAY,)))
    q = probe.home
    for _ in range(30):
        q, _ = probe.cartesian_step(q, np.array([0.0, 0.0, -0.05]), 0.2)
    forearm_end, gcp_end = probe.kinematics.frame_pose(q, "t67").translation(), probe.kinematics.frame_pose(q).translation()
    around_the_hand = MotionPlanner(ArmKinematics(STATION.robot, (ObstacleBox((0.06, 0.06, 0.06), tuple(gcp_end)),)))
    assert around_the_hand.kinematics.clearance_at(q) < 0.0 < around_the_hand.kinematics.arm_clearance_at(q)
    assert around_the_hand.cartesian_path_is_feasible(around_the_hand.home, down)
    around_the_forearm = MotionPlanner(ArmKinematics(STATION.robot, (ObstacleBox((0.08, 0.08, 0.08),
                                                                                 tuple(forearm_end)),)))
    assert not around_the_forearm.cartesian_path_is_feasible(around_the_forearm.home, down)


def test_a_blocked_straight_move_goes_through_home(no_table):
    """Joint-space moves: straight when clear, else through home; none when both are blocked;
    nothing when the arm is already there."""
    k = no_table.kinematics
    q_from = k.solve(RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.55, -0.45, 0.12]),
                     q_seed=no_table.home).q_arm
    q_to = k.solve(RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.60, 0.05, 0.12]), q_seed=q_from).q_arm
    assert no_table.moves(q_from, q_from + 1e-4, 0) == []
    straight = no_table.moves(q_from, q_to, 3)
    assert [s.kind for s in straight] == ["move"] and straight[0].task_index == 3
    np.testing.assert_allclose(straight[0].q_target, q_to)
    # A box where the hand passes halfway along the straight joint-space path.
    halfway = k.frame_pose((q_from + q_to) / 2).translation()
    box = ObstacleBox((0.05, 0.05, 0.05), tuple(halfway))
    blocked = MotionPlanner(ArmKinematics(STATION.robot, (FAR_AWAY, box)))
    assert not blocked.kinematics.path_is_clear(q_from, q_to)
    via_home = blocked.moves(q_from, q_to, 0)
    assert via_home is not None and len(via_home) == 2
    np.testing.assert_allclose(via_home[0].q_target, blocked.home)
    np.testing.assert_allclose(via_home[1].q_target, q_to)
    # A second box where the hand passes on the way from home: no move is clear.
    from_home = k.frame_pose((blocked.home + q_to) / 2).translation()
    both = MotionPlanner(ArmKinematics(STATION.robot, (box, ObstacleBox((0.05, 0.05, 0.05), tuple(from_home)))))
    assert both.moves(q_from, q_to, 0) is None


def test_a_grasp_is_reached_from_above_then_approached_closed_lifted_and_checked(planner):
    c = ControllerConfig()
    X_WG = top_down_grasp_of_the_can()
    segments = planner.expand(GraspTask(X_WG), 4, planner.home)
    assert not isinstance(segments, str), segments
    kinds = [s.kind for s in segments]
    moves = kinds.index("open")
    assert moves >= 2 and kinds[:moves] == ["move"] * moves
    assert kinds[moves:] == ["open", "dwell", "cartesian", "close", "cartesian", "dwell", "check_load"]
    assert all(s.task_index == 4 for s in segments)
    # The last two moves: the pre-grasp raised by the via height, then the pre-grasp itself
    # (15 cm back along the approach, above the can), the hand's orientation that of the grasp.
    k = planner.kinematics
    pregrasp = X_WG[:3, 3] + [0.0, 0.0, 0.15]
    raised, there = (k.frame_pose(s.q_target) for s in segments[moves - 2:moves])
    np.testing.assert_allclose(raised.translation(), pregrasp + [0.0, 0.0, c.via_height], atol=2e-3)
    np.testing.assert_allclose(there.translation(), pregrasp, atol=2e-3)
    assert there.rotation().InvertAndCompose(RotationMatrix(X_WG[:3, :3])).ToAngleAxis().angle() < 0.02
    tare, approach, close, lift, hold = segments[moves + 1:moves + 6]
    assert tare.tare and tare.duration == c.settle_time
    assert approach.phase == Phase.APPROACH and approach.on_contact == "grasp"
    np.testing.assert_allclose(approach.velocity, [0.0, 0.0, -c.approach_speed], atol=1e-12)
    assert approach.distance == pytest.approx(0.15 + 0.02) and approach.force_threshold == c.approach_force_threshold
    assert close.phase == Phase.CLOSE and close.duration == c.close_time
    assert lift.phase == Phase.LIFT and lift.force_threshold is None and lift.distance == c.lift_height
    np.testing.assert_allclose(lift.velocity, [0.0, 0.0, c.lift_speed])
    assert hold.phase == Phase.HOLD and hold.duration == c.hold_time
    assert planner.can_execute(GraspTask(X_WG))


def test_the_approach_goes_the_configured_extra_travel_past_the_plan_and_no_more(planner):
    X_WG = top_down_grasp_of_the_can()
    for extra in (0.0, 0.01):
        exact = MotionPlanner(planner.kinematics, dataclasses.replace(ControllerConfig(), approach_extra_travel=extra))
        approach = next(s for s in exact.expand(GraspTask(X_WG), 0, exact.home) if s.phase == Phase.APPROACH)
        # The planned pose is required; only the travel past it is optional (a joint limit may end it).
        assert approach.distance == pytest.approx(0.15 + extra) and approach.required_distance == pytest.approx(0.15)
    for bad in (-0.001, 0.06):
        with pytest.raises(ValueError, match="approach_extra_travel must be in"):
            ControllerConfig(approach_extra_travel=bad)


def test_a_touch_is_solved_with_the_touch_restarts_and_a_grasp_with_the_grasp_restarts(planner, monkeypatch):
    asked = []

    def recording(name):
        solve = getattr(planner.kinematics, name)
        return lambda *args, **kwargs: asked.append((name, kwargs["restarts"])) or solve(*args, **kwargs)

    for name in ("solve", "solve_pointing"):
        monkeypatch.setattr(planner.kinematics, name, recording(name))
    config = ControllerConfig(ik_restarts=3, touch_ik_restarts=1)
    custom = MotionPlanner(planner.kinematics, config)
    assert not isinstance(custom.expand(TouchTask(np.array([0.66, -0.30, 0.05]), np.array([0.0, 1.0, 0.0])), 0,
                                        custom.home), str)
    assert asked and set(asked) == {("solve_pointing", 1)}
    asked.clear()
    assert not isinstance(custom.expand(GraspTask(top_down_grasp_of_the_can()), 0, custom.home), str)
    assert asked and set(asked) == {("solve", 3)}
    for bad in (dict(touch_ik_restarts=-1), dict(ik_restarts=101)):
        with pytest.raises(ValueError, match="restarts must be in 0..100"):
            ControllerConfig(**bad)


def test_a_grasp_whose_lift_runs_into_the_arm_limits_cannot_start(planner):
    """can_execute checks the straight approach and the lift with the loop's differential IK."""
    X_WG = top_down_grasp_of_the_can()
    too_high = MotionPlanner(planner.kinematics, dataclasses.replace(ControllerConfig(), lift_height=1.5))
    assert too_high.expand(GraspTask(X_WG), 0, too_high.home) == "unreachable"
    assert not too_high.can_execute(GraspTask(X_WG))


def test_a_grasp_out_of_reach_is_unreachable(planner):
    far = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [1.8, 0.6, 0.1])  # 1.9 m from the shoulder
    assert planner.expand(GraspTask(far.GetAsMatrix4()), 0, planner.home) == "unreachable"


def test_a_touch_goes_back_the_way_it_came(planner):
    """A touch's last moves are its first ones reversed, ending where the task began, so the
    next task starts where its planning assumed (home), whether or not the straight way home
    from beside the object is clear."""
    c = ControllerConfig()
    direction = np.array([-0.69, 0.72, -0.06])
    touch = TouchTask(np.array([0.75, -0.28, 0.03]), direction, max_travel=0.12)
    segments = planner.expand(touch, 1, planner.home)
    assert not isinstance(segments, str), segments
    moves = [s for s in segments if s.kind == "move"]
    index = next(i for i, s in enumerate(segments) if s.phase == Phase.TOUCH)
    way_in = [s.q_target for s in segments[:index] if s.kind == "move"]
    way_back = [s.q_target for s in segments[index:] if s.kind == "move"]
    assert len(way_back) == len(way_in) >= 1 and len(moves) == 2 * len(way_in)
    np.testing.assert_allclose(way_back[-1], planner.home)
    for there, back in zip(way_in[:-1], way_back[-2::-1]):
        np.testing.assert_allclose(back, there)
    # Before the touch: a tare; the touch itself along the direction, force-watched; then the
    # retract back along it, twice as fast.
    tare, run, retract = segments[index - 1:index + 2]
    assert tare.kind == "dwell" and tare.tare
    unit = direction / np.linalg.norm(direction)
    np.testing.assert_allclose(run.velocity, unit * c.touch_speed)
    assert run.on_contact == "touch" and run.distance == 0.12 and run.force_threshold == c.touch_force_threshold
    assert retract.phase == Phase.RETRACT and retract.kind == "cartesian"
    np.testing.assert_allclose(retract.velocity, -unit * 2 * c.touch_speed)
    # The fingertip, where the touch begins, is a fingertip radius short of the start, pointing along it.
    from vhgrasp.robot import armar6

    tip = planner.kinematics.frame_pose(way_in[-1], armar6.FINGERTIP_FRAME).translation()
    np.testing.assert_allclose(tip, touch.start - armar6.PHALANX_RADIUS * unit, atol=2e-3)


def test_a_touch_is_planned_as_straight_as_the_arm_allows_and_an_unreachable_one_is_tried_once(planner, monkeypatch):
    """The smallest tilt that reaches is taken; an unreachable touch costs one attempt, at the
    largest tilt (which admits every pose the smaller ones do), not one per tilt."""
    c = ControllerConfig()
    tilts = []
    solve_pointing = planner.kinematics.solve_pointing

    def recording(*args, angle_tolerance, **kwargs):
        tilts.append(angle_tolerance)
        return solve_pointing(*args, angle_tolerance=angle_tolerance, **kwargs)

    monkeypatch.setattr(planner.kinematics, "solve_pointing", recording)
    reachable = TouchTask(np.array([0.75, -0.28, 0.03]), np.array([-0.69, 0.72, -0.06]), max_travel=0.12)
    segments = planner.expand(reachable, 0, planner.home)
    assert not isinstance(segments, str)
    # The largest tilt first, then from the smallest up: the first that reaches is the plan's.
    chosen = tilts[-1]
    assert tilts[0] == c.touch_max_tilt and c.touch_max_tilt / 4 in tilts[1:] and chosen < c.touch_max_tilt
    moves = [s.q_target for s in segments if s.kind == "move"]
    q_touch = moves[len(moves) // 2 - 1]  # the way in, then the same moves back
    palm_x = planner.kinematics.frame_pose(q_touch, "palm").rotation().matrix()[:, 0]
    along = reachable.direction / np.linalg.norm(reachable.direction)
    assert np.arccos(np.clip(palm_x @ along, -1.0, 1.0)) < 2 * chosen  # IkResult's acceptance
    tilts.clear()
    beyond_the_arm = TouchTask(np.array([1.60, -0.28, 0.30]), np.array([1.0, 0.0, 0.0]), max_travel=0.12)
    assert planner.expand(beyond_the_arm, 0, planner.home) == "unreachable"
    assert tilts and set(tilts) == {c.touch_max_tilt}


def test_a_touch_whose_fingertip_cannot_keep_clear_of_the_table_is_refused_without_ik(planner, monkeypatch):
    """A fingertip started 4 mm above the table cannot keep the arm's 1 cm clearance in any
    configuration (its tip ball alone is closer): refused with no IK solve, the answer the IK
    gives. One started 3 cm up is asked of the IK."""
    from vhgrasp.robot import armar6

    direction = np.array([-0.69, 0.72, 0.06])
    unit = direction / np.linalg.norm(direction)
    low = TouchTask(np.array([0.75, -0.28, 0.0]) + (0.004 + armar6.PHALANX_RADIUS) * np.array([0, 0, 1.0])
                    + armar6.PHALANX_RADIUS * unit, direction, max_travel=0.12)
    solve_pointing = planner.kinematics.solve_pointing
    asked = []
    monkeypatch.setattr(planner.kinematics, "solve_pointing",
                        lambda *args, **kwargs: asked.append(args) or solve_pointing(*args, **kwargs))
    assert planner.expand(low, 0, planner.home) == "unreachable"
    assert asked == []
    # The IK agrees (every restart's constrained solve fails), at the tip's target itself.
    tip = low.start - armar6.PHALANX_RADIUS * unit
    assert not solve_pointing(tip, unit, q_seed=planner.home, restarts=1, angle_tolerance=0.9).success
    higher = TouchTask(low.start + np.array([0.0, 0.0, 0.03]), direction, max_travel=0.12)
    planner.expand(higher, 0, planner.home)
    assert asked


def test_a_touch_starts_where_its_moves_end_and_leads_with_the_fingertip_or_says_which_link_leads(planner):
    """`touch_start` is the joints the way in ends at (the tared wait's); the lead check sweeps the
    open hand from there along the touch: on the can's side, where the task aims, the middle
    fingertip meets it first; a ball on the ring fingertip's line, the ring finger does."""
    from vhgrasp.robot import armar6

    direction = np.array([-0.69, 0.72, -0.06])
    touch = TouchTask(np.array([0.75, -0.28, 0.03]), direction, max_travel=0.12)
    segments = planner.expand(touch, 0, planner.home)
    q = planner.touch_start(touch)
    dwell = next(i for i, s in enumerate(segments) if s.kind == "dwell")
    np.testing.assert_array_equal(q, segments[dwell - 1].q_target)
    assert planner.touch_start(TouchTask(np.array([0.75, -0.28, -0.30]), np.array([0.0, 0.0, 1.0]))) is None

    unit = direction / np.linalg.norm(direction)
    centre, radius = np.array([*STATION.object_xy, 0.05]), 0.0338

    def can(points):  # the can's side (a cylinder without ends)
        return np.linalg.norm((points - centre)[:, :2], axis=1) - radius

    assert planner.touch_leading_link(touch, q, can) is None
    # A ball 2 cm ahead of the ring fingertip on its line: the ring finger meets it first.
    from vhgrasp.grasping.planners.common import OpenHandGeometry

    hand = OpenHandGeometry.from_model()
    points = hand.in_world(planner.kinematics.frame_pose(q, "gcp").GetAsMatrix4())[0]
    ring = points[np.array(hand.links) == "ring_link_3"]
    ring_tip = ring[np.argmax(ring @ unit)]
    ball = ring_tip + 0.03 * unit

    def ahead_of_the_ring(points):
        return np.linalg.norm(points - ball, axis=1) - 0.01

    assert planner.touch_leading_link(touch, q, ahead_of_the_ring) == "ring_link_3"


def test_an_unknown_task_is_a_type_error(planner):
    with pytest.raises(TypeError, match="TouchTask or GraspTask"):
        planner.expand("grasp", 0, planner.home)


def test_a_keep_out_box_reroutes_a_move_no_deeper_than_its_ends(no_table):
    """`moves(..., keep_out=box)`: the estimated object's box, not an obstacle of the kinematics,
    re-routes a straight move whose hand would sweep through it (through home) and leaves a move
    that ends beside it alone: the path comes no closer than where it ends."""
    k = no_table.kinematics
    q_from = k.solve(RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.55, -0.45, 0.12]),
                     q_seed=no_table.home).q_arm
    q_to = k.solve(RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.60, 0.05, 0.12]), q_seed=q_from).q_arm
    halfway = ObstacleBox((0.05, 0.05, 0.05), tuple(k.frame_pose((q_from + q_to) / 2).translation()))
    assert not no_table.path_keeps_out(q_from, q_to, halfway)
    assert no_table.path_keeps_out(q_from, q_to, FAR_AWAY)
    assert [m.kind for m in no_table.moves(q_from, q_to, 0)] == ["move"]
    around = no_table.moves(q_from, q_to, 0, keep_out=halfway)
    assert around is not None and len(around) == 2
    np.testing.assert_allclose(around[0].q_target, no_table.home)
    # A box about the hand where the move ends (a touch's start beside the object): allowed.
    at_the_end = ObstacleBox((0.06, 0.06, 0.06), tuple(k.frame_pose(q_to).translation()))
    assert no_table.path_keeps_out(q_from, q_to, at_the_end)
    assert len(no_table.moves(q_from, q_to, 0, keep_out=at_the_end)) == 1
