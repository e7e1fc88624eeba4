"""scripts/headline_table.py: the README's headline table read back from a report's trials."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

from vhgrasp.evaluation.report import TRIAL_COLUMNS, TrialResult
from vhgrasp.atomic import atomic_write_csv

ROOT = Path(__file__).resolve().parents[1]


def test_the_headline_row_pools_the_trials_and_pairs_the_scorers(tmp_path):
    """Two objects x 10 poses at 1 touch: the network fails the box's first 2, the baseline the
    box's first 6 and every ball: 18/20 against 4/20, 14 discordant pairs one way; without the
    ball 8/10 against 4/10."""
    trials = [TrialResult("fc", name, t, 7, 1, scorer,
                          success=not ((scorer == "dnn+check" and name == "box" and t < 2)
                                       or (scorer == "baseline" and (name == "ball" or t < 6))))
              for name in ("box", "ball") for t in range(10) for scorer in ("dnn+check", "baseline")]
    trials += [dataclasses.replace(t, touches=0, success=False) for t in trials]  # another touch count
    atomic_write_csv(tmp_path / "trials.csv", TRIAL_COLUMNS, (dataclasses.asdict(t) for t in trials))
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "headline_table.py"), f"set={tmp_path}",
                             "--without", "ball"], capture_output=True, text=True, check=True)
    lines = result.stdout.splitlines()
    assert len(lines) == 4
    assert lines[2].startswith("| set | 2 x 10 | - | 90.0% [69.9%, 97.2%] | 20.0% [8.1%, 41.6%] | - | +70.0 [")
    assert "p 0.00012" in lines[2]  # McNemar: 14 of 14 discordant one way
    assert lines[3].startswith("| set without ball | 1 x 10 | - | 80.0% [49.0%, 94.3%] | 40.0% [16.8%, 68.7%] |")


def test_a_folder_without_trials_is_one_line_and_exit_code_2(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "headline_table.py"), f"set={tmp_path}"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1 and "LABEL=REPORT_DIR" in result.stderr
