"""The grasp decision: S4 plan -> S5 filter -> S6 score -> S7 select, composed in one place.

Two steps, because their callers keep the first and repeat the second:

* `plan_grasps_on(gpis, PlanningConfig, reachability)`: S4 and S5 on one estimate, the
  `PlannedGrasps` (the GPIS 0-level mesh, the hypotheses that pass the filter, the filter's
  report). It depends on no scorer, so the evaluation caches it (`vhgrasp.evaluation.cache`)
  and the pipeline's planning system computes it once per estimate.
* `GraspDecision(planned, gpis, ...)`: S6 and S7 of any number of scorers on those grasps.
  Each `decide(scorer)` gives a `Decision`. The scorers of one GraspDecision share what
  does not depend on them: the network's scores (dnn and dnn+check score with the same
  network and differ only in S7), scores computed beforehand (the cached baseline, the
  oracle's labels) and every answer of the reachability questions (each grasp's IK is
  solved once, whichever scorer asks first).

S7's two questions about a grasp, both asked lazily in the scorer's order (`select_best`):

* `admissible(X_WG)`: S5's reachability left to S7 (`FilterConfig(reachability="lazy")`,
  `filtering.ReachabilityRule.admissible`). A grasp it rejects is passed over as if S5 had
  removed it, uncounted.
* `eligible(X_WG)`: whether the grasp may be executed (the pipeline: the controller's
  motion planning; the evaluation: the arm's IK). At most `max_examined` of the best are
  asked; S7 takes the first it accepts, and dnn+check checks only grasps it accepts, so the
  check compares the grasps S7 can choose.

The callers: `systems.planning.PlanningSystem` (plan) and `systems.scoring.ScoringSystem`
(one scorer's decision) in the pipeline's Diagram; `vhgrasp.evaluation.evaluate` (every scorer of an
fc evaluation on one observation); `apps.scenes` (the training scenes' S4 + S5);
`scripts/compare_decisions.py` and `benchmarks/bench_decision.py`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from vhgrasp.grasping.baseline import BaselineConfig
from vhgrasp.grasping.filtering import FilterConfig, FilterReport
from vhgrasp.grasping.planners import GraspHypothesis, SkeletonPlannerConfig, SurfacePlannerConfig, stack_poses
from vhgrasp.learning.scorer_names import BASELINE, DNN_CHECKED, KNOWN_SCORERS, NETWORK_SCORERS
from vhgrasp.grasping.selection import EstimateCheck, score_order

__all__ = ["PlanningConfig", "PlannedGrasps", "plan_grasps_on", "baseline_scores_or_failure", "GraspDecision",
           "touch_targets",
           "Decision", "Selection", "SCORE_KEY", "SELECTION_KEY", "ESTIMATE_KEY"]

# The metadata keys of `Decision.scored_hypotheses`.
SCORE_KEY = "p_g"
SELECTION_KEY = "selection_value"
ESTIMATE_KEY = "estimate_p_g"


@dataclass(frozen=True)
class PlanningConfig:
    """Args:
        surface, skeleton: the planners' configs (None leaves that planner out).
        filter: the S5 rules (default: table at z = 0, from above within 65 degrees,
            reachability by IK asked lazily by S7, in score order: `ReachabilityRule.admissible`).
        baseline: the baseline score written into each kept hypothesis' `score` (default:
            4-edge cones at the pads' friction); None: not computed (`score` stays None; the
            pipeline computes it only for the baseline scorer).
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


@dataclass
class PlannedGrasps:
    """S4 + S5 on one estimate, what every scorer's decision starts from (picklable).

    Args:
        mesh: the GPIS 0-level mesh the grasps were planned on (dnn+check closes the hand on
            it, the baseline scores on it); None where a caller has hypotheses without it.
        hypotheses: those that passed S5, in the planners' order (a decision's indices are theirs).
        report: how many each S5 rule removed; None where a caller has hypotheses without it.
    """

    mesh: object
    hypotheses: list[GraspHypothesis]
    report: FilterReport | None = None

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) X_WG of the hypotheses."""
        return stack_poses(self.hypotheses) if self.hypotheses else np.zeros((0, 4, 4))


def plan_grasps_on(gpis, config: PlanningConfig = PlanningConfig(), reachability=None,
                   mesh=None) -> PlannedGrasps:
    """S4 and S5 on one GPIS (and the baseline score, with `config.baseline`).

    Args:
        gpis: S3's `vhgrasp.perception.gpis.Gpis`.
        config: planners, filter, baseline, mesh resolution, seed.
        reachability: the station's arm (`systems.station.station_kinematics`) or a
            `ReachabilityMap` on it, required by the filter's modes "map" and "ik"
            (`filtering.ReachabilityRule.for_filter` gives the one for a mode).
        mesh: the GPIS 0-level mesh at `config.mesh_resolution` when the caller made it
            already (None: made here).
    Raises:
        TypeError: `gpis` is not a Gpis. The planners' and the baseline's errors propagate
        (an empty GPIS inside, an open mesh); an all-filtered scene is no error (the report
        says why).
    """
    from vhgrasp.grasping import filtering
    from vhgrasp.perception.gpis import Gpis

    if not isinstance(gpis, Gpis):
        raise TypeError(f"gpis must be a vhgrasp.perception.gpis.Gpis (S3's model), got {type(gpis).__name__}")
    if mesh is None:
        mesh = gpis.surface_mesh(config.mesh_resolution)
    kept, report = filtering.plan_and_filter(mesh, config.filter, config.surface, config.skeleton,
                                             reachability=reachability, seed=config.seed)
    if config.baseline is not None:
        from vhgrasp.grasping.baseline import score_with_baseline

        kept = score_with_baseline(kept, mesh, config.baseline)
    return PlannedGrasps(mesh, kept, report)


def baseline_scores_or_failure(planned: PlannedGrasps, config: BaselineConfig = BaselineConfig()
                               ) -> np.ndarray | str:
    """The baseline's S6 of the planned grasps on their mesh, or the one-line text of its
    failure (`failure_text`): the baseline fails alone on an estimate it cannot score, and
    the text keeps in the evaluation's cache where an exception would not."""
    from vhgrasp.grasping.baseline import baseline_scores

    try:
        return baseline_scores(planned.hypotheses, planned.mesh, config)
    except ValueError as error:
        return failure_text(error)


def touch_targets(gpis, planning: PlanningConfig, dnn, top_k: int = 5) -> np.ndarray:
    """What S2's rule "grasp_contacts" aims at on an estimate: S4 + S5 on it (`plan_grasps_on`,
    no reachability asked), the network's S6, and where the fingers of its `top_k` best meet the
    estimate (`selection.grasp_contact_targets`), (T, 3); none where nothing survives S5."""
    from vhgrasp.grasping.selection import grasp_contact_targets

    planned = plan_grasps_on(gpis, planning)
    if not planned.hypotheses:
        return np.zeros((0, 3))
    scores = GraspDecision(planned, gpis, dnn=dnn).scores("dnn")
    return grasp_contact_targets(planned.poses, scores, planned.mesh, top_k)


def failure_text(error: BaseException) -> str:
    """A failure's reason in one line: its type and the start of its message."""
    return f"{type(error).__name__}: {str(error)[:160]}"


@dataclass(frozen=True)
class Selection:
    """S7's choice, as the pipeline's scoring system outputs it.

    Args:
        grasp: the selected hypothesis (an item of the scored list), None when none qualifies.
        examined: how many of the best admissible hypotheses S7 examined, the one it took
            included (with `eligible`: how many it asked whether they may be executed).
    """

    grasp: GraspHypothesis | None
    examined: int


@dataclass(frozen=True, eq=False)
class Decision:
    """One scorer's S6 and S7 on planned grasps.

    Args:
        scorer: the scorer's name.
        hypotheses: S5's survivors, in planning order; every index below is into them.
        scores: S6's value of each (N,): the network's P_G (dnn+check too), the baseline's
            epsilon (-inf: a hypothesis without one), the oracle's ground truth; empty when
            the scorer failed.
        selection_values: what S7 orders by (N,): the scores, or dnn+check's network P_G x P_G
            on the estimate for the checked hypotheses (the others behind them, in score order).
        estimate_p_g: (N,) P_G on the estimate of the hypotheses dnn+check checked, NaN elsewhere.
        selected: the index of S7's grasp; None when none qualifies (`reason` says why).
        examined: how many of the best S7 examined, the selected one included.
        reason: why none was selected ("" when one was): the scorer's failure, no hypothesis,
            or none of the examined eligible.
        failure: the scorer's failure in one line (`failure_text`), None when it scored.
        error: the scorer's exception, None when it scored or its failure came as text.
        filter_report: S5's count of what each rule removed (None when not known).
        eligible_answers: ((index, answer), ...) the `eligible` questions this scorer asked,
            in the order it asked them (each once); the answers are shared with the other
            scorers of its GraspDecision.
        admissible_answers: the same for S5's lazy reachability (`admissible`).
    """

    scorer: str
    hypotheses: tuple[GraspHypothesis, ...]
    scores: np.ndarray
    selection_values: np.ndarray
    estimate_p_g: np.ndarray
    selected: int | None
    examined: int
    reason: str = ""
    failure: str | None = None
    error: BaseException | None = None
    filter_report: FilterReport | None = None
    eligible_answers: tuple[tuple[int, bool], ...] = ()
    admissible_answers: tuple[tuple[int, bool], ...] = ()

    @property
    def ranked(self) -> np.ndarray:
        """The hypotheses' indices in S7's order (`selection.score_order` of the selection values)."""
        return score_order(self.selection_values)

    @property
    def grasp(self) -> GraspHypothesis | None:
        """The selected hypothesis, None when none was."""
        return None if self.selected is None else self.hypotheses[self.selected]

    @property
    def refused(self) -> tuple[int, ...]:
        """The examined hypotheses `eligible` refused (those S7 passed over for the one it took)."""
        return tuple(index for index, answer in self.eligible_answers if not answer)

    def scored_hypotheses(self) -> list[GraspHypothesis]:
        """Copies of the hypotheses, in their order, with metadata["p_g"] (the score),
        ["selection_value"], ["estimate_p_g"] and ["scorer"]; the inputs are left as they are."""
        scored = []
        for hypothesis, value, key, on_estimate in zip(self.hypotheses, self.scores, self.selection_values,
                                                       self.estimate_p_g):
            item = copy.copy(hypothesis)
            item.metadata = dict(hypothesis.metadata, **{SCORE_KEY: float(value), SELECTION_KEY: float(key),
                                                         ESTIMATE_KEY: float(on_estimate), "scorer": self.scorer})
            scored.append(item)
        return scored

    def scored_and_selection(self) -> tuple[list[GraspHypothesis], Selection]:
        """`scored_hypotheses()` and the `Selection` of one of them (the same object)."""
        scored = self.scored_hypotheses()
        return scored, Selection(None if self.selected is None else scored[self.selected], self.examined)


class GraspDecision:
    """S6 and S7 of one or more scorers on one observation's planned grasps (module docstring).

    Args:
        planned: S4 + S5's result (`plan_grasps_on`).
        gpis: S3's GPIS, the network's features are made on it (network scorers only).
        dnn: the network (`vhgrasp.learning.scorer.DnnScorer`) of "dnn" and "dnn+check".
        scores: S6 values computed beforehand, by scorer name: "dnn" (the network's, shared
            with "dnn+check"), "baseline", "oracle" (the ground truth); a str is that scorer's
            failure (`baseline_scores_or_failure`). Without "baseline" the baseline's values
            are the hypotheses' own `score` (`PlanningConfig.baseline` fills them).
        check: how "dnn+check" checks the network's best on `planned.mesh`.
        eligible: which grasps (X_WG) may be executed (None: all).
        max_examined: ask `eligible` about at most this many, best first (None: all).
        deeper_examined: where `eligible` refuses every one of the best `max_examined`, ask on
            down to this many before selecting none (None: stop at `max_examined`). A decision
            that finds an eligible grasp among the best `max_examined` is the same with it.
        admissible: S5's lazy reachability of an X_WG (None: the hypotheses passed S5 whole).
        eligible_means: what `eligible` checks, in the reason of a decision that selects none
            ("none of the best 40 candidates is reachable").
    Raises:
        TypeError: an entry of `planned.hypotheses` is not a GraspHypothesis.
        ValueError: given scores that are not one per hypothesis.
    """

    def __init__(self, planned: PlannedGrasps, gpis=None, *, dnn=None,
                 scores: Mapping[str, np.ndarray | Sequence[float] | str] | None = None,
                 check: EstimateCheck = EstimateCheck(), eligible: Callable[[np.ndarray], bool] | None = None,
                 max_examined: int | None = None, admissible: Callable[[np.ndarray], bool] | None = None,
                 eligible_means: str = "eligible", deeper_examined: int | None = None):
        hypotheses = list(planned.hypotheses)
        for index, hypothesis in enumerate(hypotheses):
            if not isinstance(hypothesis, GraspHypothesis):
                raise TypeError(f"hypotheses[{index}] is a {type(hypothesis).__name__}, not a GraspHypothesis")
        self.planned = PlannedGrasps(planned.mesh, hypotheses, planned.report)
        self.poses = self.planned.poses
        self.gpis = gpis
        self.dnn = dnn
        self.check = check
        self.max_examined = max_examined
        self.deeper_examined = deeper_examined
        self.eligible_means = eligible_means
        self._given = {}
        for name, given in (scores or {}).items():
            if not isinstance(given, str):
                given = np.asarray(given, float).reshape(-1)
                if len(given) != len(self.poses):
                    raise ValueError(f"{len(given)} {name} scores for {len(self.poses)} hypotheses: pass one per "
                                     "hypothesis")
            self._given[name] = given
        self._computed: dict[str, np.ndarray | BaseException] = {}
        self._predicates = {"eligible": eligible, "admissible": admissible}
        self._answers: dict[str, dict[int, bool]] = {"eligible": {}, "admissible": {}}

    def scores(self, scorer: str) -> np.ndarray:
        """S6 of `scorer` (N,), computed once per source (the network's serve dnn and dnn+check).

        Raises:
            ValueError: the scorer failed on this observation (the same error again on every call),
                or it cannot run as configured (no network, no estimate for dnn+check).
        """
        self._check_can_score(scorer)
        source = "dnn" if scorer in NETWORK_SCORERS else scorer
        if source not in self._computed:
            try:
                self._computed[source] = self._score(source)
            except ValueError as error:
                self._computed[source] = error
        value = self._computed[source]
        if isinstance(value, BaseException):
            raise value
        return value

    def decide(self, scorer: str) -> Decision:
        """S6 and S7 of `scorer`: a `Decision`. A failure of the scorer on this observation (a
        ValueError of its scores or of dnn+check's check) is the decision's `failure`, not raised."""
        from vhgrasp.grasping.selection import checked_selection_values, select_best

        self._check_can_score(scorer)
        asked: dict[str, dict[int, bool]] = {"eligible": {}, "admissible": {}}
        eligible, admissible = (self._asking(name, asked[name]) for name in ("eligible", "admissible"))
        count = len(self.poses)

        def values_for(scores, limit):
            """The selection values with at most `limit` examined, and the estimate's P_G."""
            if scorer == DNN_CHECKED and count:
                return checked_selection_values(scores, self.poses, self.planned.mesh, self.check, eligible, limit,
                                                admissible)
            return scores, np.full(count, np.nan)

        try:
            scores = self.scores(scorer)
            values, on_estimate = values_for(scores, self.max_examined)
        except ValueError as error:
            return self._failed(scorer, error, asked)
        selected, examined = select_best(values, eligible, top_k=self.max_examined, admissible=admissible)
        # Every one of the best max_examined refused (not the list ended before them): look deeper.
        if (selected is None and self.max_examined is not None and examined == self.max_examined
                and self.deeper_examined is not None and self.deeper_examined > self.max_examined):
            try:
                values, on_estimate = values_for(scores, self.deeper_examined)
            except ValueError as error:  # the check on grasps first found down there
                return self._failed(scorer, error, asked)
            selected, examined = select_best(values, eligible, top_k=self.deeper_examined, admissible=admissible)
        reason = ""
        if selected is None:
            reason = ("no hypothesis passed S5" if count == 0 else
                      f"none of the best {examined} candidates is {self.eligible_means}")
        return Decision(scorer, tuple(self.planned.hypotheses), np.asarray(scores, float), np.asarray(values, float),
                        on_estimate, selected, examined, reason=reason, filter_report=self.planned.report,
                        **self._answered(asked))

    # -- internals ---------------------------------------------------------------------

    def _failed(self, scorer: str, error: ValueError, asked: dict[str, dict[int, bool]]) -> Decision:
        """The decision of a scorer that failed on this observation (its scores or the check)."""
        text = str(error) if isinstance(error, _GivenFailure) else failure_text(error)
        return Decision(scorer, tuple(self.planned.hypotheses), np.zeros(0), np.zeros(0), np.zeros(0), None, 0,
                        reason=text, failure=text, error=None if isinstance(error, _GivenFailure) else error,
                        filter_report=self.planned.report, **self._answered(asked))

    def _check_can_score(self, scorer: str) -> None:
        """The errors of a decision that is wired wrong (raised, not a scorer's failure)."""
        from vhgrasp.perception.gpis import Gpis

        if scorer not in KNOWN_SCORERS:
            raise ValueError(f"scorer must be one of {', '.join(KNOWN_SCORERS)}, got {scorer!r}")
        if scorer in NETWORK_SCORERS and "dnn" not in self._given:
            if self.dnn is None:
                raise ValueError("the dnn scorer needs a DnnScorer (a checkpoint)")
            if not isinstance(self.gpis, Gpis):
                raise TypeError(f"gpis must be a vhgrasp.perception.gpis.Gpis (S3's model), got {type(self.gpis).__name__}")
        if scorer == DNN_CHECKED and self.planned.hypotheses and self.planned.mesh is None:
            raise ValueError("the dnn+check scorer closes the hand on the estimate: connect the PlanningSystem's "
                             "estimate_mesh output to the scoring system's estimate_mesh input")
        if scorer not in NETWORK_SCORERS + (BASELINE,) and scorer not in self._given:
            raise ValueError(f"the {scorer} scorer's values come from its caller: pass scores={{{scorer!r}: ...}}")

    def _score(self, source: str) -> np.ndarray:
        if source in self._given:
            given = self._given[source]
            if isinstance(given, str):
                raise _GivenFailure(given)
            return given
        if source == "dnn":
            return self.dnn.score_poses(self.gpis, self.poses) if len(self.poses) else np.zeros(0)
        # The baseline without given values: the hypotheses' own (PlanningConfig.baseline).
        return np.array([-np.inf if h.score is None else float(h.score) for h in self.planned.hypotheses])

    def _asking(self, name: str, asked: dict[int, bool]) -> Callable[[int], bool] | None:
        """An index predicate for S7 that asks `name`'s pose predicate once per hypothesis
        (answers shared by the scorers) and records what this scorer asked."""
        predicate = self._predicates[name]
        if predicate is None:
            return None
        answers = self._answers[name]

        def ask(index: int) -> bool:
            if index not in answers:
                answers[index] = bool(predicate(self.poses[index]))
            asked.setdefault(index, answers[index])
            return answers[index]

        return ask

    @staticmethod
    def _answered(asked: dict[str, dict[int, bool]]) -> dict:
        return {"eligible_answers": tuple(asked["eligible"].items()),
                "admissible_answers": tuple(asked["admissible"].items())}


class _GivenFailure(ValueError):
    """A scorer's failure that its caller handed in as text (`scores={"baseline": "..."}`)."""
