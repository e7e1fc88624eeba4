"""The README's headline table from evaluation reports: each rate with its interval, and the
network against the baseline as a paired difference.

    .venv/bin/python scripts/headline_table.py "LABEL=REPORT_DIR" ... [--touches 1] [--without OBJECT,...]

Each REPORT_DIR is a `vhgrasp evaluate` folder; its ``trials.csv`` (or, for a run still going,
``trials.partial.csv``) is read back (`evaluation_report.read_trials`). LABEL names the row;
`--without` adds, under each report that has them, a row without those objects (the figures
"with and without" an object the station cannot take). Per row, at one touch count (`--touches`, default 1) over the
row's objects: the trials per scorer, each scorer's success rate with its 95% Wilson interval,
and DNN + estimate check minus the baseline on the same observations with Newcombe's paired
interval and McNemar's exact p (`vhgrasp.evaluation.statistics`). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCORERS = ("dnn", "dnn+check", "baseline", "oracle")
TITLES = {"dnn": "DNN", "dnn+check": "DNN + estimate check", "baseline": "baseline", "oracle": "oracle"}


def report_trials(folder: Path):
    from vhgrasp.evaluation.report import read_trials, report_trials_file

    return read_trials(report_trials_file(folder))


def headline_row(label: str, trials, touches: int) -> str:
    from vhgrasp.evaluation.report import outcomes_by_pose
    from vhgrasp.evaluation.statistics import paired_comparison, wilson_interval

    chosen = [t for t in trials if t.touches == touches]
    outcomes = {s: outcomes_by_pose(chosen, s, touches) for s in SCORERS}
    cells = []
    for scorer in SCORERS:
        values = list(outcomes[scorer].values())
        if not values:
            cells.append("-")
            continue
        low, high = wilson_interval(sum(values), len(values))
        cells.append(f"{sum(values) / len(values):.1%} [{low:.1%}, {high:.1%}]")
    pairs = [k for k in outcomes["dnn+check"] if k in outcomes["baseline"]]
    difference = "-"
    if pairs:
        c = paired_comparison([outcomes["dnn+check"][k] for k in pairs], [outcomes["baseline"][k] for k in pairs])
        difference = f"{c.difference * 100:+.1f} [{c.low * 100:+.1f}, {c.high * 100:+.1f}], p {c.p_value:.2g}"
    count = max(len(v) for v in outcomes.values())
    objects = len({t.object for t in chosen})
    return f"| {label} | {objects} x {count // max(1, objects)} | " + " | ".join(cells) + f" | {difference} |"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", metavar="LABEL=REPORT_DIR")
    parser.add_argument("--touches", type=int, default=1)
    parser.add_argument("--without", default="", help="comma-separated objects for a second row per report")
    args = parser.parse_args()
    from vhgrasp.evaluation.report import report_trials_file

    lines = ["| evaluation | objects x poses | " + " | ".join(TITLES[s] for s in SCORERS) +
             " | DNN + check - baseline [points], paired |", "|---|---|" + "---|" * (len(SCORERS) + 1)]
    for item in args.reports:
        label, _, folder = item.partition("=")
        folder = Path(folder)
        if not label or report_trials_file(folder) is None:
            print(f"headline_table: {item!r} is not LABEL=REPORT_DIR with a trials.csv; give e.g. "
                  "'paper kinds=out/table1_paper_kinds'", file=sys.stderr)
            return 2
        trials = report_trials(folder)
        lines.append(headline_row(label, trials, args.touches))
        dropped = {name for name in args.without.split(",") if name} & {t.object for t in trials}
        if dropped:
            lines.append(headline_row(f"{label} without {', '.join(sorted(dropped))}",
                                      [t for t in trials if t.object not in dropped], args.touches))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
