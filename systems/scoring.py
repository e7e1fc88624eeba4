"""S6 + S7 as a Drake LeafSystem: GPIS and hypotheses in, scored hypotheses and the chosen grasp out.

Ports:
    input  gpis               (abstract vhgrasp.gpis.Gpis, world frame)
    input  hypotheses         (abstract list of vhgrasp.planners.GraspHypothesis, e.g. the
                               PlanningSystem's S5 survivors)
    input  estimate_mesh      (abstract trimesh.Trimesh, the PlanningSystem's GPIS 0-level
                               mesh; needed by "dnn+check" only, may stay unconnected otherwise)
    output scored_hypotheses  (abstract list of GraspHypothesis: copies of the inputs, in input
                               order, with metadata["p_g"] = the scorer's value and
                               metadata["selection_value"] = what S7 orders by)
    output selected_grasp     (abstract `Selection`: S7's grasp, one of scored_hypotheses, or
                               None, and how many of the best were examined for it)

Scorers:
    "dnn"       the network of a checkpoint (default models/scorer/scorer.pt) on the
                grasp-aligned features of the GPIS (`vhgrasp.scorer.DnnScorer`);
                metadata["p_g"] is its predicted P_G.
    "dnn+check" the network's P_G, and S7 of `vhgrasp.selection`: its best `EstimateCheck.top_k`
                are closed on the estimate under pose perturbations and ordered by P_G x
                that P_G on the estimate (metadata["estimate_p_g"]; NaN for the others).
    "baseline"  the hypotheses' own `score` (the PlanningSystem fills it with the baseline
                wrench-space score on the GPIS mesh); metadata["p_g"] is that score (not a
                probability); a hypothesis without a score ranks last.

S7 (`vhgrasp.selection.select_best`) takes the hypothesis of the highest selection value
that S5's lazy reachability admits and, with `eligible`, that the arm can execute, examining
at most `max_examined` of the best. It lives here, in the one place of the Diagram that
selects: the order it follows is the scorer's ("dnn+check" reorders the network's best by
the estimate check), and that check compares only the grasps `eligible` accepts, so the check
and the choice ask one predicate about one order. The pipeline's sequencer hands
`selected_grasp` to the controller and chooses nothing itself.

Both outputs come from one cache entry, computed once per input change. Ties go to
the earlier hypothesis. A missing or mismatched checkpoint raises the scorer
module's error when the system is built.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.scorer import DnnScorer
from vhgrasp.scorer_names import DEFAULT_CHECKPOINT, DNN_CHECKED, NETWORK_SCORERS, PIPELINE_SCORERS
from vhgrasp.gpis import Gpis
from vhgrasp.planners import GraspHypothesis, stack_poses
from vhgrasp.selection import EstimateCheck, checked_selection_values, select_best

__all__ = ["ScoringSystem", "Selection", "score_and_select", "SCORERS"]

SCORE_KEY = "p_g"
SELECTION_KEY = "selection_value"
ESTIMATE_KEY = "estimate_p_g"
SCORERS = PIPELINE_SCORERS


@dataclass(frozen=True)
class Selection:
    """S7's choice.

    Args:
        grasp: the selected hypothesis (an item of the scored list), None when none qualifies.
        examined: how many of the best admissible hypotheses S7 examined, the one it took
            included (with `eligible`: how many it asked whether the arm can execute them).
    """

    grasp: GraspHypothesis | None
    examined: int


def score_and_select(gpis, hypotheses, scorer: str = "dnn", dnn: DnnScorer | None = None, estimate=None,
                     check: EstimateCheck = EstimateCheck(), eligible: Callable[[np.ndarray], bool] | None = None,
                     max_examined: int | None = None, admissible: Callable[[np.ndarray], bool] | None = None
                     ) -> tuple[list[GraspHypothesis], Selection]:
    """Score `hypotheses` (copies with metadata["p_g"], ["selection_value"]) and select one (S7):
    (scored, Selection). `eligible(X_WG)`: which grasps the arm can execute (None: all);
    "dnn+check" checks the best `check.top_k` it accepts on `estimate` (the GPIS 0-level
    mesh), and S7 takes the best it accepts; both ask it about at most `max_examined` (None:
    all). `admissible(X_WG)`: S5's lazy reachability (`PlanningSystem.admissible`); hypotheses
    it rejects are passed over as if filtered out, uncounted."""
    hypotheses = list(hypotheses)
    for index, hypothesis in enumerate(hypotheses):
        if not isinstance(hypothesis, GraspHypothesis):
            raise TypeError(f"hypotheses[{index}] is a {type(hypothesis).__name__}, not a GraspHypothesis")
    if scorer not in SCORERS:
        raise ValueError(f"scorer must be one of {', '.join(SCORERS)}, got {scorer!r}")
    if scorer in NETWORK_SCORERS:
        if dnn is None:
            raise ValueError("the dnn scorer needs a DnnScorer (a checkpoint)")
        if not isinstance(gpis, Gpis):
            raise TypeError(f"gpis must be a vhgrasp.gpis.Gpis (S3's model), got {type(gpis).__name__}")
        values = dnn.score_hypotheses(gpis, hypotheses) if hypotheses else np.zeros(0)
    else:
        values = np.array([-np.inf if h.score is None else float(h.score) for h in hypotheses])
    poses = stack_poses(hypotheses) if hypotheses else np.zeros((0, 4, 4))
    by_index = {name: None if predicate is None else (lambda i, predicate=predicate: bool(predicate(poses[i])))
                for name, predicate in (("eligible", eligible), ("admissible", admissible))}
    order_by, on_estimate = values, np.full(len(values), np.nan)
    if scorer == DNN_CHECKED and hypotheses:
        if estimate is None:
            raise ValueError("the dnn+check scorer closes the hand on the estimate: connect the PlanningSystem's "
                             "estimate_mesh output to the scoring system's estimate_mesh input")
        order_by, on_estimate = checked_selection_values(values, poses, estimate, check, by_index["eligible"],
                                                         max_examined, by_index["admissible"])
    scored = []
    for hypothesis, value, key, on_est in zip(hypotheses, values, order_by, on_estimate):
        item = copy.copy(hypothesis)
        item.metadata = dict(hypothesis.metadata, **{SCORE_KEY: float(value), SELECTION_KEY: float(key),
                                                     ESTIMATE_KEY: float(on_est), "scorer": scorer})
        scored.append(item)
    best, examined = select_best(order_by, by_index["eligible"], top_k=max_examined,
                                 admissible=by_index["admissible"])
    return scored, Selection(scored[best] if best is not None else None, examined)


class ScoringSystem(LeafSystem):
    """Wraps `score_and_select`.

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
            selects none when all of them are refused.
        admissible: S5's lazy reachability of an X_WG (`PlanningSystem.admissible`); None:
            the input hypotheses passed S5 whole.
    """

    def __init__(self, scorer: str = "dnn", checkpoint: str | Path = DEFAULT_CHECKPOINT, device: str | None = None,
                 check: EstimateCheck = EstimateCheck(), eligible: Callable[[np.ndarray], bool] | None = None,
                 max_examined: int | None = None, admissible: Callable[[np.ndarray], bool] | None = None):
        super().__init__()
        if scorer not in SCORERS:
            raise ValueError(f"scorer must be one of {', '.join(SCORERS)}, got {scorer!r}")
        self.set_name("scoring")
        self._scorer = scorer
        self._check = check
        self._eligible = eligible
        self._max_examined = max_examined
        self._admissible = admissible
        self._dnn = DnnScorer(checkpoint, device=device) if scorer in NETWORK_SCORERS else None
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._hypotheses_port = self.DeclareAbstractInputPort("hypotheses", AbstractValue.Make([]))
        self._estimate_port = self.DeclareAbstractInputPort("estimate_mesh", AbstractValue.Make(object()))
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
        value.set_value(score_and_select(self._gpis_port.Eval(context), self._hypotheses_port.Eval(context),
                                         self._scorer, self._dnn, estimate, self._check, self._eligible,
                                         self._max_examined, self._admissible))
