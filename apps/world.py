"""`vhgrasp world`: the station on its own, with a scripted hand and arm.

The object settles on the table; the open hand closes in the air and opens
again; the arm brings the hand over the object (a top-down grasp at the grasp
centre point, by inverse kinematics), lowers it, the hand closes around the
object, the arm lifts it and holds. What happens in contact is simulated, not
scripted: the printed outcome says whether the object came up with the hand.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from systems.replay import ReplayRecorder, make_meshcat
from systems.station import Station, StationConfig, build_station, station_kinematics
from vhgrasp.robot.kinematics import ArmKinematics


class UnreachableError(RuntimeError):
    pass


@dataclass(frozen=True)
class WorldScriptConfig:
    """Timing and geometry of the scripted run (s, m).

    Args:
        settle: the object comes to rest, hand open.
        close_in_air, open_in_air: the hand closes fully and opens again.
        approach: from home to the pre-grasp pose, `pregrasp_height` above the grasp.
        descend: down to the grasp pose.
        close: both motors closed.
        lift, hold: up by `lift_height`, then held still.
        grasp_height_fraction: grasp centre height as a share of the object's height. Near
            the top: the station's arm keeps the open hand, whose thumb hangs 7.5 cm below
            the grasp centre, `clearance` away from the table (the can's 10 cm: 0.8 puts it
            in the table, 0.9 leaves 1.7 cm).
        grasp_yaw: rotation of the hand about the vertical (rad).
    """

    settle: float = 0.5
    close_in_air: float = 1.0
    open_in_air: float = 0.8
    approach: float = 1.5
    descend: float = 1.0
    close: float = 1.2
    lift: float = 1.0
    hold: float = 1.0
    pregrasp_height: float = 0.12
    lift_height: float = 0.15
    grasp_height_fraction: float = 0.9
    grasp_yaw: float = 0.0
    command_period: float = 0.02


@dataclass
class WorldResult:
    object_name: str
    sim_time: float
    wall_time: float
    lift_height: float  # how far the object rose (m)
    held: bool
    hand_closed_in_air: np.ndarray
    hand_closed_on_object: np.ndarray
    replay: Path | None = None
    stage_times: dict = field(default_factory=dict)

    @property
    def real_time_rate(self) -> float:
        return self.sim_time / self.wall_time

    def summary(self) -> str:
        lines = [
            f"object: {self.object_name}",
            f"hand closed in the air: joint angles {np.round(self.hand_closed_in_air, 2).tolist()}",
            f"hand closed on the object: joint angles {np.round(self.hand_closed_on_object, 2).tolist()}",
            f"object lifted by {self.lift_height * 100:.1f} cm: {'held' if self.held else 'not held'}",
            f"simulated {self.sim_time:.1f} s in {self.wall_time:.1f} s (real-time rate {self.real_time_rate:.2f})",
        ]
        if self.replay:
            lines.append(f"replay: {self.replay}")
        return "\n".join(lines)


def top_down_grasp(station: Station, height_fraction: float, yaw: float) -> RigidTransform:
    """X_WG for a top-down grasp: grasp centre over the object's footprint centre."""
    mesh = station.object_mesh_in_world(station.diagram.CreateDefaultContext())
    lo, hi = mesh.bounds
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] + height_fraction * (hi[2] - lo[2])])
    return RigidTransform(RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeXRotation(np.pi), centre)


def plan_scripted_grasp(kinematics: ArmKinematics, X_WG: RigidTransform, script: WorldScriptConfig,
                        q_home: np.ndarray) -> dict[str, np.ndarray]:
    """Arm joint values of pre-grasp, grasp and lift, each seeded from the last."""
    poses = {
        "pregrasp": RigidTransform(X_WG.rotation(), X_WG.translation() + [0, 0, script.pregrasp_height]),
        "grasp": X_WG,
        "lift": RigidTransform(X_WG.rotation(), X_WG.translation() + [0, 0, script.lift_height]),
    }
    seed, solution = q_home, {}
    for name, X in poses.items():
        result = kinematics.solve(X, q_seed=seed)
        if not result.success:
            raise UnreachableError(
                f"the {name} pose at {np.round(X.translation(), 3).tolist()} is out of the arm's reach "
                f"(IK position error {result.position_error * 1000:.0f} mm, angle error "
                f"{np.degrees(result.angle_error):.0f} deg); place the object closer to "
                f"{kinematics.placement.base_xyz[:2]} + (0.6, -0.2) or change --grasp-yaw")
        solution[name] = seed = result.q_arm
    return solution


def run_world(config: StationConfig | None = None, script: WorldScriptConfig | None = None,
              replay: str | Path | None = None, object_library=None, meshcat=None,
              realtime: bool = False) -> WorldResult:
    """The scripted grasp; `meshcat`: a live view to draw into (else one only for a replay);
    `realtime`: pace the simulation at real time."""
    config = config or StationConfig()
    script = script or WorldScriptConfig()
    if meshcat is None and replay:
        meshcat = make_meshcat()
    station = build_station(config, meshcat=meshcat, object_library=object_library)
    if station.object_body is None:
        raise ValueError("the world script needs an object on the table (object_name is None)")
    kinematics = station_kinematics(config)
    q_home = np.asarray(config.robot.arm_home, float)
    X_WG = top_down_grasp(station, script.grasp_height_fraction, script.grasp_yaw)
    q = plan_scripted_grasp(kinematics, X_WG, script, q_home)

    diagram = station.diagram
    context = diagram.CreateDefaultContext()
    simulator = Simulator(diagram, context)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    arm_in = diagram.GetInputPort("arm.position_command")
    hand_in = diagram.GetInputPort("hand.motor_command")
    hand_q = diagram.GetOutputPort("hand.joint_positions")
    recorder = ReplayRecorder(station.visualizer, meshcat) if replay else None
    if recorder:
        recorder.start()

    arm_in.FixValue(context, q_home)
    hand_in.FixValue(context, np.zeros(2))
    stage_times: dict[str, float] = {}
    wall_start = time.perf_counter()

    def hold_for(duration: float, name: str):
        start = time.perf_counter()
        simulator.AdvanceTo(context.get_time() + duration)
        stage_times[name] = time.perf_counter() - start

    def move_arm(q_from, q_to, duration: float, name: str):
        start = time.perf_counter()
        steps = max(1, int(round(duration / script.command_period)))
        for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
            # Smooth (cosine) interpolation in joint space: zero speed at both ends.
            w = 0.5 - 0.5 * np.cos(np.pi * s)
            arm_in.FixValue(context, (1 - w) * q_from + w * q_to)
            simulator.AdvanceTo(context.get_time() + duration / steps)
        stage_times[name] = time.perf_counter() - start

    hold_for(script.settle, "settle")
    z_rest = station.object_pose(context).translation()[2]
    hand_in.FixValue(context, np.ones(2))
    hold_for(script.close_in_air, "close in the air")
    closed_in_air = hand_q.Eval(context).copy()
    hand_in.FixValue(context, np.zeros(2))
    hold_for(script.open_in_air, "open in the air")
    move_arm(q_home, q["pregrasp"], script.approach, "approach")
    move_arm(q["pregrasp"], q["grasp"], script.descend, "descend")
    hand_in.FixValue(context, np.ones(2))
    hold_for(script.close, "close on the object")
    closed_on_object = hand_q.Eval(context).copy()
    move_arm(q["grasp"], q["lift"], script.lift, "lift")
    hold_for(script.hold, "hold")
    wall = time.perf_counter() - wall_start

    lift = float(station.object_pose(context).translation()[2] - z_rest)
    saved = recorder.save(replay) if recorder else None
    return WorldResult(object_name=station.grasp_object.name, sim_time=context.get_time(), wall_time=wall,
                       lift_height=lift, held=lift > 0.5 * script.lift_height,
                       hand_closed_in_air=closed_in_air, hand_closed_on_object=closed_on_object,
                       replay=saved, stage_times=stage_times)
