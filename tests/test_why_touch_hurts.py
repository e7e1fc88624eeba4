"""scripts/why_touch_hurts.py: which trials a touch hurt or helped, and the summary of their measures."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from vhgrasp.atomic import atomic_write_csv
from vhgrasp.evaluation.report import TRIAL_COLUMNS, TrialResult

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import why_touch_hurts  # noqa: E402


def test_the_trials_are_grouped_by_the_change_the_touch_made(tmp_path):
    """Three poses: the touch turns pose 0's success into a failure, pose 1's failure into a
    success, and leaves pose 2 a success; the other scorer's rows do not count."""
    rows = []
    for trial, (before, after) in enumerate([(True, False), (False, True), (True, True)]):
        for touches, success in ((0, before), (1, after)):
            rows.append(TrialResult("fc", "box", trial, 7 + trial, touches, "dnn", success=success))
            rows.append(TrialResult("fc", "box", trial, 7 + trial, touches, "baseline", success=not success))
    atomic_write_csv(tmp_path / "trials.csv", TRIAL_COLUMNS, (dataclasses.asdict(r) for r in rows))
    table = why_touch_hurts._trials(tmp_path)
    hurt, helped = why_touch_hurts.groups_of(table, "dnn", 0, 1)
    assert hurt == [("box", 0)] and helped == [("box", 1)]
    assert why_touch_hurts.groups_of(table, "baseline", 0, 1) == ([("box", 1)], [("box", 0)])


def test_the_summary_counts_a_worse_estimate_near_the_grasp_and_a_near_contact():
    records = [
        {"estimate_error_near_grasp_from": 0.001, "estimate_error_near_grasp_to": 0.002, "contact_to_grasp": 0.02,
         "view_offset_at_contact": 0.01},
        {"estimate_error_near_grasp_from": 0.002, "estimate_error_near_grasp_to": 0.002, "contact_to_grasp": 0.12,
         "view_offset_at_contact": 0.03},
        {"reason": "no hypothesis"},
    ]
    summary = why_touch_hurts.summarise(records)
    assert summary["trials"] == 3 and summary["no_new_contact"] == 1
    assert summary["estimate_worse"] == 1 and summary["contact_within_5cm"] == 1
    assert summary["estimate_worse_and_contact_near"] == 1
    assert summary["median_view_offset_at_contact_mm"] == 20.0
