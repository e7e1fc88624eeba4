"""Closed loop in contact: touches and grasps driven by the wrist force sensor."""

import numpy as np
import pytest
import trimesh
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from systems.control import (
    ControllerConfig, GraspTask, Phase, TouchTask, build_closed_loop, run_until_finished,
)
from apps.world import top_down_grasp
from systems.pipeline import GraspWitness, grasp_evidence
from systems.station import StationConfig, build_station
from vhgrasp.evaluation import lift_failures
from vhgrasp.robot.kinematics import ObstacleBox
from vhgrasp.robot.motion import MOVING_IN_HAND, hold_failure

# The largest load drift (N) over the hold's last second of an object held still: the drill that
# turned in the hand on an edge drifted 0.27 N, held ones 0.00 N.
HELD_DRIFT_LIMIT = 0.05


def object_box(station) -> ObstacleBox:
    lo, hi = station.object_mesh_in_world(station.diagram.CreateDefaultContext()).bounds
    return ObstacleBox(tuple(hi - lo + 0.01), tuple((hi + lo) / 2))


def hand_touches_object(station, context) -> bool:
    results = station.diagram.GetOutputPort("plant.contact_results").Eval(station.diagram.GetMyContextFromRoot(context))
    inspector = station.scene_graph.model_inspector()
    object_body = station.object_body.index()
    hand_bodies = set(station.plant.GetBodyIndices(station.hand))
    for i in range(results.num_hydroelastic_contacts()):
        surface = results.hydroelastic_contact_info(i).contact_surface()
        bodies = {station.plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
                  for g in (surface.id_M(), surface.id_N())}
        if object_body in bodies and bodies & hand_bodies:
            return True
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        bodies = {info.bodyA_index(), info.bodyB_index()}
        if object_body in bodies and bodies & hand_bodies:
            return True
    return False


@pytest.fixture(scope="module")
def good_grasp():
    """The top-down can grasp run by the controller, sampled every 10 ms, the hold's drift
    checked (`max_hold_load_drift`)."""
    station = build_station(StationConfig())
    X_WG = top_down_grasp(station, 0.6, 0.0)
    params = ControllerConfig(max_hold_load_drift=HELD_DRIFT_LIMIT)
    diagram, controller = build_closed_loop(station, [GraspTask(X_WG.GetAsMatrix4())], params,
                                            keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    simulator = Simulator(diagram, context)
    witness = GraspWitness(station, controller, simulator, context)
    witness.selected()  # the grasp is given at the start, the can at rest
    log = []
    while context.get_time() < 25.0:
        witness.advance_to(context.get_time() + 0.01)
        report = diagram.GetOutputPort("controller.report").Eval(context)
        log.append(dict(t=context.get_time(), phase=report.phase,
                        gcp=station.frame_pose(context, "gcp").translation(),
                        touching=hand_touches_object(station, context),
                        hand=controller.GetOutputPort("hand.motor_command").Eval(
                            controller.GetMyContextFromRoot(context)).copy()))
        if report.phase in (Phase.DONE, Phase.FAILED):
            break
    z0 = station.X_WO_initial.translation()[2]
    return dict(station=station, context=context, report=report, log=log, params=params,
                lift=station.object_pose(context).translation()[2] - z0, X_WG=X_WG.GetAsMatrix4(),
                moments=witness.moments, z0=z0)


def test_good_grasp_lifts_and_holds_the_can(good_grasp):
    report = good_grasp["report"]
    assert report.succeeded, f"failed: {report.failure}"
    assert good_grasp["lift"] > 0.10, "the can should be 10 cm or more above the table after the hold"
    can_weight = good_grasp["station"].plant.CalcTotalMass(
        good_grasp["station"].plant_context(good_grasp["context"]),
        [good_grasp["station"].object_body.model_instance()]) * 9.81
    # The tare is the still hand's steady force, so the held load is the can's weight to a few
    # hundredths of a newton (one ringing sample as the tare was off by up to a newton).
    print(f"held load {report.held_load:.4f} N, can weight {can_weight:.4f} N")
    assert report.held_load == pytest.approx(can_weight, abs=0.05)
    # Held, the load is flat over the hold's last second (a pivoting object's creeps by tenths),
    # so the drift check passes it.
    print(f"hold load drift {report.hold_load_drift:.6f} N")
    assert report.hold_load_drift is not None and 0.0 <= report.hold_load_drift < HELD_DRIFT_LIMIT


def test_the_hold_fails_an_object_whose_load_still_drifts_and_not_one_held_still():
    config = ControllerConfig(max_hold_load_drift=0.1)
    # The drill pivoting on an edge: the reason says by how much.
    assert hold_failure(9.06, 0.27, config) == (f"{MOVING_IN_HAND}: its load drifted 0.270 N in the hold's last 1 s "
                                                f"(held: at most 0.1 N)")
    assert hold_failure(9.06, 0.004, config) is None  # held still
    assert hold_failure(9.06, None, config) is None  # no hold measured: the load decides alone
    assert hold_failure(0.02, 0.0, config) == "object slipped"  # an empty hand, whatever its drift
    assert hold_failure(9.06, 0.27, ControllerConfig()) is None  # unchecked by default
    with pytest.raises(ValueError, match="max_hold_load_drift must be a positive load"):
        ControllerConfig(max_hold_load_drift=0.0)


def test_the_closed_fingers_felt_the_can_where_it_stands(good_grasp):
    """The finger joints alone tell where the hand touched the can (`felt_finger_contacts`)."""
    felt = good_grasp["report"].felt_contacts
    station = good_grasp["station"]
    can = station.grasp_object.mesh.copy().apply_transform(station.X_WO_initial.GetAsMatrix4())
    distance = np.abs(trimesh.proximity.signed_distance(can, felt))
    print(f"felt {len(felt)} contacts, {np.round(distance * 1000, 1).tolist()} mm from the can")
    # The index, middle and ring fingers' pads wrap the can within a centimetre; the thumb
    # stopped short with its pad 3 cm off the can (the second attempt keeps only the contacts
    # on the view's estimate: `systems.pipeline`).
    assert len(felt) >= 3
    assert np.sum(distance < 0.012) >= 3


def test_the_grasp_as_executed_is_the_planned_one_and_classified_lifted(good_grasp):
    """What tells how a grasp went (`vhgrasp.evaluation.lift_failures`): the grasp frame when the
    fingers start closing (the approach stops on the can's top, within 2 cm of the plan) and the
    true can, where it stood until then and carried off the table by the lift."""
    evidence = grasp_evidence(good_grasp["report"], good_grasp["X_WG"], good_grasp["moments"],
                              lifted=good_grasp["lift"] > 0.10, rise_at_end=good_grasp["lift"], z_rest=good_grasp["z0"])
    assert evidence.force_stop and evidence.rise_after_lift > 0.10 and evidence.carried_rise > 0.10
    classified = lift_failures.classify_lift(evidence)
    print(f"executed grasp: {classified}")
    assert classified.failure_class == lift_failures.LIFTED
    assert classified.position_error < 0.02 and classified.angle_error < 3.0
    assert abs(classified.approach_offset) <= classified.position_error
    assert classified.object_shift < 0.005, "the approach left the can where it stood"


def test_approach_stops_within_5_mm_after_first_contact(good_grasp):
    log = good_grasp["log"]
    first = next(i for i, s in enumerate(log) if s["phase"] in (Phase.APPROACH, Phase.CLOSE) and s["touching"])
    # Where the hand is when the fingers start closing, 0.3 s after the stop.
    closing = [s for s in log if s["phase"] == Phase.CLOSE]
    assert closing, "the hand never started closing"
    settled = min(closing, key=lambda s: abs(s["t"] - (closing[0]["t"] + 0.3)))
    motion = np.linalg.norm(settled["gcp"] - log[first]["gcp"])
    assert motion < 0.005, f"the hand moved {motion * 1000:.1f} mm after the first contact"


def test_only_the_force_threshold_triggers_closing(good_grasp):
    log = good_grasp["log"]
    approach = [s for s in log if s["phase"] == Phase.APPROACH]
    assert approach and all(np.all(s["hand"] == 0.0) for s in approach), "no closing while approaching"
    events = good_grasp["report"].events
    trigger = next(e for e in events if e.phase == Phase.APPROACH and "force" in e.note)
    close = next(e for e in events if e.phase == Phase.CLOSE)
    assert close.time == pytest.approx(trigger.time)
    # ... before the planned distance was used up: the planned pose is 2 cm past the stop at most.
    assert "used up" not in " ".join(e.note for e in events)


@pytest.mark.parametrize("rise, expected, note", [
    # At the can's grasp height the fingertips meet the table before the planned pose.
    (0.0, lift_failures.COLLISION, "stopped on the table"),
    # Higher, the approach goes its whole way and the hand lifts nothing.
    (0.04, lift_failures.CLOSED_ON_NOTHING, "the object rose 0 mm")])
def test_grasp_beside_the_object_is_reported_as_slipped(rise, expected, note):
    station = build_station(StationConfig())
    X_WG = top_down_grasp(station, 0.6, 0.0)
    beside = RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, -0.12, rise])
    diagram, controller = build_closed_loop(station, [GraspTask(beside.GetAsMatrix4())],
                                            keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    simulator = Simulator(diagram, context)
    witness = GraspWitness(station, controller, simulator, context)
    witness.selected()
    while context.get_time() < 25.0:
        witness.advance_to(context.get_time() + 0.1)
        report = diagram.GetOutputPort("controller.report").Eval(context)
        if report.phase in (Phase.DONE, Phase.FAILED):
            break
    assert report.phase == Phase.FAILED and report.failure == "object slipped"
    assert not report.succeeded
    print(f"empty hand's held load {report.held_load:.4f} N")
    assert abs(report.held_load) < 0.05, "an empty hand reads its tare"
    # How it failed, from the controller's report and the true can (`vhgrasp.evaluation.lift_failures`).
    z0 = station.X_WO_initial.translation()[2]
    classified = lift_failures.classify_lift(grasp_evidence(
        report, beside.GetAsMatrix4(), witness.moments, lifted=False, failure=report.failure, z_rest=z0,
        rise_at_end=station.object_pose(context).translation()[2] - z0))
    print(classified)
    assert classified.failure_class == expected and note in classified.notes[0], classified
    assert witness.moments.bottom_rise_in_lift < 0.005 and classified.object_shift < 0.005


def test_a_failed_grasp_with_recovery_ends_open_and_home_ready_for_another():
    station = build_station(StationConfig())
    X_WG = top_down_grasp(station, 0.6, 0.0)
    beside = RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, -0.12, 0.04])
    diagram, controller = build_closed_loop(station, [GraspTask(beside.GetAsMatrix4(), recover=True)],
                                            keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    simulator = Simulator(diagram, context)
    report = run_until_finished(diagram, context, simulator, timeout=40.0)
    assert report.phase == Phase.FAILED and report.failure == "object slipped" and report.recovered
    phases = [e.phase for e in report.events]
    assert phases.index(Phase.RECOVER) > phases.index(Phase.HOLD)
    assert len(report.felt_contacts) == 0, "the fingers closed on nothing"
    controller_context = controller.GetMyContextFromRoot(context)
    assert np.all(controller.GetOutputPort("hand.motor_command").Eval(controller_context) == 0.0)
    q = station.diagram.GetOutputPort("arm.position_measured").Eval(station.diagram.GetMyContextFromRoot(context))
    assert np.abs(q - controller.motion.home).max() < 0.02


def test_a_hold_whose_load_drifts_beyond_the_limit_fails_and_recovers_for_another_attempt():
    """The drift check in the loop: the held can's load varies by about 1e-6 N over the hold's
    last second, so a limit below that fails the grasp as one moving in the hand would be, and
    the recovery opens the hand and goes home, as after a slip."""
    station = build_station(StationConfig())
    X_WG = top_down_grasp(station, 0.6, 0.0)
    diagram, controller = build_closed_loop(station, [GraspTask(X_WG.GetAsMatrix4(), recover=True)],
                                            ControllerConfig(max_hold_load_drift=1e-9),
                                            keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    report = run_until_finished(diagram, context, Simulator(diagram, context), timeout=40.0)
    assert report.phase == Phase.FAILED and report.failure.startswith(MOVING_IN_HAND) and report.recovered
    assert report.held_load > 2.0 and report.hold_load_drift > 1e-9  # the can was in the hand, its load steady
    phases = [e.phase for e in report.events]
    assert phases.index(Phase.RECOVER) > phases.index(Phase.HOLD)


@pytest.mark.parametrize("start, direction", [((0.66, -0.30, 0.05), (0.0, 1.0, 0.0)),
                                              ((0.66, -0.20, 0.16), (0.0, 0.0, -1.0))])
def test_touch_finds_the_surface_without_moving_the_object(start, direction):
    station = build_station(StationConfig())
    diagram, _ = build_closed_loop(station, [TouchTask(np.array(start), np.array(direction))],
                                   keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    report = run_until_finished(diagram, context, Simulator(diagram, context), timeout=40.0)
    assert report.succeeded, report.failure
    assert report.touch_results == ["contact"]
    truth = station.grasp_object.mesh.copy().apply_transform(station.X_WO_initial.GetAsMatrix4())
    _, distance, _ = trimesh.proximity.closest_point(truth, np.array(report.contacts))
    assert distance[0] < 0.005, f"contact {distance[0] * 1000:.1f} mm from the true surface"
    moved = np.linalg.norm(station.object_pose(context).translation() - station.X_WO_initial.translation())
    assert moved < 0.01
    # The finger went back the way it came: the arm is home, out of the camera's view.
    np.testing.assert_allclose(station.arm_positions(context), station.config.robot.arm_home, atol=0.02)


def test_unreachable_grasp_fails_with_that_reason():
    station = build_station(StationConfig())
    X_WG = top_down_grasp(station, 0.6, 0.0)
    far = RigidTransform(X_WG.rotation(), [1.8, 0.6, 0.1])  # 1.9 m from the shoulder
    diagram, _ = build_closed_loop(station, [GraspTask(far.GetAsMatrix4())])
    context = diagram.CreateDefaultContext()
    report = run_until_finished(diagram, context, Simulator(diagram, context), timeout=5.0)
    assert report.failure == "unreachable"


def _touch_in_the_air_with_stuck_ik(monkeypatch, stuck, max_travel):
    """Run one touch in free air along -y whose differential IK step returns None where
    `stuck(velocity @ direction, dt)` says so; the controller report."""
    from vhgrasp.robot import armar6
    from vhgrasp.robot.motion import MotionPlanner

    direction = np.array([0.0, -1.0, 0.0])
    step = MotionPlanner.cartesian_step

    def patched(self, q_arm, velocity, dt, frame="gcp"):
        if frame == armar6.FINGERTIP_FRAME and stuck(velocity @ direction, dt):
            return None
        return step(self, q_arm, velocity, dt, frame)

    monkeypatch.setattr(MotionPlanner, "cartesian_step", patched)
    station = build_station(StationConfig())
    in_the_air = TouchTask(np.array([0.6, -0.45, 0.25]), direction, max_travel=max_travel)
    diagram, _ = build_closed_loop(station, [in_the_air], keep_out=(object_box(station),))
    context = diagram.CreateDefaultContext()
    return run_until_finished(diagram, context, Simulator(diagram, context), timeout=40.0)


def test_a_touch_the_arm_cannot_finish_is_given_up_not_the_run(monkeypatch):
    """A touch is information: one whose straight path gets the arm stuck (here: the
    differential IK refuses after 2 cm) is reported "unreachable", the finger goes back, and
    the plan goes on (DONE, no failure)."""
    touches = []

    def after_2_cm(along, dt):
        if along > 0:
            touches.append(1)
        return along > 0 and len(touches) * dt * 0.03 > 0.02

    report = _touch_in_the_air_with_stuck_ik(monkeypatch, after_2_cm, max_travel=0.2)
    assert report.touch_results == ["unreachable"]
    assert report.succeeded, report.failure


def test_a_retract_the_arm_cannot_finish_ends_where_it_is_and_the_plan_goes_on(monkeypatch):
    """The finger goes back along the touch line as far as the arm can; then it goes home."""
    report = _touch_in_the_air_with_stuck_ik(monkeypatch, lambda along, dt: along < 0, max_travel=0.03)
    assert report.touch_results == ["no contact"]
    assert report.succeeded, report.failure
