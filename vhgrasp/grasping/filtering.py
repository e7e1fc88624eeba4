"""Geometric grasp filtering (S5): approach from above, no table collision, reachable by the arm.

The paper (section IV, S5) keeps hypotheses "reachable and [that] do not
collide with the supporting surface" by "a simple filtering method regarding
grasp position and orientation"; on ARMAR-6 objects are grasped from the top.
`filter_hypotheses` applies three rules in this order (cheapest first) and
counts each removed hypothesis under the FIRST rule that removed it:

1. direction: the approach (G's z) must lie within `max_approach_angle_deg` of
   straight down (-z); `from_above=False` disables the rule.
2. table: every surface point of the open hand must be above
   `table_z + table_margin` (the hand's collision shapes, `OpenHandGeometry`).
3. reachability: the arm's inverse kinematics reaches X_WG (`ReachabilityMap`:
   a lazily filled, disk-cached grid over position x approach direction x roll
   whose cells hold the IK result at the cell centre; or direct IK per
   hypothesis; or off). A conservative reach sphere around the shoulder rejects
   far poses without IK in both modes. Mode "lazy" leaves the rule to S7: the
   selection asks `ik_reachability(kinematics)` about candidates in score order and
   passes over the unreachable ones as if they had been filtered out here (the same
   grasp is selected, with IK solved for the few best instead of every hypothesis).

An empty result is not an error: the `FilterReport` says why everything went.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from vhgrasp.robot import armar6
from vhgrasp.atomic import atomic_save_npz
from vhgrasp.geometry import fibonacci_sphere
from vhgrasp.paths import cache_dir
from vhgrasp.grasping.planners.common import (GraspHypothesis, OpenHandGeometry, PlannerInputError, approach_angles_from_down,
                                              stack_poses, within_approach_cone)
from vhgrasp.grasping.planners import SkeletonPlannerConfig, SurfacePlannerConfig, plan_grasps
from vhgrasp.grasping.quality import as_rigid_transforms
from vhgrasp.robot.kinematics import ArmKinematics
from vhgrasp.grasping.filter_config import REACHABILITY_MODES, FilterConfig

__all__ = ["FilterConfig", "FilterReport", "ReachabilityGrid", "ReachabilityMap", "ReachabilityRule",
           "filter_hypotheses", "plan_and_filter", "approach_angles_from_down", "table_clearances", "ik_reachability"]

BOUNDARY = 2  # a reachability cell whose test poses disagree
IK_RESTARTS = 2  # random IK seeds after the home pose (see ik_reachable)


@dataclass
class FilterReport:
    """How many hypotheses each rule removed (each counted once, by the first rule that removed it)."""

    total: int = 0
    removed_direction: int = 0
    removed_table: int = 0
    removed_unreachable: int = 0
    kept: int = 0

    def as_dict(self) -> dict:
        return asdict(self)

    def __str__(self) -> str:
        return (f"{self.kept}/{self.total} kept; removed: direction {self.removed_direction}, "
                f"table {self.removed_table}, unreachable {self.removed_unreachable}")


def table_clearances(X_WG: np.ndarray, hand_geometry: OpenHandGeometry, table_z: float = 0.0) -> np.ndarray:
    """Lowest open-hand surface point above the table [m] per pose (< 0: the hand cuts the table)."""
    X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
    if len(X_WG) == 0:
        return np.zeros(0)
    # Only the z row of the transform matters: one matrix product, no (N, M, 3) array.
    z = X_WG[:, 2, :3] @ hand_geometry.points_G.T + X_WG[:, 2, 3:4]
    return z.min(axis=1) - table_z


# --------------------------------------------------------------------------
# Reachability
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class ReachabilityGrid:
    """The cells of a `ReachabilityMap`.

    Args:
        lower, upper: world box of grasp centre positions covered [m]; poses outside count as
            unreachable. Default: the table area in front of the robot's right arm.
        position_step: cell size [m]. Default 4 cm.
        num_directions: approach direction bins (Fibonacci sphere; 64: ~26 degrees apart).
        num_rolls: roll bins about the approach (8: 45 degrees).
    """

    lower: tuple[float, float, float] = (0.20, -0.90, -0.10)
    upper: tuple[float, float, float] = (1.20, 0.40, 0.70)
    position_step: float = 0.04
    num_directions: int = 64
    num_rolls: int = 8

    def __post_init__(self) -> None:
        if not (self.position_step > 0 and self.num_directions >= 2 and self.num_rolls >= 1):
            raise ValueError("position_step must be > 0, num_directions >= 2, num_rolls >= 1")
        if not np.all(np.asarray(self.upper) > np.asarray(self.lower)):
            raise ValueError(f"upper {self.upper} must exceed lower {self.lower} on every axis")

    @property
    def shape(self) -> tuple[int, int, int]:
        extent = np.asarray(self.upper) - np.asarray(self.lower)
        return tuple(int(v) for v in np.ceil(extent / self.position_step - 1e-9).astype(int))


def _reference_y(directions: np.ndarray) -> np.ndarray:
    """A fixed y axis perpendicular to each direction (roll 0 of its bin)."""
    helper = np.where(np.abs(directions[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    y = helper - (helper * directions).sum(1, keepdims=True) * directions
    return y / np.linalg.norm(y, axis=1, keepdims=True)


class ReachabilityMap:
    """Arm reachability of grasp poses X_WG, memoised per grid cell and cached on disk.

    A cell is (position box, approach-direction bin, roll bin). Its value comes from
    `ik_reachable` at `samples_per_cell` poses in it (the centre and seeded random
    ones): all reachable (1), none (0), or mixed: a BOUNDARY cell, where the query pose
    itself goes to direct IK. Why the boundary class: ARMAR-6's wrist (Wri1 +-37 deg)
    makes the reachable set change sharply with orientation, and a plain centre-value
    map (4 cm, 64 directions, 8 rolls) agreed with direct IK on only 85-90 % of random
    top grasps; interior cells are answered by the map alone. Cells are computed lazily
    on first query and saved atomically to `<cache_dir>/reachability/<key>.npz`, the key
    hashing the placement, the obstacles, the grid, the sampling and the robot URDFs, so later
    processes reuse them (a test checks the map against direct IK on random poses).

    Args:
        kinematics: the arm whose IK the cells record: where the robot stands and what it keeps
            clear of (the station's, `systems.station.station_kinematics`); both are in the key.
        grid: the cells.
        cache_path: the .npz file (default under `paths.cache_dir()`); None with
            `persistent=False` keeps the map in memory only.
        persistent: read and write the disk cache.
        samples_per_cell: IK test poses per cell (>= 1; 1 = centre only, no boundary class).
        ik_restarts: random IK restarts after the home seed (`ik_reachable`).
    """

    def __init__(self, kinematics: ArmKinematics, grid: ReachabilityGrid = ReachabilityGrid(),
                 cache_path: Path | str | None = None, persistent: bool = True, samples_per_cell: int = 4,
                 ik_restarts: int = IK_RESTARTS):
        if not isinstance(kinematics, ArmKinematics):
            raise TypeError(f"ReachabilityMap needs the arm's ArmKinematics, got {type(kinematics).__name__}")
        self.kinematics = kinematics
        self.placement = kinematics.placement
        self.grid = grid
        self.directions = fibonacci_sphere(grid.num_directions)
        self._y_reference = _reference_y(self.directions)
        self.samples_per_cell = int(samples_per_cell)
        self.ik_restarts = int(ik_restarts)
        if self.samples_per_cell < 1 or self.ik_restarts < 0:
            raise ValueError("samples_per_cell must be >= 1 and ik_restarts >= 0")
        self.persistent = persistent
        self.cache_path = Path(cache_path) if cache_path else cache_dir() / "reachability" / f"{self.key()}.npz"
        self._values: dict[int, int] = {}
        self.ik_calls = 0
        self.boundary_queries = 0
        if persistent and self.cache_path.is_file():
            self._values.update(self._read(self.cache_path))

    # -- identity and storage ------------------------------------------------------

    def key(self) -> str:
        # The obstacles and the clearance decide IK answers as much as the placement does: a
        # map computed without the table must not answer for an arm that keeps clear of it.
        description = json.dumps({"placement": asdict(self.placement), "grid": asdict(self.grid),
                                  "obstacles": [asdict(box) for box in self.kinematics.obstacles],
                                  "clearance": self.kinematics.clearance,
                                  "urdf": hashlib.sha256(armar6.robot_urdf().encode()).hexdigest(),
                                  "hand": hashlib.sha256(armar6.hand_urdf().encode()).hexdigest(),
                                  "samples_per_cell": self.samples_per_cell, "ik_restarts": self.ik_restarts,
                                  "version": 2}, sort_keys=True)
        return hashlib.sha256(description.encode()).hexdigest()[:20]

    @staticmethod
    def _read(path: Path) -> dict[int, int]:
        try:
            with np.load(path, allow_pickle=False) as data:
                return dict(zip(data["cells"].tolist(), data["reachable"].astype(int).tolist()))
        except (OSError, KeyError, ValueError):
            return {}  # a damaged cache is recomputed, not trusted

    def save(self) -> None:
        """Write the known cells (merged with what another process saved meanwhile)."""
        if not self.persistent:
            return
        merged = self._read(self.cache_path) if self.cache_path.is_file() else {}
        merged.update(self._values)
        cells = np.fromiter(merged.keys(), dtype=np.int64, count=len(merged))
        atomic_save_npz(self.cache_path, cells=cells,
                         reachable=np.fromiter(merged.values(), dtype=np.int8, count=len(merged)))

    @property
    def known_cells(self) -> int:
        return len(self._values)

    # -- cells -----------------------------------------------------------------------

    def cells(self, X_WG: np.ndarray) -> np.ndarray:
        """Cell index of each pose (N,), -1 where the position is outside the grid."""
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        shape = np.array(self.grid.shape)
        ijk = np.floor((X_WG[:, :3, 3] - np.asarray(self.grid.lower)) / self.grid.position_step).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < shape), axis=1)
        approach = X_WG[:, :3, 2]
        direction = np.argmax(approach @ self.directions.T, axis=1)
        centre = self.directions[direction]
        y = X_WG[:, :3, 1]
        y = y - (y * centre).sum(1, keepdims=True) * centre
        reference = self._y_reference[direction]
        roll = np.arctan2((np.cross(reference, y) * centre).sum(1), (reference * y).sum(1))
        roll_bin = np.floor(np.mod(roll, 2 * np.pi) / (2 * np.pi / self.grid.num_rolls)).astype(np.int64)
        roll_bin = np.minimum(roll_bin, self.grid.num_rolls - 1)
        position = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
        cell = (position * self.grid.num_directions + direction) * self.grid.num_rolls + roll_bin
        return np.where(inside, cell, -1)

    def cell_pose(self, cell: int) -> np.ndarray:
        """The 4x4 centre pose of a cell."""
        shape = self.grid.shape
        rest, roll_bin = divmod(int(cell), self.grid.num_rolls)
        position, direction = divmod(rest, self.grid.num_directions)
        ij, k = divmod(position, shape[2])
        i, j = divmod(ij, shape[1])
        p = np.asarray(self.grid.lower) + (np.array([i, j, k]) + 0.5) * self.grid.position_step
        z = self.directions[direction]
        roll = (roll_bin + 0.5) * 2 * np.pi / self.grid.num_rolls
        y0 = self._y_reference[direction]
        y = np.cos(roll) * y0 + np.sin(roll) * np.cross(z, y0)
        X = np.eye(4)
        X[:3, 0], X[:3, 1], X[:3, 2], X[:3, 3] = np.cross(y, z), y, z, p
        return X

    def cell_samples(self, cell: int) -> np.ndarray:
        """The cell's test poses: its centre, then random poses inside it (seeded by the cell id)."""
        centre = self.cell_pose(cell)
        samples = [centre]
        rng = np.random.default_rng(int(cell))
        half_step = self.grid.position_step / 2
        spread = np.sqrt(4 * np.pi / self.grid.num_directions) / 2  # ~half a direction bin [rad]
        for _ in range(8 * self.samples_per_cell):
            if len(samples) >= self.samples_per_cell:
                break
            X = centre.copy()
            X[:3, 3] += rng.uniform(-half_step, half_step, 3)
            axis = rng.normal(size=3)
            angle = rng.uniform(0, spread) if self.grid.num_directions > 1 else 0.0
            from scipy.spatial.transform import Rotation

            X[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() @ centre[:3, :3]
            roll = rng.uniform(-np.pi, np.pi) / self.grid.num_rolls
            X[:3, :3] = X[:3, :3] @ Rotation.from_rotvec([0, 0, roll]).as_matrix()
            if self.cells(X[None])[0] == cell:
                samples.append(X)
        return np.stack(samples)

    def _compute(self, cells: np.ndarray) -> None:
        new = [int(c) for c in np.unique(cells) if c >= 0 and int(c) not in self._values]
        for cell in new:
            samples = self.cell_samples(cell)
            near = within_reach(self.kinematics, samples)
            results = [bool(ok) and ik_reachable(self.kinematics, X, self.ik_restarts) for X, ok in zip(samples, near)]
            self.ik_calls += int(near.sum())
            self._values[cell] = BOUNDARY if 0 < sum(results) < len(results) else int(results[0])
        if new:
            self.save()

    def reachable(self, X_WG: np.ndarray) -> np.ndarray:
        """(N,) bool: the pose's cell is reachable; in boundary cells, direct IK decides.

        Cells are computed on first use.
        """
        X_WG = np.asarray(X_WG, float).reshape(-1, 4, 4)
        cells = self.cells(X_WG)
        self._compute(cells)
        out = np.zeros(len(cells), bool)
        for index, cell in enumerate(cells):
            if cell < 0:
                continue
            value = self._values[int(cell)]
            if value == BOUNDARY:
                self.boundary_queries += 1
                self.ik_calls += 1
                out[index] = ik_reachable(self.kinematics, X_WG[index], self.ik_restarts)
            else:
                out[index] = bool(value)
        return out


def ik_reachable(kinematics: ArmKinematics, X_WG: np.ndarray, restarts: int = IK_RESTARTS) -> bool:
    """Direct IK: the gcp frame reaches X_WG within the default tolerances.

    Seeds: the home pose, then `restarts` fixed random ones (`ArmKinematics.seeds`): a
    single seed misses some reachable poses (local minima), which made map and IK
    disagree on ~10 % of random grasps; two restarts cost time only on failures.
    """
    from pydrake.math import RigidTransform

    return bool(kinematics.solve(RigidTransform(np.asarray(X_WG, float)), frame="gcp",
                                 restarts=restarts).success)


def ik_reachability(kinematics: ArmKinematics):
    """S5's reachability rule as a predicate on one X_WG (4x4): within the arm's reach and
    reached by `ik_reachable`. Answers are remembered per pose (the same grasp asked again,
    by S7 and the estimate check, costs nothing)."""
    answers: dict[bytes, bool] = {}

    def reachable(X_WG) -> bool:
        X = np.asarray(X_WG, float).reshape(4, 4)
        key = X.tobytes()
        if key not in answers:
            answers[key] = bool(within_reach(kinematics, X)[0]) and ik_reachable(kinematics, X)
        return answers[key]

    return reachable


class ReachabilityRule:
    """S5's reachability rule on one arm, in a filter mode: what answers it in `filter_hypotheses`
    (`for_filter`) and, in mode "lazy", the question S7 asks in score order (`admissible`).

    Args:
        mode: `FilterConfig.reachability` ("map", "ik", "lazy" or "none").
        kinematics: the station's arm (`systems.station.station_kinematics`: where the robot
            stands, the table it keeps clear of). Modes "ik" and "lazy" ask its IK, mode "map" a
            `ReachabilityMap` on it, built at its first use (or `reachability_map`).
        reachability_map: a map on `kinematics` to reuse in mode "map".
    Raises:
        ValueError: an unknown mode, or a map built on another arm.
    """

    def __init__(self, mode: str, kinematics: ArmKinematics, reachability_map: ReachabilityMap | None = None):
        if mode not in REACHABILITY_MODES:
            raise ValueError(f"reachability must be one of {REACHABILITY_MODES}, got {mode!r}")
        if reachability_map is not None and reachability_map.kinematics is not kinematics:
            raise ValueError("reachability_map must be built on the rule's kinematics (the planning system's)")
        self.mode = mode
        self.kinematics = kinematics
        self._reachability_map = reachability_map
        self._admissible = None

    def for_filter(self) -> ReachabilityMap | ArmKinematics | None:
        """What answers the filter's rule (`filter_hypotheses(reachability=)`): the map in mode
        "map" (built on first use), the arm in "ik" and "lazy", None in "none"."""
        if self.mode == "none":
            return None
        if self.mode == "map":
            if self._reachability_map is None:
                self._reachability_map = ReachabilityMap(self.kinematics)
            return self._reachability_map
        return self.kinematics

    def admissible(self, X_WG) -> bool:
        """The rule for one X_WG as S7 asks it (`select_best(admissible=)`): the IK
        (`ik_reachability`, answers remembered per pose) in mode "lazy"; True otherwise (the
        filter applied the rule already, or it is off)."""
        if self.mode != "lazy":
            return True
        if self._admissible is None:
            self._admissible = ik_reachability(self.kinematics)
        return self._admissible(X_WG)


def _shoulder_and_reach(kinematics: ArmKinematics) -> tuple[np.ndarray, float]:
    cached = getattr(kinematics, "_vhgrasp_reach", None)
    if cached is None:
        # The first joint whose position moves with the arm (Sho1's frame) and the sum of
        # the joint-to-joint offsets from there to the gcp: no pose beyond it is reachable.
        plant, context = kinematics.plant, kinematics.context
        kinematics.set_arm(np.asarray(kinematics.placement.arm_home, float))
        names = ["t12", "t23", "t45", "t56", "t67", "t8"]
        frames = [plant.GetFrameByName(n) for n in names] + [kinematics.palm, kinematics.gcp]
        positions = [f.CalcPoseInWorld(context).translation() for f in frames]
        reach = float(sum(np.linalg.norm(b - a) for a, b in zip(positions[:-1], positions[1:])))
        cached = (positions[0], reach * 1.05)
        kinematics._vhgrasp_reach = cached
    return cached


def within_reach(kinematics: ArmKinematics, X_WG: np.ndarray) -> np.ndarray:
    """Conservative fast path: False where the grasp centre is beyond the arm's total length."""
    shoulder, reach = _shoulder_and_reach(kinematics)
    positions = np.asarray(X_WG, float).reshape(-1, 4, 4)[:, :3, 3]
    return np.linalg.norm(positions - shoulder, axis=1) <= reach


# --------------------------------------------------------------------------
# The filter
# --------------------------------------------------------------------------


def filter_hypotheses(
    hypotheses: Sequence[GraspHypothesis],
    config: FilterConfig = FilterConfig(),
    hand_geometry: OpenHandGeometry | None = None,
    reachability: ReachabilityMap | ArmKinematics | None = None,
) -> tuple[list[GraspHypothesis], FilterReport]:
    """The hypotheses that pass S5, in their input order, and the count removed by each rule.

    Args:
        hypotheses: `GraspHypothesis` list (poses in the world frame of the robot placement).
        config: the rules.
        hand_geometry: the open hand's surface in G (default `OpenHandGeometry.from_model()`,
            the kinematic hand's collision surface).
        reachability: the arm's `ArmKinematics` (the station's, `systems.station.station_kinematics`)
            or a `ReachabilityMap` on it; required in modes "map" (a map built on the
            kinematics when given those) and "ik", unused in "lazy" and "none".
    Raises:
        InvalidPoseError: a hypothesis' pose is not a rigid transform.
        PlannerInputError: an entry is not a GraspHypothesis.
        ValueError: mode "map" or "ik" without `reachability`.
    """
    if config.reachability in ("map", "ik") and not isinstance(reachability, (ReachabilityMap, ArmKinematics)):
        raise ValueError(f'FilterConfig(reachability="{config.reachability}") needs the arm: pass reachability= '
                         "an ArmKinematics (systems.station.station_kinematics) or a ReachabilityMap, "
                         f"got {type(reachability).__name__}")
    hypotheses = list(hypotheses)
    for index, hypothesis in enumerate(hypotheses):
        if not isinstance(hypothesis, GraspHypothesis):
            raise PlannerInputError(f"hypothesis {index} is a {type(hypothesis).__name__}, not a GraspHypothesis")
    report = FilterReport(total=len(hypotheses))
    X = stack_poses(hypotheses)
    if len(X):
        as_rigid_transforms(X)  # poses may have been edited after construction: all checked at once
    keep = np.ones(len(hypotheses), bool)

    if config.from_above and len(X):
        ok = within_approach_cone(X, config.max_approach_angle_deg)
        report.removed_direction = int((keep & ~ok).sum())
        keep &= ok

    if np.any(keep):
        hand_geometry = hand_geometry or OpenHandGeometry.from_model()
        index = np.flatnonzero(keep)
        ok = table_clearances(X[index], hand_geometry, config.table_z) >= config.table_margin
        report.removed_table = int((~ok).sum())
        keep[index[~ok]] = False

    if config.reachability in ("map", "ik") and np.any(keep):
        index = np.flatnonzero(keep)
        if config.reachability == "map":
            reach_map = reachability if isinstance(reachability, ReachabilityMap) else ReachabilityMap(reachability)
            ok = reach_map.reachable(X[index])
        else:
            kinematics = reachability.kinematics if isinstance(reachability, ReachabilityMap) else reachability
            reachable = ik_reachability(kinematics)
            ok = np.array([reachable(X[i]) for i in index], bool)
        report.removed_unreachable = int((~ok).sum())
        keep[index[~ok]] = False

    report.kept = int(keep.sum())
    return [h for h, k in zip(hypotheses, keep) if k], report


def plan_and_filter(
    mesh,
    config: FilterConfig = FilterConfig(),
    surface: SurfacePlannerConfig | None = SurfacePlannerConfig(),
    skeleton: SkeletonPlannerConfig | None = SkeletonPlannerConfig(),
    hand_geometry: OpenHandGeometry | None = None,
    reachability: ReachabilityMap | ArmKinematics | None = None,
    seed: int = 0,
) -> tuple[list[GraspHypothesis], FilterReport]:
    """S4 and S5 on one estimated surface: the hypotheses of both planners that pass the filter,
    and the filter's report. The one composition of the two stages (the pipeline's planning
    system, the evaluation and the data generation all call it).

    The direction rule is applied in S4, to the planners' start poses (`within_approach_cone`),
    because a back-off leaves a pose's direction as it is: the poses it rules out are not
    backed off at all (about 70 % of the surface planner's), and the kept hypotheses are the
    ones planning everything and filtering afterwards keeps. The report's `total` therefore
    counts the hypotheses planned within the cone, and `removed_direction` is 0.

    Args:
        mesh: the estimate's watertight 0-level mesh (world frame).
        config: S5's rules.
        surface, skeleton: the planners' settings; None leaves that planner out.
        hand_geometry: the open hand (default `OpenHandGeometry.from_model()`).
        reachability: the arm, as `filter_hypotheses` takes it (modes "map" and "ik").
        seed: the surface planner's sampling seed.
    """
    hand_geometry = hand_geometry or OpenHandGeometry.from_model()
    cone = config.max_approach_angle_deg if config.from_above else None
    hypotheses = plan_grasps(mesh, surface, skeleton, hand_geometry, seed=seed, max_approach_angle_deg=cone)
    return filter_hypotheses(hypotheses, config, hand_geometry, reachability)
