"""Closed-loop arm and hand control: touches (S2) and grasps (S8) watched by the wrist sensor.

`ArmHandController` is a LeafSystem that runs a list of tasks against the
station's `arm.position_measured` and `wrist.force_torque` and drives its
`arm.position_command` and `hand.motor_command`:

- `TouchTask` (S2): the open hand's middle fingertip goes to the touch's start,
  pointing along the touch direction, waits still (the force sensor is tared),
  then moves along the direction at constant Cartesian speed until the force
  rises above a threshold; the fingertip position (from the measured joints)
  is the contact; then it backs off to the start and goes back the way it came.
- `GraspTask` (S8): joint-space move to the pre-grasp pose (the grasp backed
  off along its approach), a still wait (tare), the approach along the
  approach vector at constant Cartesian velocity until force is detected or
  the planned distance is used up, both motors closed, a lift, a hold; the
  wrist sensor then tells whether the object is still in the hand.

Cartesian motion is velocity control: Drake's differential inverse kinematics
turns the hand's desired spatial velocity into joint velocities (joint and
speed limits respected), which are integrated into the position command.
The controller knows only what the robot knows: its joint angles and the
wrist wrench; it never reads the object's pose.

Phases (output `controller.phase`, the numeric value of `Phase`): idle, move,
touch, retract, approach, close, lift, hold, done, failed. Failures are named
in the report: "unreachable", "no contact", "object slipped", "timeout".
"""

from __future__ import annotations

import copy
import enum
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from vhgrasp import armar6
from vhgrasp.robot import ArmKinematics


class Phase(enum.IntEnum):
    IDLE = 0
    MOVE = 1
    TOUCH = 2
    RETRACT = 3
    APPROACH = 4
    CLOSE = 5
    LIFT = 6
    HOLD = 7
    DONE = 8
    FAILED = 9


@dataclass
class ControllerParams:
    """Speeds, thresholds and timing of the controller.

    Args:
        period: control update period (s).
        joint_speed: peak joint speed of free-space moves (rad/s); a move lasts
            at least `min_move_time`.
        settle_time: still wait before a force-watched motion; the wrist wrench at its end is
            the tare.
        touch_speed, touch_force_threshold: fingertip speed (m/s) and the force rise (N) that
            ends a touch. Slow and light so the object is not knocked away.
        approach_speed, approach_force_threshold: the same for the grasp approach.
        close_time: time the motors get to close (the driver closes in 0.8 s).
        lift_height, lift_speed: how far (m) and fast (m/s) the hand rises after closing.
        hold_time: how long the object is held in the air (s).
        min_held_load: wrist load (N, along gravity, above the tare) below which the object
            counts as slipped out of the hand.
        cartesian_joint_speed: joint speed limit of the differential IK (rad/s).
        ik_restarts: random restarts of the inverse kinematics of a task's start pose.
        touch_max_tilt: largest angle (rad) between the finger and the touch direction. The
            fingertip is a hemisphere, so a tilted finger still leads with its tip; the contact
            is taken as the tip centre plus its radius along the direction. Straight-on touches
            of the object's far side are out of the arm's reach; tilted ones are not.
        via_height: how far above a task's start pose the hand passes on its way there (m).
    """

    period: float = 0.01
    joint_speed: float = 1.0
    min_move_time: float = 1.0
    settle_time: float = 0.3
    touch_speed: float = 0.03
    touch_force_threshold: float = 1.5
    approach_speed: float = 0.04
    approach_force_threshold: float = 3.0
    close_time: float = 1.2
    lift_height: float = 0.15
    lift_speed: float = 0.1
    hold_time: float = 2.0
    min_held_load: float = 0.3
    cartesian_joint_speed: float = 1.0
    ik_restarts: int = 10
    touch_max_tilt: float = 0.9
    via_height: float = 0.2


@dataclass
class TouchTask:
    """A straight fingertip touch: from `start` (m, world) along unit `direction` for at most `max_travel`."""

    start: np.ndarray
    direction: np.ndarray
    max_travel: float = 0.15


@dataclass
class GraspTask:
    """A power grasp at X_WG (grasp frame G: z = approach). The hand starts `pregrasp_distance`
    back along the approach and may go `extra_travel` past the planned pose before closing."""

    X_WG: np.ndarray
    pregrasp_distance: float = 0.15
    extra_travel: float = 0.02


@dataclass
class TaskPlan:
    """Tasks handed to the controller through its `controller.tasks` input. A plan with a new
    `plan_id` starts once the controller has finished the previous one (phase done)."""

    plan_id: int = 0
    tasks: list = field(default_factory=list)


@dataclass
class ControllerEvent:
    time: float
    phase: Phase
    note: str = ""


@dataclass
class ControllerReport:
    """What the controller did: the phase log, touch contacts, and how the tasks ended."""

    phase: Phase = Phase.IDLE
    plan_id: int = 0  # the plan the phase belongs to
    events: list[ControllerEvent] = field(default_factory=list)
    contacts: list[np.ndarray] = field(default_factory=list)  # fingertip at each touch's contact
    touch_results: list[str] = field(default_factory=list)  # "contact" / "no contact" / "unreachable"
    failure: str | None = None
    grasp_contact_time: float | None = None
    held_load: float | None = None  # N along gravity, object weight seen at the wrist

    @property
    def succeeded(self) -> bool:
        return self.phase == Phase.DONE and self.failure is None


@dataclass
class _Segment:
    kind: str  # move, dwell, cartesian, close, open, check_load
    phase: Phase
    duration: float = 0.0
    q_target: np.ndarray | None = None
    velocity: np.ndarray | None = None  # hand frame's linear velocity (m/s, world)
    distance: float = 0.0
    frame: str = "gcp"
    force_threshold: float | None = None
    on_contact: str = ""  # "touch" (record, continue) or "grasp" (stop, continue)
    tare: bool = False
    task_index: int = 0


@dataclass
class _State:
    q_command: np.ndarray
    hand_command: np.ndarray
    segments: list[_Segment]
    segment_start: float = 0.0
    q_at_segment_start: np.ndarray | None = None
    travelled: float = 0.0
    tare_W: np.ndarray | None = None  # wrist force in the world at the last tare
    grasp_tare_W: np.ndarray | None = None
    contact_position: np.ndarray | None = None
    touch_travel: float = 0.0  # how far the last touch went: its retract goes back as far
    report: ControllerReport = field(default_factory=ControllerReport)
    started: bool = False
    tasks: list = field(default_factory=list)


class ArmHandController(LeafSystem):
    """Runs `tasks` (TouchTask / GraspTask) in order, then goes home (after touches) or holds.

    With `tasks=None` the tasks come through the abstract input `controller.tasks` (a TaskPlan):
    the controller holds still until a plan arrives, runs it, and takes the next plan (a new
    plan_id) once done. A failed plan ends the controller's work (phase failed).

    `kinematics`: the station's arm (`systems.station.station_kinematics`), which knows where
    the robot stands and the table it plans around.

    Inputs: arm.position_measured (8), wrist.force_torque (6: torque, force on the arm, palm frame),
            controller.tasks (only with tasks=None).
    Outputs: arm.position_command (8), hand.motor_command (2), controller.phase (1),
             controller.report (abstract ControllerReport).
    """

    def __init__(self, tasks: list | None, kinematics: ArmKinematics, params: ControllerParams | None = None):
        super().__init__()
        self.set_name("arm_hand_controller")
        self.params = params or ControllerParams()
        if not kinematics.obstacles:
            raise ValueError("ArmHandController needs kinematics that know the table: "
                             "systems.station.station_kinematics(config)")
        self.kinematics = kinematics
        self.placement = kinematics.placement
        self._q_home = np.asarray(self.placement.arm_home, float)
        self._arm_port = self.DeclareVectorInputPort("arm.position_measured", 8)
        self._wrist_port = self.DeclareVectorInputPort("wrist.force_torque", 6)
        self._plan_port = (self.DeclareAbstractInputPort("controller.tasks", AbstractValue.Make(TaskPlan()))
                           if tasks is None else None)
        initial = _State(q_command=self._q_home.copy(), hand_command=np.zeros(2), segments=[],
                         tasks=list(tasks or []))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.params.period, 0.0, self._update)
        state_only = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("arm.position_command", 8, self._calc_arm, prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("hand.motor_command", 2, self._calc_hand, prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("controller.phase", 1, self._calc_phase, prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("controller.report", lambda: AbstractValue.Make(ControllerReport()),
                                       self._calc_report, prerequisites_of_calc=state_only)

    # --- outputs -----------------------------------------------------------
    def _state(self, context) -> _State:
        return context.get_abstract_state(self._state_index).get_value()

    def _calc_arm(self, context, output):
        output.SetFromVector(self._state(context).q_command)

    def _calc_hand(self, context, output):
        output.SetFromVector(self._state(context).hand_command)

    def _calc_phase(self, context, output):
        output.SetFromVector([float(self._state(context).report.phase)])

    def _calc_report(self, context, output):
        output.set_value(copy.deepcopy(self._state(context).report))

    # --- planning of segments ---------------------------------------------------
    def _move(self, q_from, q_to, phase: Phase, task_index: int) -> _Segment:
        span = float(np.max(np.abs(np.asarray(q_to) - q_from)))
        duration = max(self.params.min_move_time, 1.5 * span / self.params.joint_speed)
        return _Segment("move", phase, duration=duration, q_target=np.asarray(q_to, float), task_index=task_index)

    def _moves(self, q_from, q_to, task_index: int) -> list[_Segment] | None:
        """Joint-space moves from q_from to q_to clear of the table: straight, else through home;
        none when the arm is already there."""
        if np.max(np.abs(np.asarray(q_to, float) - q_from)) < 1e-3:
            return []
        k = self.kinematics
        for waypoints in ([q_from, q_to], [q_from, self._q_home, q_to]):
            waypoints = [np.asarray(q, float) for q in waypoints]
            if all(k.path_is_clear(a, b) for a, b in zip(waypoints[:-1], waypoints[1:])):
                return [self._move(a, b, Phase.MOVE, task_index) for a, b in zip(waypoints[:-1], waypoints[1:])]
        return None

    def _reach(self, solve, q_from, task_index: int) -> list[_Segment] | None:
        """Moves to the configuration `solve(offset, seed)` gives for the task's start pose.

        The hand first goes to the pose raised by `via_height` (seeded from where the arm is),
        then down to the pose itself, seeded from the raised one: both on one IK branch, so the
        last joint-space move is short and near-vertical, clear of the table and, coming from
        above, of the object beside the pose.
        """
        raised = solve(np.array([0.0, 0.0, self.params.via_height]), q_from)
        if raised.success:
            target = solve(np.zeros(3), raised.q_arm)
            if target.success and self.kinematics.path_is_clear(raised.q_arm, target.q_arm):
                to_raised = self._moves(q_from, raised.q_arm, task_index)
                if to_raised is not None:
                    return to_raised + [self._move(raised.q_arm, target.q_arm, Phase.MOVE, task_index)]
        # No way down from above: straight there (or through home), if that is clear.
        direct = solve(np.zeros(3), q_from)
        return self._moves(q_from, direct.q_arm, task_index) if direct.success else None

    def _differential_ik_step(self, q_arm, velocity, dt: float, frame: str = "gcp"):
        """One step of the Cartesian segments: `frame` moved at `velocity` (m/s) for `dt` by the
        differential IK (limits, joint speed). (next arm joints, distance moved) or None when stuck."""
        V_WE = np.concatenate([np.zeros(3), velocity])
        qdot = self.kinematics.arm_velocity(q_arm, V_WE, dt, frame=frame,
                                            joint_speed_limit=self.params.cartesian_joint_speed)
        if qdot is None:
            return None
        q_next = q_arm + qdot * dt
        return q_next, float(np.linalg.norm(self.kinematics.jacobian(q_next, frame)[3:] @ qdot)) * dt

    def _cartesian_path_is_feasible(self, q_start, legs, step: float = 0.01) -> bool:
        """Whether the gcp can follow `legs` [(velocity, distance), ...] one after the other from
        `q_start` with the controller's own Cartesian step, at `step` (m) resolution: False when
        the IK is stuck, makes less than half the commanded progress, or brings an arm link
        into an obstacle (a forearm on the table stops the approach by its force, short of the
        grasp, as if the object had been met)."""
        q = np.asarray(q_start, float)
        for velocity, distance in legs:
            dt = step / float(np.linalg.norm(velocity))
            travelled = 0.0
            while travelled < distance - 1e-9:
                moved = self._differential_ik_step(q, velocity, dt)
                if moved is None or moved[1] < 0.5 * step:
                    return False
                q, achieved = moved
                travelled += achieved
                if self.kinematics.arm_clearance_at(q) <= 0.0:
                    return False
        return True

    def can_execute(self, task, q_from=None) -> bool:
        """Whether the controller can start `task` from `q_from` (default: home): its start pose
        is reachable and a collision-free way there exists (the same planning as when it runs)."""
        q_from = self._q_home if q_from is None else np.asarray(q_from, float)
        return not isinstance(self._expand(task, 0, q_from), str)

    def _expand(self, task, task_index: int, q_from: np.ndarray) -> list[_Segment] | str:
        """The segments of one task, or the reason it cannot start."""
        p = self.params
        if isinstance(task, TouchTask):
            direction = np.asarray(task.direction, float)
            direction = direction / np.linalg.norm(direction)
            # As straight as the arm allows: a tilted hand may lead with another finger.
            moves = None
            tip_start = task.start - armar6.PHALANX_RADIUS * direction
            for tilt in (p.touch_max_tilt / 4, p.touch_max_tilt / 2, p.touch_max_tilt):
                def solve(offset, seed, tilt=tilt):
                    return self.kinematics.solve_pointing(tip_start + offset, direction, q_seed=seed,
                                                          restarts=p.ik_restarts, angle_tolerance=tilt)
                moves = self._reach(solve, q_from, task_index)
                if moves is not None:
                    break
            if moves is None:
                return "unreachable"
            back = _Segment("cartesian", Phase.RETRACT, velocity=-direction * 2 * p.touch_speed, distance=0.0,
                            frame=armar6.FINGERTIP_FRAME, task_index=task_index)
            # Then the way in, backwards, to where the task began: the touch leaves the arm where
            # the next task's planning (and the sequencer's feasibility checks) assume it is, and
            # not beside the object, in the camera's view of it.
            starts = [q_from] + [m.q_target for m in moves[:-1]]
            way_back = [self._move(m.q_target, q, Phase.RETRACT, task_index) for m, q in zip(moves[::-1], starts[::-1])]
            return moves + [
                    _Segment("dwell", Phase.MOVE, duration=p.settle_time, tare=True, task_index=task_index),
                    _Segment("cartesian", Phase.TOUCH, velocity=direction * p.touch_speed, distance=task.max_travel,
                             frame=armar6.FINGERTIP_FRAME, force_threshold=p.touch_force_threshold,
                             on_contact="touch", task_index=task_index),
                    back] + way_back
        if isinstance(task, GraspTask):
            X_WG = RigidTransform(np.asarray(task.X_WG, float))
            approach = X_WG.rotation().matrix()[:, 2]
            pregrasp = RigidTransform(X_WG.rotation(), X_WG.translation() - task.pregrasp_distance * approach)
            def solve(offset, seed):
                return self.kinematics.solve(RigidTransform(pregrasp.rotation(), pregrasp.translation() + offset),
                                             q_seed=seed, restarts=p.ik_restarts)
            moves = self._reach(solve, q_from, task_index)
            if moves is None:
                return "unreachable"
            # The straight approach and the lift are differential IK in the loop: check they do
            # not run into a joint limit from where the moves end (else the grasp would fail
            # "unreachable" halfway, after the object was already touched).
            path = [(approach * p.approach_speed, task.pregrasp_distance + task.extra_travel),
                    (np.array([0.0, 0.0, p.lift_speed]), p.lift_height)]
            if not self._cartesian_path_is_feasible(moves[-1].q_target if moves else q_from, path):
                return "unreachable"
            return moves + [
                    _Segment("open", Phase.MOVE, task_index=task_index),
                    _Segment("dwell", Phase.MOVE, duration=p.settle_time, tare=True, task_index=task_index),
                    _Segment("cartesian", Phase.APPROACH, velocity=approach * p.approach_speed,
                             distance=task.pregrasp_distance + task.extra_travel,
                             force_threshold=p.approach_force_threshold, on_contact="grasp", task_index=task_index),
                    _Segment("close", Phase.CLOSE, duration=p.close_time, task_index=task_index),
                    _Segment("cartesian", Phase.LIFT, velocity=np.array([0.0, 0.0, p.lift_speed]),
                             distance=p.lift_height, task_index=task_index),
                    _Segment("dwell", Phase.HOLD, duration=p.hold_time, task_index=task_index),
                    _Segment("check_load", Phase.HOLD, task_index=task_index)]
        raise TypeError(f"unknown task {task!r}: use TouchTask or GraspTask")

    # --- the update -----------------------------------------------------------------
    def _wrist_force_W(self, context, q_measured) -> np.ndarray:
        R_WP = self.kinematics.frame_pose(q_measured, "palm").rotation().matrix()
        return R_WP @ self._wrist_port.Eval(context)[3:]

    def _log(self, state: _State, t: float, phase: Phase, note: str = ""):
        if state.report.phase != phase or note:
            state.report.events.append(ControllerEvent(t, phase, note))
        state.report.phase = phase

    def _fail(self, state: _State, t: float, reason: str):
        state.report.failure = reason
        state.segments = []
        self._log(state, t, Phase.FAILED, reason)

    def _next_task(self, state: _State, t: float, task_index: int) -> bool:
        """Queue the segments of the tasks from `task_index` on; False when one cannot start."""
        tasks = state.tasks
        while task_index < len(tasks):
            task = tasks[task_index]
            expanded = self._expand(task, task_index, state.q_command)
            if isinstance(expanded, str):
                if isinstance(task, TouchTask):  # a touch that cannot be made is skipped, and said so
                    state.report.touch_results.append(expanded)
                    self._log(state, t, state.report.phase, f"touch {task_index}: {expanded}")
                    task_index += 1
                    continue
                self._fail(state, t, expanded)
                return False
            state.segments = expanded
            return True
        # All tasks done: after touches only, go home with the hand open (once).
        going_home = task_index > len(tasks)
        if not going_home and tasks and all(isinstance(task, TouchTask) for task in tasks):
            state.segments = self._moves(state.q_command, self._q_home, len(tasks)) or []
            return True
        state.segments = []
        return True

    def _update(self, context, discrete_state):
        # The update's output already holds Drake's own (deep) copy of the context's state:
        # it is changed in place, not copied again.
        state = discrete_state.get_mutable_abstract_state(self._state_index).get_mutable_value()
        t = context.get_time()
        q_measured = self._arm_port.Eval(context)
        if not state.started:
            state.started = True
            state.q_command = q_measured.copy()
            state.segment_start = t
            if self._plan_port is None and not self._start_tasks(state, t, q_measured):
                discrete_state.get_mutable_abstract_state(self._state_index).set_value(state)
                return
        if self._plan_port is not None and state.report.phase in (Phase.IDLE, Phase.DONE):
            plan = self._plan_port.Eval(context)
            if plan.plan_id != state.report.plan_id and plan.tasks:
                state.tasks = list(plan.tasks)
                state.report.plan_id = plan.plan_id
                if not self._start_tasks(state, t, q_measured):
                    discrete_state.get_mutable_abstract_state(self._state_index).set_value(state)
                    return
        self._step(state, context, t, q_measured)
        discrete_state.get_mutable_abstract_state(self._state_index).set_value(state)

    def _start_tasks(self, state: _State, t: float, q_measured) -> bool:
        if not self._next_task(state, t, 0):
            return False
        self._begin(state, t, q_measured)
        return True

    def _begin(self, state: _State, t: float, q_measured):
        state.segment_start = t
        state.q_at_segment_start = state.q_command.copy()
        state.travelled = 0.0
        if state.segments:
            self._log(state, t, state.segments[0].phase)
        elif state.report.phase != Phase.FAILED:
            self._log(state, t, Phase.DONE)

    def _finish_segment(self, state: _State, context, t: float, q_measured):
        finished = state.segments.pop(0)
        if not state.segments:
            if not self._next_task(state, t, finished.task_index + 1):
                return
        self._begin(state, t, q_measured)

    def _step(self, state: _State, context, t: float, q_measured):
        if not state.segments:
            return
        p = self.params
        seg = state.segments[0]
        elapsed = t - state.segment_start
        if seg.kind == "move":
            s = min(1.0, elapsed / seg.duration)
            w = 0.5 - 0.5 * np.cos(np.pi * s)
            state.q_command = (1 - w) * state.q_at_segment_start + w * seg.q_target
            if s >= 1.0:
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "dwell":
            if elapsed >= seg.duration:
                if seg.tare:
                    state.tare_W = self._wrist_force_W(context, q_measured)
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "open":
            state.hand_command = np.zeros(2)
            self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "close":
            state.hand_command = np.ones(2)
            if elapsed >= seg.duration:
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "check_load":
            load = float(-(self._wrist_force_W(context, q_measured) - state.grasp_tare_W)[2])
            state.report.held_load = load
            if load < p.min_held_load:
                self._fail(state, t, "object slipped")
                return
            self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "cartesian":
            self._cartesian_step(state, context, t, q_measured, seg)

    def _cartesian_step(self, state: _State, context, t: float, q_measured, seg: _Segment):
        p = self.params
        if seg.phase == Phase.RETRACT:
            seg.distance = state.touch_travel
        if seg.force_threshold is not None and state.tare_W is not None:
            force_rise = np.linalg.norm(self._wrist_force_W(context, q_measured) - state.tare_W)
            if force_rise > seg.force_threshold:
                self._on_contact(state, context, t, q_measured, seg)
                return
        if state.travelled >= seg.distance:
            if seg.on_contact == "touch":
                state.report.touch_results.append("no contact")
                self._log(state, t, seg.phase, f"touch {seg.task_index}: no contact within {seg.distance:.2f} m")
                state.touch_travel = state.travelled
            elif seg.on_contact == "grasp":
                # The planned distance is used up without a force: close anyway (S8 of the paper).
                state.grasp_tare_W = state.tare_W
                self._log(state, t, seg.phase, "approach distance used up without contact")
            self._finish_segment(state, context, t, q_measured)
            return
        if seg.on_contact == "grasp" and state.grasp_tare_W is None:
            state.grasp_tare_W = state.tare_W
        # Ramp the speed up over the first 0.1 s so the start does not jolt the wrist sensor.
        ramp = min(1.0, (t - state.segment_start) / 0.1 + p.period / 0.1)
        moved = self._differential_ik_step(state.q_command, seg.velocity * ramp, p.period, seg.frame)
        if moved is None:
            if seg.on_contact == "touch":
                # A touch is information, not the task: one the arm cannot finish is given up
                # (and said so), the finger goes back, the next touch or the grasp follows.
                state.report.touch_results.append("unreachable")
                self._log(state, t, seg.phase, f"touch {seg.task_index}: unreachable after {state.travelled:.3f} m")
                state.touch_travel = state.travelled
                self._finish_segment(state, context, t, q_measured)
                return
            if seg.phase == Phase.RETRACT:
                # Back as far as the arm goes along the touch line; the way back follows.
                self._log(state, t, seg.phase, f"retract stopped after {state.travelled:.3f} m: unreachable")
                self._finish_segment(state, context, t, q_measured)
                return
            self._fail(state, t, "unreachable")
            return
        state.q_command, achieved = moved
        state.travelled += achieved

    def _on_contact(self, state: _State, context, t: float, q_measured, seg: _Segment):
        tip = self.kinematics.frame_pose(q_measured, seg.frame).translation()
        if seg.on_contact == "touch":
            # The leading point of the fingertip's hemisphere (the frame is at its centre).
            tip = tip + armar6.PHALANX_RADIUS * seg.velocity / np.linalg.norm(seg.velocity)
            state.report.contacts.append(tip)
            state.report.touch_results.append("contact")
            state.touch_travel = state.travelled
            self._log(state, t, seg.phase, f"touch {seg.task_index}: contact at {np.round(tip, 3).tolist()}")
        else:
            state.report.grasp_contact_time = t
            state.contact_position = tip
            self._log(state, t, seg.phase, "force detected: closing")
        # Stop where the arm is now: no further motion into the object.
        state.q_command = q_measured.copy()
        self._finish_segment(state, context, t, q_measured)


def build_closed_loop(station, tasks: list, params: ControllerParams | None = None,
                      keep_out: tuple = ()):
    """A Diagram of `station` driven by an ArmHandController running `tasks`.

    Args:
        station: a built `systems.station.Station` (its diagram becomes a subsystem).
        keep_out: extra `ObstacleBox`es the free-space moves avoid (such as the estimated
            object's bounding box); the table is always avoided.
    Returns: (diagram, controller).
    """
    from pydrake.systems.framework import DiagramBuilder

    from systems.station import station_kinematics

    kinematics = station_kinematics(station.config, extra_obstacles=keep_out)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    controller = builder.AddSystem(ArmHandController(tasks, kinematics, params))
    for name in ("arm.position_command", "hand.motor_command"):
        builder.Connect(controller.GetOutputPort(name), station.diagram.GetInputPort(name))
    for name in ("arm.position_measured", "wrist.force_torque"):
        builder.Connect(station.diagram.GetOutputPort(name), controller.GetInputPort(name))
    for name in ("controller.phase", "controller.report"):
        builder.ExportOutput(controller.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("closed_loop")
    return diagram, controller


def run_until_finished(diagram, context, simulator, timeout: float, check_period: float = 0.1):
    """Advances until the controller reports done or failed (or `timeout` s); returns the report."""
    report_port = diagram.GetOutputPort("controller.report")
    while context.get_time() < timeout:
        simulator.AdvanceTo(context.get_time() + check_period)
        report = report_port.Eval(context)
        if report.phase in (Phase.DONE, Phase.FAILED):
            return report
    report = report_port.Eval(context)
    if report.phase not in (Phase.DONE, Phase.FAILED):
        report.failure = "timeout"
        report.phase = Phase.FAILED
    return report
