"""Arm inverse kinematics with obstacles (vhgrasp.robot.kinematics.ArmKinematics)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

import vhgrasp.robot.kinematics as robot
import systems.station
from systems.station import StationConfig
from vhgrasp.robot.kinematics import ArmKinematics, ObstacleBox

# G's z (the approach) straight down, the fingers along world x.
DOWN = RotationMatrix(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]))


@pytest.fixture(scope="module")
def station_kinematics() -> ArmKinematics:
    return systems.station.station_kinematics(StationConfig())


def test_the_arm_is_built_with_its_obstacles_named():
    """No obstacle-free default: an arm without a table is asked for, never fallen into."""
    with pytest.raises(TypeError, match="obstacles"):
        ArmKinematics(StationConfig().robot)


@pytest.fixture
def solve_calls(monkeypatch) -> list[int]:
    """The number of generic constraints of every program `ArmKinematics` hands to Drake's Solve
    (the clearance constraint is one more than the task's)."""
    calls = []
    solve = robot.Solve

    def counting(program, seed):
        calls.append(len(program.generic_constraints()))
        return solve(program, seed)

    monkeypatch.setattr(robot, "Solve", counting)
    return calls


def test_a_grasp_above_the_table_is_solved_without_the_clearance_constraint(station_kinematics, solve_calls):
    X_WG = RigidTransform(DOWN, [0.66, -0.20, 0.15])
    result = station_kinematics.solve(X_WG, restarts=2)
    assert result.success
    assert station_kinematics.clearance_at(result.q_arm) >= station_kinematics.clearance
    assert station_kinematics.frame_pose(result.q_arm).translation() == pytest.approx(X_WG.translation(), abs=2e-3)
    assert solve_calls == [2]  # one solve, position and orientation only


def test_a_grasp_that_puts_the_hand_into_the_table_is_refused_without_a_constrained_solve(
        station_kinematics, solve_calls):
    """The open thumb hangs 7.5 cm along the approach: a top-down grasp centre 5 cm above the
    table puts it into the table whatever the arm does (the pose is reachable without the
    table), so no solve with the clearance constraint is tried."""
    X_WG = RigidTransform(DOWN, [0.55, -0.20, 0.05])
    assert ArmKinematics(StationConfig().robot, obstacles=()).solve(X_WG, restarts=2).success
    solve_calls.clear()
    result = station_kinematics.solve(X_WG, restarts=2)
    assert not result.success
    assert station_kinematics._arm_and_hand_clearance(result.q_arm)[1] < 0.0  # the hand is in the table
    assert solve_calls and 3 not in solve_calls


def test_an_arm_that_comes_too_close_is_solved_again_with_the_constraint(solve_calls):
    """An obstacle where the unconstrained solution's forearm is: the solution returned keeps
    the clearance (found by the constrained solve from the unconstrained one), and the grasp
    pose is still reached."""
    config = StationConfig()
    X_WG = RigidTransform(DOWN, [0.66, -0.20, 0.15])
    free_arm = ArmKinematics(config.robot, obstacles=())
    free = free_arm.solve(X_WG, restarts=2)
    assert free.success
    elbow = free_arm.frame_pose(free.q_arm, "t56").translation()
    kinematics = ArmKinematics(config.robot, (ObstacleBox((0.05, 0.05, 0.05), tuple(elbow + [0, 0, 0.10])),))
    assert kinematics.arm_clearance_at(free.q_arm) < kinematics.clearance  # the obstacle is in the way
    solve_calls.clear()
    result = kinematics.solve(X_WG, restarts=2)
    assert result.success
    assert kinematics.clearance_at(result.q_arm) >= kinematics.clearance - 1e-4
    assert kinematics.frame_pose(result.q_arm).translation() == pytest.approx(X_WG.translation(), abs=2e-3)
    assert 3 in solve_calls  # a solve with the clearance constraint ran


def test_obstacle_distance_is_the_signed_distance_to_the_nearest_box():
    from vhgrasp.robot.kinematics import ObstacleBox

    kinematics = ArmKinematics(StationConfig().robot, obstacles=(ObstacleBox((1.0, 2.0, 0.5), (1.0, 0.0, -0.25)),))
    points = np.array([[1.0, 0.0, 0.1], [1.0, 0.0, -0.05], [1.8, 0.0, 0.3], [0.9, 0.1, -0.25]])
    np.testing.assert_allclose(kinematics.obstacle_distance(points), [0.1, -0.05, np.hypot(0.3, 0.3), -0.25])
    assert kinematics.obstacle_distance([1.0, 0.0, 0.2]).shape == (1,)


def test_restart_seeds_do_not_repeat_home():
    kinematics = ArmKinematics(StationConfig().robot, obstacles=())
    home = np.asarray(kinematics.placement.arm_home, float)
    seeds = kinematics.seeds(None, restarts=2)
    assert len(seeds) == 3 and np.allclose(seeds[0], home)
    assert not np.allclose(seeds[1], home)
    given = home + 0.1
    assert len(kinematics.seeds(given, restarts=2)) == 4 and np.allclose(kinematics.seeds(given, 2)[1], home)
    # Given home, home is solved once (the same program from the same seed: the same answer).
    assert len(kinematics.seeds(home, restarts=2)) == 3 and np.allclose(kinematics.seeds(home, 2)[0], home)


@pytest.mark.parametrize("target, at_pitch_limit", [((0.80, -0.35, 0.10), False), ((1.00, 0.05, 0.20), False),
                                                    ((0.66, -0.20, 0.03), True)])
def test_the_neck_points_the_head_camera_at_the_target(target, at_pitch_limit):
    """The station's neck solve: after it the camera's optical axis points at a target the neck
    can face; for one closer below (the station's default, the table in front of the robot) the
    pitch stops at its limit, and no other yaw there points closer."""
    from pydrake.multibody.plant import MultibodyPlant

    from vhgrasp.robot import armar6
    from vhgrasp.robot.kinematics import RobotPlacement, add_armar6, neck_angles_looking_at

    plant = MultibodyPlant(0.0)
    instance = add_armar6(plant, RobotPlacement()).robot
    plant.Finalize()
    context = plant.CreateDefaultContext()
    target = np.asarray(target, float)
    yaw, pitch = neck_angles_looking_at(plant, context, instance, target)
    assert abs(yaw) <= armar6.NECK_YAW_LIMIT + 1e-9 and abs(pitch) <= armar6.NECK_PITCH_LIMIT + 1e-9

    def alignment(yaw_angle: float) -> float:
        plant.GetJointByName("neck_yaw", instance).set_angle(context, yaw_angle)
        plant.GetJointByName("neck_pitch", instance).set_angle(context, pitch)
        X = plant.GetFrameByName("DepthCamera", instance).CalcPoseInWorld(context)
        direction = (target - X.translation()) / np.linalg.norm(target - X.translation())
        return float(X.rotation().matrix()[:, 2] @ direction)

    if at_pitch_limit:
        assert abs(pitch) == pytest.approx(armar6.NECK_PITCH_LIMIT)
        assert alignment(yaw) >= max(alignment(yaw - 0.05), alignment(yaw + 0.05))
    else:
        assert alignment(yaw) > 0.9999
