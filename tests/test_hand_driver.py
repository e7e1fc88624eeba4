"""The tendon hand: closes fully in free space, wraps on when one phalanx is blocked."""

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from systems.hand_driver import HandDriver, HandDriverConfig
from systems.station import _instance_indices
from vhgrasp.robot import armar6
from vhgrasp.robot.kinematics import make_parser

TIME_STEP = 2e-3


def close_hand(X_WP: RigidTransform, world_geometries=(), duration: float = 1.5) -> dict[str, float]:
    """The hand welded with its palm at X_WP, fixed world geometries [(name, X_WG, shape,
    friction)] around it, both motors closed for `duration`; final joint angles by name."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="lagged",
                                                      contact_model="hydroelastic_with_fallback"), builder)
    hand = make_parser(plant).AddModelsFromUrl(armar6.HAND_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("palm"), X_WP)
    for name, X_WG, shape, friction in world_geometries:
        plant.RegisterCollisionGeometry(plant.world_body(), X_WG, shape, name, CoulombFriction(friction, friction))
    plant.Finalize()
    nx = plant.num_positions(hand) + plant.num_velocities(hand)
    driver = builder.AddSystem(HandDriver(
        HandDriverConfig(update_period=TIME_STEP), num_state=nx,
        position_indices=_instance_indices(plant, hand, armar6.HAND_JOINT_NAMES, "q"),
        velocity_indices=plant.num_positions(hand) + _instance_indices(plant, hand, armar6.HAND_JOINT_NAMES, "v")))
    closed = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(closed.get_output_port(), driver.GetInputPort("finger_motor"))
    builder.Connect(closed.get_output_port(), driver.GetInputPort("thumb_motor"))
    builder.Connect(plant.get_state_output_port(hand), driver.GetInputPort("hand_state"))
    builder.Connect(driver.GetOutputPort("joint_torques"), plant.get_actuation_input_port(hand))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    return {name: plant.GetJointByName(name).get_angle(context) for name in armar6.HAND_JOINT_NAMES}


def close_hand_on_stand(obstacle_in_palm: RigidTransform | None, obstacle_size=(0.02, 0.01, 0.03),
                        duration: float = 1.5) -> dict[str, float]:
    """The hand welded palm-down in the air, both motors closed; final joint angles by name."""
    X_WP = RigidTransform(RollPitchYaw(np.pi / 2, 0, 0), [0, 0, 0.5])
    obstacles = [] if obstacle_in_palm is None else [("obstacle", X_WP @ obstacle_in_palm, Box(*obstacle_size), 1.0)]
    return close_hand(X_WP, obstacles, duration)


def test_free_hand_reaches_closed_limits():
    q = close_hand_on_stand(None)
    for name, angle in q.items():
        assert angle > armar6.FINGER_CLOSED - 0.05, f"{name} stopped at {angle:.2f} rad"


def test_blocked_proximal_phalanx_lets_the_rest_close():
    # A fixed block in the sweep of the index finger's proximal phalanx only:
    # index base at palm (0.145, 0, -0.039); the middle finger at z = -0.0075 passes beside it.
    q = close_hand_on_stand(RigidTransform([0.175, -0.03, -0.046]))
    assert q["index_joint_1"] < 0.9, "the block should stop the index proximal joint"
    assert q["index_joint_2"] > 1.3 and q["index_joint_3"] > 1.3, "distal joints keep closing (adaptive)"
    for finger in ("middle", "ring", "pinky", "thumb"):
        for name in armar6.FINGERS[[f.name for f in armar6.FINGERS].index(finger)].joint_names:
            assert q[name] > armar6.FINGER_CLOSED - 0.05, f"{name} should close past the blocked index"


def test_open_command_gives_no_tension():
    driver = HandDriver()
    context = driver.CreateDefaultContext()
    driver.GetInputPort("finger_motor").FixValue(context, [0.0])
    driver.GetInputPort("thumb_motor").FixValue(context, [0.0])
    driver.GetInputPort("hand_state").FixValue(context, np.zeros(28))
    np.testing.assert_allclose(driver.GetOutputPort("tendon_tension").Eval(context), 0.0)
    np.testing.assert_allclose(driver.GetOutputPort("joint_torques").Eval(context), 0.0)


def test_non_finite_command_is_refused():
    driver = HandDriver()
    context = driver.CreateDefaultContext()
    driver.GetInputPort("finger_motor").FixValue(context, [np.nan])
    driver.GetInputPort("thumb_motor").FixValue(context, [0.0])
    driver.GetInputPort("hand_state").FixValue(context, np.zeros(28))
    with pytest.raises(ValueError, match="finite"):
        driver.EvalUniquePeriodicDiscreteUpdate(context)


def test_motor_moves_at_limited_speed():
    params = HandDriverConfig(closing_time=0.8, update_period=0.01)
    driver = HandDriver(params)
    context = driver.CreateDefaultContext()
    driver.GetInputPort("finger_motor").FixValue(context, [1.0])
    driver.GetInputPort("thumb_motor").FixValue(context, [0.5])
    driver.GetInputPort("hand_state").FixValue(context, np.zeros(28))
    m = driver.EvalUniquePeriodicDiscreteUpdate(context).get_vector().get_value()
    np.testing.assert_allclose(m, driver.motor_closed * 0.01 / 0.8)


def test_the_simulated_and_the_kinematic_hand_close_on_a_small_ball_beside_the_table_alike():
    """A 4.6 cm ball (fixed) on the table, grasped from above its side as S7 selected a plum in the
    paper-kind lift: the tendon hand in Drake (its pads against the table at the station's 0.8)
    ends with the same phalanges on the ball as the kinematic hand whose fingers slide along the
    table (a link counts as touching within 2 mm of the ball: the pads are compliant), and the
    kinematic hand whose fingers stop at the table misses one of them."""
    import trimesh
    from pydrake.geometry import Sphere

    from grasp_frames import PLUM_GRASP
    from vhgrasp.robot.hand import ClosingConfig, KinematicHand
    from vhgrasp.grasping.sdf import ObjectSdf

    radius, centre = 0.023, np.array([0.0, 0.0, 0.023])
    kinematic = KinematicHand()
    X_WP = kinematic.palm_pose(PLUM_GRASP)
    q = close_hand(RigidTransform(X_WP), [("ball", RigidTransform(centre), Sphere(radius), 1.0),
                                           ("table", RigidTransform([0.0, 0.0, -0.05]), Box(1.0, 1.0, 0.1), 2.0 / 3.0)])
    q_sim = np.array([q[name] for name in armar6.HAND_JOINT_NAMES])

    start, end, r = kinematic.capsules(q_sim, X_WP)
    t = np.clip(np.einsum("kj,kj->k", centre - start, end - start) / np.einsum("kj,kj->k", end - start, end - start),
                0.0, 1.0)
    gap = np.linalg.norm(start + t[:, None] * (end - start) - centre, axis=1) - r - radius
    simulated = {name for name, g in zip(kinematic.link_names, gap) if g < 0.002}

    ball = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    ball.apply_translation(centre)
    sdf = ObjectSdf.from_mesh(ball)
    sliding = set(kinematic.close(PLUM_GRASP, sdf).in_contact_links[0]) - {"palm"}
    stopped = set(KinematicHand(ClosingConfig(fingers_stop_at_table=True)).close(PLUM_GRASP, sdf).in_contact_links[0])
    assert len(simulated) >= 3
    assert sliding == simulated
    assert simulated - stopped
