"""S6 + S7 as a Drake LeafSystem: GPIS and hypotheses in, scored hypotheses and the chosen grasp out.

Ports:
    input  gpis               (abstract vhgrasp.perception.gpis.Gpis, world frame)
    input  hypotheses         (abstract list of vhgrasp.grasping.planners.GraspHypothesis, e.g. the
                               PlanningSystem's S5 survivors)
    input  estimate_mesh      (abstract trimesh.Trimesh, the PlanningSystem's GPIS 0-level
                               mesh; needed by "dnn+check" only, may stay unconnected otherwise)
    input  excluded_grasps    (abstract list of 4 x 4 X_WG, optional: grasps that failed; S7
                               passes over their neighbourhood, `GraspExclusion`, as if S5 had
                               removed it)
    output scored_hypotheses  (abstract list of GraspHypothesis: copies of the inputs, in input
                               order, with metadata["p_g"] = the scorer's value and
                               metadata["selection_value"] = what S7 orders by)
    output selected_grasp     (abstract `Selection`: S7's grasp, one of scored_hypotheses, or
                               None, and how many of the best were examined for it)

Scorers:
    "dnn"       the network of a checkpoint (default models/scorer/scorer.pt) on the
                grasp-aligned features of the GPIS (`vhgrasp.learning.scorer.DnnScorer`);
                metadata["p_g"] is its predicted P_G.
    "dnn+check" the network's P_G, and S7 of `vhgrasp.grasping.selection`: its best `EstimateCheck.top_k`
                are closed on the estimate under pose perturbations and ordered by P_G x
                that P_G on the estimate (metadata["estimate_p_g"]; NaN for the others).
    "baseline"  the hypotheses' own `score` (the PlanningSystem fills it with the baseline
                wrench-space score on the GPIS mesh); metadata["p_g"] is that score (not a
                probability); a hypothesis without a score ranks last.

A thin adapter of `vhgrasp.grasping.decision.GraspDecision`, one scorer's S6 and S7 on the inputs.
S7 (`vhgrasp.grasping.selection.select_best`) takes the hypothesis of the highest selection value
that S5's lazy reachability admits and, with `eligible`, that the arm can execute, examining
at most `max_examined` of the best. This system is the one place of the Diagram that
selects: the order it follows is the scorer's ("dnn+check" reorders the network's best by
the estimate check), and that check compares only the grasps `eligible` accepts, so the check
and the choice ask one predicate about one order. The pipeline's sequencer hands
`selected_grasp` to the controller and chooses nothing itself.

Both outputs come from one cache entry, computed once per input change. Ties go to
the earlier hypothesis. A missing or mismatched checkpoint raises the scorer
module's error when the system is built; a scorer's failure on the inputs (the network's
features, the estimate check) raises its error when the outputs are evaluated.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.grasping.decision import GraspDecision, PlannedGrasps, Selection
from vhgrasp.learning.scorer import DnnScorer
from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT, DNN_CHECKED, NETWORK_SCORERS, PIPELINE_SCORERS
from vhgrasp.grasping.selection import EstimateCheck, GraspExclusion

__all__ = ["ScoringSystem", "SCORERS"]

SCORERS = PIPELINE_SCORERS


class ScoringSystem(LeafSystem):
    """Wraps `vhgrasp.grasping.decision.GraspDecision(...).decide(scorer)`.

    Args:
        scorer: "dnn", "dnn+check" or "baseline".
        checkpoint: the network for "dnn" and "dnn+check" (default the shipped
            models/scorer/scorer.pt).
        device: where the network runs (default CUDA when present, else CPU).
        check: the estimate check of "dnn+check".
        eligible: which grasps (X_WG) the arm can execute (the pipeline passes the controller's
            motion planning): S7 selects only those, and "dnn+check" checks only those, so
            the check compares the grasps S7 can choose. None: every input hypothesis is
            eligible (they passed S5's reachability).
        max_examined: ask `eligible` about at most this many, best first (None: all); S7
            selects none when all of them are refused (and `deeper_examined` finds none).
        deeper_examined: where all of the best `max_examined` are refused, ask on down to this
            many (`GraspDecision`'s; None: stop at `max_examined`).
        admissible: S5's lazy reachability of an X_WG (`PlanningSystem.admissible`); None:
            the input hypotheses passed S5 whole.
        exclusion: the neighbourhood of an `excluded_grasps` grasp that S7 passes over.
        eligible_on_estimate: `eligible` is asked `eligible(X_WG, gpis)`, on the input estimate
            (the pipeline's `ArmQueries.can_grasp`: its moves keep out of the estimate's box).
    """

    def __init__(self, scorer: str = "dnn", checkpoint: str | Path = DEFAULT_CHECKPOINT, device: str | None = None,
                 check: EstimateCheck = EstimateCheck(), eligible: Callable[[np.ndarray], bool] | None = None,
                 max_examined: int | None = None, admissible: Callable[[np.ndarray], bool] | None = None,
                 exclusion: GraspExclusion = GraspExclusion(), eligible_on_estimate: bool = False,
                 deeper_examined: int | None = None):
        super().__init__()
        if scorer not in SCORERS:
            raise ValueError(f"scorer must be one of {', '.join(SCORERS)}, got {scorer!r}")
        self.set_name("scoring")
        self._scorer = scorer
        self._check = check
        self._eligible = eligible
        self._max_examined = max_examined
        self._deeper_examined = deeper_examined
        self._admissible = admissible
        self._exclusion = exclusion
        self._eligible_on_estimate = eligible_on_estimate
        self._dnn = DnnScorer(checkpoint, device=device) if scorer in NETWORK_SCORERS else None
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._hypotheses_port = self.DeclareAbstractInputPort("hypotheses", AbstractValue.Make([]))
        self._estimate_port = self.DeclareAbstractInputPort("estimate_mesh", AbstractValue.Make(object()))
        self._excluded_port = self.DeclareAbstractInputPort("excluded_grasps", AbstractValue.Make([]))
        self._result = self.DeclareCacheEntry(
            description="scored hypotheses and the selected grasp",
            value_producer=ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()})
        self.DeclareAbstractOutputPort("scored_hypotheses", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._result.Eval(context)[0]))
        self.DeclareAbstractOutputPort("selected_grasp", lambda: AbstractValue.Make(Selection(None, 0)),
                                       lambda context, output: output.set_value(self._result.Eval(context)[1]))

    @property
    def scorer(self) -> str:
        return self._scorer

    def _calc(self, context, value) -> None:
        estimate = None
        if self._scorer == DNN_CHECKED and self._estimate_port.HasValue(context):
            estimate = self._estimate_port.Eval(context)
        planned = PlannedGrasps(estimate, list(self._hypotheses_port.Eval(context)))
        excluded = np.asarray(self._excluded_port.Eval(context) if self._excluded_port.HasValue(context) else [],
                              float).reshape(-1, 4, 4)

        def admissible_here(X_WG, s5=self._admissible):
            return not self._exclusion.excludes(X_WG, excluded) and (s5 is None or s5(X_WG))

        admissible = admissible_here if len(excluded) else self._admissible
        gpis = self._gpis_port.Eval(context)
        eligible = self._eligible
        if eligible is not None and self._eligible_on_estimate:
            def eligible(X_WG, ask=self._eligible):
                return ask(X_WG, gpis)
        decision = GraspDecision(planned, gpis, dnn=self._dnn, check=self._check,
                                 eligible=eligible, max_examined=self._max_examined,
                                 deeper_examined=self._deeper_examined, admissible=admissible).decide(self._scorer)
        if decision.error is not None:
            raise decision.error
        value.set_value(decision.scored_and_selection())
