"""scripts/learning_curve.py: the training runs' sizes and AUCs with their reports' success, paired."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

from vhgrasp.atomic import atomic_write_csv
from vhgrasp.evaluation.report import TRIAL_COLUMNS, TrialResult
from vhgrasp.learning.features import FeatureConfig
from vhgrasp.learning.scorer import GraspScorer, ScorerConfig, save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "learning_curve.py"


def _run(tmp_path: Path, name: str, samples: int, auc: float, failures: int) -> str:
    """A training folder (a tiny network's best.pt recording `samples` and `auc`) and its report:
    20 poses of one object, the first `failures` failed."""
    features = FeatureConfig(grid_size=8)
    model = GraspScorer(ScorerConfig.for_features(features, conv1=(3, 1, 2), conv2=(3, 1, 2), fusion_hidden=4,
                                                  pose_hidden=(4, 4)))
    save_checkpoint(tmp_path / name / "best.pt", model, features,
                    extra={"train_data": {"samples": samples}, "metrics": {"val_auc": auc}})
    report = tmp_path / f"fc_{name}"
    trials = [TrialResult("fc", "box", t, 7, 1, "dnn", success=t >= failures) for t in range(20)]
    trials += [dataclasses.replace(t, touches=0, success=False) for t in trials]  # another touch count
    report.mkdir()
    atomic_write_csv(report / "trials.csv", TRIAL_COLUMNS, (dataclasses.asdict(t) for t in trials))
    return f"{tmp_path / name}:{report}"


def test_the_curve_pairs_each_run_with_the_largest_and_draws_it(tmp_path):
    small = _run(tmp_path, "small", 100_000, 0.95, failures=6)
    large = _run(tmp_path, "large", 1_000_000, 0.97, failures=1)
    out = tmp_path / "curve.png"
    result = subprocess.run([sys.executable, str(SCRIPT), large, small, "--reference", f"ref={tmp_path / 'fc_small'}",
                             "--out", str(out)], capture_output=True, text=True, check=True)
    lines = result.stdout.splitlines()
    # Sorted by size; 14/20 against 19/20 on the same poses: 5 discordant pairs, all one way.
    assert lines[2].startswith("| small | 100,000 | 0.950 | 70.0% [48.1%, 85.5%] (14/20) | -25.0 [")
    assert "p 0.062" in lines[2]
    assert lines[3].startswith("| large | 1,000,000 | 0.970 | 95.0% [76.4%, 99.1%] (19/20) | - | +25.0 [")
    assert out.is_file() and out.stat().st_size > 10_000


def test_a_folder_without_a_checkpoint_is_one_line_and_exit_code_2(tmp_path):
    result = subprocess.run([sys.executable, str(SCRIPT), f"{tmp_path}:{tmp_path}"], capture_output=True, text=True)
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1 and "RUN_DIR:REPORT_DIR" in result.stderr


def test_a_reference_without_a_report_is_one_line_and_exit_code_2(tmp_path):
    run = _run(tmp_path, "small", 100_000, 0.95, failures=6)
    result = subprocess.run([sys.executable, str(SCRIPT), run, "--reference", f"ref={tmp_path / 'missing'}"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1 and "LABEL=REPORT_DIR" in result.stderr
