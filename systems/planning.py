"""S4 + S5 + the baseline score as a Drake LeafSystem: the GPIS model in, scored grasps out.

Ports:
    input  gpis           (abstract vhgrasp.gpis.Gpis, world frame)
    output hypotheses     (abstract list of vhgrasp.planners.GraspHypothesis: those that
                           pass the filter, input order, `score` = the baseline score; with
                           the lazy reachability of the default filter, S7 asks
                           `PlanningSystem.admissible` about them in score order)
    output filter_report  (abstract vhgrasp.filtering.FilterReport: how many each rule removed)
    output estimate_mesh  (abstract trimesh.Trimesh: the GPIS 0-level mesh the grasps were
                           planned and scored on; S7's estimate check closes the hand on it)

A thin adapter of `plan_scored_grasps`: the GPIS 0-level mesh
(`Gpis.surface_mesh`), both planners and the S5 filter (`plan_and_filter`: table
top z = 0, from above, reachable by the arm) and the baseline (`vhgrasp.baseline.score_with_baseline` on the same mesh). The outputs
come from one cache entry, computed once per GPIS value; errors (an empty GPIS
inside, an open mesh) propagate. An all-filtered scene gives an empty list and
the report, not an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.baseline import BaselineConfig, score_with_baseline
from vhgrasp.filtering import FilterConfig, FilterReport, ReachabilityMap, ik_reachability, plan_and_filter
from vhgrasp.gpis import Gpis
from vhgrasp.planners import GraspHypothesis, SkeletonPlannerConfig, SurfacePlannerConfig
from vhgrasp.robot import ArmKinematics

__all__ = ["PlanningConfig", "PlanningSystem", "plan_scored_grasps"]


@dataclass(frozen=True)
class PlanningConfig:
    """Args:
        surface, skeleton: the planners' configs (None leaves that planner out).
        filter: the S5 rules (default: table at z = 0, from above within 65 degrees,
            reachability by IK asked lazily by S7, in score order: `PlanningSystem.admissible`).
        baseline: the baseline score (default: 4-edge cones at the pads' friction); None:
            not computed (`score` stays None; `build_pipeline` computes it only for the
            baseline scorer).
        mesh_resolution: grid cells per axis of the GPIS 0-level mesh. Default 64.
        seed: the surface planner's sampling seed. Default 0.
    """

    surface: SurfacePlannerConfig | None = SurfacePlannerConfig()
    skeleton: SkeletonPlannerConfig | None = SkeletonPlannerConfig()
    filter: FilterConfig = FilterConfig(reachability="lazy")
    baseline: BaselineConfig | None = field(default_factory=BaselineConfig)
    mesh_resolution: int = 64
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.mesh_resolution) != self.mesh_resolution or self.mesh_resolution < 8:
            raise ValueError(f"mesh_resolution must be an integer >= 8, got {self.mesh_resolution}")


def plan_scored_grasps(gpis: Gpis, config: PlanningConfig = PlanningConfig(),
                       reachability: ReachabilityMap | ArmKinematics | None = None
                       ) -> tuple[list[GraspHypothesis], FilterReport]:
    """S4, S5 and the baseline on one GPIS: (kept hypotheses with `score`, filter report).
    `reachability`: the station's arm (`station_kinematics`) or a map on it, required by
    the filter's modes "map" and "ik" (`filter_hypotheses`)."""
    kept, report, _ = _plan_on_gpis(gpis, config, reachability)
    return kept, report


def _plan_on_gpis(gpis: Gpis, config: PlanningConfig, reachability) -> tuple[list[GraspHypothesis], FilterReport,
                                                                              "trimesh.Trimesh"]:
    """`plan_scored_grasps` and the GPIS 0-level mesh it planned on."""
    if not isinstance(gpis, Gpis):
        raise TypeError(f"gpis must be a vhgrasp.gpis.Gpis (S3's model), got {type(gpis).__name__}")
    mesh = gpis.surface_mesh(config.mesh_resolution)
    kept, report = plan_and_filter(mesh, config.filter, config.surface, config.skeleton, reachability=reachability,
                                   seed=config.seed)
    if config.baseline is not None:
        kept = score_with_baseline(kept, mesh, config.baseline)
    return kept, report, mesh


class PlanningSystem(LeafSystem):
    """Wraps `plan_scored_grasps`.

    Args:
        config: planners, filter, baseline.
        kinematics: the station's arm (`systems.station.station_kinematics`: where the robot
            stands, the table it keeps clear of), shared with the controller in a pipeline.
            Mode "ik" and "lazy" ask its IK; mode "map" a `ReachabilityMap` on it, built on the
            first evaluation that needs it (or `reachability_map`).
        reachability_map: a map on `kinematics` to reuse in mode "map".
    """

    def __init__(self, config: PlanningConfig = PlanningConfig(), *, kinematics: ArmKinematics,
                 reachability_map: ReachabilityMap | None = None):
        super().__init__()
        self.set_name("planning")
        if reachability_map is not None and reachability_map.kinematics is not kinematics:
            raise ValueError("reachability_map must be built on the planning system's kinematics")
        self._config = config
        self.kinematics = kinematics
        self._reachability_map = reachability_map
        self._admissible = None
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._plan = self.DeclareCacheEntry(
            description="planned, filtered and scored grasps",
            value_producer=ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc_plan),
            prerequisites_of_calc={self.input_port_ticket(self._gpis_port.get_index())})
        self.DeclareAbstractOutputPort("hypotheses", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._plan.Eval(context)[0]))
        self.DeclareAbstractOutputPort("filter_report", lambda: AbstractValue.Make(FilterReport()),
                                       lambda context, output: output.set_value(self._plan.Eval(context)[1]))
        self.DeclareAbstractOutputPort("estimate_mesh", lambda: AbstractValue.Make(object()),
                                       lambda context, output: output.set_value(self._plan.Eval(context)[2]))

    def reachability(self) -> ReachabilityMap | ArmKinematics | None:
        """What answers the filter's reachability rule (the map built on first use; None for mode "none")."""
        mode = self._config.filter.reachability
        if mode == "none":
            return None
        if mode == "map":
            if self._reachability_map is None:
                self._reachability_map = ReachabilityMap(self.kinematics)
            return self._reachability_map
        return self.kinematics

    def admissible(self, X_WG) -> bool:
        """S5's reachability of one output hypothesis' X_WG, for S7 to ask in score order
        (`select_best(admissible=)`): the IK rule in mode "lazy"; True otherwise (the
        outputs already passed it, or the rule is off)."""
        if self._config.filter.reachability != "lazy":
            return True
        if self._admissible is None:
            self._admissible = ik_reachability(self.kinematics)
        return self._admissible(X_WG)

    def _calc_plan(self, context, value) -> None:
        gpis = self._gpis_port.Eval(context)
        value.set_value(_plan_on_gpis(gpis, self._config, self.reachability()))
