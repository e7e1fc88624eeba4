"""The grasping station: ARMAR-6 at a table with one object, its head camera and wrist sensor.

`build_station(config)` makes one Diagram in a fixed, readable order: the
plant (discrete, SAP family, hydroelastic with fallback) with the robot, the
hand, the table and the object; the arm's PD drives inside the plant with
gravity compensation; the hand's tendon driver; the wrist force-torque
sensor; the head RGB-D camera (VTK, headless) and its world-frame point
cloud; Meshcat when asked. World frame: table top at z = 0, the robot faces +x.
Friction is `StationConfig.friction`, the table the ground truth reads too
(`vhgrasp.grasping.friction`); the object's mass is its real one (`vhgrasp.scene.masses`).
Its configuration, `StationConfig` (Drake's MultibodyPlantConfig and CameraConfig among
its fields), is `vhgrasp.robot.station_config`'s, so that vhgrasp/ can make one too.

Exported ports:
    inputs:  arm.position_command (8), hand.motor_command (2: fingers, thumb closure 0..1)
    outputs: arm.position_measured (8), arm.velocity_estimated (8),
             hand.joint_positions (14), hand.tendon_tension (5),
             wrist.force_torque (6: torque then force that the hand exerts on the arm,
                                 expressed in the palm frame; sampled, one step late),
             camera.rgb_image, camera.depth_image, camera.label_image, camera.pose,
             camera.point_cloud (world frame, not finite where no return; self-filtered: the
                                 pixels that see the robot itself count as no return,
                                 `RobotSelfFilter`),
             object.state (13; empty where the station holds the object), plant.state,
             plant.body_poses, plant.contact_results,
             scene_graph.query_object
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration, MakeRenderEngineVtk, MeshcatVisualizer, MeshcatVisualizerParams, ProximityProperties,
    RenderEngineVtkParams, Role, RoleAssign, Box, AddCompliantHydroelasticProperties, AddContactMaterial,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction
from pydrake.multibody.tree import PdControllerGains, SpatialInertia, UnitInertia
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, MatrixGain
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, PixelType, RgbdSensor

from systems.depth_noise import DepthNoiseSystem
from systems.hand_driver import HandDriver
from vhgrasp.robot import armar6
from vhgrasp.scene.object_bodies import add_object_to_plant
from vhgrasp.scene.objects import GraspObject, ObjectLibrary, resting_pose
from vhgrasp.robot.kinematics import ArmKinematics, ObstacleBox, add_armar6, neck_angles_looking_at
from vhgrasp.robot.station_config import HeadCameraConfig, StationConfig, TableConfig

__all__ = ["HeadCameraConfig", "Station", "StationConfig", "TableConfig", "build_station", "station_kinematics",
           "station_obstacles"]


class WristForceTorqueSensor(LeafSystem):
    """The F/T sensor at the palm weld: wrench of the hand on the arm, in the palm frame.

    Drake reports the reaction on the weld's child (the palm) from its parent
    (t8); the sensor reads the opposite, what the hand pushes on the arm, so a
    hand at rest reads its own weight. Output [torque (3), force (3)].
    """

    def __init__(self, plant, weld_joint_index: int):
        super().__init__()
        self._index = int(weld_joint_index)
        self.DeclareAbstractInputPort("reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self.DeclareVectorOutputPort("force_torque", 6, self._calc)

    def _calc(self, context, output):
        F_palm = self.get_input_port(0).Eval(context)[self._index]
        output.SetFromVector(-np.concatenate([F_palm.rotational(), F_palm.translational()]))


class GravityCompensation(LeafSystem):
    """Feed-forward torques that cancel gravity on the robot's actuated joints."""

    def __init__(self, plant, robot_instance):
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._nx = plant.num_multibody_states()
        actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(robot_instance)]
        self._dof = np.array([a.joint().velocity_start() for a in actuators])
        self.DeclareVectorInputPort("plant_state", self._nx)
        self.DeclareVectorOutputPort("actuation", len(actuators), self._calc)

    def _calc(self, context, output):
        self._plant.SetPositionsAndVelocities(self._plant_context, self.get_input_port(0).Eval(context))
        tau_g = self._plant.CalcGravityGeneralizedForces(self._plant_context)
        output.SetFromVector(-tau_g[self._dof])


class RobotSelfFilter(LeafSystem):
    """Depth image with every pixel that sees the robot itself set to "too far" (no return).

    A real robot filters itself out of its depth images by rendering its own model; here
    the camera's label image says which body each pixel sees (MultibodyPlant labels a
    body's geometry with its body index). Without it a hand near the object, e.g. after
    a touch, becomes part of the seen object.
    """

    def __init__(self, robot_labels, width: int, height: int):
        super().__init__()
        self._robot_labels = np.asarray(sorted(int(label) for label in robot_labels))
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._label_in = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(width, height)))
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)), self._calc)

    def _calc(self, context, output):
        depth = self._depth_in.Eval(context)
        labels = self._label_in.Eval(context)
        filtered = output.get_mutable_value()
        filtered.resize(depth.width(), depth.height())
        filtered.mutable_data[:] = depth.data
        filtered.mutable_data[np.isin(labels.data, self._robot_labels)] = np.inf


class RobotDesiredState(LeafSystem):
    """Arm position command -> desired state of all PD actuators (arm, then torso and neck held)."""

    def __init__(self, held_positions: np.ndarray):
        super().__init__()
        self._held = np.asarray(held_positions, float)
        self.DeclareVectorInputPort("arm_position", len(armar6.ARM_JOINT_NAMES))
        n = len(armar6.ARM_JOINT_NAMES) + len(self._held)
        self.DeclareVectorOutputPort("desired_state", 2 * n, self._calc)

    def _calc(self, context, output):
        q = np.concatenate([self.get_input_port(0).Eval(context), self._held])
        output.SetFromVector(np.concatenate([q, np.zeros_like(q)]))


@dataclass
class Station:
    """The built station: its Diagram and handles to what is inside.

    The methods take the root context of whatever Diagram the station is in
    (the station's own, or a larger one that contains it).
    """

    config: StationConfig
    diagram: object
    plant: object
    scene_graph: object
    robot: object
    hand: object
    object_body: object | None
    grasp_object: GraspObject | None
    X_WO_initial: RigidTransform | None
    meshcat: object | None
    visualizer: object | None
    hand_driver: HandDriver

    def plant_context(self, diagram_context):
        return self.plant.GetMyContextFromRoot(diagram_context)

    def arm_positions(self, diagram_context) -> np.ndarray:
        context = self.diagram.GetMyContextFromRoot(diagram_context)
        return self.diagram.GetOutputPort("arm.position_measured").Eval(context)

    def object_pose(self, diagram_context) -> RigidTransform:
        return self.plant.EvalBodyPoseInWorld(self.plant_context(diagram_context), self.object_body)

    def object_mesh_in_world(self, diagram_context):
        """The true object surface at its current pose (trimesh, world frame)."""
        return self.grasp_object.mesh.copy().apply_transform(self.object_pose(diagram_context).GetAsMatrix4())

    def frame_pose(self, diagram_context, frame_name: str) -> RigidTransform:
        return self.plant.GetFrameByName(frame_name).CalcPoseInWorld(self.plant_context(diagram_context))


def station_obstacles(config: StationConfig) -> tuple[ObstacleBox, ...]:
    """What the arm must keep clear of, for ArmKinematics: the table."""
    sx, sy, sz = config.table.size
    return (ObstacleBox(tuple(config.table.size), (config.table.centre_xy[0], config.table.centre_xy[1], -sz / 2)),)


def station_kinematics(config: StationConfig, extra_obstacles: Sequence[ObstacleBox] = ()) -> ArmKinematics:
    """The arm's kinematics (FK, IK, differential IK, clearance) at this station: placed as the
    robot stands, keeping clear of the table and of `extra_obstacles` (keep-out boxes such as
    the estimated object's). The one place the product builds an `ArmKinematics`, so that the
    controller, the planner's reachability, the sequencer and the evaluation see one table."""
    return ArmKinematics(config.robot, station_obstacles(config) + tuple(extra_obstacles))


def _set_hand_friction(plant, scene_graph, hand, friction: float) -> None:
    """Every collision geometry of the hand (palm and phalanges) gets the Coulomb coefficient
    `friction` (static = dynamic): the URDF's pads carry the default friction table's (1.0),
    a StationConfig.friction of other pairs needs others. The plant reads the coefficients from
    SceneGraph's proximity properties when it makes contact pairs, so replacing them here
    (before Finalize) is what it simulates with."""
    wanted = CoulombFriction(friction, friction)
    inspector = scene_graph.model_inspector()
    for index in plant.GetBodyIndices(hand):
        for geometry_id in plant.GetCollisionGeometriesForBody(plant.get_body(index)):
            properties = ProximityProperties(inspector.GetProximityProperties(geometry_id))
            current = properties.GetProperty("material", "coulomb_friction")
            if (current.static_friction(), current.dynamic_friction()) == (friction, friction):
                continue  # the URDF's value: no need to rebuild its hydroelastic mesh
            properties.UpdateProperty("material", "coulomb_friction", wanted)
            scene_graph.AssignRole(plant.get_source_id(), geometry_id, properties, RoleAssign.kReplace)


def _add_table(plant, config: TableConfig, friction: float):
    sx, sy, sz = config.size
    X_WT = RigidTransform([config.centre_xy[0], config.centre_xy[1], -sz / 2])
    table = plant.AddRigidBody("table", plant.AddModelInstance("table"),
                               SpatialInertia(20.0, np.zeros(3), UnitInertia.SolidBox(sx, sy, sz)))
    plant.WeldFrames(plant.world_frame(), table.body_frame(), X_WT)
    # A compliant box (not a half-space: the arm hangs below the top's height
    # beside the table). Its cost against a resting object mesh is about that of a
    # half-space (measured: real-time rate 0.71 against 0.65).
    props = ProximityProperties()
    AddCompliantHydroelasticProperties(config.resolution_hint, config.hydroelastic_modulus, props)
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(friction, friction), properties=props)
    plant.RegisterCollisionGeometry(table, RigidTransform(), Box(sx, sy, sz), "table_collision", props)
    plant.RegisterVisualGeometry(table, RigidTransform(), Box(sx, sy, sz), "table_visual",
                                 np.array([0.62, 0.48, 0.32, 1.0]))
    return table


def _instance_indices(plant, instance, joint_names, kind: str) -> np.ndarray:
    """Where each named joint sits in the model instance's position (or velocity) vector."""
    n = plant.num_positions() if kind == "q" else plant.num_velocities()
    select = plant.GetPositionsFromArray if kind == "q" else plant.GetVelocitiesFromArray
    order = list(select(instance, np.arange(n, dtype=float)).astype(int))
    starts = [plant.GetJointByName(name, instance).position_start() if kind == "q"
              else plant.GetJointByName(name, instance).velocity_start() for name in joint_names]
    return np.array([order.index(s) for s in starts])


def build_station(config: StationConfig | None = None, meshcat=None, object_library: ObjectLibrary | None = None,
                  grasp_object: GraspObject | None = None) -> Station:
    """Builds the station Diagram.

    Args:
        config: the station's parameters.
        meshcat: a pydrake Meshcat to draw into; if None and config.meshcat, one is started.
        object_library: where `config.object_name` is looked up (default: the procedural
            set plus `config.objects_dir`).
        grasp_object: an already loaded object, used instead of `config.object_name`.
    """
    config = config or StationConfig()
    builder = DiagramBuilder()

    # 1. Plant and scene graph.
    plant, scene_graph = AddMultibodyPlant(config.plant, builder)
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    instances = add_armar6(plant, config.robot)
    robot, hand = instances.robot, instances.hand
    # One friction table for the plant and the ground truth (vhgrasp/grasping/friction.py): each
    # geometry's coefficient is chosen so that Drake's combination 2 mu1 mu2 / (mu1 + mu2) of a
    # pad and the object is the ground truth's pad-object mu (1.0 by default: pad 1.0 x object
    # 1.0), and object-table and pad-table are config.friction's (0.8: table 2/3).
    friction = config.friction.geometry_coefficients()
    _set_hand_friction(plant, scene_graph, hand, friction.pad)
    _add_table(plant, config.table, friction.table)

    # 2. The object, resting on the table (or held where it is put: object_orientation "any").
    object_body, X_WO = None, None
    if grasp_object is None and config.object_name is not None:
        library = object_library or config.object_library()
        grasp_object = library.load(config.object_name, seed=config.object_seed)
    if grasp_object is not None:
        object_body = add_object_to_plant(plant, grasp_object, density=config.object_density, friction=friction.object,
                                          name="object")
        if config.holds_object:
            # Touching the table at its lowest vertex, not above it: a welded object does not settle.
            X_WO = resting_pose(grasp_object, xy=config.object_xy, yaw=config.object_yaw, clearance=0.0)
            plant.WeldFrames(plant.world_frame(), object_body.body_frame(), X_WO)
        else:
            X_WO = resting_pose(grasp_object, xy=config.object_xy, yaw=config.object_yaw)
            plant.SetDefaultFloatingBaseBodyPose(object_body, X_WO)

    # 3. Drives: PD inside the plant for every robot actuator, torque for the hand.
    for name in armar6.ARM_JOINT_NAMES + armar6.HELD_JOINT_NAMES:
        arm = name in armar6.ARM_JOINT_NAMES
        plant.GetJointActuatorByName(f"{name}_motor", robot).set_controller_gains(
            PdControllerGains(p=config.arm_kp if arm else config.held_kp,
                              d=config.arm_kd if arm else config.held_kd))

    # The robot never collides with itself (the finger limits keep the fist apart).
    robot_bodies = plant.GetBodyIndices(robot) + plant.GetBodyIndices(hand)
    robot_geometries = plant.CollectRegisteredGeometries([plant.get_body(i) for i in robot_bodies])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot_geometries))
    plant.Finalize()
    # Actuation and desired-state vectors are ordered by actuator; the driver
    # and RobotDesiredState assume the URDF's order, so check it.
    for instance, expected in ((robot, armar6.ARM_JOINT_NAMES + armar6.HELD_JOINT_NAMES),
                               (hand, armar6.HAND_JOINT_NAMES)):
        found = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices(instance)]
        if found != expected:
            raise RuntimeError(f"unexpected actuator order {found}; regenerate the models with "
                               "`python -m vhgrasp.robot.armar6`")

    # The head: solve the neck angles that centre the look-at point.
    held = np.array([config.robot.torso_height, config.robot.neck_yaw, config.robot.neck_pitch])
    if config.camera.look_at is not None:
        probe = plant.CreateDefaultContext()
        plant.GetJointByName("torso", robot).set_translation(probe, config.robot.torso_height)
        held[1:] = neck_angles_looking_at(plant, probe, robot, np.asarray(config.camera.look_at, float))
    for name, value in zip(armar6.HELD_JOINT_NAMES, held):
        plant.GetJointByName(name, robot).set_default_positions([value])

    desired = builder.AddNamedSystem("arm_desired_state", RobotDesiredState(held))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(robot))
    builder.ExportInput(desired.get_input_port(), "arm.position_command")
    gravity = builder.AddNamedSystem("gravity_compensation", GravityCompensation(plant, robot))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port())
    builder.Connect(gravity.get_output_port(), plant.get_actuation_input_port(robot))

    arm_q = _instance_indices(plant, robot, armar6.ARM_JOINT_NAMES, "q")
    arm_v = _instance_indices(plant, robot, armar6.ARM_JOINT_NAMES, "v")
    nq_robot, nv_robot = plant.num_positions(robot), plant.num_velocities(robot)
    select_q = np.zeros((8, nq_robot + nv_robot))
    select_q[np.arange(8), arm_q] = 1.0
    select_v = np.zeros((8, nq_robot + nv_robot))
    select_v[np.arange(8), nq_robot + arm_v] = 1.0
    arm_position = builder.AddNamedSystem("arm_position_measured", MatrixGain(select_q))
    arm_velocity = builder.AddNamedSystem("arm_velocity_estimated", MatrixGain(select_v))
    for system, port in ((arm_position, "arm.position_measured"), (arm_velocity, "arm.velocity_estimated")):
        builder.Connect(plant.get_state_output_port(robot), system.get_input_port())
        builder.ExportOutput(system.get_output_port(), port)

    hand_q = _instance_indices(plant, hand, armar6.HAND_JOINT_NAMES, "q")
    hand_v = plant.num_positions(hand) + _instance_indices(plant, hand, armar6.HAND_JOINT_NAMES, "v")
    hand_config = dataclasses.replace(config.hand, update_period=config.plant.time_step)
    driver = builder.AddNamedSystem("hand_driver", HandDriver(
        hand_config, num_state=plant.num_positions(hand) + plant.num_velocities(hand),
        position_indices=hand_q, velocity_indices=hand_v))
    builder.Connect(plant.get_state_output_port(hand), driver.GetInputPort("hand_state"))
    builder.Connect(driver.GetOutputPort("joint_torques"), plant.get_actuation_input_port(hand))
    motors = builder.AddNamedSystem("hand_motor_split", Demultiplexer(2, 1))
    builder.Connect(motors.get_output_port(0), driver.GetInputPort("finger_motor"))
    builder.Connect(motors.get_output_port(1), driver.GetInputPort("thumb_motor"))
    builder.ExportInput(motors.get_input_port(), "hand.motor_command")
    builder.ExportOutput(driver.GetOutputPort("tendon_tension"), "hand.tendon_tension")
    select_hand = np.zeros((14, plant.num_positions(hand) + plant.num_velocities(hand)))
    select_hand[np.arange(14), hand_q] = 1.0
    hand_position = builder.AddNamedSystem("hand_joint_positions", MatrixGain(select_hand))
    builder.Connect(plant.get_state_output_port(hand), hand_position.get_input_port())
    builder.ExportOutput(hand_position.get_output_port(), "hand.joint_positions")

    # 4. The wrist force-torque sensor at the palm weld.
    wrist = builder.AddNamedSystem("wrist_force_torque", WristForceTorqueSensor(plant, instances.palm_weld.index()))
    builder.Connect(plant.get_reaction_forces_output_port(), wrist.get_input_port())
    builder.ExportOutput(wrist.get_output_port(), "wrist.force_torque")

    # 5. The head camera and its world-frame point cloud (its images as Drake's CameraConfig
    # makes them, mounted on the head's DepthCamera body).
    cam = config.camera
    width, height = cam.sensor.width, cam.sensor.height
    scene_graph.AddRenderer(cam.sensor.renderer_name, MakeRenderEngineVtk(
        RenderEngineVtkParams(default_clear_color=cam.sensor.background.rgba[:3])))
    color_camera, depth_camera = cam.sensor.MakeCameras()
    camera_body = plant.GetBodyByName("DepthCamera", robot)
    sensor = builder.AddNamedSystem("head_camera", RgbdSensor(
        plant.GetBodyFrameIdOrThrow(camera_body.index()), RigidTransform(), color_camera, depth_camera))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    intrinsics = sensor.default_depth_render_camera().core().intrinsics()
    to_cloud = builder.AddNamedSystem("depth_to_point_cloud", DepthImageToPointCloud(
        intrinsics, PixelType.kDepth32F, 1.0, BaseField.kXYZs))
    self_filter = builder.AddNamedSystem("robot_self_filter", RobotSelfFilter(
        robot_bodies, width, height))
    # What the sensor reads: the rendering, or the rendering with the sensor's noise.
    depth_port = sensor.depth_image_32F_output_port()
    if cam.depth_noise.enabled:
        noise = builder.AddSystem(DepthNoiseSystem(
            cam.depth_noise, (intrinsics.focal_x(), intrinsics.focal_y(), intrinsics.center_x(), intrinsics.center_y()),
            width, height, scene_seed=config.object_seed or 0))
        builder.Connect(depth_port, noise.GetInputPort("depth_image"))
        depth_port = noise.GetOutputPort("depth_image")
    builder.Connect(depth_port, self_filter.GetInputPort("depth_image"))
    builder.Connect(sensor.label_image_output_port(), self_filter.GetInputPort("label_image"))
    builder.Connect(self_filter.GetOutputPort("depth_image"), to_cloud.depth_image_input_port())
    builder.Connect(sensor.body_pose_in_world_output_port(), to_cloud.camera_pose_input_port())
    builder.ExportOutput(sensor.color_image_output_port(), "camera.rgb_image")
    builder.ExportOutput(depth_port, "camera.depth_image")
    builder.ExportOutput(sensor.label_image_output_port(), "camera.label_image")
    builder.ExportOutput(sensor.body_pose_in_world_output_port(), "camera.pose")
    builder.ExportOutput(to_cloud.point_cloud_output_port(), "camera.point_cloud")

    # 6. Plain plant and scene outputs for controllers, tests and evaluation.
    if object_body is not None:
        builder.ExportOutput(plant.get_state_output_port(object_body.model_instance()), "object.state")
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "plant.body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "plant.contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "scene_graph.query_object")

    # 7. Visualisation.
    visualizer = None
    if meshcat is None and config.meshcat:
        from pydrake.geometry import StartMeshcat
        meshcat = StartMeshcat()
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"))

    diagram = builder.Build()
    diagram.set_name("station")
    return Station(config=config, diagram=diagram, plant=plant, scene_graph=scene_graph, robot=robot, hand=hand,
                   object_body=object_body, grasp_object=grasp_object, X_WO_initial=X_WO, meshcat=meshcat,
                   visualizer=visualizer, hand_driver=driver)
