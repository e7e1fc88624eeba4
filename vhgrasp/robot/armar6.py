"""ARMAR-6 as data: the one table the simulated and the kinematic robot come from.

The figures are those of `shared/armar6.md` (measurements of the robot, not
code). `write_models()` turns them into the URDF files of the Drake package
`vhgrasp_models` (`models/armar6/armar6.urdf`: base, torso, head, right arm;
`models/armar6/armar6_hand.urdf`: the five-finger hand, loadable alone as a
free-floating body). The generated files are committed; a test checks they
equal what this module writes, so edit the tables here and run

    python -m vhgrasp.robot.armar6

Frames follow URDF: a joint's `xyz rpy` is the child frame in the parent
frame (fixed-axis roll, pitch, yaw). Every revolute joint turns about its own
z axis unless noted; finger joints turn about x, 0 = open, 1.57 = closed.
Closing curls the fingers towards the palm's -y side: that side is the inner
palm, where the thumb sits and where objects are grasped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vhgrasp.grasping.friction import FrictionConfig
from vhgrasp.paths import MODELS_DIR

PI = math.pi


@dataclass(frozen=True)
class JointSpec:
    name: str
    type: str  # revolute, prismatic, fixed
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0
    damping: float = 0.0


@dataclass(frozen=True)
class LinkSpec:
    name: str
    mass: float
    com: tuple[float, float, float]
    # A segment from the link origin to `tip` (the next joint) gives the link its
    # visual and collision capsule and its inertia (a solid cylinder of `radius`).
    tip: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.04
    collide: bool = True
    visual: bool = True


# --- Base, torso, head -------------------------------------------------------

TORSO_HEIGHT_LIMITS = (-0.365, 0.0)
NECK_YAW_LIMIT = 1.0
NECK_PITCH_LIMIT = 0.8

BODY_JOINTS = [
    JointSpec("platform", "fixed", "world_base", "platform", (0, 0, 0), (0, 0, -PI / 2)),
    JointSpec("torso", "prismatic", "platform", "torso", (0, 0, 1.195), (0, 0, 0),
              lower=-0.365, upper=0.0, velocity=0.15, effort=1000.0, damping=50.0),
    JointSpec("lower_neck", "fixed", "torso", "lower_neck", (0, 0, 0.3685), (0, 0, PI / 2)),
    JointSpec("neck_yaw", "revolute", "lower_neck", "middle_neck", (0, 0, 0), (0, 0, 0),
              lower=-1.0, upper=1.0, velocity=1.0, effort=20.0, damping=1.0),
    JointSpec("neck_pitch", "revolute", "middle_neck", "upper_neck", (0, 0, 0), (PI / 2, 0, PI / 2),
              axis=(1, 0, 0), lower=-0.8, upper=0.8, velocity=1.0, effort=20.0, damping=1.0),
    JointSpec("depth_camera", "fixed", "upper_neck", "DepthCamera", (0.033, 0.2478, 0.193), (0, 0, -PI)),
    JointSpec("arm_cla_mount", "fixed", "torso", "arm_cla", (0.09, 0, 0.1), (0, 0, -PI / 2)),
]

BODY_LINKS = [
    LinkSpec("world_base", 0.0, (0, 0, 0), collide=False, visual=False),
    LinkSpec("platform", 50.0, (0, 0, 0.2), tip=(0, 0, 0.4), radius=0.33, collide=False),
    LinkSpec("torso", 9.71, (0, 0, 0.2), tip=(0, 0, 0.35), radius=0.15, collide=False),
    LinkSpec("lower_neck", 0.2, (0, 0, 0), radius=0.03, collide=False),
    LinkSpec("middle_neck", 0.2, (0, 0, 0), radius=0.03, collide=False),
    # The head shell stays clear of the camera (0.033, 0.248, 0.193) so that it never
    # occludes the view.
    LinkSpec("upper_neck", 1.0, (0, 0.06, 0.06), tip=(0.0, 0.12, 0.11), radius=0.07, collide=False),
    LinkSpec("DepthCamera", 0.1, (0, 0, 0), radius=0.02, collide=False, visual=False),
    LinkSpec("arm_cla", 1.0, (0, 0, 0), radius=0.05, collide=False),
]

# --- Right arm (8 DOF) -------------------------------------------------------

ARM_VELOCITY_LIMIT = 1.7104
TWO_PI = 2 * PI

ARM_JOINTS = [
    JointSpec("Cla1", "revolute", "arm_cla", "t12", (0, 0, 0), (0, 0, 0),
              lower=-1.3963, upper=1.3963, velocity=ARM_VELOCITY_LIMIT, effort=240.0, damping=2.0),
    JointSpec("Sho1", "revolute", "t12", "t23", (0, 0.289778, 0.077646), (-1.309, 0, 0),
              lower=-TWO_PI, upper=TWO_PI, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=2.0),
    JointSpec("Sho2", "revolute", "t23", "t34", (0, 0, 0), (1.5708, 1.309, 1.5708),
              lower=-0.24, upper=3.1, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=2.0),
    JointSpec("Sho3", "revolute", "t34", "t45", (0, 0, 0), (-1.5708, 0, 0),
              lower=-TWO_PI, upper=TWO_PI, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=2.0),
    JointSpec("Elb1", "revolute", "t45", "t56", (0, -0.055, 0.409), (0, 1.5708, 0),
              lower=0.0, upper=2.51, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=2.0),
    JointSpec("Elb2", "revolute", "t56", "t67", (0, 0, 0), (0, -1.5708, 0),
              lower=-TWO_PI, upper=TWO_PI, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=1.0),
    JointSpec("Wri1", "revolute", "t67", "t78", (0, 0, 0.364), (1.5708, 0, 0),
              lower=-0.64, upper=0.64, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=1.0),
    JointSpec("Wri2", "revolute", "t78", "t8", (0, 0, 0), (-1.5708, 1.5708, 0), axis=(0, -1, 0),
              lower=-1.52, upper=1.52, velocity=ARM_VELOCITY_LIMIT, effort=200.0, damping=1.0),
]
ARM_JOINT_NAMES = [j.name for j in ARM_JOINTS]
HELD_JOINT_NAMES = ["torso", "neck_yaw", "neck_pitch"]

ARM_LINKS = [
    LinkSpec("t12", 3.549, (0, 0.1419, 0.0283), tip=(0, 0.289778, 0.077646), radius=0.055, collide=False),
    LinkSpec("t23", 3.038, (0.00015, -0.0036, 0.0211), radius=0.06, collide=False),
    LinkSpec("t34", 3.462, (-0.01285, 0.11, 0.00467), radius=0.06, collide=False),
    LinkSpec("t45", 3.315, (0.0163, -0.0332, 0.315), tip=(0, -0.055, 0.409), radius=0.05),
    LinkSpec("t56", 2.639, (-0.09107, 0.00476, -0.00899), radius=0.05),
    LinkSpec("t67", 2.718, (0.00107, 0.01939, 0.25303), tip=(0, 0, 0.364), radius=0.045),
    LinkSpec("t78", 1.623, (-0.00657, -0.00467, 0.01181), radius=0.045),
    LinkSpec("t8", 0.528, (-0.0120, 0.0267, 0.094), tip=(0, 0, 0.12), radius=0.04),
]

# The palm is welded to t8 here; this weld carries the wrist force-torque sensor.
PALM_IN_T8_XYZ = (0.0, 0.0, 0.14)
PALM_IN_T8_RPY = (0.0, -PI / 2, PI / 2)

# --- Right hand (5 fingers, 14 joints, 2 motors) -----------------------------

FINGER_CLOSED = 1.57
PALM_MASS = 0.6
PALM_BOX_SIZE = (0.159, 0.085, 0.119)  # along the fingers (x), thickness (y), width (z)
# The finger bases sit at x ~ 0.13..0.15 and z ~ -0.04..0.055 of the palm frame;
# the box spans them and ends at the wrist (x = 0).
PALM_BOX_CENTRE = (0.0795, 0.0, 0.008)
PHALANX_RADIUS = 0.0095
PHALANX_MASSES = (0.032, 0.028, 0.024)  # proximal, middle, distal: hand total 0.99 kg


@dataclass(frozen=True)
class FingerSpec:
    name: str
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float]
    segments: tuple[float, ...]  # joint-to-joint offsets along the phalanx's -y, then the distal length
    motor: str  # "fingers" or "thumb"

    @property
    def joint_names(self) -> list[str]:
        return [f"{self.name}_joint_{i + 1}" for i in range(len(self.segments))]

    @property
    def link_names(self) -> list[str]:
        return [f"{self.name}_link_{i + 1}" for i in range(len(self.segments))]


FINGERS = [
    FingerSpec("index", (0.14531, 0, -0.03922), (1.57081, 1.48348, -3.14158), (0.05595, 0.03197, 0.028), "fingers"),
    FingerSpec("middle", (0.15172, 0, -0.0075), (0, 1.5708, -4.71239), (0.060, 0.039, 0.030), "fingers"),
    FingerSpec("ring", (0.14652, 0, 0.0263), (-1.5708, 1.39616, 0), (0.05506, 0.03704, 0.030), "fingers"),
    FingerSpec("pinky", (0.13032, 0, 0.0553), (-1.5708, 1.16969, 0), (0.0461, 0.02706, 0.026), "fingers"),
    FingerSpec("thumb", (0.08111, -0.04691, -0.0395), (2.91903, -1.18743, -2.93505), (0.04408, 0.045), "thumb"),
]
HAND_JOINT_NAMES = [name for f in FINGERS for name in f.joint_names]
FINGERTIP_LINK = "middle_link_3"  # contact point during touches: its tip
FINGERTIP_IN_LINK = (0.0, -0.030, 0.0)
FINGERTIP_FRAME = "middle_fingertip"

# Grasp centre point (Simox GCP) in the palm frame: 7 cm in front of the inner
# palm (-y), in front of the finger bases (x ~ 0.13-0.15), 1 cm to the thumb
# side (z < 0). Why there and not midway between the open thumb (x ~ 0.08) and
# the finger bases: the open thumb hangs ~7.5 cm along the approach while the
# curling fingers reach only ~3 cm ahead of a GCP at x = 0.12, so a planner that
# puts the GCP on the surface and backs off until the open hand is free left the
# object out of the fingers' reach (half the hypotheses closed on nothing). With
# the GCP 5 cm further along the fingers the thumb passes beside a hand-sized
# part and the fingers wrap it: on 24 validation scenes the share of hypotheses
# with P_G >= 0.8 went from 4% to 34% (GCP x swept 0.12..0.185; 0.17 was best).
# Its approach direction is the palm normal, -y; the `gcp` frame has z along
# it and x along the fingers.
GCP_IN_PALM = (0.17, -0.07, -0.01)
APPROACH_IN_PALM = (0.0, -1.0, 0.0)

# Compliant hydroelastic pads: DESIGN.md's measured values.
PAD_HYDROELASTIC_MODULUS = 1.0e6
PAD_RESOLUTION_HINT = 0.01
# The Coulomb coefficient of every hand collision geometry (palm and phalanges) in the URDF: the
# pad coefficient of the default friction table (vhgrasp/grasping/friction.py: 1.0, so that pads against
# objects combine to the ground truth's 1.0). The station sets it from its StationConfig.friction;
# it is not the ground truth's mu (that is friction.PAD_OBJECT_FRICTION, a pair coefficient).
PAD_FRICTION = FrictionConfig().geometry_coefficients().pad
PALM_HYDROELASTIC_MODULUS = 1.0e6
PALM_RESOLUTION_HINT = 0.02
FINGER_JOINT_DAMPING = 0.002


# --- URDF writing --------------------------------------------------------------

def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _segment_geometry(tip: np.ndarray, radius: float) -> tuple[str, np.ndarray, float]:
    """Origin (xyz rpy) of a capsule from the link origin to `tip`, and its length."""
    length = float(np.linalg.norm(tip))
    if length < 1e-9:
        return '<origin xyz="0 0 0" rpy="0 0 0"/>', np.zeros(3), 0.0
    direction = tip / length
    # Rotate the capsule's z axis onto `direction`: pitch then yaw.
    pitch = math.acos(max(-1.0, min(1.0, direction[2])))
    yaw = math.atan2(direction[1], direction[0])
    centre = tip / 2
    return f'<origin xyz="{_fmt(centre)}" rpy="0 {pitch:.6g} {yaw:.6g}"/>', centre, length


def _cylinder_inertia(mass: float, radius: float, length: float, axis: np.ndarray) -> np.ndarray:
    """Solid cylinder inertia about its centre, axis given as a unit vector."""
    if length < 1e-9:
        return np.eye(3) * 0.4 * mass * radius**2  # a solid ball
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12
    a = axis / np.linalg.norm(axis)
    return transverse * np.eye(3) + (axial - transverse) * np.outer(a, a)


def _inertial(mass: float, com, inertia: np.ndarray) -> str:
    i = inertia
    return (f'    <inertial>\n      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n      <mass value="{mass:.6g}"/>\n'
            f'      <inertia ixx="{i[0, 0]:.6g}" ixy="{i[0, 1]:.6g}" ixz="{i[0, 2]:.6g}" '
            f'iyy="{i[1, 1]:.6g}" iyz="{i[1, 2]:.6g}" izz="{i[2, 2]:.6g}"/>\n    </inertial>\n')


def _link_xml(link: LinkSpec, colour: str) -> str:
    tip = np.asarray(link.tip, float)
    origin, _, length = _segment_geometry(tip, link.radius)
    out = [f'  <link name="{link.name}">\n']
    if link.mass > 0:
        axis = tip if length > 0 else np.array([0.0, 0.0, 1.0])
        out.append(_inertial(link.mass, link.com, _cylinder_inertia(link.mass, link.radius, length, axis)))
    if link.visual:
        shape = (f'<capsule radius="{link.radius:.6g}" length="{length:.6g}"/>' if length > 0
                 else f'<sphere radius="{link.radius:.6g}"/>')
        out.append(f'    <visual>\n      {origin}\n      <geometry>{shape}</geometry>\n'
                   f'      <material name="{colour}"/>\n    </visual>\n')
        if link.collide:
            out.append(f'    <collision>\n      {origin}\n      <geometry>{shape}</geometry>\n    </collision>\n')
    out.append('  </link>\n')
    return "".join(out)


def _joint_xml(joint: JointSpec) -> str:
    out = [f'  <joint name="{joint.name}" type="{joint.type}">\n',
           f'    <parent link="{joint.parent}"/>\n    <child link="{joint.child}"/>\n',
           f'    <origin xyz="{_fmt(joint.xyz)}" rpy="{_fmt(joint.rpy)}"/>\n']
    if joint.type != "fixed":
        out.append(f'    <axis xyz="{_fmt(joint.axis)}"/>\n')
        out.append(f'    <limit lower="{joint.lower:.6g}" upper="{joint.upper:.6g}" '
                   f'velocity="{joint.velocity:.6g}" effort="{joint.effort:.6g}"/>\n')
        out.append(f'    <dynamics damping="{joint.damping:.6g}"/>\n')
    out.append('  </joint>\n')
    return "".join(out)


def _transmission_xml(joint_name: str) -> str:
    return (f'  <transmission name="{joint_name}_transmission">\n'
            f'    <type>transmission_interface/SimpleTransmission</type>\n'
            f'    <joint name="{joint_name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
            f'    <actuator name="{joint_name}_motor"/>\n  </transmission>\n')


_MATERIALS = ('  <material name="body"><color rgba="0.75 0.75 0.78 1"/></material>\n'
              '  <material name="arm"><color rgba="0.25 0.27 0.32 1"/></material>\n'
              '  <material name="hand"><color rgba="0.15 0.15 0.17 1"/></material>\n'
              '  <material name="pad"><color rgba="0.55 0.2 0.2 1"/></material>\n')

_HEADER = ("<?xml version=\"1.0\"?>\n<!-- Generated by `python -m vhgrasp.robot.armar6` from the tables in\n"
           "     vhgrasp/robot/armar6.py (figures of shared/armar6.md). Do not edit by hand. -->\n")


def robot_urdf() -> str:
    """Base, torso, head (camera frame) and the right arm up to link t8."""
    out = [_HEADER, '<robot name="armar6">\n', _MATERIALS]
    for link in BODY_LINKS:
        out.append(_link_xml(link, "body"))
    for link in ARM_LINKS:
        out.append(_link_xml(link, "arm"))
    for joint in BODY_JOINTS + ARM_JOINTS:
        out.append(_joint_xml(joint))
    # Actuators: the arm first, then the torso and neck, which the station holds still.
    for name in ARM_JOINT_NAMES + HELD_JOINT_NAMES:
        out.append(_transmission_xml(name))
    out.append('</robot>\n')
    return "".join(out)


def _proximity(modulus: float, resolution: float, friction: float) -> str:
    return ('      <drake:proximity_properties>\n        <drake:compliant_hydroelastic/>\n'
            f'        <drake:hydroelastic_modulus value="{modulus:.6g}"/>\n'
            f'        <drake:mesh_resolution_hint value="{resolution:.6g}"/>\n'
            f'        <drake:hunt_crossley_dissipation value="3.0"/>\n'
            f'        <drake:mu_dynamic value="{friction:.6g}"/>\n'
            f'        <drake:mu_static value="{friction:.6g}"/>\n'
            '      </drake:proximity_properties>\n')


def _phalanx_masses(finger: FingerSpec) -> tuple[float, ...]:
    """Proximal, (middle,) distal masses; the two-joint thumb has no middle phalanx."""
    return PHALANX_MASSES if len(finger.segments) == 3 else (PHALANX_MASSES[0], PHALANX_MASSES[2])


def hand_urdf() -> str:
    """The five-finger hand, root link `palm` (free-floating when loaded alone)."""
    out = [_HEADER, '<robot name="armar6_hand" xmlns:drake="http://drake.mit.edu">\n', _MATERIALS]
    sx, sy, sz = PALM_BOX_SIZE
    box_inertia = PALM_MASS / 12 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
    out.append('  <link name="palm">\n')
    out.append(_inertial(PALM_MASS, PALM_BOX_CENTRE, box_inertia))
    for element in ("visual", "collision"):
        out.append(f'    <{element}>\n      <origin xyz="{_fmt(PALM_BOX_CENTRE)}" rpy="0 0 0"/>\n'
                   f'      <geometry><box size="{_fmt(PALM_BOX_SIZE)}"/></geometry>\n')
        if element == "visual":
            out.append('      <material name="hand"/>\n')
        else:
            out.append(_proximity(PALM_HYDROELASTIC_MODULUS, PALM_RESOLUTION_HINT, PAD_FRICTION))
        out.append(f'    </{element}>\n')
    out.append('  </link>\n')
    # Massless marker frames: the grasp centre point, and the middle fingertip that
    # is taken as the contact point during touches.
    out.append(f'  <frame name="gcp" link="palm" xyz="{_fmt(GCP_IN_PALM)}" rpy="{PI / 2:.6g} 0 0"/>\n')
    out.append(f'  <frame name="{FINGERTIP_FRAME}" link="{FINGERTIP_LINK}" xyz="{_fmt(FINGERTIP_IN_LINK)}" rpy="0 0 0"/>\n')
    joints = []
    for finger in FINGERS:
        masses = _phalanx_masses(finger)
        parent = "palm"
        xyz, rpy = finger.base_xyz, finger.base_rpy
        for i, (link_name, joint_name, length) in enumerate(zip(finger.link_names, finger.joint_names,
                                                                  finger.segments)):
            tip = np.array([0.0, -length, 0.0])
            origin, centre, _ = _segment_geometry(tip, PHALANX_RADIUS)
            inertia = _cylinder_inertia(masses[i], PHALANX_RADIUS, length, tip)
            out.append(f'  <link name="{link_name}">\n')
            out.append(_inertial(masses[i], centre, inertia))
            shape = f'<capsule radius="{PHALANX_RADIUS:.6g}" length="{length:.6g}"/>'
            out.append(f'    <visual>\n      {origin}\n      <geometry>{shape}</geometry>\n'
                       f'      <material name="{"pad" if i == len(finger.segments) - 1 else "hand"}"/>\n'
                       '    </visual>\n')
            out.append(f'    <collision>\n      {origin}\n      <geometry>{shape}</geometry>\n')
            out.append(_proximity(PAD_HYDROELASTIC_MODULUS, PAD_RESOLUTION_HINT, PAD_FRICTION))
            out.append('    </collision>\n  </link>\n')
            joints.append(JointSpec(joint_name, "revolute", parent, link_name, xyz, rpy, axis=(1, 0, 0),
                                    lower=0.0, upper=FINGER_CLOSED, velocity=10.0, effort=5.0,
                                    damping=FINGER_JOINT_DAMPING))
            parent, xyz, rpy = link_name, (0.0, -length, 0.0), (0.0, 0.0, 0.0)
    for joint in joints:
        out.append(_joint_xml(joint))
    for joint in joints:
        out.append(_transmission_xml(joint.name))
    # No self-collision inside the hand: the closed fist folds the phalanges into
    # each other and the palm, and the joint limits alone bound the motion.
    out.append('  <drake:collision_filter_group name="hand_self">\n    <drake:member link="palm"/>\n')
    for finger in FINGERS:
        for link_name in finger.link_names:
            out.append(f'    <drake:member link="{link_name}"/>\n')
    out.append('    <drake:ignored_collision_filter_group name="hand_self"/>\n  </drake:collision_filter_group>\n')
    out.append('</robot>\n')
    return "".join(out)


ROBOT_URDF = MODELS_DIR / "armar6" / "armar6.urdf"
HAND_URDF = MODELS_DIR / "armar6" / "armar6_hand.urdf"
ROBOT_URL = "package://vhgrasp_models/armar6/armar6.urdf"
HAND_URL = "package://vhgrasp_models/armar6/armar6_hand.urdf"


def write_models(folder: Path | None = None) -> list[Path]:
    folder = Path(folder) if folder else MODELS_DIR / "armar6"
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in (("armar6.urdf", robot_urdf()), ("armar6_hand.urdf", hand_urdf())):
        path = folder / name
        path.write_text(text)
        written.append(path)
    return written


def hand_mass() -> float:
    return PALM_MASS + sum(sum(_phalanx_masses(finger)) for finger in FINGERS)


if __name__ == "__main__":
    for p in write_models():
        print(f"wrote {p}")
