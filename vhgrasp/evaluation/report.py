"""The evaluation's report: results.csv, trials.csv, results.md and the figures of Fig. 5 and Table I.

From the trial rows of `vhgrasp.evaluation.evaluate` (fc mode) or `apps.lift_evaluation` (lift mode):

* ``results.csv``: one row per object, scorer and touch count (`summarise`, RESULT_COLUMNS);
* ``trials.csv``: one row per trial, touch count and scorer (TRIAL_COLUMNS, the fields of
  `TrialResult`); ``trials.partial.csv`` the rows so far during a run
  (`write_partial_trials`; in lift mode with ``trials.partial.settings``, what made them, so
  that `vhgrasp evaluate --mode lift --resume` goes on from them), removed when the whole
  report is written;
* ``comparisons.csv``: the paired comparisons (`paired_comparisons`): each two scorers at each
  touch count, and each touch count against the first and the previous one for each scorer, on
  the trials both have (the same object poses), with the difference's 95% interval and
  McNemar's exact p-value (`vhgrasp.evaluation.statistics`);
* ``results.md``: the tables with each rate's 95% Wilson interval, the paired comparisons and
  the smallest difference the run resolves (`markdown_report`, also printed by `vhgrasp
  evaluate`); in lift mode also the two judges set against each other (`judges_agreement`: the
  static ground truth's P_G >= the threshold against lifted, per trial of an executed grasp) and
  why lifts fail (`failure_class_lines`: failure classes x scorers, and the lift failures of
  grasps the static judge passes);
* ``fig5_success_by_object.png`` (per object, like Fig. 5) and ``table1_success_by_touches.png``
  (success against touches per object and scorer, like Table I, and the mean over objects
  against touches), both with the Wilson intervals as error bars.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from vhgrasp.atomic import atomic_save_figure, atomic_write_csv, atomic_write_text
from vhgrasp.learning.scorer_names import DNN_CHECKED, ORACLE
from vhgrasp.evaluation.statistics import (
    CONFIDENCE, fewest_significant_discordant, paired_comparison, smallest_resolvable_difference, wilson_interval,
)

if TYPE_CHECKING:
    from vhgrasp.evaluation.evaluate import EvaluationConfig

@dataclass
class TrialResult:
    """One row of trials.csv."""

    mode: str
    object: str
    trial: int
    object_seed: int
    touches: int
    scorer: str
    contacts: int = 0
    hypotheses: int = 0
    after_filter: int = 0
    ik_checked: int = 0
    selected_planner: str = ""
    selected_score: float = float("nan")
    # "dnn+check": the selected grasp's P_G on the ESTIMATE (`selection.estimate_p_g`); NaN otherwise.
    estimate_p_g: float = float("nan")
    p_g: float = float("nan")
    free_share: float = float("nan")  # of the selected grasp's perturbed poses, the share whose open hand is free
    success: bool = False
    reason: str = ""
    seconds: float = 0.0
    # The selected X_WG's top three rows, row-major, 12 numbers (`pose_text`); "" when none.
    selected_pose: str = ""
    # Lift mode: why the run ended as it did (`vhgrasp.evaluation.lift_failures`: the class, and
    # what decided it), the executed grasp frame when the fingers started closing against the
    # selected X_WG (position [m], angle [deg], offset along the approach [m], negative: short of
    # the planned pose), and how far the true object moved from the selection to the closing and
    # during the closing [m]. Empty / NaN in fc mode and where not measured.
    failure_class: str = ""
    failure_note: str = ""
    grasp_position_error: float = float("nan")
    grasp_angle_error: float = float("nan")
    approach_offset: float = float("nan")
    object_shift: float = float("nan")
    closing_shift: float = float("nan")
    # Lift mode: what the closed loop's touches gave ("contact", "no contact", "unreachable" per
    # touch made; "none planned" when S2 found none the arm can make; "dropped" when a touch
    # moved the object and its contact was dropped), the grasps tried (`PipelineConfig.attempts`
    # at most; 0: none was selected), and how the first failed where a later attempt followed.
    touch_outcome: str = ""
    attempts: int = 0
    first_failure: str = ""
    felt_kept: str = ""  # of the first failed grasp: "kept/felt" contacts (joined the GPIS / felt)
    # Lift mode: how much the wrist's load changed over the last grasp's hold's last second (N,
    # `ControllerReport.hold_load_drift`); NaN without a hold.
    hold_load_drift: float = float("nan")


@dataclass
class EvaluationResult:
    trials: list[TrialResult]
    rows: list[dict]
    out_dir: Path | None = None
    files: dict = field(default_factory=dict)


RESULT_COLUMNS = ("mode", "object", "scorer", "touches", "trials", "successes", "success_rate", "ci_low",
                  "ci_high")
COMPARISON_COLUMNS = ("mode", "comparison", "scorer_a", "touches_a", "scorer_b", "touches_b", "pairs", "rate_a",
                      "rate_b", "a_only", "b_only", "difference", "ci_low", "ci_high", "mcnemar_p")
# The lift trials' classification columns, beside the outcome. A trials table without them (one
# written before they were recorded, e.g. the partial trials of a lift evaluation to resume)
# is read with their defaults: its rows count as not classified.
CLASSIFICATION_COLUMNS = ("failure_class", "failure_note", "grasp_position_error", "grasp_angle_error",
                          "approach_offset", "object_shift", "closing_shift")
# The lift trials' touch outcome and attempts; a table without them is read as one attempt per
# selected grasp and no touch outcome.
CLOSED_LOOP_COLUMNS = ("touch_outcome", "attempts", "first_failure", "felt_kept")
# The hold's load drift; a table without it is read with NaN.
HOLD_COLUMNS = ("hold_load_drift",)
TRIAL_COLUMNS = ("mode", "object", "trial", "object_seed", "touches", "scorer", "contacts", "hypotheses",
                 "after_filter", "ik_checked", "selected_planner", "selected_score", "estimate_p_g", "p_g",
                 "free_share", "success", "reason", *CLASSIFICATION_COLUMNS, "seconds", "selected_pose",
                 *CLOSED_LOOP_COLUMNS, *HOLD_COLUMNS)
# The column groups in the order the trials table gained them: a table written before the last
# k of them were recorded lacks exactly those and is read with their defaults.
LATER_COLUMN_GROUPS = (CLASSIFICATION_COLUMNS, CLOSED_LOOP_COLUMNS, HOLD_COLUMNS)
READABLE_TRIAL_COLUMNS = tuple(
    tuple(c for c in TRIAL_COLUMNS if not any(c in group for group in LATER_COLUMN_GROUPS[k:]))
    for k in range(len(LATER_COLUMN_GROUPS), -1, -1))
PARTIAL_TRIALS = "trials.partial.csv"
PARTIAL_SETTINGS = "trials.partial.settings"  # what made the partial trials (lift mode)


def summarise(trials: Sequence[TrialResult], config: EvaluationConfig) -> list[dict]:
    """results.csv rows: one per object, scorer and touch count (input order of objects)."""
    rows = []
    objects = list(dict.fromkeys(t.object for t in trials))
    for name in objects:
        for scorer in config.scorers:
            for touches in config.touches:
                chosen = [t for t in trials if t.object == name and t.scorer == scorer and t.touches == touches]
                if not chosen:
                    continue
                successes = sum(t.success for t in chosen)
                low, high = wilson_interval(successes, len(chosen))
                rows.append({"mode": config.mode, "object": name, "scorer": scorer, "touches": touches,
                             "trials": len(chosen), "successes": successes,
                             "success_rate": round(successes / len(chosen), 4), "ci_low": round(low, 4),
                             "ci_high": round(high, 4)})
    return rows


def outcomes_by_pose(trials: Sequence[TrialResult], scorer: str, touches: int) -> dict[tuple[str, int], bool]:
    """(object, trial) -> success of one scorer at one touch count: the pairing key, since the
    object's pose (and, with nested touches, its view) is that of the (object, trial)."""
    return {(t.object, int(t.trial)): bool(t.success) for t in trials if t.scorer == scorer and t.touches == touches}


def _comparison_row(mode: str, kind: str, trials, a: tuple[str, int], b: tuple[str, int]) -> dict | None:
    first, second = outcomes_by_pose(trials, *a), outcomes_by_pose(trials, *b)
    keys = [k for k in first if k in second]
    if not keys:
        return None
    c = paired_comparison([first[k] for k in keys], [second[k] for k in keys])
    return {"mode": mode, "comparison": kind, "scorer_a": a[0], "touches_a": a[1], "scorer_b": b[0],
            "touches_b": b[1], "pairs": c.pairs, "rate_a": round(c.rate_a, 4), "rate_b": round(c.rate_b, 4),
            "a_only": c.only_a, "b_only": c.only_b, "difference": round(c.difference, 4),
            "ci_low": round(c.low, 4), "ci_high": round(c.high, 4), "mcnemar_p": float(f"{c.p_value:.4g}")}


def paired_comparisons(trials: Sequence[TrialResult], config: EvaluationConfig) -> list[dict]:
    """comparisons.csv rows over all objects, each on the (object, trial) pairs both sides have:

    * ``scorers``: each two scorers at each touch count (A before B in `config.scorers`' order);
    * ``touches``: for each scorer, each touch count against the first one (Table I's gain of
      touching) and, where different, against the previous one (the gain of that touch)."""
    rows = []
    for touches in config.touches:
        for i, a in enumerate(config.scorers):
            for b in config.scorers[i + 1:]:
                rows.append(_comparison_row(config.mode, "scorers", trials, (a, touches), (b, touches)))
    for scorer in config.scorers:
        for k, touches in enumerate(config.touches[1:], start=1):
            rows.append(_comparison_row(config.mode, "touches", trials, (scorer, touches),
                                        (scorer, config.touches[0])))
            if k > 1:
                rows.append(_comparison_row(config.mode, "touches", trials, (scorer, touches),
                                            (scorer, config.touches[k - 1])))
    return [r for r in rows if r is not None]


def _pooled(rows: list[dict], scorer: str, touches: int) -> tuple[int, int]:
    chosen = [r for r in rows if r["scorer"] == scorer and r["touches"] == touches]
    return sum(r["successes"] for r in chosen), sum(r["trials"] for r in chosen)


def _interval_text(low: float, high: float) -> str:
    return f"[{low * 100:.0f}, {high * 100:.0f}]"


def resolution_line(rows: list[dict], config: EvaluationConfig) -> str:
    """What the run can tell apart: the paired trials of one cell (all objects), the fewest
    one-way discordant trials McNemar's exact test needs, and the interval of a single rate."""
    cells = [_pooled(rows, s, t) for s in config.scorers for t in config.touches]
    pairs = max((n for _, n in cells), default=0)
    if pairs == 0:
        return ""
    needed = fewest_significant_discordant()
    resolvable = smallest_resolvable_difference(pairs)
    successes = sum(k for k, _ in cells) / max(1, sum(n for _, n in cells)) * pairs
    low, high = wilson_interval(round(successes), pairs)
    difference = (f"a paired difference of {resolvable * 100:.1f} points ({needed} one-way discordant trials) is "
                  "the smallest that reaches p < 0.05" if resolvable == resolvable else
                  f"too few for any paired difference to reach p < 0.05 (that needs {needed} discordant trials)")
    return (f"Resolution: {pairs} paired trials per cell over all objects; {difference}; a single rate near "
            f"the run's mean ({successes / pairs:.0%}) has a {CONFIDENCE:.0%} interval of "
            f"{_interval_text(low, high)} %.")


# Lift outcomes of a selected grasp that was never closed on the object (`systems.control`).
NOT_EXECUTED = ("unreachable",)
NOT_LIFTED = "not lifted: "  # how `systems.pipeline.PipelineResult.outcome` opens a failed lift


def failure_reason(trial: TrialResult) -> str:
    """A trial's reason without the lift outcome's opening ("object slipped", "unreachable", or
    fc mode's why no grasp was selected)."""
    return trial.reason.removeprefix(NOT_LIFTED)


@dataclasses.dataclass(frozen=True)
class JudgesAgreement:
    """The static ground truth (P_G of the executed grasp >= threshold) against the simulated lift.

    Counts trials that executed a grasp with a static P_G; the others are `unjudged` (nothing
    selected, or the arm could not make the approach: the hand never closed, so the lift judged
    no grasp).
    `disagreements` lists (object, trial, P_G, outcome) of the trials the judges split on."""

    both_success: int
    static_only: int  # P_G says success, the lift failed (a slip, a push, ...)
    lift_only: int  # P_G says failure, the object was lifted and held
    both_failure: int
    unjudged: int
    disagreements: tuple[tuple[str, int, float, str], ...]

    @property
    def judged(self) -> int:
        return self.both_success + self.static_only + self.lift_only + self.both_failure

    @property
    def agreement(self) -> float:
        """The share of judged trials both judges call the same; NaN when none was judged."""
        return (self.both_success + self.both_failure) / self.judged if self.judged else float("nan")


def judges_agreement(trials: Sequence[TrialResult], threshold: float) -> JudgesAgreement:
    """The confusion matrix of the static ground truth against the lift over lift-mode `trials`."""
    counts = {"both_success": 0, "static_only": 0, "lift_only": 0, "both_failure": 0, "unjudged": 0}
    disagreements = []
    for trial in trials:
        if not np.isfinite(trial.p_g) or failure_reason(trial) in NOT_EXECUTED:
            counts["unjudged"] += 1
            continue
        static = bool(trial.p_g >= threshold)
        key = {(True, True): "both_success", (True, False): "static_only", (False, True): "lift_only",
               (False, False): "both_failure"}[(static, bool(trial.success))]
        counts[key] += 1
        if static != bool(trial.success):
            disagreements.append((trial.object, int(trial.trial), float(trial.p_g),
                                  "lifted" if trial.success else (trial.reason or "not lifted")))
    return JudgesAgreement(**counts, disagreements=tuple(disagreements))


def _agreement_lines(trials: Sequence[TrialResult], threshold: float) -> list[str]:
    agreement = judges_agreement(trials, threshold)
    if not agreement.judged:
        return []
    lines = ["", "## The two judges (static P_G of the executed grasp against the lift)", "",
             "| | lifted | not lifted |", "|---|---|---|",
             f"| P_G >= {threshold} | {agreement.both_success} | {agreement.static_only} |",
             f"| P_G < {threshold} | {agreement.lift_only} | {agreement.both_failure} |", "",
             f"They agree on {agreement.both_success + agreement.both_failure} of {agreement.judged} trials "
             f"({agreement.agreement:.0%}); {agreement.unjudged} closed the hand on no grasp (none selected, or the "
             "approach out of the arm's reach)."]
    if agreement.disagreements:
        lines += ["", "Split on: " + "; ".join(f"{name} #{trial} P_G {p_g:.2f} {outcome}"
                                               for name, trial, p_g, outcome in agreement.disagreements)]
    return lines


def _median_text(values: list[float], scale: float, digits: int) -> str:
    finite = [v for v in values if np.isfinite(v)]
    return f"{np.median(finite) * scale:.{digits}f}" if finite else "-"


def _value_text(value: float, scale: float, digits: int) -> str:
    return _median_text([value], scale, digits)


def _replay_text(config: EvaluationConfig) -> str:
    return ("A row's run again, with its replay: `vhgrasp run --scenario SCENARIO --object OBJECT --touches T "
            f"--scorer SCORER --scenario-text '{{station: {{object_seed: SEED}}, pipeline: {{seed: {config.seed}}}}}' "
            "--replay out/OBJECT_SEED.html` (SCENARIO: the evaluation's scenario files; OBJECT, SEED, T and SCORER "
            "the row's).")


def failure_class_lines(trials: Sequence[TrialResult], config: EvaluationConfig) -> list[str]:
    """The lift report's failure classes (`vhgrasp.evaluation.lift_failures`): a table of classes
    x scorers (x touch counts, where several), each class with the median error of its executed
    grasps, and the trials the static judge passes (P_G >= the threshold) that were not lifted."""
    from vhgrasp.evaluation.lift_failures import FAILURE_CLASSES, NOT_CLASSIFIED

    if not trials:
        return []
    cells = [(s, t) for t in config.touches for s in config.scorers]
    several = len(config.touches) > 1
    heads = [f"{s} @ {t}" if several else s for s, t in cells]
    by_class: dict[str, list[TrialResult]] = {}
    for trial in trials:
        by_class.setdefault(trial.failure_class or NOT_CLASSIFIED, []).append(trial)
    order = [c for c in FAILURE_CLASSES if c in by_class] + sorted(set(by_class) - set(FAILURE_CLASSES))
    lines = ["", "## Why lifts fail (failure class x scorer)", "",
             "| class | " + " | ".join(heads) + " | median grasp error at closing: position [mm], angle [deg] |",
             "|---|" + "---|" * (len(heads) + 1)]
    for name in order:
        chosen = by_class[name]
        counts = [sum(1 for t in chosen if t.scorer == s and t.touches == k) for s, k in cells]
        error = (f"{_median_text([t.grasp_position_error for t in chosen], 1000, 0)}, "
                 f"{_median_text([t.grasp_angle_error for t in chosen], 1, 1)}")
        lines.append(f"| {name} | " + " | ".join(str(n) for n in counts) + f" | {error} |")
    lines.append("| **trials** | " + " | ".join(str(sum(1 for t in trials if t.scorer == s and t.touches == k))
                                             for s, k in cells) + " | |")
    lines += ["", "Each run's class is the first of these that applies (`vhgrasp.evaluation.lift_failures`): lifted; "
              "run error; timeout; no grasp selected; unreachable (refused, or a joint limit on the approach or the "
              "lift); collision on approach (the wrist force stopped the hand > 1 cm short of the planned pose); "
              "object pushed before closing (> 1 cm or 10 deg since the selection); fingers closed on nothing (the "
              "object never left the table in the lift and the wrist is empty after the hold); slip during lift "
              "(carried, but < 10 cm up at the lift's end: fallen out, slid down or turned in the hand); dropped "
              "during hold; other. The grasp error: the grasp frame from the measured joints when the fingers "
              "started closing against the selected X_WG (its offset along the approach: negative short of the "
              "plan, positive past it)."]
    missed = [t for t in trials if np.isfinite(t.p_g) and t.p_g >= config.success_threshold and not t.success]
    if missed:
        lines += ["", f"## Lift failures of grasps the static judge passes (P_G >= {config.success_threshold})", "",
                  "| object | trial | seed | touches | scorer | P_G | class | what decided it | position error [mm] | "
                  "angle error [deg] | approach offset [mm] | object shift before / while closing [mm] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for t in missed:
            lines.append(f"| {t.object} | {t.trial} | {t.object_seed} | {t.touches} | {t.scorer} | {t.p_g:.2f} | "
                         f"{t.failure_class or NOT_CLASSIFIED} | {t.failure_note or failure_reason(t)} | "
                         f"{_value_text(t.grasp_position_error, 1000, 0)} | {_value_text(t.grasp_angle_error, 1, 1)} | "
                         f"{_value_text(t.approach_offset, 1000, 0)} | {_value_text(t.object_shift, 1000, 0)} / "
                         f"{_value_text(t.closing_shift, 1000, 0)} |")
        lines += ["", _replay_text(config)]
    return lines


def _mean_rate(rows: list[dict], scorer: str, touches: int) -> float:
    rates = [r["success_rate"] for r in rows if r["scorer"] == scorer and r["touches"] == touches]
    return float(np.mean(rates)) if rates else float("nan")


def _mean_cell(rows: list[dict], scorer: str, touches: int) -> str:
    """The mean over objects and the Wilson interval of all their trials (the same rate when
    every object has as many trials, as the protocol runs them)."""
    successes, trials = _pooled(rows, scorer, touches)
    if not trials:
        return "-"
    return f"**{_mean_rate(rows, scorer, touches):.1%}** {_interval_text(*wilson_interval(successes, trials))}"


def _comparison_lines(comparisons: list[dict]) -> list[str]:
    if not comparisons:
        return []
    lines = ["", f"## Paired comparisons (same object poses; difference A - B with its {CONFIDENCE:.0%} interval, "
             "McNemar's exact p)", "",
             "| A (scorer @ touches) | B | pairs | A only | B only | A - B [points] | p |",
             "|---|---|---|---|---|---|---|"]
    for c in comparisons:
        lines.append(f"| {c['scorer_a']} @ {c['touches_a']} | {c['scorer_b']} @ {c['touches_b']} | "
                     f"{c['pairs']} | {c['a_only']} | {c['b_only']} | {c['difference'] * 100:+.1f} "
                     f"[{c['ci_low'] * 100:+.1f}, {c['ci_high'] * 100:+.1f}] | {c['mcnemar_p']:.3g} |")
    return lines


def markdown_report(result: EvaluationResult, config: EvaluationConfig) -> str:
    rows = result.rows
    objects = list(dict.fromkeys(r["object"] for r in rows))
    criterion = ("the object is >= 10 cm above the table and held after the 2 s hold" if config.mode == "lift"
                 else f"ground-truth P_G >= {config.success_threshold}")
    lines = [f"# Evaluation ({config.mode}: success when {criterion})", "",
             f"{len(objects)} objects x {config.trials} trials; touches {list(config.touches)}; seed {config.seed}; "
             f"scorers {list(config.scorers)}; reachability {config.reachability} "
             f"(top {config.top_k_reachability}). Rates with their {CONFIDENCE:.0%} Wilson intervals [%].", ""]
    for touches in config.touches:
        lines += [f"## {touches} touch{'es' if touches != 1 else ''}", "",
                  "| object | " + " | ".join(config.scorers) + " |",
                  "|---|" + "---|" * len(config.scorers)]
        for name in objects:
            cells = []
            for scorer in config.scorers:
                row = next((r for r in rows if r["object"] == name and r["scorer"] == scorer
                            and r["touches"] == touches), None)
                cells.append("-" if row is None else f"{row['successes']}/{row['trials']} ({row['success_rate']:.0%}) "
                             f"{_interval_text(row['ci_low'], row['ci_high'])}")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("| **mean over objects** | " + " | ".join(_mean_cell(rows, s, touches) for s in config.scorers)
                     + " |")
        failures = {s: sum(r["trials"] - r["successes"] for r in rows if r["scorer"] == s
                           and r["touches"] == touches) for s in config.scorers}
        lines += ["", "Failures: " + ", ".join(f"{s} {n}" for s, n in failures.items()) + "."]
        if ORACLE in config.scorers:
            lines += ["", f"{ORACLE}: the survivor with the highest ground-truth P_G that the arm reaches; its rate "
                      "is the ceiling of these hypotheses for any scorer."]
        lines.append("")
    lines += ["## Success against touches (mean over objects)", "",
              "| scorer | " + " | ".join(str(t) for t in config.touches) + " |",
              "|---|" + "---|" * len(config.touches)]
    for scorer in config.scorers:
        lines.append(f"| {scorer} | " + " | ".join(_mean_cell(rows, scorer, t) for t in config.touches) + " |")
    lines += _comparison_lines(paired_comparisons(result.trials, config))
    resolution = resolution_line(rows, config)
    if resolution:
        lines += ["", resolution]
    reasons = {}
    for trial in result.trials:
        if trial.reason and not trial.success:
            # fc: "why no grasp was selected"; lift: the outcome ("not lifted: object slipped")
            key = failure_reason(trial).split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    if reasons:
        what = "Failed runs by outcome" if config.mode == "lift" else \
            "Trials without a successful selection for a pipeline reason"
        lines += ["", f"{what} (per scorer row): " + ", ".join(f"{k} x{v}" for k, v in sorted(reasons.items()))]
    if config.mode == "lift":
        lines += touch_outcome_lines(result.trials)
        lines += attempt_lines(result.trials, config)
        lines += _agreement_lines(result.trials, config.success_threshold)
        lines += failure_class_lines(result.trials, config)
    return "\n".join(lines) + "\n"


def touch_outcome_lines(trials: Sequence[TrialResult]) -> list[str]:
    """How many runs that asked for touches fed a contact to the fusion, and what the others'
    touches gave; nothing when the trials do not record it."""
    asked = [t for t in trials if t.touches > 0 and t.touch_outcome]
    if not asked:
        return []
    def fed_a_contact(trial: TrialResult) -> bool:
        parts = trial.touch_outcome.split("; ")
        return "contact" in parts and "dropped" not in parts

    fed = sum(map(fed_a_contact, asked))
    low, high = wilson_interval(fed, len(asked))
    others: dict[str, int] = {}
    for trial in asked:
        if not fed_a_contact(trial):
            others[trial.touch_outcome] = others.get(trial.touch_outcome, 0) + 1
    line = (f"Runs whose touches fed a contact to the fusion: {fed}/{len(asked)} ({fed / len(asked):.0%}) "
            f"{_interval_text(low, high)}")
    if others:
        line += "; the others: " + ", ".join(f"{k} x{v}" for k, v in sorted(others.items()))
    return ["", line + "."]


def attempt_lines(trials: Sequence[TrialResult], config: EvaluationConfig) -> list[str]:
    """Table II: per object, the runs lifted at the first attempt and within all attempts, with
    their Wilson intervals, per scorer and touch count; nothing when no run tried a second grasp
    or the trials do not record attempts."""
    most = max((t.attempts for t in trials), default=0)
    if most <= 1:
        return []
    lines = ["", f"## Attempts (Table II: lifted at the first grasp and within {most})", ""]
    for touches in config.touches:
        for scorer in config.scorers:
            runs = [t for t in trials if t.scorer == scorer and t.touches == touches]
            if not runs:
                continue
            lines += [f"{scorer}, {touches} touch{'es' if touches != 1 else ''}:", "",
                      "| object | runs | lifted at attempt 1 | lifted within " + str(most) + " | second attempts "
                      "| felt contacts kept |", "|---|---|---|---|---|---|"]
            for name in [*dict.fromkeys(t.object for t in runs), None]:
                group = [t for t in runs if name is None or t.object == name]
                first = sum(t.success and t.attempts == 1 for t in group)
                within = sum(t.success for t in group)
                cells = [f"{k}/{len(group)} ({k / len(group):.0%}) {_interval_text(*wilson_interval(k, len(group)))}"
                         for k in (first, within)]
                label = "**all**" if name is None else name
                felt = [tuple(int(n) for n in t.felt_kept.split("/")) for t in group if t.felt_kept]
                lines.append(f"| {label} | {len(group)} | {cells[0]} | {cells[1]} | "
                             f"{sum(t.attempts > 1 for t in group)} | "
                             f"{sum(k for k, _ in felt)}/{sum(n for _, n in felt)} |")
            lines.append("")
    return lines


def write_report(result: EvaluationResult, config: EvaluationConfig, out_dir: str | Path) -> dict[str, Path]:
    """results.csv, trials.csv, results.md and the two PNGs in `out_dir`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"results": out / "results.csv", "comparisons": out / "comparisons.csv", "trials": out / "trials.csv",
             "markdown": out / "results.md", "fig5": out / "fig5_success_by_object.png",
             "table1": out / "table1_success_by_touches.png"}
    atomic_write_csv(files["results"], RESULT_COLUMNS, result.rows)
    atomic_write_csv(files["comparisons"], COMPARISON_COLUMNS, paired_comparisons(result.trials, config))
    atomic_write_csv(files["trials"], TRIAL_COLUMNS, (dataclasses.asdict(t) for t in result.trials))
    atomic_write_text(files["markdown"], markdown_report(result, config))

    rows = result.rows
    objects = list(dict.fromkeys(r["object"] for r in rows))
    touches_for_bars = 1 if 1 in config.touches else config.touches[0]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(objects) + 2), 4))
    width = 0.8 / len(config.scorers)
    colours = {"dnn": "tab:blue", DNN_CHECKED: "tab:cyan", "baseline": "tab:orange", ORACLE: "tab:gray"}
    for k, scorer in enumerate(config.scorers):
        chosen = [next((r for r in rows if r["object"] == n and r["scorer"] == scorer
                        and r["touches"] == touches_for_bars), None) for n in objects]
        rates, low, high = (np.array([np.nan if r is None else r[key] for r in chosen]) * 100
                            for key in ("success_rate", "ci_low", "ci_high"))
        ax.bar(np.arange(len(objects)) + (k - (len(config.scorers) - 1) / 2) * width, rates, width,
               yerr=np.vstack([rates - low, high - rates]), capsize=1.5, error_kw={"elinewidth": 0.6},
               label=scorer.replace("dnn", "DNN"), color=colours.get(scorer))
    ax.set_xticks(np.arange(len(objects)))
    ax.set_xticklabels(objects, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"success per object ({touches_for_bars} touch{'es' if touches_for_bars != 1 else ''}, "
                 f"{config.trials} trials; {CONFIDENCE:.0%} Wilson intervals)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)  # beside the bars, not over them
    fig.tight_layout()
    atomic_save_figure(fig, files["fig5"], dpi=110)
    plt.close(fig)

    # One grid per scorer side by side (the object names label the first only), then the mean
    # over objects against touches with its intervals.
    fig, axes = plt.subplots(1, len(config.scorers) + 1, figsize=(7.5 + (0.9 + 0.6 * len(config.touches)) *
                                                                  len(config.scorers), 1.5 + 0.3 * len(objects)),
                             squeeze=False)
    for column, (ax, scorer) in enumerate(zip(axes[0], config.scorers)):
        grid = np.array([[next((r["success_rate"] for r in rows if r["object"] == n and r["scorer"] == scorer
                                and r["touches"] == t), np.nan) for t in config.touches] for n in objects] +
                        [[_mean_rate(rows, scorer, t) for t in config.touches]])
        ax.imshow(grid * 100, vmin=0, vmax=100, cmap="RdYlGn", aspect="auto")
        for (i, j), value in np.ndenumerate(grid):
            ax.text(j, i, "-" if np.isnan(value) else f"{value:.0%}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(config.touches)))
        ax.set_xticklabels(config.touches)
        ax.set_xlabel("touches")
        ax.set_yticks(range(len(objects) + 1))
        ax.set_yticklabels(objects + ["mean"] if column == 0 else [], fontsize=7)
        ax.set_title(scorer)
    ax = axes[0][-1]
    for k, scorer in enumerate(config.scorers):
        pooled = [_pooled(rows, scorer, t) for t in config.touches]
        means = np.array([_mean_rate(rows, scorer, t) for t in config.touches]) * 100
        bounds = np.array([wilson_interval(s, n) for s, n in pooled]).reshape(-1, 2) * 100
        offset = (k - (len(config.scorers) - 1) / 2) * 0.06  # the intervals side by side, not on top
        ax.errorbar(np.arange(len(config.touches)) + offset, means,
                    yerr=np.vstack([means - bounds[:, 0], bounds[:, 1] - means]), marker="o", markersize=3,
                    capsize=2, label=scorer, color=colours.get(scorer))
    ax.set_xticks(range(len(config.touches)))
    ax.set_xticklabels(config.touches)
    ax.set_xlabel("touches")
    ax.set_ylabel("mean success [%]")
    ax.set_title(f"mean over objects ({CONFIDENCE:.0%} interval)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_save_figure(fig, files["table1"], dpi=110)
    plt.close(fig)
    # The whole report replaces the partial one once it is written: an interrupt before that
    # leaves the partial trials for a resume.
    for partial in (PARTIAL_TRIALS, PARTIAL_SETTINGS):
        (out / partial).unlink(missing_ok=True)
    result.out_dir, result.files = out, files
    return files


def write_and_print_report(result: EvaluationResult, config: EvaluationConfig, out_dir: str | Path) -> dict[str, Path]:
    """`write_report`, then the tables and the files written on stdout (what `vhgrasp evaluate`
    prints at the end of a run)."""
    files = write_report(result, config, out_dir)
    print(markdown_report(result, config))
    print("wrote " + ", ".join(str(p) for p in files.values()))
    return files


def write_partial_trials(trials: Sequence[TrialResult], out_dir: Path, settings: str | None = None) -> None:
    """``trials.partial.csv`` with the trials so far: a long run can be read early, and a lift
    evaluation goes on from it (`read_partial_trials`; `write_report` removes both files).
    `settings`: the fingerprint of what made the trials (`apps.lift_evaluation.lift_settings`),
    kept beside them in ``trials.partial.settings``."""
    out = Path(out_dir)
    if settings is not None:
        atomic_write_text(out / PARTIAL_SETTINGS, settings + "\n")
    atomic_write_csv(out / PARTIAL_TRIALS, TRIAL_COLUMNS, (dataclasses.asdict(t) for t in trials))


def report_trials_file(folder: str | Path) -> Path | None:
    """The trials table of a report folder: its ``trials.csv``, else the ``trials.partial.csv`` of
    a run still going (or interrupted); None when it holds neither."""
    for name in ("trials.csv", PARTIAL_TRIALS):
        if (Path(folder) / name).is_file():
            return Path(folder) / name
    return None


def read_trials(path: str | Path) -> list[TrialResult]:
    """The rows of a trials table (``trials.csv`` or ``trials.partial.csv``) typed as
    `TrialResult`; a table without the `CLASSIFICATION_COLUMNS` gives their defaults (not
    classified). A file that is not a trials table raises ValueError naming it."""
    import csv

    path = Path(path)
    types = {f.name: f.type for f in dataclasses.fields(TrialResult)}
    parse = {"int": int, "float": float, "str": str, "bool": lambda text: text == "True"}
    trials = []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        columns = tuple(reader.fieldnames or ())
        if columns not in READABLE_TRIAL_COLUMNS:
            raise ValueError(f"{path} has columns {reader.fieldnames}, not a trials table's {list(TRIAL_COLUMNS)}")
        for line, row in enumerate(reader, start=2):
            try:
                trial = TrialResult(**{k: parse[types[k]](v) for k, v in row.items()})
                if "attempts" not in row and trial.selected_pose:
                    trial.attempts = 1
                trials.append(trial)
            except (TypeError, ValueError) as error:
                raise ValueError(f"{path} line {line}: {error}") from None
    return trials


def read_partial_trials(out_dir: Path) -> tuple[list[TrialResult], str | None]:
    """The trials of an unfinished run in `out_dir` (``trials.partial.csv``, `read_trials`) and
    the settings fingerprint written with them (None when absent); ([], None) when there is no
    partial file. A file that is not a trials table raises ValueError."""
    out = Path(out_dir)
    if not (out / PARTIAL_TRIALS).is_file():
        return [], None
    trials = read_trials(out / PARTIAL_TRIALS)
    settings_file = out / PARTIAL_SETTINGS
    return trials, settings_file.read_text().strip() if settings_file.is_file() else None
