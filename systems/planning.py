"""S4 + S5 (+ the baseline score) as a Drake LeafSystem: the GPIS model in, planned grasps out.

Ports:
    input  gpis           (abstract vhgrasp.perception.gpis.Gpis, world frame)
    output hypotheses     (abstract list of vhgrasp.grasping.planners.GraspHypothesis: those that
                           pass the filter, input order, `score` = the baseline score; with
                           the lazy reachability of the default filter, S7 asks
                           `PlanningSystem.admissible` about them in score order)
    output filter_report  (abstract vhgrasp.grasping.filtering.FilterReport: how many each rule removed)
    output estimate_mesh  (abstract trimesh.Trimesh: the GPIS 0-level mesh the grasps were
                           planned and scored on; S7's estimate check closes the hand on it)

A thin adapter of `vhgrasp.grasping.decision.plan_grasps_on` (the GPIS 0-level mesh, both planners,
the S5 filter and, with `PlanningConfig.baseline`, the baseline on the same mesh), with S5's
reachability rule on the station's arm (`vhgrasp.grasping.filtering.ReachabilityRule`). The outputs
come from one cache entry, computed once per GPIS value; errors (an empty GPIS inside, an
open mesh) propagate. An all-filtered scene gives an empty list and the report, not an error.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.grasping.decision import PlanningConfig, plan_grasps_on
from vhgrasp.grasping.filtering import FilterReport, ReachabilityMap, ReachabilityRule
from vhgrasp.robot.kinematics import ArmKinematics

__all__ = ["PlanningSystem"]


class PlanningSystem(LeafSystem):
    """Wraps `vhgrasp.grasping.decision.plan_grasps_on`.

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
        self._config = config
        self.kinematics = kinematics
        self._rule = ReachabilityRule(config.filter.reachability, kinematics, reachability_map)
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._plan = self.DeclareCacheEntry(
            description="planned, filtered and scored grasps",
            value_producer=ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc_plan),
            prerequisites_of_calc={self.input_port_ticket(self._gpis_port.get_index())})
        self.DeclareAbstractOutputPort("hypotheses", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._plan.Eval(context).hypotheses))
        self.DeclareAbstractOutputPort("filter_report", lambda: AbstractValue.Make(FilterReport()),
                                       lambda context, output: output.set_value(self._plan.Eval(context).report))
        self.DeclareAbstractOutputPort("estimate_mesh", lambda: AbstractValue.Make(object()),
                                       lambda context, output: output.set_value(self._plan.Eval(context).mesh))

    def reachability(self) -> ReachabilityMap | ArmKinematics | None:
        """What answers the filter's reachability rule (the map built on first use; None for mode "none")."""
        return self._rule.for_filter()

    def admissible(self, X_WG) -> bool:
        """S5's reachability of one output hypothesis' X_WG, for S7 to ask in score order
        (`ReachabilityRule.admissible`: the IK in mode "lazy"; True otherwise)."""
        return self._rule.admissible(X_WG)

    def _calc_plan(self, context, value) -> None:
        value.set_value(plan_grasps_on(self._gpis_port.Eval(context), self._config, self.reachability()))
