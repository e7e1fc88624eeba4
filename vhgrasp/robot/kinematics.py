"""Loading ARMAR-6 into a MultibodyPlant, and its arm's kinematics.

`add_armar6` is the one place the robot is put into a plant: the station and
the kinematic helpers (inverse kinematics, reachability) both call it, so
they agree on where the robot stands and how its head looks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters, DifferentialInverseKinematicsStatus, DoDifferentialInverseKinematics,
    InverseKinematics,
)
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.multibody.parsing import Parser
from pydrake.geometry import Box, CollisionFilterDeclaration
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.solvers import Solve
from scipy.optimize import minimize

from vhgrasp.robot import armar6
from vhgrasp.paths import PACKAGE_XML


@dataclass(frozen=True)
class RobotPlacement:
    """Where ARMAR-6 stands relative to the table (world frame: table top at z = 0).

    Args:
        base_xyz: the platform origin in the world; its z is minus the table height.
        base_yaw: rotation of the platform about z (0: the robot faces +x).
        torso_height: torso joint value (m), -0.365 .. 0; lower brings the camera and
            shoulders closer to the table.
        neck_yaw, neck_pitch: head joint values (rad). `look_at` in the station can
            override them so that the camera centres a point.
        arm_home: the arm's joint values at the start (rad, in ARM_JOINT_NAMES order).
    """

    base_xyz: tuple[float, float, float] = (0.0, 0.0, -0.80)
    base_yaw: float = 0.0
    torso_height: float = -0.30
    neck_yaw: float = -0.55
    neck_pitch: float = 0.80
    # Hand raised to the right of the table, palm down, out of the camera's view
    # (the grasp centre at about (0.40, -0.55, 0.30)); on the IK branch of top-down grasps.
    arm_home: tuple[float, ...] = (-0.49, 0.72, -0.09, 3.2, 2.26, 0.69, -0.21, -1.27)

    @property
    def X_WBase(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(0.0, 0.0, self.base_yaw), self.base_xyz)

    def body_positions(self) -> dict[str, float]:
        """Fixed values of the non-arm joints that the station holds with PD."""
        return {"torso": self.torso_height, "neck_yaw": self.neck_yaw, "neck_pitch": self.neck_pitch}


@dataclass
class Armar6Instances:
    robot: object
    hand: object
    palm_weld: object  # the weld joint t8 -> palm: the wrist force-torque sensor


def make_parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    return parser


def add_armar6(plant: MultibodyPlant, placement: RobotPlacement, parser: Parser | None = None) -> Armar6Instances:
    """Adds the robot (welded at its base) and the hand (welded to link t8)."""
    parser = parser or make_parser(plant)
    robot = parser.AddModelsFromUrl(armar6.ROBOT_URL)[0]
    hand = parser.AddModelsFromUrl(armar6.HAND_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("world_base", robot), placement.X_WBase)
    palm_weld = plant.WeldFrames(
        plant.GetFrameByName("t8", robot), plant.GetFrameByName("palm", hand),
        RigidTransform(RollPitchYaw(armar6.PALM_IN_T8_RPY), armar6.PALM_IN_T8_XYZ))
    for name, value in placement.body_positions().items():
        joint = plant.GetJointByName(name, robot)
        joint.set_default_positions([value])
    for name, value in zip(armar6.ARM_JOINT_NAMES, placement.arm_home):
        plant.GetJointByName(name, robot).set_default_positions([value])
    return Armar6Instances(robot, hand, palm_weld)


def arm_joint_limits(plant: MultibodyPlant, robot) -> tuple[np.ndarray, np.ndarray]:
    joints = [plant.GetJointByName(n, robot) for n in armar6.ARM_JOINT_NAMES]
    return (np.array([j.position_lower_limits()[0] for j in joints]),
            np.array([j.position_upper_limits()[0] for j in joints]))


# How far the position (1 mm per axis) and orientation (0.01 rad, on a hand ~0.25 m long)
# tolerances of a full-pose IK let the hand's surface move: a hand closer to an obstacle than
# the clearance by less than this may still be cleared by the constrained solve.
HAND_SLACK_UNDER_TOLERANCES = 0.005


@dataclass
class IkResult:
    success: bool
    q_arm: np.ndarray
    position_error: float
    angle_error: float


@dataclass
class ObstacleBox:
    """A fixed box the arm must keep clear of (the table): size (m) and centre in the world."""

    size: tuple[float, float, float]
    centre: tuple[float, float, float]


@dataclass
class ArmKinematics:
    """Forward and inverse kinematics of the right arm with the hand.

    The plant holds the robot and the hand with the torso and head fixed at
    `placement`, plus `obstacles` (fixed boxes such as the table); decision
    variables of the IK are the eight arm joints. With obstacles, `solve` keeps
    the arm and hand `clearance` away from them and `path_is_clear` checks a
    joint-space move.

    Both are required: an arm without its table plans grasps through it. The product
    builds its kinematics from the station's configuration only
    (`systems.station.station_kinematics`); code under vhgrasp/ takes them as an argument.
    """

    placement: RobotPlacement
    obstacles: tuple[ObstacleBox, ...]
    clearance: float = 0.01

    def __post_init__(self):
        self.obstacles = tuple(self.obstacles)
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self.instances = add_armar6(self.plant, self.placement)
        for i, box in enumerate(self.obstacles):
            self.plant.RegisterCollisionGeometry(self.plant.world_body(), RigidTransform(box.centre), Box(*box.size),
                                                 f"obstacle_{i}", CoulombFriction(1.0, 1.0))
        robot_bodies = [self.plant.get_body(b) for b in
                        self.plant.GetBodyIndices(self.instances.robot) + self.plant.GetBodyIndices(self.instances.hand)]
        self.scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(self.plant.CollectRegisteredGeometries(robot_bodies)))
        self.plant.Finalize()
        self._hand_geometries = {g for b in self.plant.GetBodyIndices(self.instances.hand)
                                 for g in self.plant.GetCollisionGeometriesForBody(self.plant.get_body(b))}
        self._diagram = builder.Build()
        self._diagram_context = self._diagram.CreateDefaultContext()
        self.context = self.plant.GetMyMutableContextFromRoot(self._diagram_context)
        self._arm_q_index = np.array([self.plant.GetJointByName(n, self.instances.robot).position_start()
                                      for n in armar6.ARM_JOINT_NAMES])
        self._arm_v_index = np.array([self.plant.GetJointByName(n, self.instances.robot).velocity_start()
                                      for n in armar6.ARM_JOINT_NAMES])
        self.lower, self.upper = arm_joint_limits(self.plant, self.instances.robot)
        self.gcp = self.plant.GetFrameByName("gcp", self.instances.hand)
        self.palm = self.plant.GetFrameByName("palm", self.instances.hand)

    def set_arm(self, q_arm) -> None:
        q = self.plant.GetPositions(self.context)
        q[self._arm_q_index] = q_arm
        self.plant.SetPositions(self.context, q)

    def frame_pose(self, q_arm, frame: str = "gcp") -> RigidTransform:
        self.set_arm(q_arm)
        return self.plant.GetFrameByName(frame).CalcPoseInWorld(self.context)

    def jacobian(self, q_arm, frame: str = "gcp") -> np.ndarray:
        """J (6 x 8): spatial velocity [w; v] of `frame`'s origin in the world per arm joint velocity."""
        self.set_arm(q_arm)
        J = self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self.plant.GetFrameByName(frame), [0, 0, 0],
            self.plant.world_frame(), self.plant.world_frame())
        return J[:, self._arm_v_index]

    def arm_velocity(self, q_arm, V_WE: np.ndarray, dt: float, frame: str = "gcp",
                     joint_speed_limit: float = 1.0) -> np.ndarray | None:
        """Arm joint velocities that give `frame` the spatial velocity V_WE = [w; v] (Drake's
        differential IK: joint position and velocity limits respected, the direction kept,
        the speed scaled down where limits bind). None when stuck at a limit."""
        params = DifferentialInverseKinematicsParameters(8, 8)
        params.set_time_step(dt)
        params.set_joint_position_limits((self.lower, self.upper))
        params.set_joint_velocity_limits((-np.full(8, joint_speed_limit), np.full(8, joint_speed_limit)))
        params.set_nominal_joint_position(np.asarray(q_arm, float))
        result = DoDifferentialInverseKinematics(np.asarray(q_arm, float), np.zeros(8), np.asarray(V_WE, float),
                                                 self.jacobian(q_arm, frame), params)
        if result.status != DifferentialInverseKinematicsStatus.kSolutionFound:
            return None
        return np.asarray(result.joint_velocities).ravel()

    def _add_clearance(self, ik: InverseKinematics) -> None:
        if self.obstacles:
            ik.AddMinimumDistanceLowerBoundConstraint(self.clearance, 2 * self.clearance + 0.02)

    def clearance_at(self, q_arm) -> float:
        """Smallest signed distance (m) between the robot and the obstacles (inf without obstacles)."""
        return min(self._arm_and_hand_clearance(q_arm))

    def arm_clearance_at(self, q_arm) -> float:
        """Like `clearance_at`, for the arm's links only (the hand left out): a hand that goes
        into an object's keep-out box or near the table on purpose, along a grasp approach,
        must still not bring the forearm or the wrist down onto the table."""
        return self._arm_and_hand_clearance(q_arm)[0]

    def _arm_and_hand_clearance(self, q_arm) -> tuple[float, float]:
        """Smallest signed distances (m) of the arm's links and of the hand to the obstacles."""
        if not self.obstacles:
            return float("inf"), float("inf")
        self.set_arm(q_arm)
        query = self.plant.get_geometry_query_input_port().Eval(self.context)
        arm, hand = float("inf"), float("inf")
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.5):
            if pair.id_A in self._hand_geometries or pair.id_B in self._hand_geometries:
                hand = min(hand, pair.distance)
            else:
                arm = min(arm, pair.distance)
        return arm, hand

    def obstacle_distance(self, points_W) -> np.ndarray:
        """Signed distances (m) of world points, (3,) or (K, 3), to the nearest obstacle box
        (negative inside one; inf without obstacles): a bound the IK cannot beat, cheaply, where
        a frame's position is fixed (`MotionPlanner`'s touch refusal)."""
        points = np.atleast_2d(np.asarray(points_W, float))
        distance = np.full(len(points), np.inf)
        for box in self.obstacles:
            offset = np.abs(points - np.asarray(box.centre, float)) - np.asarray(box.size, float) / 2
            outside = np.linalg.norm(np.maximum(offset, 0.0), axis=1)
            distance = np.minimum(distance, outside + np.minimum(offset.max(axis=1), 0.0))
        return distance

    def path_is_clear(self, q_from, q_to, step: float = 0.05) -> bool:
        """Whether the straight joint-space path stays clear of the obstacles (sampled every `step` rad)."""
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        n = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / step)) + 1)
        return all(self.clearance_at(q_from + s * (q_to - q_from)) > 0.0 for s in np.linspace(0, 1, n))

    def seeds(self, q_seed, restarts: int) -> list[np.ndarray]:
        """The seed (when given and not home), home, then `restarts` random configurations
        (fixed generator: reproducible). Home is not repeated: the same program solved from the
        same seed gives the same answer."""
        rng = np.random.default_rng(0)
        seeds = [np.asarray(self.placement.arm_home, float)]
        if q_seed is not None and not np.array_equal(np.asarray(q_seed, float), seeds[0]):
            seeds.insert(0, np.asarray(q_seed, float))
        lo, hi = np.maximum(self.lower, -np.pi), np.minimum(self.upper, np.pi)
        seeds += [rng.uniform(lo, hi) for _ in range(restarts)]
        return seeds

    def _arm_ik(self, q_seed, add_task, with_clearance: bool) -> tuple[InverseKinematics, object]:
        """An IK over the arm joints only (the rest held where they are), preferring joints near
        the seed (or home), with the task's constraints (`add_task(ik)`) and, when asked, clear
        of the obstacles."""
        ik = InverseKinematics(self.plant, self.context, with_joint_limits=True)
        q = ik.q()
        q_now = self.plant.GetPositions(self.context)
        others = np.setdiff1d(np.arange(self.plant.num_positions()), self._arm_q_index)
        ik.prog().AddBoundingBoxConstraint(q_now[others], q_now[others], q[others])
        if with_clearance:
            self._add_clearance(ik)
        prefer = np.asarray(self.placement.arm_home if q_seed is None else q_seed, float)
        ik.prog().AddQuadraticErrorCost(np.eye(8) * 1e-3, prefer, q[self._arm_q_index])
        add_task(ik)
        return ik, q

    def _solve_with_restarts(self, add_task, q_seed, restarts: int, evaluate, hand_pose_fixed: bool) -> IkResult:
        """Solves from the seed, home and `restarts` random seeds; the first success, else the
        closest miss. `add_task(ik)` adds the task's constraints; `evaluate(q_arm, solver_ok)`
        measures a solution; `hand_pose_fixed`: the task fixes the whole hand pose (so no arm
        configuration moves the hand away from an obstacle).

        With obstacles, each seed is first solved without the clearance constraint, and a
        solution that keeps `clearance` anyway is taken as it is: it is then also the solution
        of the constrained problem (the constraint is inactive at it, and the cost is the same).
        A solution whose arm comes too close is solved again with the constraint, from itself;
        one whose hand does, under a task that fixes the hand pose, is infeasible for every
        seed (unless the hand misses the clearance by less than the task's tolerances can move
        it, `HAND_SLACK_UNDER_TOLERANCES`: solved again too). Why: Drake's minimum-distance
        constraint makes a solve 10-100x slower (6 ms becomes 0.1-1.2 s, the slowest on poses
        that put the hand into the table), while most grasps above a table keep the arm far from
        it (benchmarks/bench_robot.py).
        """
        q_now = self.plant.GetPositions(self.context)
        free_ik, q = self._arm_ik(q_seed, add_task, with_clearance=False)
        constrained = None
        best = None
        for seed_arm in self.seeds(q_seed, restarts):
            seed = q_now.copy()
            seed[self._arm_q_index] = seed_arm
            solution = Solve(free_ik.prog(), seed)
            result = evaluate(solution.GetSolution(q)[self._arm_q_index], solution.is_success())
            if result.success and self.obstacles:
                arm, hand = self._arm_and_hand_clearance(result.q_arm)
                if hand_pose_fixed and hand < self.clearance - HAND_SLACK_UNDER_TOLERANCES:
                    return IkResult(False, result.q_arm, result.position_error, result.angle_error)
                if min(arm, hand) < self.clearance:
                    if constrained is None:
                        constrained = self._arm_ik(q_seed, add_task, with_clearance=True)
                    seed[self._arm_q_index] = result.q_arm
                    solution = Solve(constrained[0].prog(), seed)
                    result = evaluate(solution.GetSolution(constrained[1])[self._arm_q_index],
                                      solution.is_success())
            if result.success:
                return result
            if best is None or result.position_error < best.position_error:
                best = result
        return best

    def solve_pointing(self, p_WF, direction_W, q_seed=None, frame: str = armar6.FINGERTIP_FRAME,
                       axis_in_palm=(1.0, 0.0, 0.0), position_tolerance: float = 1e-3,
                       angle_tolerance: float = 0.05, restarts: int = 0) -> IkResult:
        """Arm joints that put `frame` at p_WF with the palm's `axis_in_palm` along `direction_W`,
        the roll about that axis left free (a fingertip touch needs no more)."""
        direction_W = np.asarray(direction_W, float) / np.linalg.norm(direction_W)
        axis_in_palm = np.asarray(axis_in_palm, float)
        target = np.asarray(p_WF, float)

        def add_task(ik: InverseKinematics) -> None:
            ik.AddPositionConstraint(self.plant.GetFrameByName(frame), [0, 0, 0], self.plant.world_frame(),
                                     target - position_tolerance, target + position_tolerance)
            ik.AddAngleBetweenVectorsConstraint(self.plant.world_frame(), direction_W, self.palm, axis_in_palm,
                                                0.0, angle_tolerance)

        def evaluate(q_arm, solver_ok) -> IkResult:
            p = self.frame_pose(q_arm, frame).translation()
            axis = self.frame_pose(q_arm, "palm").rotation().matrix() @ axis_in_palm
            pos_err = float(np.linalg.norm(p - target))
            ang_err = float(np.arccos(np.clip(axis @ direction_W, -1.0, 1.0)))
            ok = solver_ok and pos_err < 2 * position_tolerance and ang_err < 2 * angle_tolerance
            return IkResult(bool(ok), q_arm, pos_err, ang_err)

        return self._solve_with_restarts(add_task, q_seed, restarts, evaluate, hand_pose_fixed=False)

    def solve(self, X_WG: RigidTransform, q_seed=None, frame: str = "gcp",
              position_tolerance: float = 1e-3, angle_tolerance: float = 1e-2, restarts: int = 0) -> IkResult:
        """Arm joints that put `frame` at X_WG, within the tolerances, or success False."""
        add_task, evaluate = self.pose_task(X_WG, frame, position_tolerance, angle_tolerance)
        return self._solve_with_restarts(add_task, q_seed, restarts, evaluate, hand_pose_fixed=True)

    def pose_task(self, X_WG: RigidTransform, frame: str = "gcp", position_tolerance: float = 1e-3,
                  angle_tolerance: float = 1e-2):
        """`solve`'s task: (add_task(ik), evaluate(q_arm, solver_ok) -> IkResult) for `frame` at X_WG."""
        frame_G = self.plant.GetFrameByName(frame)

        def add_task(ik: InverseKinematics) -> None:
            ik.AddPositionConstraint(frame_G, [0, 0, 0], self.plant.world_frame(),
                                     X_WG.translation() - position_tolerance, X_WG.translation() + position_tolerance)
            ik.AddOrientationConstraint(frame_G, RollPitchYaw(0, 0, 0).ToRotationMatrix(), self.plant.world_frame(),
                                        X_WG.rotation(), angle_tolerance)

        def evaluate(q_arm, solver_ok) -> IkResult:
            X = self.frame_pose(q_arm, frame)
            pos_err = float(np.linalg.norm(X.translation() - X_WG.translation()))
            ang_err = float(X.rotation().InvertAndCompose(X_WG.rotation()).ToAngleAxis().angle())
            ok = solver_ok and pos_err < 2 * position_tolerance and ang_err < 2 * angle_tolerance
            return IkResult(bool(ok), q_arm, pos_err, ang_err)

        return add_task, evaluate


def neck_angles_looking_at(plant, plant_context, robot, target: np.ndarray) -> tuple[float, float]:
    """Neck yaw and pitch (within the joint limits) that point the head camera's optical axis
    (the `DepthCamera` frame's z) at `target` (world, m), for ARMAR-6 (`robot`, its model
    instance) in `plant` at the other joint values of `plant_context` (which this sets the neck
    joints of). The best of five L-BFGS-B starts of the cosine between the axis and the target
    direction; a target outside the neck's reach gets the closest axis."""
    yaw_joint, pitch_joint = plant.GetJointByName("neck_yaw", robot), plant.GetJointByName("neck_pitch", robot)
    camera = plant.GetFrameByName("DepthCamera", robot)

    def misalignment(angles):
        yaw_joint.set_angle(plant_context, angles[0])
        pitch_joint.set_angle(plant_context, angles[1])
        X = camera.CalcPoseInWorld(plant_context)
        direction = target - X.translation()
        return -float(X.rotation().matrix()[:, 2] @ (direction / np.linalg.norm(direction)))

    bounds = [(armar6.NECK_YAW_LIMIT * -1, armar6.NECK_YAW_LIMIT),
              (-armar6.NECK_PITCH_LIMIT, armar6.NECK_PITCH_LIMIT)]
    best = min((minimize(misalignment, x0, bounds=bounds, method="L-BFGS-B") for x0 in
                ([0.0, 0.0], [-0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [0.5, 0.5])), key=lambda r: r.fun)
    return float(best.x[0]), float(best.x[1])
