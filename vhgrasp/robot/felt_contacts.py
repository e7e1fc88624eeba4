"""Where the closed hand touched the object, from what the robot measures: the finger joints.

The tendon hand closes every finger until something stops it
(`vhgrasp.robot.hand`'s stopping rule: a joint stops once its own phalanx or one distal to it
touches). So a finger whose joints all reached their limit closed on nothing, and in a finger
stopped short the most distal stopped joint's phalanx is the one that touches: the joints
beyond it went on to their limits, free. That phalanx's inner pad (the side it closes
towards, the link frame's -z) at mid-length is taken as the contact, a point on the object's
surface to within about the pad's half-length. A phalanx that reaches down to the table top
may have been stopped by the table, not the object: its finger's contact is left out. A finger stopped by something other than its pad on the
object gives a point off it (the thumb of a top-down can grasp: 3 cm, `tests/test_control.py`),
so the user of these points checks them against what the camera sees.

What it serves: after a failed grasp, the points the hand felt become GPIS contact
observations for the second attempt (`systems.pipeline`), as the exploration touches' are.
"""

from __future__ import annotations

import numpy as np

from vhgrasp.robot.hand import KinematicHand

__all__ = ["felt_finger_contacts", "STOPPED_SHORT", "ABOVE_TABLE"]

# A joint this far (rad) below its limit was stopped by a contact: the simulated tendon hand's
# free fingers end within 0.05 rad of their limits after the controller's close time.
STOPPED_SHORT = 0.15
# A stopped phalanx whose lowest point is less than this above the table top (m) may rest on it.
ABOVE_TABLE = 0.01


def felt_finger_contacts(hand: KinematicHand, q_hand, X_WP, table_z: float = 0.0,
                         stopped_short: float = STOPPED_SHORT, above_table: float = ABOVE_TABLE) -> np.ndarray:
    """The points (K, 3, world) the closed fingers touch, at most one per finger.

    Args:
        hand: the kinematic hand (its joint limits, link lengths and forward kinematics).
        q_hand: the 14 measured finger joints (armar6.HAND_JOINT_NAMES order) once closed.
        X_WP: the palm's pose (4 x 4, world) from the measured arm joints.
        table_z: the table top's height (m).
        stopped_short: a joint more than this (rad) below its limit was stopped.
        above_table: a stopped phalanx whose lowest point is less than this above the table
            may have been stopped by it: its finger's contact is left out.
    """
    q = np.asarray(q_hand, float)
    poses = hand.fk(q, np.asarray(X_WP, float))
    short = q < hand.upper - stopped_short
    points = []
    for finger, start in enumerate(hand.finger_starts):
        joints = np.flatnonzero(hand.finger_of_joint == finger)
        stopped = joints[short[joints]]
        if not len(stopped):
            continue  # every joint at its limit: this finger closed on nothing
        link = int(stopped[-1])
        pose = poses[link]
        end = pose[:3, 3] - hand.link_lengths[link] * pose[:3, 1]
        if min(pose[2, 3], end[2]) - hand.phalanx_radius < table_z + above_table:
            continue
        mid = pose[:3, 3] - 0.5 * hand.link_lengths[link] * pose[:3, 1]
        points.append(mid - hand.phalanx_radius * pose[:3, 2])
    return np.asarray(points, float).reshape(-1, 3)
