"""The ARMAR-6 model: generated from the spec tables, parsed by Drake with the spec's numbers."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from vhgrasp.robot import armar6
from vhgrasp.robot.kinematics import RobotPlacement, add_armar6, make_parser

# Figures of shared/armar6.md, typed in again here so that a wrong table fails.
SPEC_ARM_LIMITS = {
    "Cla1": (-1.3963, 1.3963), "Sho2": (-0.24, 3.1), "Elb1": (0.0, 2.51),
    "Wri1": (-0.64, 0.64), "Wri2": (-1.52, 1.52),
}
SPEC_CONTINUOUS = ["Sho1", "Sho3", "Elb2"]
SPEC_LINK_MASSES = {"t12": 3.549, "t23": 3.038, "t34": 3.462, "t45": 3.315, "t56": 2.639,
                    "t67": 2.718, "t78": 1.623, "t8": 0.528}


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(0.001)
    add_armar6(plant, RobotPlacement())
    plant.Finalize()
    return plant


def test_committed_urdf_matches_the_tables():
    assert armar6.ROBOT_URDF.read_text() == armar6.robot_urdf(), "run `python -m vhgrasp.robot.armar6`"
    assert armar6.HAND_URDF.read_text() == armar6.hand_urdf(), "run `python -m vhgrasp.robot.armar6`"


def test_arm_has_eight_joints_with_spec_limits(plant):
    assert len(armar6.ARM_JOINT_NAMES) == 8
    for name in armar6.ARM_JOINT_NAMES:
        joint = plant.GetJointByName(name)
        assert joint.num_velocities() == 1
        assert joint.velocity_upper_limits()[0] == pytest.approx(1.7104)
        effort = plant.GetJointActuatorByName(f"{name}_motor").effort_limit()
        assert effort == pytest.approx(240.0 if name == "Cla1" else 200.0)
    for name, (lo, hi) in SPEC_ARM_LIMITS.items():
        joint = plant.GetJointByName(name)
        assert joint.position_lower_limits()[0] == pytest.approx(lo)
        assert joint.position_upper_limits()[0] == pytest.approx(hi)
    for name in SPEC_CONTINUOUS:
        assert plant.GetJointByName(name).position_upper_limits()[0] == pytest.approx(2 * np.pi)
    np.testing.assert_allclose(plant.GetJointByName("Wri2").revolute_axis(), [0, -1, 0])
    for link, mass in SPEC_LINK_MASSES.items():
        assert plant.GetBodyByName(link).default_mass() == pytest.approx(mass)


def test_hand_has_fourteen_joints_closing_from_zero_to_157(plant):
    assert len(armar6.HAND_JOINT_NAMES) == 14
    for name in armar6.HAND_JOINT_NAMES:
        joint = plant.GetJointByName(name)
        np.testing.assert_allclose(joint.revolute_axis(), [1, 0, 0])
        assert joint.position_lower_limits()[0] == 0.0
        assert joint.position_upper_limits()[0] == pytest.approx(1.57)
        assert joint.child_body().default_mass() > 0.0
    hand_mass = sum(plant.GetBodyByName(b).default_mass() for b in
                    ["palm"] + [link for f in armar6.FINGERS for link in f.link_names])
    assert hand_mass == pytest.approx(0.99, abs=0.02)


def test_fingers_curl_towards_the_inner_palm():
    # Tips at open and closed, by chaining the URDF joint transforms.
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    for finger in armar6.FINGERS:
        tips = []
        for q in (0.0, armar6.FINGER_CLOSED):
            X = RigidTransform(RollPitchYaw(finger.base_rpy), finger.base_xyz)
            for length in finger.segments:
                X = X @ RigidTransform(RotationMatrix.MakeXRotation(q)) @ RigidTransform([0, -length, 0])
            tips.append(X.translation())
        open_tip, closed_tip = tips
        if finger.name == "thumb":
            assert open_tip[1] < -0.1  # pointing out of the inner palm when open
            assert closed_tip[0] > open_tip[0] + 0.02  # folds towards the fingers
        else:
            assert open_tip[0] > 0.2 and abs(open_tip[1]) < 1e-3  # straight out along palm x
            assert closed_tip[1] < -0.01 and closed_tip[0] < open_tip[0] - 0.08


def test_hand_loads_alone_as_a_free_body():
    plant = MultibodyPlant(0.001)
    make_parser(plant).AddModelsFromUrl(armar6.HAND_URL)
    plant.Finalize()
    assert plant.num_positions() == 7 + 14  # quaternion floating base + finger joints
    assert plant.GetBodyByName("palm").is_floating_base_body()
    assert plant.HasFrameNamed("gcp")
