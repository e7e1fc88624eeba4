"""scripts/compare_runs.py: two runs paired on their common object poses."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

from compare_runs import comparison_rows, main  # noqa: E402

from vhgrasp.evaluation.report import TrialResult, write_partial_trials  # noqa: E402


def trials(outcomes, touches=1):
    return [TrialResult("fc", "can", trial, trial, touches, "dnn", success=ok) for trial, ok in enumerate(outcomes)]


def test_runs_are_paired_on_the_trials_both_have(tmp_path, capsys):
    a = trials([True, True, True, False, True])
    b = trials([True, False, False, False])  # one trial fewer: 4 pairs
    (row,) = comparison_rows(a, b)
    assert (row["pairs"], row["only_a"], row["only_b"]) == (4, 2, 0)
    assert row["rate_a"] == pytest.approx(0.75) and row["rate_b"] == pytest.approx(0.25)
    assert row["difference"] == pytest.approx(0.5) and row["low"] < 0.5 < row["high"] and row["p"] == pytest.approx(0.5)
    assert comparison_rows(a, trials([True], touches=0)) == []
    assert comparison_rows(a, b, touches={0}) == []
    for name, run in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        write_partial_trials(run, tmp_path / name)
    assert main([f"rule={tmp_path / 'a'}", f"paper={tmp_path / 'b'}"]) == 0
    assert "| dnn | 1 | 4 | 75.0%" in capsys.readouterr().out


def test_b_touches_pairs_a_touch_count_with_the_other_runs_zero_touch_cells():
    a = trials([True, True, False, True], touches=1)
    b = trials([True, False, False, False], touches=0) + trials([False, False, False, False], touches=1)
    (row,) = comparison_rows(a, b, b_touches=0)
    assert (row["touches"], row["pairs"], row["only_a"], row["only_b"]) == (1, 4, 2, 0)
    assert row["rate_b"] == pytest.approx(0.25)
    (same_count,) = comparison_rows(a, b)
    assert same_count["rate_b"] == 0.0  # without it, B's own 1-touch cells


def test_first_attempt_counts_only_the_lifts_of_the_first_grasp():
    def lift(attempts):  # (success, attempts) per trial
        return [TrialResult("lift", "can", trial, trial, 1, "dnn+check", success=ok, attempts=n)
                for trial, (ok, n) in enumerate(attempts)]

    a = lift([(True, 1), (True, 2), (False, 2), (True, 1)])
    b = lift([(True, 1), (True, 1), (True, 2), (True, 1)])
    (within,) = comparison_rows(a, b)
    assert (within["rate_a"], within["rate_b"], within["only_a"], within["only_b"]) == (0.75, 1.0, 0, 1)
    (first,) = comparison_rows(a, b, first_attempt=True)
    assert (first["rate_a"], first["rate_b"], first["only_a"], first["only_b"]) == (0.5, 0.75, 0, 1)


def test_without_leaves_the_named_objects_out_of_both_runs():
    def of(name, outcomes):
        return [TrialResult("fc", name, trial, trial, 1, "dnn", success=ok) for trial, ok in enumerate(outcomes)]

    a, b = of("can", [True, True]) + of("box", [False, False]), of("can", [True, False]) + of("box", [True, True])
    (both,) = comparison_rows(a, b)
    assert (both["pairs"], both["only_a"], both["only_b"]) == (4, 1, 2)
    (cans,) = comparison_rows(a, b, without={"box"})
    assert (cans["pairs"], cans["rate_a"], cans["rate_b"]) == (2, 1.0, 0.5)
