"""Closed-loop arm and hand control: touches (S2) and grasps (S8) watched by the wrist sensor.

`ArmHandController` is a LeafSystem that runs a list of tasks against the
station's `arm.position_measured` and `wrist.force_torque` and drives its
`arm.position_command` and `hand.motor_command`. What each task does, and the
way there, is planned by `vhgrasp.robot.motion.MotionPlanner` (joint-space moves clear
of the table, still waits, Cartesian motions, hand open and close, a load
check); this system runs those segments in the loop:

- `TouchTask` (S2): the touch ends when the wrist force rises above a threshold; the
  fingertip position (from the measured joints) is the contact; the finger backs off
  along the touch line as far as it went, then goes back the way it came.
- `GraspTask` (S8): the approach ends when force is detected or the planned distance is
  used up; both motors close, the hand lifts and holds; the wrist sensor then tells
  whether the object is still in the hand. Once closed, the finger joints tell where the
  fingers touched something (`vhgrasp.robot.felt_contacts`). A grasp task with `recover`
  that fails after the arm moved (the object slipped, the arm's reach ended the approach)
  opens the hand, rises and goes home (phase recover), then reports failed, recovered: the
  controller then takes the next plan, another attempt.

Cartesian motion is velocity control: Drake's differential inverse kinematics
turns the hand's desired spatial velocity into joint velocities (joint and
speed limits respected), which are integrated into the position command
(`MotionPlanner.cartesian_step`, the step the planner checks grasps with).
The controller knows only what the robot knows: its joint angles and the
wrist wrench; it never reads the object's pose.

Phases (output `controller.phase`, the numeric value of `Phase`): idle, move,
touch, retract, approach, close, lift, hold, done, failed, recover. Failures are named
in the report: "unreachable", "no contact", "object slipped", "object moving in the hand: ..."
(`vhgrasp.robot.motion.hold_failure`), "timeout".
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from vhgrasp.robot import armar6
from vhgrasp.robot.felt_contacts import felt_finger_contacts
from vhgrasp.robot.hand import KinematicHand
from vhgrasp.robot.motion import (HOLD_DRIFT_WINDOW, ControllerConfig, GraspTask, MotionPlanner, Phase, Segment,
                                  TouchTask, hold_failure)
from vhgrasp.robot.kinematics import ArmKinematics

# The task types and the controller's settings are the motion planner's; they are named here
# too because the controller's users (the pipeline, the world script, tests) build them.
__all__ = ["ArmHandController", "ControllerConfig", "ControllerEvent", "ControllerReport", "GraspTask", "Phase",
           "TaskPlan", "TouchTask", "build_closed_loop", "run_until_finished"]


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
    # How much that load still changed over the hold's last `HOLD_DRIFT_WINDOW` s (N, max - min):
    # a held object's is flat to hundredths of a newton, one that pivots on the table on an
    # edge still creeps by tenths (`ControllerConfig.max_hold_load_drift` fails such a grasp).
    hold_load_drift: float | None = None
    # The grasp frame (4 x 4, world, from the measured joints) when the fingers start closing:
    # the grasp as executed, against the one planned (`vhgrasp.evaluation.lift_failures`).
    grasp_pose_at_close: np.ndarray | None = None
    # Where the closed fingers touched something (K, 3, world; `felt_finger_contacts` of the
    # measured hand and arm joints), of the last grasp; empty before a grasp closed.
    felt_contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # A failed grasp with `recover` ended with the hand open and the arm home: a next plan may start.
    recovered: bool = False

    @property
    def succeeded(self) -> bool:
        return self.phase == Phase.DONE and self.failure is None


@dataclass
class _State:
    q_command: np.ndarray
    hand_command: np.ndarray
    segments: list[Segment]
    segment_start: float = 0.0
    q_at_segment_start: np.ndarray | None = None
    travelled: float = 0.0
    tare_W: np.ndarray | None = None  # wrist force in the world at the last tare
    tare_samples: list = field(default_factory=list)  # wrist forces (world) of the tared wait so far
    hold_loads: list = field(default_factory=list)  # the hold's tared loads along gravity so far (N)
    grasp_tare_W: np.ndarray | None = None
    contact_position: np.ndarray | None = None
    touch_travel: float = 0.0  # how far the last touch went: its retract goes back as far
    report: ControllerReport = field(default_factory=ControllerReport)
    started: bool = False
    tasks: list = field(default_factory=list)
    recovering: bool = False  # running `MotionPlanner.recovery` after a failed grasp
    current_task: int = -1  # the task whose segments run (-1: none started yet)


class ArmHandController(LeafSystem):
    """Runs `tasks` (TouchTask / GraspTask) in order, then goes home (after touches) or holds.

    With `tasks=None` the tasks come through the abstract input `controller.tasks` (a TaskPlan):
    the controller holds still until a plan arrives, runs it, and takes the next plan (a new
    plan_id) once done. A failed plan ends the controller's work (phase failed).

    Args:
        tasks: the tasks to run, or None to take them from the `controller.tasks` input.
        kinematics: the station's arm (`systems.station.station_kinematics`), which knows where
            the robot stands and the table it plans around.
        config: speeds, thresholds and timing.

    Attributes:
        motion: the `MotionPlanner` the tasks are expanded by; `motion.can_execute(task)` says
            whether the controller could start a task from home.

    Inputs: arm.position_measured (8), wrist.force_torque (6: torque, force on the arm, palm frame),
            hand.joint_positions (14, optional: without it no contacts are felt), controller.tasks
            (only with tasks=None).
    Outputs: arm.position_command (8), hand.motor_command (2), controller.phase (1),
             controller.report (abstract ControllerReport).
    """

    def __init__(self, tasks: list | None, kinematics: ArmKinematics, config: ControllerConfig = ControllerConfig()):
        super().__init__()
        self.set_name("arm_hand_controller")
        self.config = config
        self.motion = MotionPlanner(kinematics, config)
        self.kinematics = kinematics
        self._tare_window = max(2, int(round(config.tare_window / config.period)))
        self._hold_drift_window = max(2, int(round(HOLD_DRIFT_WINDOW / config.period)))
        self._arm_port = self.DeclareVectorInputPort("arm.position_measured", 8)
        self._wrist_port = self.DeclareVectorInputPort("wrist.force_torque", 6)
        self._hand_port = self.DeclareVectorInputPort("hand.joint_positions", len(armar6.HAND_JOINT_NAMES))
        self._hand = KinematicHand()
        self._plan_port = (self.DeclareAbstractInputPort("controller.tasks", AbstractValue.Make(TaskPlan()))
                           if tasks is None else None)
        initial = _State(q_command=self.motion.home.copy(), hand_command=np.zeros(2), segments=[],
                         tasks=list(tasks or []))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.config.period, 0.0, self._update)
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

    # --- the update -----------------------------------------------------------------
    def _steady_force(self, samples: list) -> np.ndarray | None:
        """The mean wrist force of the last `tare_window` (s) of a still wait, or None while it
        still varies by more than `tare_steadiness` (N, any component). Why: a move ends with
        the hand ringing on the arm by up to 1 N for a second; one sample of that as the tare
        offsets every force threshold after it and the held load, by more than a light object
        weighs (a 39 g plum held in the air read 0.26 N against the 0.3 N of an empty hand)."""
        if len(samples) < self._tare_window:
            return None
        window = np.asarray(samples[-self._tare_window:])
        if np.max(np.ptp(window, axis=0)) > self.config.tare_steadiness:
            return None
        return window.mean(axis=0)

    def _wrist_force_W(self, context, q_measured) -> np.ndarray:
        R_WP = self.kinematics.frame_pose(q_measured, "palm").rotation().matrix()
        return R_WP @ self._wrist_port.Eval(context)[3:]

    def _load(self, state: _State, context, q_measured) -> float:
        """The wrist's load along gravity above the grasp's tare (N): the carried weight."""
        return float(-(self._wrist_force_W(context, q_measured) - state.grasp_tare_W)[2])

    def _log(self, state: _State, t: float, phase: Phase, note: str = ""):
        if state.report.phase != phase or note:
            state.report.events.append(ControllerEvent(t, phase, note))
        state.report.phase = phase

    def _fail(self, state: _State, t: float, reason: str):
        state.report.failure = reason
        state.segments = []
        task = state.tasks[state.current_task] if 0 <= state.current_task < len(state.tasks) else None
        if isinstance(task, GraspTask) and task.recover and not state.recovering:
            state.recovering = True
            state.segments = self.motion.recovery(state.current_task)
            self._log(state, t, Phase.RECOVER, reason)
            self._begin(state, t, state.q_command)
            return
        self._log(state, t, Phase.FAILED, reason)

    def _felt(self, state: _State, context, q_measured) -> None:
        """The contacts the closed fingers felt (the report's `felt_contacts`)."""
        if not self._hand_port.HasValue(context):
            return
        X_WP = self.kinematics.frame_pose(q_measured, "palm").GetAsMatrix4()
        state.report.felt_contacts = felt_finger_contacts(self._hand, self._hand_port.Eval(context), X_WP)

    def _next_task(self, state: _State, t: float, task_index: int) -> bool:
        """Queue the segments of the tasks from `task_index` on; False when one cannot start."""
        tasks = state.tasks
        while task_index < len(tasks):
            task = tasks[task_index]
            expanded = self.motion.expand(task, task_index, state.q_command)
            if isinstance(expanded, str):
                if isinstance(task, TouchTask):  # a touch that cannot be made is skipped, and said so
                    state.report.touch_results.append(expanded)
                    self._log(state, t, state.report.phase, f"touch {task_index}: {expanded}")
                    task_index += 1
                    continue
                self._fail(state, t, expanded)
                return False
            state.segments = expanded
            state.current_task = task_index
            return True
        # All tasks done: after touches only, go home with the hand open (once).
        going_home = task_index > len(tasks)
        if not going_home and tasks and all(isinstance(task, TouchTask) for task in tasks):
            state.segments = self.motion.moves(state.q_command, self.motion.home, len(tasks)) or []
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
        ready = state.report.phase in (Phase.IDLE, Phase.DONE) or (state.report.phase == Phase.FAILED
                                                                    and state.report.recovered)
        if self._plan_port is not None and ready:
            plan = self._plan_port.Eval(context)
            if plan.plan_id != state.report.plan_id and plan.tasks:
                state.tasks = list(plan.tasks)
                state.report.plan_id = plan.plan_id
                if state.report.recovered:  # another attempt: what the report says of a grasp is of this one
                    report = state.report
                    report.failure, report.recovered = None, False
                    report.held_load, report.hold_load_drift = None, None
                    report.grasp_contact_time, report.grasp_pose_at_close = None, None
                    report.felt_contacts = np.zeros((0, 3))
                    state.grasp_tare_W, state.contact_position, state.current_task = None, None, -1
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
        state.tare_samples = []
        state.q_at_segment_start = state.q_command.copy()
        state.travelled = 0.0
        if state.segments and state.segments[0].kind == "move" and state.segments[0].duration <= 0.0:
            # Planned when it starts (`Segment`): from where the arm is, through home where the
            # straight way is not clear.
            target = state.segments.pop(0)
            moves = self.motion.moves(state.q_command, target.q_target, target.task_index)
            if moves is None:
                moves = [self.motion.move(state.q_command, target.q_target, target.phase, target.task_index)]
            state.segments[:0] = [dataclasses.replace(move, phase=target.phase) for move in moves]
        if state.segments:
            if state.segments[0].kind == "close":
                state.report.grasp_pose_at_close = self.kinematics.frame_pose(q_measured, "gcp").GetAsMatrix4()
            self._log(state, t, state.segments[0].phase)
        elif state.recovering:
            self._end_recovery(state, t)
        elif state.report.phase != Phase.FAILED:
            self._log(state, t, Phase.DONE)

    def _end_recovery(self, state: _State, t: float):
        state.recovering = False
        state.report.recovered = True
        self._log(state, t, Phase.FAILED, "recovered: the hand open, the arm home")

    def _finish_segment(self, state: _State, context, t: float, q_measured):
        finished = state.segments.pop(0)
        if not state.segments and state.recovering:
            self._end_recovery(state, t)
            return
        if not state.segments:
            if not self._next_task(state, t, finished.task_index + 1):
                return
        self._begin(state, t, q_measured)

    def _step(self, state: _State, context, t: float, q_measured):
        if not state.segments:
            return
        p = self.config
        seg = state.segments[0]
        elapsed = t - state.segment_start
        if seg.kind == "move":
            s = min(1.0, elapsed / seg.duration)
            w = 0.5 - 0.5 * np.cos(np.pi * s)
            state.q_command = (1 - w) * state.q_at_segment_start + w * seg.q_target
            if s >= 1.0:
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "dwell":
            if seg.phase == Phase.HOLD and state.grasp_tare_W is not None:
                state.hold_loads.append(self._load(state, context, q_measured))
                del state.hold_loads[:-self._hold_drift_window]
            if seg.tare:
                state.tare_samples.append(self._wrist_force_W(context, q_measured))
                del state.tare_samples[:-self._tare_window]
            if elapsed >= seg.duration:
                if seg.tare:
                    steady = self._steady_force(state.tare_samples)
                    if steady is None and elapsed < p.max_settle_time:
                        return  # the hand still rings from the move there: wait on
                    state.tare_W = steady if steady is not None else np.mean(state.tare_samples, axis=0)
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "open":
            state.hand_command = np.zeros(2)
            self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "close":
            state.hand_command = np.ones(2)
            if elapsed >= seg.duration:
                self._felt(state, context, q_measured)
                self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "check_load":
            load = self._load(state, context, q_measured)
            state.report.held_load = load
            if state.hold_loads:
                state.report.hold_load_drift = float(np.ptp(state.hold_loads))
            state.hold_loads = []
            failure = hold_failure(load, state.report.hold_load_drift, p)
            if failure is not None:
                self._fail(state, t, failure)
                return
            self._finish_segment(state, context, t, q_measured)
        elif seg.kind == "cartesian":
            self._cartesian_step(state, context, t, q_measured, seg)

    def _cartesian_step(self, state: _State, context, t: float, q_measured, seg: Segment):
        p = self.config
        # A retract goes back as far as the touch before it went (the segment's own distance is 0).
        distance = state.touch_travel if seg.phase == Phase.RETRACT else seg.distance
        if seg.force_threshold is not None and state.tare_W is not None:
            force_rise = np.linalg.norm(self._wrist_force_W(context, q_measured) - state.tare_W)
            if force_rise > seg.force_threshold:
                self._on_contact(state, context, t, q_measured, seg)
                return
        if state.travelled >= distance:
            if seg.on_contact == "touch":
                state.report.touch_results.append("no contact")
                self._log(state, t, seg.phase, f"touch {seg.task_index}: no contact within {distance:.2f} m")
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
        moved = self.motion.cartesian_step(state.q_command, seg.velocity * ramp, p.period, seg.frame)
        if moved is None and seg.required_distance is not None and state.travelled >= seg.required_distance:
            # Past the part that must be made (a grasp's planned pose): a joint limit ends the
            # optional rest as the used-up distance would.
            then = ": closing" if seg.on_contact == "grasp" else ""
            self._log(state, t, seg.phase, f"stopped by the arm's reach {state.travelled:.3f} m in{then}")
            self._finish_segment(state, context, t, q_measured)
            return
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

    def _on_contact(self, state: _State, context, t: float, q_measured, seg: Segment):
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


def build_closed_loop(station, tasks: list, config: ControllerConfig = ControllerConfig(),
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
    controller = builder.AddSystem(ArmHandController(tasks, kinematics, config))
    for name in ("arm.position_command", "hand.motor_command"):
        builder.Connect(controller.GetOutputPort(name), station.diagram.GetInputPort(name))
    for name in ("arm.position_measured", "wrist.force_torque", "hand.joint_positions"):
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
