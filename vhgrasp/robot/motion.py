"""Motion planning of the arm's tasks: a touch (S2) or a grasp (S8) as segments to run in order.

`MotionPlanner.expand` turns one task into `Segment`s, or names why it cannot start:

- `TouchTask`: joint-space moves to the fingertip's start pose (pointing along the touch
  direction), a still wait (the wrist sensor is tared at its end), the touch at constant
  Cartesian speed until a force rise, the retract along the touch line, and the way in,
  backwards, to where the task began.
- `GraspTask`: joint-space moves to the pre-grasp pose (the grasp backed off along its
  approach), the hand opened, a still wait (tare), the approach along the approach vector
  until a force rise or the planned distance is used up, the hand closed, the lift, the
  hold and the check that the load is still in the hand.

A start pose is reached from above: the hand first goes to the pose raised by
`ControllerConfig.via_height`, then down to it on the same IK branch (`MotionPlanner.reach`);
each joint-space move is straight when that keeps the arm clear of the obstacles, else it
goes through the home configuration (`MotionPlanner.moves`). The Cartesian segments of a grasp
are checked before it starts with the same differential-IK step the controller runs them
with (`cartesian_step`, `cartesian_path_is_feasible`), so a grasp that would stop at a joint
limit halfway, after the object was touched, is refused at planning instead.

Plain code over `vhgrasp.robot.kinematics.ArmKinematics`: no Simulator. `systems.control.ArmHandController`
runs the segments in the closed loop; the pipeline asks `can_execute` (the same planning) which
touches and grasps the controller can start.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform

from vhgrasp.robot import armar6
from vhgrasp.robot.kinematics import ArmKinematics, IkResult, ObstacleBox

__all__ = ["HOLD_DRIFT_WINDOW", "MOVING_IN_HAND", "ControllerConfig", "GraspTask", "MotionPlanner", "Phase",
           "Segment", "TouchTask", "hold_failure"]

TOUCH_POSITION_TOLERANCE = 1e-3  # m, per axis: the fingertip's start pose in the touch's IK


class Phase(enum.IntEnum):
    """What the arm and hand are doing (the controller's `controller.phase` output)."""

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
    RECOVER = 10  # after a failed grasp: the hand opens, rises and the arm goes home


# Beyond this the fingers would close on the far side of a small object, not on the one planned.
MAX_APPROACH_EXTRA_TRAVEL = 0.05
# Every restart is a solve (6 ms to 1 s) for each task asked about: more would stall S2 and S7.
MAX_IK_RESTARTS = 100
# The end of the hold over which the held load's drift is measured (s): the load check's
# `ControllerReport.hold_load_drift`, and `ControllerConfig.max_hold_load_drift`'s window.
HOLD_DRIFT_WINDOW = 1.0
MOVING_IN_HAND = "object moving in the hand"  # the start of `hold_failure`'s reason for a drifting load


@dataclass(frozen=True)
class ControllerConfig:
    """Speeds, thresholds and timing of the controller's motions.

    Args:
        period: control update period (s).
        joint_speed: peak joint speed of free-space moves (rad/s); a move lasts
            at least `min_move_time`.
        settle_time: still wait before a force-watched motion: at least this long, and on
            until the wrist force has varied by at most `tare_steadiness` (N) over the last
            `tare_window` (s), or `max_settle_time` (s) has passed; the tare is that window's mean.
        touch_speed, touch_force_threshold: fingertip speed (m/s) and the force rise (N) that
            ends a touch. Slow and light so the object is not knocked away.
        approach_speed, approach_force_threshold: the same for the grasp approach.
        approach_extra_travel: how far (m) past the planned grasp pose the approach may go
            when no force has stopped it, before the hand closes.
        close_time: time the motors get to close (the driver closes in 0.8 s).
        lift_height, lift_speed: how far (m) and fast (m/s) the hand rises after closing.
        hold_time: how long the object is held in the air (s).
        min_held_load: wrist load (N, along gravity, above the tare) below which the object
            counts as slipped out of the hand: an empty closed hand reads its tare within
            0.02 N, so 0.1 N (a 10 g object) tells them apart.
        max_hold_load_drift: the held load's largest change (N, max - min) over the hold's last
            `HOLD_DRIFT_WINDOW` s for the object to count as held; beyond it the grasp fails
            "object moving in the hand". Why: an object turned in the hand about an edge still
            on the table puts its weight on the wrist and passes the load check, but its load
            still creeps by tenths of a newton at the end of the hold, where a held one's is
            flat to hundredths. None: not checked (the drift is recorded either way).
        cartesian_joint_speed: joint speed limit of the differential IK (rad/s).
        ik_restarts: random restarts of the inverse kinematics of a grasp's start pose.
        touch_ik_restarts: the same for a touch's. Fewer, because S2 asks the arm about some 25
            candidates for each touch and most are out of reach, each costing every restart
            (75 % of the touch planning's IK time is spent on answers that come out "no"). 4
            gave the same answers, touches and plans as 10 on 16 stored observations
            (`scripts/compare_touch_plans.py`), in 19 % less time.
        touch_max_tilt: largest angle (rad) between the finger and the touch direction. The
            fingertip is a hemisphere, so a tilted finger still leads with its tip; the contact
            is taken as the tip centre plus its radius along the direction. Straight-on touches
            of the object's far side are out of the arm's reach; tilted ones are not.
        via_height: how far above a task's start pose the hand passes on its way there (m).
        touch_rise: how far the fingertip rises after a touch's retract, before the joint-space
            way back (m; less where the arm's reach ends it).
    """

    period: float = 0.01
    joint_speed: float = 1.0
    min_move_time: float = 1.0
    settle_time: float = 0.3
    tare_window: float = 0.2
    tare_steadiness: float = 0.05
    max_settle_time: float = 2.0
    touch_speed: float = 0.03
    touch_force_threshold: float = 1.5
    approach_speed: float = 0.04
    approach_force_threshold: float = 3.0
    approach_extra_travel: float = 0.02
    close_time: float = 1.2
    lift_height: float = 0.15
    lift_speed: float = 0.1
    hold_time: float = 2.0
    min_held_load: float = 0.1
    max_hold_load_drift: float | None = None
    cartesian_joint_speed: float = 1.0
    ik_restarts: int = 10
    touch_ik_restarts: int = 4
    touch_max_tilt: float = 0.9
    via_height: float = 0.2
    touch_rise: float = 0.1

    def __post_init__(self):
        if not 0.0 <= self.approach_extra_travel <= MAX_APPROACH_EXTRA_TRAVEL:
            raise ValueError(f"controller.approach_extra_travel must be in [0, {MAX_APPROACH_EXTRA_TRAVEL}] m, got "
                             f"{self.approach_extra_travel}; set it in that range (0: close at the planned pose)")
        for name in ("ik_restarts", "touch_ik_restarts"):
            if not 0 <= getattr(self, name) <= MAX_IK_RESTARTS:
                raise ValueError(f"controller.{name} must be in 0..{MAX_IK_RESTARTS}, got {getattr(self, name)}; "
                                 f"set it in that range")
        if self.max_hold_load_drift is not None and not self.max_hold_load_drift > 0.0:
            raise ValueError(f"controller.max_hold_load_drift must be a positive load (N) or null, got "
                             f"{self.max_hold_load_drift}; set it above 0, or null to leave the drift unchecked")


def hold_failure(held_load: float, load_drift: float | None, config: ControllerConfig) -> str | None:
    """Why the load check after the hold fails the grasp ("object slipped": less load than
    `min_held_load`; `MOVING_IN_HAND` and the drift: it still drifts by more than
    `max_hold_load_drift`), or None when the object counts as held. `load_drift`: the load's
    max - min over the hold's last `HOLD_DRIFT_WINDOW` s (None: not measured)."""
    if held_load < config.min_held_load:
        return "object slipped"
    if (config.max_hold_load_drift is not None and load_drift is not None
            and load_drift > config.max_hold_load_drift):
        return (f"{MOVING_IN_HAND}: its load drifted {load_drift:.3f} N in the hold's last {HOLD_DRIFT_WINDOW:g} s "
                f"(held: at most {config.max_hold_load_drift:g} N)")
    return None


@dataclass
class TouchTask:
    """A straight fingertip touch: from `start` (m, world) along unit `direction` for at most
    `max_travel`. With `keep_out` (the estimated object's box), its free-space moves keep the
    arm and hand out of the box, no deeper than where they start and end (`MotionPlanner.moves`)."""

    start: np.ndarray
    direction: np.ndarray
    max_travel: float = 0.15
    keep_out: ObstacleBox | None = None


@dataclass
class GraspTask:
    """A power grasp at X_WG (grasp frame G: z = approach). The hand starts `pregrasp_distance`
    back along the approach and may go `ControllerConfig.approach_extra_travel` past the
    planned pose before closing.
    With `recover`, a grasp that fails once the arm has moved ends with the hand open and the
    arm home (`MotionPlanner.recovery`), ready for another attempt; without, where it failed."""

    X_WG: np.ndarray
    pregrasp_distance: float = 0.15
    recover: bool = False
    keep_out: ObstacleBox | None = None  # as a TouchTask's


@dataclass(frozen=True)
class Segment:
    """One step of a task, run by the controller.

    kind:
        "move": joint-space move to `q_target` in `duration` (a cosine profile; a duration of 0
            is `MotionPlanner.move`'s from where the arm is when the segment starts).
        "dwell": a still wait of `duration`; with `tare`, longer while the wrist force still
            varies (`ControllerConfig.settle_time`), and its steady mean is the reference of
            the next force-watched motion and of the held load.
        "cartesian": `frame` moved at the linear `velocity` (m/s, world) for `distance` (m),
            ended early when the wrist force rises by `force_threshold` (N) above the tare;
            `on_contact` says what the contact means: "touch" (a contact point is recorded)
            or "grasp" (the hand closes next). A retract's distance is 0 here: it goes back
            as far as the touch before it went, which is known only once that touch ended.
            With `required_distance` (< `distance`), the rest is optional: the arm stopped
            by a joint limit beyond it ends the motion as if the distance were used up (a
            grasp approach's extra travel past the planned pose).
        "open", "close": the hand's motors (a close lasts `duration`).
        "check_load": whether the wrist still carries the object.
    phase: reported while the segment runs. task_index: the task it belongs to.
    """

    kind: str
    phase: Phase
    duration: float = 0.0
    q_target: np.ndarray | None = None
    velocity: np.ndarray | None = None
    distance: float = 0.0
    frame: str = "gcp"
    force_threshold: float | None = None
    on_contact: str = ""
    tare: bool = False
    task_index: int = 0
    required_distance: float | None = None

    def __deepcopy__(self, memo) -> "Segment":
        # Immutable (its arrays are never changed in place): Drake copies the controller's state
        # at every 10 ms update, and the copies share the remaining segments.
        return self


class MotionPlanner:
    """Plans the controller's tasks for one arm (see the module docstring).

    Args:
        kinematics: the station's arm (`systems.station.station_kinematics`): where the robot
            stands and the obstacles (the table, keep-out boxes) its moves keep clear of.
        config: speeds, thresholds and the via height.

    Raises:
        ValueError: `kinematics` has no obstacles: an arm that does not know the table plans
            moves through it.
    """

    def __init__(self, kinematics: ArmKinematics, config: ControllerConfig = ControllerConfig()):
        if not kinematics.obstacles:
            raise ValueError("motion planning needs kinematics that know the table: "
                             "systems.station.station_kinematics(config)")
        self.kinematics = kinematics
        self.config = config
        self.home = np.asarray(kinematics.placement.arm_home, float)
        self._keep_out: dict[tuple, ArmKinematics] = {}  # the arm against one keep-out box, per box

    # --- joint-space moves ------------------------------------------------------------
    def move(self, q_from, q_to, phase: Phase, task_index: int) -> Segment:
        """A joint-space move lasting 1.5 x (largest joint change) / `joint_speed`, at least
        `min_move_time`: the cosine profile peaks at pi/2 times its mean speed, so the fastest
        joint peaks at about `joint_speed`."""
        span = float(np.max(np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))))
        duration = max(self.config.min_move_time, 1.5 * span / self.config.joint_speed)
        return Segment("move", phase, duration=duration, q_target=np.asarray(q_to, float), task_index=task_index)

    def moves(self, q_from, q_to, task_index: int, keep_out: ObstacleBox | None = None) -> list[Segment] | None:
        """Joint-space moves from q_from to q_to clear of the obstacles (and, with `keep_out`, out
        of that box: `path_keeps_out`): straight, else through home; [] when the arm is already
        there; None when neither way is clear."""
        q_from = np.asarray(q_from, float)
        if np.max(np.abs(np.asarray(q_to, float) - q_from)) < 1e-3:
            return []
        for waypoints in ([q_from, q_to], [q_from, self.home, q_to]):
            waypoints = [np.asarray(q, float) for q in waypoints]
            legs = list(zip(waypoints[:-1], waypoints[1:]))
            if all(self._clear(a, b, keep_out) for a, b in legs):
                return [self.move(a, b, Phase.MOVE, task_index) for a, b in legs]
        return None

    def _clear(self, q_from, q_to, keep_out: ObstacleBox | None) -> bool:
        return self.kinematics.path_is_clear(q_from, q_to) and (
            keep_out is None or self.path_keeps_out(q_from, q_to, keep_out))

    def path_keeps_out(self, q_from, q_to, box: ObstacleBox, step: float = 0.05) -> bool:
        """Whether the straight joint-space path keeps the arm and hand out of `box` (the
        estimated object's, with a margin): every sample is clear of it, except, where an end
        itself lies in the box (a touch's start beside the object), the half of the path next
        to that end. Why: the moves avoid the table by the kinematics' obstacles; without the
        object an arm swinging past it can knock it over (the baseball of the paper-kind lift
        runs), and a move between two poses clear of the object must pass it clear too."""
        key = (tuple(float(v) for v in box.size), tuple(float(v) for v in box.centre))
        if key not in self._keep_out:
            self._keep_out[key] = ArmKinematics(self.kinematics.placement, (box,), clearance=self.kinematics.clearance)
        against = self._keep_out[key]
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        n = max(3, int(np.ceil(np.max(np.abs(q_to - q_from)) / step)) + 1)
        from_inside, to_inside = against.clearance_at(q_from) < 0.0, against.clearance_at(q_to) < 0.0
        for s in np.linspace(0, 1, n)[1:-1]:
            if (from_inside and s <= 0.5) or (to_inside and s >= 0.5):
                continue
            if against.clearance_at(q_from + s * (q_to - q_from)) < 0.0:
                return False
        return True

    def reach(self, solve: Callable[[np.ndarray, np.ndarray], IkResult], q_from,
              task_index: int, keep_out: ObstacleBox | None = None) -> list[Segment] | None:
        """Moves to the configuration `solve(offset, seed)` gives for a task's start pose
        (`offset`: a world translation of that pose); None when none is reachable and clear.

        The hand first goes to the pose raised by `via_height` (seeded from where the arm is),
        then down to the pose itself, seeded from the raised one: both on one IK branch, so the
        last joint-space move is short and near-vertical, clear of the table and, coming from
        above, of the object beside the pose.
        """
        raised = solve(np.array([0.0, 0.0, self.config.via_height]), q_from)
        if raised.success:
            target = solve(np.zeros(3), raised.q_arm)
            if target.success and self._clear(raised.q_arm, target.q_arm, keep_out):
                to_raised = self.moves(q_from, raised.q_arm, task_index, keep_out)
                if to_raised is not None:
                    return to_raised + [self.move(raised.q_arm, target.q_arm, Phase.MOVE, task_index)]
        # No way down from above: straight there (or through home), if that is clear.
        direct = solve(np.zeros(3), q_from)
        return self.moves(q_from, direct.q_arm, task_index, keep_out) if direct.success else None

    # --- Cartesian motion -------------------------------------------------------------
    def cartesian_step(self, q_arm, velocity, dt: float, frame: str = "gcp") -> tuple[np.ndarray, float] | None:
        """One step of a Cartesian segment: `frame` moved at the linear `velocity` (m/s, world)
        for `dt` by Drake's differential IK (joint position limits, `cartesian_joint_speed`).
        (next arm joints, distance the frame moved) or None when stuck at a limit."""
        q_arm = np.asarray(q_arm, float)
        V_WE = np.concatenate([np.zeros(3), np.asarray(velocity, float)])
        qdot = self.kinematics.arm_velocity(q_arm, V_WE, dt, frame=frame,
                                            joint_speed_limit=self.config.cartesian_joint_speed)
        if qdot is None:
            return None
        q_next = q_arm + qdot * dt
        return q_next, float(np.linalg.norm(self.kinematics.jacobian(q_next, frame)[3:] @ qdot)) * dt

    def cartesian_path_is_feasible(self, q_start, legs, clearance_step: float = 0.01) -> bool:
        """Whether the gcp can follow `legs` [(velocity, distance), ...] one after the other from
        `q_start` with the controller's own Cartesian steps (`cartesian_step` every
        `ControllerConfig.period` at each leg's speed): False when the IK is stuck, a step makes
        less than half its commanded progress (a leg (velocity, distance, required) may stop so
        after its first `required` metres: the next leg starts where it stopped), or an arm link
        comes into an obstacle (checked every `clearance_step` (m) of travel and at each leg's
        end: a forearm on the table stops the approach by its force, short of the grasp, as if
        the object had been met). The hand itself may go where it is sent: into an object's
        keep-out box, along a grasp approach.

        The controller's step, not a coarser one: near a joint limit the differential IK's
        progress shrinks step by step until it is stuck, and a path that 1 cm steps got through
        stopped the loop 15 cm into a 17 cm approach (a drill grasp of the paper-kind lift)."""
        q = np.asarray(q_start, float)
        dt = self.config.period
        for velocity, distance, *required in legs:
            required = required[0] if required else distance
            step = float(np.linalg.norm(velocity)) * dt
            travelled, since_check = 0.0, 0.0
            while travelled < distance - 1e-9:
                moved = self.cartesian_step(q, velocity, dt)
                if moved is None or moved[1] < 0.5 * step:
                    if travelled >= required - 1e-9:
                        break
                    return False
                q, achieved = moved
                travelled += achieved
                since_check += achieved
                if since_check >= clearance_step or travelled >= distance - 1e-9:
                    if self.kinematics.arm_clearance_at(q) <= 0.0:
                        return False
                    since_check = 0.0
        return True

    def recovery(self, task_index: int) -> list[Segment]:
        """After a failed grasp, from wherever the arm stopped: the hand opens (and is given
        time to), rises by `via_height` (less where the arm's reach ends it) and the arm goes
        home, out of the camera's view of the object, which it may have moved."""
        c = self.config
        return [Segment("open", Phase.RECOVER, task_index=task_index),
                Segment("dwell", Phase.RECOVER, duration=c.close_time, task_index=task_index),
                Segment("cartesian", Phase.RECOVER, velocity=np.array([0.0, 0.0, c.lift_speed]),
                        distance=c.via_height, task_index=task_index, required_distance=0.0),
                # Its duration (0: planned when it starts) follows from where the rise ended.
                Segment("move", Phase.RECOVER, duration=0.0, q_target=self.home.copy(), task_index=task_index)]

    # --- tasks --------------------------------------------------------------------------
    def can_execute(self, task, q_from=None) -> bool:
        """Whether the controller can start `task` from `q_from` (default: home): its start pose
        is reachable and a collision-free way there exists (the planning it runs with)."""
        q_from = self.home if q_from is None else np.asarray(q_from, float)
        return not isinstance(self.expand(task, 0, q_from), str)

    def touch_start(self, task: TouchTask, q_from=None) -> np.ndarray | None:
        """The arm's joints where `task` starts (after the moves there, before the touch), as the
        controller will run it from `q_from` (default home); None when it cannot start."""
        q_from = self.home if q_from is None else np.asarray(q_from, float)
        segments = self.expand(task, 0, q_from)
        if isinstance(segments, str):
            return None
        dwell = next(i for i, segment in enumerate(segments) if segment.kind == "dwell")
        return segments[dwell - 1].q_target if dwell else q_from

    def touch_leading_link(self, task: TouchTask, q_start, distance, clearance: float = 0.005) -> str | None:
        """Which hand link other than the touching fingertip's would meet the estimate first on
        `task`'s touch line, the arm at `q_start` (`touch_start`) and the hand open
        (`vhgrasp.perception.exploration.leading_link` on the open hand's collision surface); None when the
        fingertip leads. `distance`: the estimate's signed distance, (K, 3) -> (K,)."""
        from vhgrasp.perception.exploration import leading_link
        from vhgrasp.grasping.planners.common import OpenHandGeometry

        direction = np.asarray(task.direction, float) / np.linalg.norm(task.direction)
        hand = OpenHandGeometry.from_model()
        points_W = hand.in_world(self.kinematics.frame_pose(q_start, "gcp").GetAsMatrix4())[0]
        lead = (self.kinematics.frame_pose(q_start, armar6.FINGERTIP_FRAME).translation()
                + armar6.PHALANX_RADIUS * direction)
        return leading_link(points_W, hand.links, lead, direction, distance, task.max_travel,
                            touching_link=armar6.FINGERTIP_LINK, clearance=clearance)

    def expand(self, task, task_index: int, q_from) -> list[Segment] | str:
        """The segments of one task started at `q_from`, or the reason it cannot start
        ("unreachable")."""
        q_from = np.asarray(q_from, float)
        if isinstance(task, TouchTask):
            return self._expand_touch(task, task_index, q_from)
        if isinstance(task, GraspTask):
            return self._expand_grasp(task, task_index, q_from)
        raise TypeError(f"unknown task {task!r}: use TouchTask or GraspTask")

    def _expand_touch(self, task: TouchTask, task_index: int, q_from: np.ndarray) -> list[Segment] | str:
        c = self.config
        direction = np.asarray(task.direction, float)
        direction = direction / np.linalg.norm(direction)
        # The fingertip frame is the tip's centre: it starts a radius short of the touch's start.
        tip_start = np.asarray(task.start, float) - armar6.PHALANX_RADIUS * direction
        if not self._fingertip_can_keep_clear(tip_start):
            return "unreachable"
        def reach_within(tilt):
            def solve(offset, seed):
                return self.kinematics.solve_pointing(tip_start + offset, direction, q_seed=seed,
                                                      restarts=c.touch_ik_restarts, angle_tolerance=tilt,
                                                      position_tolerance=TOUCH_POSITION_TOLERANCE)
            return self.reach(solve, q_from, task_index, task.keep_out)

        # As straight as the arm allows: a tilted hand may lead with another finger. The
        # largest tilt is tried first because it admits every pose the smaller ones do: where
        # it finds no way, none does, and an unreachable touch (most of S2's candidates, each
        # asked by its feasibility check) costs one attempt instead of three.
        tilts = (c.touch_max_tilt / 4, c.touch_max_tilt / 2, c.touch_max_tilt)
        loosest = reach_within(tilts[-1])
        if loosest is None:
            return "unreachable"
        moves = next((m for m in map(reach_within, tilts[:-1]) if m is not None), loosest)
        back = Segment("cartesian", Phase.RETRACT, velocity=-direction * 2 * c.touch_speed, distance=0.0,
                       frame=armar6.FINGERTIP_FRAME, task_index=task_index)
        # Then the way in, backwards, to where the task began: the touch leaves the arm where
        # the next task's planning (and the pipeline's feasibility checks) assume it is, and
        # not beside the object, in the camera's view of it.
        # The hand first rises clear of the object: a joint-space sweep from beside it, the way
        # in reversed, can carry another finger through it (the arm's moves avoid the table only).
        rise = Segment("cartesian", Phase.RETRACT, velocity=np.array([0.0, 0.0, 2 * c.touch_speed]),
                       distance=c.touch_rise, frame=armar6.FINGERTIP_FRAME, task_index=task_index,
                       required_distance=0.0)
        starts = [q_from] + [m.q_target for m in moves[:-1]]
        way_back = [rise] + [self.move(m.q_target, q, Phase.RETRACT, task_index)
                             for m, q in zip(moves[::-1], starts[::-1])]
        return moves + [
            Segment("dwell", Phase.MOVE, duration=c.settle_time, tare=True, task_index=task_index),
            Segment("cartesian", Phase.TOUCH, velocity=direction * c.touch_speed, distance=task.max_travel,
                    frame=armar6.FINGERTIP_FRAME, force_threshold=c.touch_force_threshold,
                    on_contact="touch", task_index=task_index),
            back] + way_back

    def _fingertip_can_keep_clear(self, tip_start: np.ndarray) -> bool:
        """False where no arm configuration puts the fingertip frame at `tip_start` with the hand
        `kinematics.clearance` away from the obstacles: the tip's ball (PHALANX_RADIUS about the
        frame, inside its capsule whatever the hand's orientation) is closer than that to one, the
        IK's position tolerance and its solver's feasibility tolerance granted. Such a touch would
        be refused anyway, after every restart's constrained solve (seconds each for a touch start
        just above the table, the lowest of S2's candidates); the answer is the same, without IK."""
        tolerance = np.sqrt(3) * TOUCH_POSITION_TOLERANCE + 1e-4
        best_clearance = float(self.kinematics.obstacle_distance(tip_start)[0]) - armar6.PHALANX_RADIUS + tolerance
        return best_clearance >= self.kinematics.clearance

    def _expand_grasp(self, task: GraspTask, task_index: int, q_from: np.ndarray) -> list[Segment] | str:
        c = self.config
        X_WG = RigidTransform(np.asarray(task.X_WG, float))
        approach = X_WG.rotation().matrix()[:, 2]
        pregrasp = RigidTransform(X_WG.rotation(), X_WG.translation() - task.pregrasp_distance * approach)

        def solve(offset, seed):
            return self.kinematics.solve(RigidTransform(pregrasp.rotation(), pregrasp.translation() + offset),
                                         q_seed=seed, restarts=c.ik_restarts)

        moves = self.reach(solve, q_from, task_index, task.keep_out)
        if moves is None:
            return "unreachable"
        # The straight approach and the lift are differential IK in the loop: check they do
        # not run into a joint limit from where the moves end (else the grasp would fail
        # "unreachable" halfway, after the object was already touched).
        approach_distance = task.pregrasp_distance + c.approach_extra_travel
        lift_velocity = np.array([0.0, 0.0, c.lift_speed])
        # The extra travel past the planned pose is optional: where a joint limit ends it,
        # the hand closes there (`Segment.required_distance`) and lifts from there.
        path = [(approach * c.approach_speed, approach_distance, task.pregrasp_distance),
                (lift_velocity, c.lift_height)]
        if not self.cartesian_path_is_feasible(moves[-1].q_target if moves else q_from, path):
            return "unreachable"
        return moves + [
            Segment("open", Phase.MOVE, task_index=task_index),
            Segment("dwell", Phase.MOVE, duration=c.settle_time, tare=True, task_index=task_index),
            Segment("cartesian", Phase.APPROACH, velocity=approach * c.approach_speed, distance=approach_distance,
                    force_threshold=c.approach_force_threshold, on_contact="grasp", task_index=task_index,
                    required_distance=task.pregrasp_distance),
            Segment("close", Phase.CLOSE, duration=c.close_time, task_index=task_index),
            Segment("cartesian", Phase.LIFT, velocity=lift_velocity, distance=c.lift_height, task_index=task_index),
            Segment("dwell", Phase.HOLD, duration=c.hold_time, task_index=task_index),
            Segment("check_load", Phase.HOLD, task_index=task_index)]
