"""S6 + S7 as a Drake LeafSystem: GPIS and hypotheses in, scored hypotheses and the chosen grasp out.

Ports:
    input  gpis               (abstract vhgrasp.gpis.Gpis, world frame)
    input  hypotheses         (abstract list of vhgrasp.planners.GraspHypothesis, e.g. the
                               PlanningSystem's S5 survivors)
    output scored_hypotheses  (abstract list of GraspHypothesis: copies of the inputs, in input
                               order, with metadata["p_g"] = the scorer's value)
    output selected_grasp     (abstract GraspHypothesis of the highest value, or None for an
                               empty list)

Scorers:
    "dnn"       the network of a checkpoint (default models/scorer/scorer.pt) on the
                grasp-aligned features of the GPIS (`vhgrasp.evaluate.DnnScorer`);
                metadata["p_g"] is its predicted P_G.
    "baseline"  the hypotheses' own `score` (the PlanningSystem fills it with the baseline
                wrench-space score on the GPIS mesh); metadata["p_g"] is that score (not a
                probability); a hypothesis without a score ranks last.

Both outputs come from one cache entry, computed once per input change. Ties go to
the earlier hypothesis. A missing or mismatched checkpoint raises the scorer
module's error when the system is built.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.evaluate import DEFAULT_CHECKPOINT, DnnScorer, select_best
from vhgrasp.gpis import Gpis
from vhgrasp.planners import GraspHypothesis

__all__ = ["ScoringSystem", "score_and_select"]

SCORE_KEY = "p_g"


def score_and_select(gpis, hypotheses, scorer: str = "dnn", dnn: DnnScorer | None = None
                     ) -> tuple[list[GraspHypothesis], GraspHypothesis | None]:
    """Score `hypotheses` (copies, metadata["p_g"]) and pick the best; (scored, best or None)."""
    hypotheses = list(hypotheses)
    for index, hypothesis in enumerate(hypotheses):
        if not isinstance(hypothesis, GraspHypothesis):
            raise TypeError(f"hypotheses[{index}] is a {type(hypothesis).__name__}, not a GraspHypothesis")
    if scorer == "dnn":
        if dnn is None:
            raise ValueError("the dnn scorer needs a DnnScorer (a checkpoint)")
        if not isinstance(gpis, Gpis):
            raise TypeError(f"gpis must be a vhgrasp.gpis.Gpis (S3's model), got {type(gpis).__name__}")
        values = dnn.score_hypotheses(gpis, hypotheses) if hypotheses else np.zeros(0)
    elif scorer == "baseline":
        values = np.array([-np.inf if h.score is None else float(h.score) for h in hypotheses])
    else:
        raise ValueError(f"scorer must be 'dnn' or 'baseline', got {scorer!r}")
    scored = []
    for hypothesis, value in zip(hypotheses, values):
        item = copy.copy(hypothesis)
        item.metadata = dict(hypothesis.metadata, **{SCORE_KEY: float(value), "scorer": scorer})
        scored.append(item)
    best, _ = select_best(values)
    return scored, (scored[best] if best is not None else None)


class ScoringSystem(LeafSystem):
    """Wraps `score_and_select`.

    Args:
        scorer: "dnn" or "baseline".
        checkpoint: the network for "dnn" (default the shipped models/scorer/scorer.pt).
        device: where the network runs (default CUDA when present, else CPU).
    """

    def __init__(self, scorer: str = "dnn", checkpoint: str | Path = DEFAULT_CHECKPOINT, device: str | None = None):
        super().__init__()
        if scorer not in ("dnn", "baseline"):
            raise ValueError(f"scorer must be 'dnn' or 'baseline', got {scorer!r}")
        self.set_name("scoring")
        self._scorer = scorer
        self._dnn = DnnScorer(checkpoint, device=device) if scorer == "dnn" else None
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._hypotheses_port = self.DeclareAbstractInputPort("hypotheses", AbstractValue.Make([]))
        self._result = self.DeclareCacheEntry(
            description="scored hypotheses and the selected grasp",
            value_producer=ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()})
        self.DeclareAbstractOutputPort("scored_hypotheses", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._result.Eval(context)[0]))
        self.DeclareAbstractOutputPort("selected_grasp", lambda: AbstractValue.Make(object()),
                                       lambda context, output: output.set_value(self._result.Eval(context)[1]))

    @property
    def scorer(self) -> str:
        return self._scorer

    def _calc(self, context, value) -> None:
        value.set_value(score_and_select(self._gpis_port.Eval(context), self._hypotheses_port.Eval(context),
                                         self._scorer, self._dnn))
