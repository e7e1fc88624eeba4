"""Two evaluation runs on the same object poses, paired: which changed what.

    .venv/bin/python scripts/compare_runs.py A=out/run_a B=out/run_b [--touches 1] [--scorers dnn,baseline]

Each run is a report folder of `vhgrasp evaluate` (its `trials.csv`, or the `trials.partial.csv`
of one still running) made with the same seed and objects, so that trial i of an object is the
same object pose in both (`vhgrasp.evaluation.evaluate.object_seed`): e.g. the touch rules
side by side (`--touch-rule`), the network candidates, depth noise against perfect depth. Per
scorer and touch count found in both: the two success rates with their Wilson intervals and
the paired difference A - B with Newcombe's interval and McNemar's exact p
(`vhgrasp.evaluation.statistics.paired_comparison`), over the (object, trial) pairs both have.
With `--b-touches K` B's cells at K touches are paired with A's at every count: a touch rule's
one touch against the 0-touch cells of another rule's run, which are the same view for every
rule (`--touches 1 --b-touches 0`). With `--first-attempt` (lift runs) a trial counts as a success
only where the first grasp lifted (`TrialResult.attempts` 1), not a later attempt: a controller
setting set against another on what it does first. With `--without OBJECTS` those objects'
trials are left out of both (the figures without an object the station cannot take). Prints a
markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run_trials(folder: Path):
    from vhgrasp.evaluation.report import PARTIAL_TRIALS, read_trials, report_trials_file

    table = report_trials_file(folder)
    if table is not None:
        return read_trials(table)
    raise SystemExit(f"{folder} holds no trials.csv (nor {PARTIAL_TRIALS}): give the report folder of a run")


def comparison_rows(a, b, touches=None, scorers=None, b_touches=None, first_attempt: bool = False,
                    without=frozenset()) -> list[dict]:
    """The rows of the table: per (scorer, touch count) both runs have; with `b_touches`, A's
    cells at each count against B's at `b_touches`; with `first_attempt`, lifted by the first
    grasp; the trials of the objects in `without` left out."""
    from vhgrasp.evaluation.statistics import paired_comparison, wilson_interval

    def outcomes(trials):
        return {(t.scorer, int(t.touches), t.object, int(t.trial)):
                bool(t.success) and (not first_attempt or int(t.attempts) == 1) for t in trials
                if t.object not in without}

    in_a, in_b = outcomes(a), outcomes(b)
    if b_touches is not None:
        counts_a = {key[1] for key in in_a}
        in_b = {(scorer, count, obj, trial): ok for (scorer, k, obj, trial), ok in in_b.items()
                if k == b_touches for count in counts_a}
    cells = sorted({key[:2] for key in in_a} & {key[:2] for key in in_b}, key=lambda cell: (cell[1], cell[0]))
    rows = []
    for scorer, count in cells:
        if (touches is not None and count not in touches) or (scorers is not None and scorer not in scorers):
            continue
        keys = sorted(k for k in in_a if k[:2] == (scorer, count) and k in in_b)
        result = paired_comparison([in_a[k] for k in keys], [in_b[k] for k in keys])
        rows.append(dict(scorer=scorer, touches=count, pairs=result.pairs,
                         rate_a=result.rate_a, interval_a=wilson_interval(result.both + result.only_a, result.pairs),
                         rate_b=result.rate_b, interval_b=wilson_interval(result.both + result.only_b, result.pairs),
                         only_a=result.only_a, only_b=result.only_b, difference=result.difference,
                         low=result.low, high=result.high, p=result.p_value))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs=2, metavar="NAME=FOLDER")
    parser.add_argument("--touches", default=None, help="comma-separated touch counts (default: all both have)")
    parser.add_argument("--scorers", default=None, help="comma-separated scorers (default: all both have)")
    parser.add_argument("--b-touches", type=int, default=None,
                        help="pair B's cells at this touch count with A's at each of its counts")
    parser.add_argument("--first-attempt", action="store_true",
                        help="lift runs: a success is a lift by the first grasp (default: by any attempt)")
    parser.add_argument("--without", default="", help="comma-separated objects whose trials are left out")
    args = parser.parse_args(argv)
    (name_a, folder_a), (name_b, folder_b) = (run.split("=", 1) if "=" in run else (Path(run).name, run)
                                              for run in args.runs)
    rows = comparison_rows(run_trials(Path(folder_a)), run_trials(Path(folder_b)),
                           touches=None if args.touches is None else {int(t) for t in args.touches.split(",")},
                           scorers=None if args.scorers is None else set(args.scorers.split(",")),
                           b_touches=args.b_touches, first_attempt=args.first_attempt,
                           without=frozenset(filter(None, args.without.split(","))))
    if not rows:
        print("the two runs share no (scorer, touch count) with common trials")
        return 1
    if args.b_touches is not None:
        name_b = f"{name_b} @ {args.b_touches}"
    print(f"| scorer | touches | pairs | {name_a} | {name_b} | {name_a} only | {name_b} only | "
          f"{name_a} - {name_b} [points] | p |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scorer']} | {r['touches']} | {r['pairs']} | {r['rate_a']:.1%} [{r['interval_a'][0]:.0%}, "
              f"{r['interval_a'][1]:.0%}] | {r['rate_b']:.1%} [{r['interval_b'][0]:.0%}, {r['interval_b'][1]:.0%}] "
              f"| {r['only_a']} | {r['only_b']} | {100 * r['difference']:+.1f} [{100 * r['low']:+.1f}, "
              f"{100 * r['high']:+.1f}] | {r['p']:.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
