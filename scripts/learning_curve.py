"""A scorer's learning curve: validation AUC and force-closure success against the training set's size.

    .venv/bin/python scripts/learning_curve.py RUN_DIR:REPORT_DIR ... [--reference LABEL=REPORT_DIR] \\
        [--touches 1] [--scorer dnn] [--out models/scorer/learning_curve_samples.png]

Each RUN_DIR is a `vhgrasp train` folder (its `best.pt` records the training set it saw:
`train_data.samples`, and its best epoch's validation AUC); each REPORT_DIR the `vhgrasp evaluate`
report of that checkpoint (`--checkpoint RUN_DIR/best.pt`), all on the same observations (e.g.
`scripts/paper_scale_training.sh`'s runs on the study's cache). Per run: the samples, the
validation AUC, the success rate over all objects with its 95% Wilson interval and, against the
largest run, the paired difference on the same (object, trial) pairs (Newcombe's interval,
McNemar's exact p); `--reference` (e.g. the shipped network's report) is drawn as a band and
compared the same way. Prints a markdown table and writes the PNG.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def report_outcomes(folder: Path, scorer: str, touches: int) -> dict:
    from vhgrasp.evaluation.report import outcomes_by_pose, read_trials, report_trials_file

    return outcomes_by_pose(read_trials(report_trials_file(folder)), scorer, touches)


def run_summary(run: Path) -> tuple[int, float]:
    """(training samples, validation AUC) of a training folder's best checkpoint."""
    from vhgrasp.learning.scorer import load_checkpoint

    _, _, meta = load_checkpoint(run / "best.pt", map_location="cpu")
    extra = meta["extra"]
    return int(extra["train_data"]["samples"]), float(extra["metrics"]["val_auc"])


def compared(a: dict, b: dict) -> str:
    from vhgrasp.evaluation.statistics import paired_comparison

    keys = [k for k in a if k in b]
    if not keys:
        return "-"
    c = paired_comparison([a[k] for k in keys], [b[k] for k in keys])
    return f"{c.difference * 100:+.1f} [{c.low * 100:+.1f}, {c.high * 100:+.1f}], p {c.p_value:.2g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR:REPORT_DIR")
    parser.add_argument("--reference", default=None, metavar="LABEL=REPORT_DIR")
    parser.add_argument("--touches", type=int, default=1)
    parser.add_argument("--scorer", default="dnn")
    parser.add_argument("--out", type=Path, default=ROOT / "models" / "scorer" / "learning_curve_samples.png")
    args = parser.parse_args(argv)

    from vhgrasp.evaluation.report import report_trials_file
    from vhgrasp.evaluation.statistics import wilson_interval

    points = []
    for item in args.runs:
        run, _, report = item.partition(":")
        run, report = Path(run), Path(report)
        if not (run / "best.pt").is_file() or report_trials_file(report) is None:
            print(f"learning_curve: {item!r} is not RUN_DIR:REPORT_DIR (a training folder with best.pt and its "
                  "evaluation report); give e.g. out/paper_scale/grid24_520:out/paper_scale/fc_grid24_520",
                  file=sys.stderr)
            return 2
        samples, auc = run_summary(run)
        outcomes = report_outcomes(report, args.scorer, args.touches)
        if not outcomes:
            print(f"learning_curve: {report} has no {args.scorer} trials at {args.touches} touches", file=sys.stderr)
            return 2
        points.append((samples, auc, outcomes, run.name))
    points.sort(key=lambda p: p[0])
    reference = None
    if args.reference:
        label, _, folder = args.reference.partition("=")
        if not label or report_trials_file(Path(folder)) is None:
            print(f"learning_curve: --reference {args.reference!r} is not LABEL=REPORT_DIR with a trials table; "
                  "give e.g. shipped=out/paper_scale/fc_shipped", file=sys.stderr)
            return 2
        reference = (label, report_outcomes(Path(folder), args.scorer, args.touches))

    largest = points[-1][2]
    lines = ["| run | training samples | validation AUC | fc success | - largest [points], paired |"
             + (f" - {reference[0]} [points], paired |" if reference else ""), "|---|---|---|---|---|"
             + ("---|" if reference else "")]
    rates = []
    for samples, auc, outcomes, name in points:
        wins, n = sum(outcomes.values()), len(outcomes)
        low, high = wilson_interval(wins, n)
        rates.append((wins / n, low, high))
        line = (f"| {name} | {samples:,} | {auc:.3f} | {wins / n:.1%} [{low:.1%}, {high:.1%}] ({wins}/{n}) | "
                f"{compared(outcomes, largest) if outcomes is not largest else '-'} |")
        if reference:
            line += f" {compared(outcomes, reference[1])} |"
        lines.append(line)
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [p[0] for p in points]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    rate = [r[0] * 100 for r in rates]
    errors = [[(r[0] - r[1]) * 100 for r in rates], [(r[2] - r[0]) * 100 for r in rates]]
    left.errorbar(x, rate, yerr=errors, marker="o", capsize=4, label=f"{args.scorer}, {args.touches} touch")
    if reference:
        values = list(reference[1].values())
        ref_low, ref_high = wilson_interval(sum(values), len(values))
        left.axhspan(ref_low * 100, ref_high * 100, color="grey", alpha=0.2)
        left.axhline(sum(values) / len(values) * 100, color="grey", label=reference[0])
    left.set(xscale="log", xlabel="training samples", ylabel="force-closure success [%] (95% interval)",
             title="selection on the same observations")
    left.legend()
    right.plot(x, [p[1] for p in points], marker="o")
    right.set(xscale="log", xlabel="training samples", ylabel="validation AUC (best epoch)", title="validation")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
