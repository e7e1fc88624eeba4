"""The kinematic ARMAR-6 hand: forward kinematics, collision shapes, closing until contact.

Everything geometric is read from `vhgrasp.robot.armar6` (the table the URDFs in
`models/armar6/` are generated from), so this hand and the simulated one agree
by construction; `tests/test_hand.py` checks the forward kinematics against
Drake's for random joint values.

Frames
------
* P, the palm frame (`palm` link of the hand URDF). Fingers lie along +x, the
  inner palm (where objects are grasped) faces -y.
* G, the grasp frame (`gcp` frame of the URDF, Simox's grasp centre point):
  origin `armar6.GCP_IN_PALM`, z = the approach direction (palm -y), x = along
  the fingers (palm +x): ``X_PG = [RotX(pi/2), GCP_IN_PALM]``. A grasp
  hypothesis is X_WG (4x4) plus a preshape (joint values).
* Link frames: each phalanx frame sits at its joint; the phalanx is a capsule
  from the frame origin to ``(0, -length, 0)`` of radius `armar6.PHALANX_RADIUS`.

Closing (`KinematicHand.close`)
-------------------------------
The kinematic counterpart of the tendon hand of `systems/hand_driver.py`:
every joint of a finger advances by the same angle per step (in free space the
return springs k_j = kappa r_j make all joints of a finger bend equally), until
contact. The stopping rule, per joint j of a finger:

    joint j stops once its own phalanx or any phalanx distal to it touches the
    object, or at its limit.

The table (`table_z`) invalidates an open hand that cuts it, but does not stop
the closing fingers: the simulated ones, driven by the tendon and compliant at
the pads, slide along the table top under their own force and go on closing
until the object stops them (they pinch a flat box between the pads and the palm,
or reach under a small ball's equator). Of the 59 grasps of a paper-kind lift
evaluation, the lift held 14 that the fingers stopped at the table judged below
P_G 0.8, and 1 that the sliding ones do. A finger's path through the table top
ends in contacts on the object only, which rests above it.
`ClosingConfig.fingers_stop_at_table` stops them at the table instead (the rule the shipped
network's labels were made with), for comparisons.

So a blocked proximal phalanx lets the middle and distal joints go on and wrap
(the adaptive behaviour of the tendon hand: the tension keeps rising and the
unblocked joints beyond keep closing), and a blocked distal phalanx stops its
own joint and the joints before it (turning a proximal joint would push the
touching distal phalanx into the object; in the tendon hand that contact force
holds the finger in equilibrium). The hand never moves a touching link further.

Steps use conservative advancement instead of a fixed angle: a link whose
obstacle distance is d cannot reach the obstacle while the joints before it
turn by less than ``d / sum(lever arms)`` (a point at distance rho from a joint
axis moves at most rho * dtheta), so the step of each finger is that bound,
clipped to [`min_step`, `max_step`] where `min_step` moves no point by more than
`contact_tolerance`. A link touches when its distance is <= `contact_tolerance`
(0.5 mm by default): it never penetrates by more than that, and far from the
object a finger closes in a few large steps.

Distances come from `ObjectSdf`, a signed distance grid built once per object
mesh. A capsule's distance is the smallest grid distance of sample points along
its axis minus the radius (samples every <= 6 mm: between two samples the
capsule surface bulges at most ~0.5 mm beyond what the samples see). The palm is
its box (`armar6.PALM_BOX_*`), sampled on its faces every ~6 mm; it does not
move during closing, but an object touching it counts as a palm contact.

Contacts: for every link (and the palm) within `contact_tolerance` of the
object at the end, the sample nearest to the object gives the contact point on
the object surface, ``p - sdf(p) * grad(p)``, and the inward contact normal
``-grad(p)`` (`quality.Contacts` convention: normals point INTO the object).

Ground truth: `vhgrasp.grasping.ground_truth` closes this hand at perturbed poses of a grasp
(`HAND_CONTACT_MODEL` is its friction model).

Placing a grasp: the inner palm face lies 2.75 cm behind G along the approach,
the open thumb hangs 7.5 cm ahead of G about 9 cm behind it along G's x, and
the curling fingers sweep the region 0..8 cm ahead of G, so a hand-sized part
with G on (or just inside) its surface is wrapped by the fingers while the
thumb passes beside it (see `armar6.GCP_IN_PALM`).

The closing steps, link and palm distances run in compiled loops
(`vhgrasp.robot.closing_kernels`: numba, one pose at a time); their speed is measured by
benchmarks/bench_hand.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from vhgrasp.robot import armar6
from vhgrasp.grasping.friction import PAD_OBJECT_FRICTION
from vhgrasp.grasping.sdf import ObjectSdf
from vhgrasp.grasping.quality import ContactModel, Contacts, as_rigid_transforms
from vhgrasp.robot.closing_kernels import close_fingers, link_distances, palm_distances

__all__ = [
    "HAND_CONTACT_MODEL",
    "ClosingConfig",
    "ClosingResult",
    "HandError",
    "KinematicHand",
    "as_pose_batch",
    "default_hand",
]


HAND_CONTACT_MODEL = ContactModel(mu=PAD_OBJECT_FRICTION)
"""The friction model of the ground truth: the pad-object coefficient of the friction table
(`vhgrasp.grasping.friction.PAD_OBJECT_FRICTION`, 1.0, the default of `FrictionConfig.pad_object`, which
the simulated station's pads and object combine to), quality's 8 cone edges and 1 cm
soft-finger patch. Why not quality's conservative mu = 0.5: this hand's open thumb hangs
along the approach, so on a top-down grasp of a can it touches ~4 cm below the fingertips;
the thumb-fingers squeeze then makes a tipping couple that only friction at mu >~ 0.7 can
hold (hand-computed for the centred can grasp: not force closure at 0.5, closure at 0.7),
while the simulated station lifts that can. Pass `model=` for another value.
"""


class HandError(ValueError):
    """Bad input to the kinematic hand: wrong joint vector shape, unknown preshape, bad pose."""


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _transform(rotation: np.ndarray, translation) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rotation
    X[:3, 3] = translation
    return X


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def as_pose_batch(X, name: str = "X_WG") -> tuple[np.ndarray, bool]:
    """(N, 4, 4) validated rigid transforms and whether a single (4, 4) was given."""
    if hasattr(X, "GetAsMatrix4"):
        X = X.GetAsMatrix4()
    try:
        array = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as error:
        raise HandError(f"{name} must be a (4, 4) or (N, 4, 4) numeric array: {error}") from None
    single = array.ndim == 2
    if single:
        array = array[None]
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        raise HandError(f"{name} must have shape (4, 4) or (N, 4, 4), got {np.shape(X)}")
    return as_rigid_transforms(array), single


# ---------------------------------------------------------------------------
# The hand
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ClosingConfig:
    """How `KinematicHand.close` closes the fingers (see the module docstring).

    Args:
        contact_tolerance: a link touches when its distance to an obstacle is <= this [m].
            Default 0.5 mm; it is also the deepest a link can penetrate.
        max_step: the largest joint angle step [rad] (default 0.2), so that the
            linearised advancement bound stays accurate.
        min_step: the smallest step [rad] before a finger first overshoots (default 0.02);
            a step that goes deeper than `contact_tolerance` is undone and this halves,
            down to the step that moves no point by more than half the tolerance.
        max_iterations: safeguard on the number of steps (default 300); a finger that
            has not touched by then stays where it is.
        collision_tolerance: the open hand collides when any of its samples is deeper
            than this inside the object or below the table [m] (default 0: any
            penetration, as Simox).
        fingers_stop_at_table: the table also stops the closing fingers (a link touching
            it stops its joint and the joints before it). Default False: the simulated
            fingers slide along the table (module docstring).
    """

    contact_tolerance: float = 0.0005
    max_step: float = 0.2
    min_step: float = 0.02
    max_iterations: int = 300
    collision_tolerance: float = 0.0
    fingers_stop_at_table: bool = False

    def __post_init__(self) -> None:
        if not (self.contact_tolerance > 0 and np.isfinite(self.contact_tolerance)):
            raise ValueError(f"contact_tolerance must be > 0 [m], got {self.contact_tolerance}")
        if not (self.max_step > 0 and np.isfinite(self.max_step)):
            raise ValueError(f"max_step must be > 0 [rad], got {self.max_step}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(f"max_iterations must be an integer >= 1, got {self.max_iterations}")
        if not (self.collision_tolerance >= 0 and np.isfinite(self.collision_tolerance)):
            raise ValueError(f"collision_tolerance must be >= 0 [m], got {self.collision_tolerance}")


@dataclass
class ClosingResult:
    """What closing the hand at N poses gave.

    Attributes:
        q: (N, 14) final joint values (armar6.HAND_JOINT_NAMES order); the preshape
            where the open hand collided.
        contacts: N `quality.Contacts` in the world frame (inward normals, link
            names); empty where the open hand collided.
        initial_collision: (N,) the open hand (preshape) already penetrates the object,
            or the table when table_z was given: such a pose is invalid (not closed).
        in_contact_links: N lists of the names of the links touching the object
            ("palm" for the palm).
        initial_object_collision, initial_table_collision: (N,) the two causes.
        iterations: number of closing steps taken (for all poses together).
    """

    q: np.ndarray
    contacts: list[Contacts]
    initial_collision: np.ndarray
    in_contact_links: list[list[str]]
    initial_object_collision: np.ndarray
    initial_table_collision: np.ndarray
    iterations: int = 0

    def contact_sets(self) -> list[Contacts | None]:
        """Contacts per pose, None where the open hand collided (the P_G convention)."""
        return [None if bad else c for c, bad in zip(self.contacts, self.initial_collision)]


class KinematicHand:
    """The ARMAR-6 hand as arrays: forward kinematics, collision shapes, closing.

    All figures come from `vhgrasp.robot.armar6` (see the module docstring).

    Attributes:
        joint_names: the 14 joint names (armar6.HAND_JOINT_NAMES).
        link_names: the 14 phalanx names, link i is the child of joint i.
        link_lengths: (14,) capsule segment lengths [m]; `phalanx_radius` the radius.
        palm_box_centre, palm_box_size: the palm box in the palm frame.
        lower, upper: (14,) joint limits [rad].
        preshapes: {"power": zeros(14)} (open hand).
        X_PG, X_GP: the grasp frame in the palm frame and its inverse (4x4).
    """

    def __init__(self, params: ClosingConfig = ClosingConfig(), axis_sample_spacing: float = 0.006,
                 palm_sample_spacing: float = 0.006):
        self.params = params
        self.joint_names = list(armar6.HAND_JOINT_NAMES)
        self.link_names = [name for finger in armar6.FINGERS for name in finger.link_names]
        self.finger_names = [finger.name for finger in armar6.FINGERS]
        self.num_joints = len(self.joint_names)
        fixed, parent, lengths, finger_of_joint = [], [], [], []
        index = 0
        for f, finger in enumerate(armar6.FINGERS):
            xyz, rpy = finger.base_xyz, finger.base_rpy
            for depth, length in enumerate(finger.segments):
                fixed.append(_transform(_rpy_matrix(rpy), xyz))
                parent.append(-1 if depth == 0 else index - 1)
                lengths.append(length)
                finger_of_joint.append(f)
                xyz, rpy = (0.0, -length, 0.0), (0.0, 0.0, 0.0)
                index += 1
        self._fixed = np.array(fixed)  # joint frame in the parent link frame, before the joint turns
        self._parent = np.array(parent)
        self.link_lengths = np.array(lengths)
        self.finger_of_joint = np.array(finger_of_joint)
        self.finger_starts = np.array([0] + list(np.cumsum([len(f.segments) for f in armar6.FINGERS])[:-1]))
        self._depth = np.array([i - self.finger_starts[f] for i, f in enumerate(self.finger_of_joint)])
        self._levels = [np.flatnonzero(self._depth == d) for d in range(self._depth.max() + 1)]
        self.phalanx_radius = float(armar6.PHALANX_RADIUS)
        self.lower = np.zeros(self.num_joints)
        self.upper = np.full(self.num_joints, float(armar6.FINGER_CLOSED))
        self.palm_box_centre = np.asarray(armar6.PALM_BOX_CENTRE, dtype=float)
        self.palm_box_size = np.asarray(armar6.PALM_BOX_SIZE, dtype=float)
        self.preshapes = {"power": np.zeros(self.num_joints)}
        self.X_PG = _transform(_rot_x(math.pi / 2), armar6.GCP_IN_PALM)
        self.X_GP = np.linalg.inv(self.X_PG)
        self.fingertip_link = armar6.FINGERTIP_LINK
        self.fingertip_in_link = np.asarray(armar6.FINGERTIP_IN_LINK, dtype=float)

        # Joint j moves link k when k is j or distal to j on the same finger.
        same_finger = self.finger_of_joint[:, None] == self.finger_of_joint[None, :]
        self._moves = same_finger & (np.arange(self.num_joints)[:, None] <= np.arange(self.num_joints)[None, :])
        # Lever arm bound: the farthest point of link k from the axis of joint j (k distal
        # to j) is at most the chain length from joint j to the end of link k plus the radius.
        chain = np.zeros((self.num_joints, self.num_joints))
        for j in range(self.num_joints):
            for k in range(self.num_joints):
                if self._moves[j, k]:
                    chain[j, k] = self.link_lengths[j:k + 1].sum() + self.phalanx_radius
        self._lever = chain

        # Samples along each capsule axis (fractions of its length) and on the palm box.
        counts = np.maximum(2, np.ceil(self.link_lengths / axis_sample_spacing).astype(int) + 1)
        self._sample_link = np.repeat(np.arange(self.num_joints), counts)
        self._sample_offset = np.concatenate([np.linspace(0.0, length, n) for length, n in
                                              zip(self.link_lengths, counts)])
        self._link_sample_starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self._link_sample_counts = counts
        # Links whose centre bound is below this are sampled along their axis.
        self._near_distance = 0.01
        self.palm_samples = _box_surface_points(self.palm_box_centre, self.palm_box_size, palm_sample_spacing)
        self._palm_coarse = _box_surface_points(self.palm_box_centre, self.palm_box_size, 0.03)
        parent = cKDTree(self._palm_coarse).query(self.palm_samples)[1]
        order = np.argsort(parent, kind="stable")
        self._palm_children = order
        self._palm_children_counts = np.bincount(parent, minlength=len(self._palm_coarse))
        self._palm_children_starts = np.cumsum(self._palm_children_counts) - self._palm_children_counts
        self._palm_cover_radius = float(np.linalg.norm(self.palm_samples - self._palm_coarse[parent], axis=1).max())
        half = self.palm_box_size / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        self.palm_corners = self.palm_box_centre + corners * half

    # --- kinematics ---------------------------------------------------------

    def _check_q(self, q) -> np.ndarray:
        try:
            q = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as error:
            raise HandError(f"joint values must be numeric: {error}") from None
        if q.shape[-1:] != (self.num_joints,):
            raise HandError(f"joint values must have shape (..., {self.num_joints}) in "
                            f"armar6.HAND_JOINT_NAMES order, got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise HandError("joint values contain NaN or infinite entries")
        return q

    def fk(self, q, X_root=None) -> np.ndarray:
        """Poses of the 14 phalanx frames, (..., 14, 4, 4), in the palm frame.

        Args:
            q: (..., 14) joint values [rad].
            X_root: optional (..., 4, 4) palm poses (e.g. X_WP) to get world poses.
        """
        q = self._check_q(q)
        batch = q.shape[:-1]
        c, s = np.cos(q), np.sin(q)
        # fixed @ RotX(q): columns x, c y + s z, -s y + c z of the fixed rotation.
        local = np.broadcast_to(self._fixed, batch + self._fixed.shape).copy()
        y_col, z_col = self._fixed[:, :3, 1], self._fixed[:, :3, 2]
        local[..., :3, 1] = c[..., None] * y_col + s[..., None] * z_col
        local[..., :3, 2] = -s[..., None] * y_col + c[..., None] * z_col
        poses = np.empty_like(local)
        for level in self._levels:
            parents = self._parent[level]
            if parents[0] < 0:
                if X_root is None:
                    poses[..., level, :, :] = local[..., level, :, :]
                else:
                    poses[..., level, :, :] = np.asarray(X_root)[..., None, :, :] @ local[..., level, :, :]
            else:
                poses[..., level, :, :] = poses[..., parents, :, :] @ local[..., level, :, :]
        return poses

    def fingertip_position(self, q, X_root=None) -> np.ndarray:
        """The middle fingertip's contact point (armar6.FINGERTIP_IN_LINK), (..., 3)."""
        k = self.link_names.index(self.fingertip_link)
        pose = self.fk(q, X_root)[..., k, :, :]
        return pose[..., :3, :3] @ self.fingertip_in_link + pose[..., :3, 3]

    def capsules(self, q, X_root=None) -> tuple[np.ndarray, np.ndarray, float]:
        """Phalanx capsules: start and end points (..., 14, 3) and the radius."""
        poses = self.fk(q, X_root)
        start = poses[..., :3, 3]
        end = start - self.link_lengths[:, None] * poses[..., :3, 1]
        return start, end, self.phalanx_radius

    def palm_pose(self, X_WG) -> np.ndarray:
        """X_WP = X_WG X_GP for (..., 4, 4) grasp poses."""
        return np.asarray(X_WG) @ self.X_GP

    def _axis_samples(self, link_poses: np.ndarray) -> np.ndarray:
        """(..., S, 3) points along every capsule axis."""
        origins = link_poses[..., :3, 3][..., self._sample_link, :]
        directions = link_poses[..., :3, 1][..., self._sample_link, :]
        return origins - self._sample_offset[:, None] * directions

    def hand_surface_points(self, q, X_WG, ring: int = 8, palm_spacing: float = 0.01) -> np.ndarray:
        """Points on the hand's collision surfaces (capsules and palm box) in the world.

        Args:
            q: (14,) or (N, 14) joint values (a single q is used for all poses).
            X_WG: (4, 4) or (N, 4, 4) grasp poses.
            ring: points around each capsule circle (the surface is sampled every
                ~PHALANX_RADIUS along the axis, plus the two hemispherical caps).
            palm_spacing: sample spacing on the palm box faces [m] (edges and corners
                included).
        Returns:
            (M, 3) for a single pose, (N, M, 3) for N poses. For a table test:
            any point with z < table_z means the hand cuts the table.
        """
        X, single = as_pose_batch(X_WG)
        q = self._check_q(q)
        if q.ndim == 1:
            q = np.broadcast_to(q, (len(X), self.num_joints))
        if q.shape[0] != len(X):
            raise HandError(f"{q.shape[0]} joint vectors for {len(X)} poses; give one or one per pose")
        X_WP = self.palm_pose(X)
        poses = self.fk(q, X_WP)  # (N, 14, 4, 4)
        local = self._capsule_surface_local(ring)  # list per link of (m, 3) in link frame
        points = [np.einsum("nij,mj->nmi", poses[:, k, :3, :3], pts) + poses[:, k, None, :3, 3]
                  for k, pts in enumerate(local)]
        palm = _box_surface_points(self.palm_box_centre, self.palm_box_size, palm_spacing)
        points.append(np.einsum("nij,mj->nmi", X_WP[:, :3, :3], palm) + X_WP[:, None, :3, 3])
        out = np.concatenate(points, axis=1)
        return out[0] if single else out

    def hand_surface_links(self, ring: int = 8, palm_spacing: float = 0.01) -> list[str]:
        """The link name of each point of `hand_surface_points` (same arguments), "palm" for the palm."""
        names = [name for name, points in zip(self.link_names, self._capsule_surface_local(ring))
                 for _ in range(len(points))]
        palm = _box_surface_points(self.palm_box_centre, self.palm_box_size, palm_spacing)
        return names + ["palm"] * len(palm)

    def _capsule_surface_local(self, ring: int) -> list[np.ndarray]:
        r = self.phalanx_radius
        angles = 2 * np.pi * np.arange(ring) / ring
        circle = np.stack([np.cos(angles), np.zeros(ring), np.sin(angles)], axis=1)  # axis is link y
        out = []
        for length in self.link_lengths:
            n = max(2, int(np.ceil(length / r)) + 1)
            rings = [circle * r + [0.0, -t, 0.0] for t in np.linspace(0.0, length, n)]
            # Caps: rings at 45 degrees and the poles, beyond each end.
            cos45 = math.cos(math.pi / 4)
            rings.append(circle * r * cos45 + [0.0, r * cos45, 0.0])
            rings.append(circle * r * cos45 + [0.0, -length - r * cos45, 0.0])
            rings.append(np.array([[0.0, r, 0.0], [0.0, -length - r, 0.0]]))
            out.append(np.concatenate(rings))
        return out

    # --- closing ------------------------------------------------------------

    def preshape(self, preshape) -> np.ndarray:
        if isinstance(preshape, str):
            if preshape not in self.preshapes:
                raise HandError(f"unknown preshape {preshape!r}; known: {sorted(self.preshapes)}")
            return self.preshapes[preshape].copy()
        q = self._check_q(preshape)
        if q.shape != (self.num_joints,):
            raise HandError(f"a preshape is one joint vector ({self.num_joints},), got {q.shape}")
        if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            raise HandError(f"preshape outside the joint limits [{self.lower[0]}, {self.upper[0]}]")
        return q

    def _obstacle_distance(self, points: np.ndarray, sdf: ObjectSdf, table_z: float | None):
        """Object distance and obstacle (object or table) distance of points (..., 3)."""
        d_object = sdf.distance(points)
        if table_z is None:
            return d_object, d_object
        return d_object, np.minimum(d_object, points[..., 2] - table_z)

    def close(self, X_WG, sdf: ObjectSdf, preshape="power", table_z: float | None = 0.0,
              params: ClosingConfig | None = None) -> ClosingResult:
        """Close the hand at N grasp poses against one object (see the module docstring).

        Args:
            X_WG: (N, 4, 4) or (4, 4) grasp frame poses in the frame of the sdf's mesh
                (the world, for a mesh placed in the world).
            sdf: the object's `ObjectSdf`.
            preshape: a name of `preshapes` or a (14,) joint vector: the open hand.
            table_z: height of the table top in that frame: an open hand that cuts it
                collides (and, with `params.fingers_stop_at_table`, it stops the
                closing fingers); None: no table.
            params: overrides `self.params`.
        """
        params = params or self.params
        if not isinstance(sdf, ObjectSdf):
            raise HandError(f"sdf must be an ObjectSdf (ObjectSdf.from_mesh(mesh)), got {type(sdf).__name__}")
        if table_z is not None and not np.isfinite(table_z):
            raise HandError(f"table_z must be a finite height or None, got {table_z}")
        X, _ = as_pose_batch(X_WG)
        n = len(X)
        q0 = self.preshape(preshape)
        q = np.tile(q0, (n, 1))
        X_WP = self.palm_pose(X)
        r = self.phalanx_radius
        tol = params.contact_tolerance

        # The open hand.
        d_link, _ = self._link_distances(self.fk(q, X_WP), sdf, None, object_only=True)
        palm_point, palm_distance = self._palm_distance(X_WP, sdf, tol)
        object_collision = (d_link.min(axis=1) < -params.collision_tolerance) | (
            palm_distance < -params.collision_tolerance)
        if table_z is None:
            table_collision = np.zeros(n, dtype=bool)
        else:
            axis_z = self._axis_samples(self.fk(q, X_WP))[..., 2]
            corners_z = np.einsum("nj,mj->nm", X_WP[:, 2, :3], self.palm_corners) + X_WP[:, None, 2, 3]
            lowest = np.minimum(axis_z.min(axis=1) - r, corners_z.min(axis=1))
            table_collision = lowest < table_z - params.collision_tolerance
        collided = object_collision | table_collision

        moving = np.tile(q0 < self.upper - 1e-12, (n, 1)) & ~collided[:, None]
        iterations = close_fingers(
            q, moving, np.ascontiguousarray(X_WP), self._fixed, self._parent, self.link_lengths, r,
            self._sample_offset, self._link_sample_starts, self._link_sample_counts, self._near_distance,
            self.finger_starts, self.finger_of_joint, self._moves, self._lever, self.upper,
            sdf.values, sdf.origin, sdf.spacing, sdf.bounds,
            float(table_z) if table_z is not None and params.fingers_stop_at_table else np.nan,
            tol, params.min_step, params.max_step, params.max_iterations)

        # Contacts at the final configuration (object only).
        d_link, link_points = self._link_distances(self.fk(q, X_WP), sdf, None, object_only=True,
                                                   points=True)
        all_points = np.concatenate([link_points, palm_point[:, None]], axis=1)  # (N, 15, 3)
        all_distance = np.concatenate([d_link, palm_distance[:, None]], axis=1)
        in_contact = (all_distance <= tol) & ~collided[:, None]
        names = self.link_names + ["palm"]
        contacts, in_contact_links = [], []
        selected = all_points[in_contact]
        validated = False
        if len(selected):
            normals = sdf.normal(selected)
            surface = selected - sdf.distance(selected)[:, None] * normals
            # What the Contacts constructor checks and does, once for all sets.
            inward = -normals
            lengths = np.linalg.norm(inward, axis=1)
            validated = bool(np.all(np.isfinite(surface)) and np.all(lengths >= 1e-12))
            if validated:
                inward = inward / lengths[:, None]
                for array in (surface, inward):
                    array.setflags(write=False)
        offsets = np.concatenate([[0], np.cumsum(in_contact.sum(axis=1))])
        empty = Contacts.empty()
        for i in range(n):
            links = [names[k] for k in np.flatnonzero(in_contact[i])]
            in_contact_links.append(links)
            if links:
                sl = slice(offsets[i], offsets[i + 1])
                contacts.append(Contacts.from_validated(surface[sl], inward[sl], tuple(links)) if validated
                                else Contacts(surface[sl], -normals[sl], links))
            else:
                contacts.append(empty)
        return ClosingResult(q, contacts, collided, in_contact_links, object_collision, table_collision,
                             iterations)

    def _link_distances(self, link_poses: np.ndarray, sdf: ObjectSdf, table_z: float | None,
                        object_only: bool = False, points: bool = False):
        """Capsule-obstacle distances (A, 14) and, with `points`, each link's axis sample
        nearest to the object (A, 14, 3).

        A link far from the object gets the lower bound sdf(centre) - length / 2 - radius
        without sampling its axis (exact enough: it only sizes the next step).
        """
        distance, best_points = link_distances(
            np.ascontiguousarray(link_poses[..., :3, 3]), np.ascontiguousarray(link_poses[..., :3, 1]),
            self.link_lengths, self.phalanx_radius, self._sample_offset, self._link_sample_starts,
            self._link_sample_counts, self._near_distance, points,
            np.nan if (table_z is None or object_only) else float(table_z),
            sdf.values, sdf.origin, sdf.spacing, sdf.bounds)
        return (distance, best_points) if points else (distance, None)

    def _palm_distance(self, X_WP: np.ndarray, sdf: ObjectSdf, tol: float):
        """The palm box's smallest object distance (N,) and the point of it (N, 3).

        Coarse samples first; the fine samples around a coarse one are evaluated only
        where the coarse distance is within their covering radius (+ tolerance).
        """
        return palm_distances(np.ascontiguousarray(X_WP), self._palm_coarse, self.palm_samples,
                                     self._palm_children, self._palm_children_starts, self._palm_children_counts,
                                     self._palm_cover_radius, tol, sdf.values, sdf.origin, sdf.spacing, sdf.bounds)


def _box_surface_points(centre: np.ndarray, size: np.ndarray, spacing: float) -> np.ndarray:
    """Points on the six faces of an axis-aligned box (edges and corners included)."""
    half = size / 2
    axes = [np.linspace(-h, h, max(2, int(np.ceil(2 * h / spacing)) + 1)) for h in half]
    points = []
    for normal_axis in range(3):
        a, b = [i for i in range(3) if i != normal_axis]
        u, v = np.meshgrid(axes[a], axes[b], indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((u.size, 3))
            face[:, a], face[:, b] = u.ravel(), v.ravel()
            face[:, normal_axis] = sign * half[normal_axis]
            points.append(face)
    return np.unique(np.round(np.concatenate(points) + centre, 12), axis=0)


_DEFAULT_HAND: KinematicHand | None = None


def default_hand() -> KinematicHand:
    """A shared `KinematicHand()` (building one takes a few milliseconds; this saves it)."""
    global _DEFAULT_HAND
    if _DEFAULT_HAND is None:
        _DEFAULT_HAND = KinematicHand()
    return _DEFAULT_HAND
