"""The evaluation's report: results.csv, trials.csv, results.md and the figures of Fig. 5 and Table I.

From the trial rows of `vhgrasp.evaluate` (fc mode) or `apps.lift_evaluation` (lift mode):

* ``results.csv``: one row per object, scorer and touch count (`summarise`, RESULT_COLUMNS);
* ``trials.csv``: one row per trial, touch count and scorer (TRIAL_COLUMNS, the fields of
  `vhgrasp.evaluate.TrialResult`); ``trials.partial.csv`` the rows so far during a run
  (`write_partial_trials`; in lift mode with ``trials.partial.settings``, what made them, so
  that `vhgrasp evaluate --mode lift --resume` goes on from them), removed when the whole
  report is written;
* ``results.md``: the tables (`markdown_report`, also printed by `vhgrasp evaluate`); in lift
  mode also the two judges set against each other (`judges_agreement`: the static ground
  truth's P_G >= the threshold against lifted, per trial of an executed grasp);
* ``fig5_success_by_object.png`` (per object, like Fig. 5) and ``table1_success_by_touches.png``
  (success against touches per object and scorer, like Table I).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from vhgrasp.atomic import atomic_write_csv, atomic_write_text
from vhgrasp.scorer_names import DNN_CHECKED, ORACLE

if TYPE_CHECKING:
    from vhgrasp.evaluate import EvaluationConfig, EvaluationResult, TrialResult

RESULT_COLUMNS = ("mode", "object", "scorer", "touches", "trials", "successes", "success_rate")
TRIAL_COLUMNS = ("mode", "object", "trial", "object_seed", "touches", "scorer", "contacts", "hypotheses",
                 "after_filter", "ik_checked", "selected_planner", "selected_score", "estimate_p_g", "p_g",
                 "free_share", "success", "reason", "seconds", "selected_pose")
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
                rows.append({"mode": config.mode, "object": name, "scorer": scorer, "touches": touches,
                             "trials": len(chosen), "successes": successes,
                             "success_rate": round(successes / len(chosen), 4)})
    return rows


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


def _mean_rate(rows: list[dict], scorer: str, touches: int) -> float:
    rates = [r["success_rate"] for r in rows if r["scorer"] == scorer and r["touches"] == touches]
    return float(np.mean(rates)) if rates else float("nan")


def markdown_report(result: EvaluationResult, config: EvaluationConfig) -> str:
    rows = result.rows
    objects = list(dict.fromkeys(r["object"] for r in rows))
    criterion = ("the object is >= 10 cm above the table and held after the 2 s hold" if config.mode == "lift"
                 else f"ground-truth P_G >= {config.success_threshold}")
    lines = [f"# Evaluation ({config.mode}: success when {criterion})", "",
             f"{len(objects)} objects x {config.trials} trials; touches {list(config.touches)}; seed {config.seed}; "
             f"scorers {list(config.scorers)}; reachability {config.reachability} "
             f"(top {config.top_k_reachability}).", ""]
    for touches in config.touches:
        lines += [f"## {touches} touch{'es' if touches != 1 else ''}", "",
                  "| object | " + " | ".join(config.scorers) + " |",
                  "|---|" + "---|" * len(config.scorers)]
        for name in objects:
            cells = []
            for scorer in config.scorers:
                row = next((r for r in rows if r["object"] == name and r["scorer"] == scorer
                            and r["touches"] == touches), None)
                cells.append("-" if row is None else f"{row['successes']}/{row['trials']} ({row['success_rate']:.0%})")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("| **mean over objects** | " + " | ".join(
            f"**{_mean_rate(rows, s, touches):.0%}**" for s in config.scorers) + " |")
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
        lines.append(f"| {scorer} | " + " | ".join(f"{_mean_rate(rows, scorer, t):.0%}" for t in config.touches) + " |")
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
        lines += _agreement_lines(result.trials, config.success_threshold)
    return "\n".join(lines) + "\n"


def write_report(result: EvaluationResult, config: EvaluationConfig, out_dir: str | Path) -> dict[str, Path]:
    """results.csv, trials.csv, results.md and the two PNGs in `out_dir`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for partial in (PARTIAL_TRIALS, PARTIAL_SETTINGS):  # the whole report replaces the partial one
        (out / partial).unlink(missing_ok=True)
    files = {"results": out / "results.csv", "trials": out / "trials.csv", "markdown": out / "results.md",
             "fig5": out / "fig5_success_by_object.png", "table1": out / "table1_success_by_touches.png"}
    atomic_write_csv(files["results"], RESULT_COLUMNS, result.rows)
    atomic_write_csv(files["trials"], TRIAL_COLUMNS, (dataclasses.asdict(t) for t in result.trials))
    files["markdown"].write_text(markdown_report(result, config))

    rows = result.rows
    objects = list(dict.fromkeys(r["object"] for r in rows))
    touches_for_bars = 1 if 1 in config.touches else config.touches[0]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(objects) + 2), 4))
    width = 0.8 / len(config.scorers)
    colours = {"dnn": "tab:blue", DNN_CHECKED: "tab:cyan", "baseline": "tab:orange", ORACLE: "tab:gray"}
    for k, scorer in enumerate(config.scorers):
        rates = [next((r["success_rate"] for r in rows if r["object"] == n and r["scorer"] == scorer
                       and r["touches"] == touches_for_bars), np.nan) for n in objects]
        ax.bar(np.arange(len(objects)) + (k - (len(config.scorers) - 1) / 2) * width, np.array(rates) * 100, width,
               label=scorer.replace("dnn", "DNN"), color=colours.get(scorer))
    ax.set_xticks(np.arange(len(objects)))
    ax.set_xticklabels(objects, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"success per object ({touches_for_bars} touch{'es' if touches_for_bars != 1 else ''}, "
                 f"{config.trials} trials)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)  # beside the bars, not over them
    fig.tight_layout()
    fig.savefig(files["fig5"], dpi=110)
    plt.close(fig)

    # One grid per scorer side by side; the object names label the first only.
    fig, axes = plt.subplots(1, len(config.scorers), figsize=(3.5 + (0.9 + 0.6 * len(config.touches)) *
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
    fig.tight_layout()
    fig.savefig(files["table1"], dpi=110)
    plt.close(fig)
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


def read_partial_trials(out_dir: Path) -> tuple[list[TrialResult], str | None]:
    """The trials of an unfinished run in `out_dir` (``trials.partial.csv``, typed as
    `TrialResult`) and the settings fingerprint written with them (None when absent); ([], None)
    when there is no partial file. A file that is not a trials table raises ValueError."""
    import csv

    from vhgrasp.evaluate import TrialResult

    out = Path(out_dir)
    if not (out / PARTIAL_TRIALS).is_file():
        return [], None
    types = {f.name: f.type for f in dataclasses.fields(TrialResult)}
    parse = {"int": int, "float": float, "str": str, "bool": lambda text: text == "True"}
    trials = []
    with open(out / PARTIAL_TRIALS, newline="") as handle:
        reader = csv.DictReader(handle)
        if tuple(reader.fieldnames or ()) != TRIAL_COLUMNS:
            raise ValueError(f"{out / PARTIAL_TRIALS} has columns {reader.fieldnames}, not a trials table's "
                             f"{list(TRIAL_COLUMNS)}")
        for line, row in enumerate(reader, start=2):
            try:
                trials.append(TrialResult(**{k: parse[types[k]](v) for k, v in row.items()}))
            except (TypeError, ValueError) as error:
                raise ValueError(f"{out / PARTIAL_TRIALS} line {line}: {error}") from None
    settings_file = out / PARTIAL_SETTINGS
    return trials, settings_file.read_text().strip() if settings_file.is_file() else None
