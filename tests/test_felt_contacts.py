"""The contacts the closed hand felt, from its joint angles alone."""

import numpy as np
import pytest
import trimesh

from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.robot import armar6
from vhgrasp.robot.felt_contacts import felt_finger_contacts
from vhgrasp.robot.hand import KinematicHand


@pytest.fixture(scope="module")
def hand():
    return KinematicHand()


def test_fingers_closed_on_a_cylinder_felt_points_on_its_surface(hand):
    radius = 0.03
    y = -armar6.PALM_BOX_SIZE[1] / 2 - radius - 0.0002
    cylinder = trimesh.creation.cylinder(radius=radius, height=0.2, sections=128)
    cylinder.apply_translation([0.14, y, 0.0])
    X_WP = np.eye(4)
    X_WP[2, 3] = 0.5  # the table (z = 0) far below
    cylinder.apply_transform(X_WP)
    result = hand.close(X_WP @ hand.X_PG, ObjectSdf.from_mesh(cylinder), table_z=None)
    felt = felt_finger_contacts(hand, result.q[0], X_WP)
    assert len(felt) == 5  # every finger stopped on the cylinder
    # Each point lies on the cylinder's surface, within the pad's reach of the true contact.
    radial = np.linalg.norm(felt[:, :2] - (X_WP[:3, :3] @ [0.14, y, 0.0])[:2] - X_WP[:2, 3], axis=1)
    assert np.abs(radial - radius).max() < 0.012
    assert np.abs(ObjectSdf.from_mesh(cylinder).distance(felt)).max() < 0.012


def test_a_free_hand_felt_nothing_and_a_phalanx_on_the_table_is_not_the_object(hand):
    assert felt_finger_contacts(hand, hand.upper, np.eye(4)).shape == (0, 3)
    q = hand.upper.copy()
    link = hand.joint_names.index("middle_joint_3")
    q[link] = 0.5
    X_WP = np.eye(4)
    point = felt_finger_contacts(hand, q, X_WP, table_z=-10.0)
    assert point.shape == (1, 3)
    start, end, radius = hand.capsules(q, X_WP)
    lowest = min(start[link, 2], end[link, 2]) - radius
    # The stopped phalanx reaches down to within 1 cm of the table top: maybe the table's contact.
    assert felt_finger_contacts(hand, q, X_WP, table_z=lowest - 0.005).shape == (0, 3)
    assert felt_finger_contacts(hand, q, X_WP, table_z=lowest - 0.02).shape == (1, 3)
