"""Why a lift failed: the failure classes on synthetic controller reports, the trials table's
classification columns (and tables without them), and the lift report's classes x scorers."""

import csv
import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from vhgrasp.evaluation import lift_failures as lf
from vhgrasp.evaluation.evaluate import EvaluationConfig
from vhgrasp.evaluation.lift_failures import LiftEvidence, classify_lift, grasp_error
from vhgrasp.evaluation.report import (
    CLOSED_LOOP_COLUMNS, CLASSIFICATION_COLUMNS, HOLD_COLUMNS, TRIAL_COLUMNS, TrialResult, markdown_report,
    read_partial_trials, read_trials, summarise, write_partial_trials, write_report,
)
from vhgrasp.robot.motion import Phase

WEIGHT = 2.5  # N: a soup can in the hand


def pose(xyz=(0.6, 0.0, 0.1), yaw_deg: float = 0.0) -> np.ndarray:
    """A top-down grasp frame (z = approach, downwards) at `xyz`, turned by `yaw_deg` about z."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    X = np.eye(4)
    X[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = xyz
    return X


X_WG = pose()
X_WO = pose((0.6, 0.0, 0.06))


def moved(X: np.ndarray, by=(0.0, 0.0, 0.0), yaw_deg: float = 0.0) -> np.ndarray:
    out = pose(X[:3, 3] + np.asarray(by), yaw_deg)
    out[:3, :3] = X[:3, :3] @ pose(yaw_deg=yaw_deg)[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    return out


def grasp_report(stop: str = "force", lifted=True, lift: str = "carried", hold: str = "held", closed_at=X_WG,
                 object_at_close=X_WO, object_after_lift=0.15, **changes) -> LiftEvidence:
    """A synthetic controller report of one grasp (the phase log a real controller writes, its
    load check) with the true object's poses. stop: how the approach ended ("force",
    "distance"); lift: "carried" (the object off the table with the hand), "empty" (it never
    rose), "stuck" (a joint limit on the way up); hold: "held" or "lost" (the load check fails)."""
    events = [(1.0, Phase.MOVE, ""), (4.0, Phase.APPROACH, "")]
    events.append((8.0, Phase.APPROACH, "force detected: closing" if stop == "force" else
                   "approach distance used up without contact"))
    events += [(8.0, Phase.CLOSE, ""), (9.2, Phase.LIFT, "")]
    failure, held, carried, after_lift = None, None, min(object_after_lift, 0.15), object_after_lift
    if lift == "empty":
        carried = after_lift = 0.002
    if lift == "stuck":
        failure, after_lift = "unreachable", None
        events.append((9.5, Phase.FAILED, "unreachable"))
    else:
        events.append((10.7, Phase.HOLD, ""))
        held = WEIGHT if hold == "held" and lift == "carried" else 0.01
        failure = None if held > 0.1 else "object slipped"
        events.append((12.7, Phase.DONE, "") if failure is None else (12.7, Phase.FAILED, failure))
    evidence = LiftEvidence(
        lifted=lifted, failure="" if failure is None else failure, X_WG=X_WG, events=tuple(events),
        controller_failure=failure, force_stop=stop == "force", X_WG_at_close=closed_at, held_load=held,
        X_WO_at_selection=X_WO, X_WO_at_close=object_at_close, X_WO_at_lift=object_at_close, carried_rise=carried,
        rise_after_lift=after_lift, rise_at_end=object_after_lift if lifted else 0.0)
    return dataclasses.replace(evidence, **changes)


def test_the_executed_grasp_error_is_its_offset_and_turn_against_the_plan():
    executed = moved(X_WG, by=(0.003, -0.004, 0.012), yaw_deg=20.0)  # 12 mm higher: short of a downward approach
    position, angle, along = grasp_error(X_WG, executed)
    assert position == pytest.approx(0.013) and angle == pytest.approx(20.0)
    assert along == pytest.approx(-0.012)


def test_a_lifted_run_is_lifted_with_its_grasp_error():
    classified = classify_lift(grasp_report(closed_at=moved(X_WG, by=(0.0, 0.0, -0.005))))
    assert classified.failure_class == lf.LIFTED
    assert classified.position_error == pytest.approx(0.005) and classified.approach_offset == pytest.approx(0.005)
    assert classified.object_shift == pytest.approx(0.0) and classified.closing_shift == pytest.approx(0.0)


@pytest.mark.parametrize("failure, expected", [
    ("no object found on the table (nothing above the table)", lf.NO_GRASP),
    ("no grasp hypothesis survived the filter", lf.NO_GRASP),
    ("none of the 20 best grasps can be executed by the arm", lf.NO_GRASP),
    ("timeout after 90 s of simulated time", lf.TIMEOUT),
])
def test_runs_that_never_handed_a_grasp_to_the_controller(failure, expected):
    classified = classify_lift(LiftEvidence(lifted=False, failure=failure))
    assert classified.failure_class == expected and failure in classified.notes
    assert np.isnan(classified.position_error)


def test_a_run_that_raised_is_a_run_error():
    assert classify_lift(LiftEvidence(lifted=False, failure="ObjectError: too large", run_error=True)
                         ).failure_class == lf.RUN_ERROR


def test_a_timeout_during_the_hold_is_a_timeout():
    evidence = grasp_report(lifted=False, failure="timeout after 90 s of simulated time", controller_failure=None)
    assert classify_lift(evidence).failure_class == lf.TIMEOUT


def test_a_grasp_the_controller_refuses_or_cannot_finish_is_unreachable():
    refused = LiftEvidence(lifted=False, failure="unreachable", X_WG=X_WG, controller_failure="unreachable",
                           events=((1.0, int(Phase.FAILED), "unreachable"),), X_WO_at_selection=X_WO)
    classified = classify_lift(refused)
    assert classified.failure_class == lf.UNREACHABLE and classified.notes == ("before closing",)
    stuck = classify_lift(grasp_report(lifted=False, lift="stuck", carried_rise=None))
    assert stuck.failure_class == lf.UNREACHABLE and stuck.notes == ("during the lift",)


def test_an_approach_stopped_short_of_the_plan_is_a_collision():
    short = moved(X_WG, by=(0.0, 0.0, 0.025))  # 2.5 cm above the planned pose on a downward approach
    classified = classify_lift(grasp_report(lifted=False, lift="empty", closed_at=short))
    assert classified.failure_class == lf.COLLISION and "2.5 cm short" in classified.notes[0]
    assert classified.approach_offset == pytest.approx(-0.025)
    # Within the tolerance the planned contact is the one met: the hand then closed on nothing.
    close = moved(X_WG, by=(0.0, 0.0, 0.006))
    assert classify_lift(grasp_report(lifted=False, lift="empty", closed_at=close)).failure_class == \
        lf.CLOSED_ON_NOTHING
    # Past the plan (the extra travel) is never short; nor is a stop on the used-up distance.
    assert classify_lift(grasp_report(lifted=False, lift="empty", stop="distance", closed_at=short)).failure_class \
        != lf.COLLISION


def test_an_object_moved_before_the_fingers_closed_was_pushed():
    for object_at_close in (moved(X_WO, by=(0.02, 0.0, 0.0)), moved(X_WO, yaw_deg=25.0)):
        classified = classify_lift(grasp_report(lifted=False, lift="empty", object_at_close=object_at_close))
        assert classified.failure_class == lf.PUSHED
    assert classified.object_shift == pytest.approx(0.0)  # turned in place
    # Knocked away by the arm's move to the pregrasp (a ball rolled 40 cm), not by the approach.
    rolled = moved(X_WO, by=(0.39, 0.02, 0.0))
    knocked = classify_lift(grasp_report(lifted=False, lift="empty", object_at_close=rolled,
                                         X_WO_at_approach=rolled))
    assert knocked.failure_class == lf.PUSHED and knocked.object_shift == pytest.approx(0.3905, abs=1e-4)
    assert knocked.notes == ("the object moved 39.1 cm and turned 0 deg before closing, 39.1 cm of it before the "
                             "approach (the arm on its way to the pregrasp)",)
    nudged = classify_lift(grasp_report(lifted=False, lift="empty", object_at_close=moved(X_WO, by=(0.005, 0, 0))))
    assert nudged.failure_class == lf.CLOSED_ON_NOTHING and nudged.object_shift == pytest.approx(0.005)


def test_a_hand_that_lifted_without_the_object_closed_on_nothing():
    classified = classify_lift(grasp_report(lifted=False, lift="empty"))
    assert classified.failure_class == lf.CLOSED_ON_NOTHING
    assert classified.notes == ("the object rose 2 mm in the lift; held load 0.01 N after the hold",)


def test_an_object_carried_off_the_table_and_low_after_the_lift_slipped_during_it():
    fallen = classify_lift(grasp_report(lifted=False, hold="lost", object_after_lift=0.02))  # up 2 cm, then out
    assert fallen.failure_class == lf.SLIP and "2.0 cm up at the lift's end" in fallen.notes[0]
    # Still in the hand (the load check passes), but slid down in it: 6 cm up instead of 15.
    low = classify_lift(grasp_report(lifted=False, object_after_lift=0.06))
    assert low.failure_class == lf.SLIP and "6.0 cm up" in low.notes[0]


def test_an_object_held_but_turned_on_an_edge_that_stayed_on_the_table_slipped():
    """A cereal box held near one end: the wrist carries most of its weight after the hold, its
    middle rose 8 cm, but its far edge never left the table."""
    classified = classify_lift(grasp_report(lifted=False, object_after_lift=0.08, carried_rise=0.0004,
                                            held_load=6.06))
    assert classified.failure_class == lf.SLIP
    assert classified.notes == ("the object 8.0 cm up at the lift's end, its lowest point 0 mm: turned in the hand "
                                "on an edge; held load 6.06 N after the hold",)


def test_an_object_up_after_the_lift_but_not_after_the_hold_was_dropped():
    classified = classify_lift(grasp_report(lifted=False, hold="lost"))
    assert classified.failure_class == lf.DROPPED and "held load 0.01 N" in classified.notes[0]


def test_the_cause_on_the_approach_names_the_trial_before_its_symptom():
    """A hand that stopped short on a pushed object and then closed on nothing: the stop."""
    evidence = grasp_report(lifted=False, lift="empty", closed_at=moved(X_WG, by=(0.0, 0.0, 0.03)),
                            object_at_close=moved(X_WO, by=(0.03, 0.0, 0.0)))
    assert classify_lift(evidence).failure_class == lf.COLLISION
    assert classify_lift(dataclasses.replace(evidence, force_stop=False)).failure_class == lf.PUSHED


def lift_trials() -> list[TrialResult]:
    rows = [("dnn", 0.95, True, lf.LIFTED), ("dnn", 0.90, False, lf.SLIP), ("dnn", 0.40, False, lf.COLLISION),
            ("baseline", float("nan"), False, lf.NO_GRASP), ("baseline", 0.85, False, lf.CLOSED_ON_NOTHING),
            ("baseline", 0.97, True, lf.LIFTED)]
    return [TrialResult("lift", "can", k if s == "dnn" else k - 3, 11 + k, 1, s, p_g=p, success=lifted,
                        reason="lifted" if lifted else "not lifted: object slipped", failure_class=c,
                        failure_note="" if lifted else f"why {k}", grasp_position_error=0.004 * k,
                        grasp_angle_error=2.0 * k, approach_offset=-0.001 * k, object_shift=0.002,
                        closing_shift=0.003) for k, (s, p, lifted, c) in enumerate(rows)]


def test_the_lift_report_counts_classes_by_scorer_and_lists_the_static_judges_misses(tmp_path):
    config = EvaluationConfig(mode="lift", touches=(1,), trials=3, scorers=("dnn", "baseline"))
    trials = lift_trials()
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    report = markdown_report(result, config)
    assert "| class | dnn | baseline | median grasp error at closing: position [mm], angle [deg] |" in report
    assert "| lifted | 1 | 1 | 10, 5.0 |" in report  # trials 0 and 5: 0 and 20 mm, 0 and 10 deg
    assert "| slip during lift | 1 | 0 |" in report and "| fingers closed on nothing | 0 | 1 |" in report
    assert "| **trials** | 3 | 3 | |" in report
    assert report.index("| lifted |") < report.index("| no grasp selected |") < report.index("| collision on")
    # The static judge's passes that failed: the slip (P_G 0.90) and the empty hand (0.85), not the
    # collision of a grasp it fails (0.40) nor a lifted one.
    misses = report.split("static judge passes (P_G >= 0.8)")[1]
    assert "| can | 1 | 12 | 1 | dnn | 0.90 | slip during lift | why 1 | 4 | 2.0 | -1 | 2 / 3 |" in misses
    assert "| can | 1 | 15 | 1 | baseline | 0.85 | fingers closed on nothing | why 4 |" in misses
    assert "collision" not in misses.split("A row's run again")[0]
    assert "--scenario-text '{station: {object_seed: SEED}, pipeline: {seed: 0}}'" in misses
    assert "Why lifts fail" not in markdown_report(result, dataclasses.replace(config, mode="fc"))
    files = write_report(result, config, tmp_path)
    with open(files["trials"]) as handle:
        header = next(csv.reader(handle))
    assert tuple(header) == TRIAL_COLUMNS
    assert header[header.index("reason") + 1:header.index("seconds")] == list(CLASSIFICATION_COLUMNS)
    again = read_trials(files["trials"])
    assert [t.failure_class for t in again] == [t.failure_class for t in trials]
    assert again[1].grasp_position_error == pytest.approx(0.004)


def test_partial_trials_without_the_classification_columns_are_read_as_not_classified(tmp_path):
    """A lift evaluation interrupted before its trials had classes resumes: its rows keep their
    outcome, with no class (the report counts them as not classified); the rest are classified."""
    from vhgrasp.atomic import atomic_write_csv

    old = [c for c in TRIAL_COLUMNS if c not in CLASSIFICATION_COLUMNS + CLOSED_LOOP_COLUMNS + HOLD_COLUMNS]
    made = lift_trials()[:2]
    atomic_write_csv(tmp_path / "trials.partial.csv", old,
                     ({k: v for k, v in dataclasses.asdict(t).items() if k in old} for t in made))
    (tmp_path / "trials.partial.settings").write_text("sha256:x\n")
    trials, settings = read_partial_trials(tmp_path)
    assert settings == "sha256:x"
    assert [(t.trial, t.success, t.p_g) for t in trials] == [(0, True, 0.95), (1, False, 0.9)]
    assert all(t.failure_class == "" and np.isnan(t.grasp_position_error) for t in trials)
    config = EvaluationConfig(mode="lift", touches=(1,), trials=1, scorers=("dnn",))
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    report = markdown_report(result, config)
    assert "| not classified | 2 |" in report and "| can | 1 | 12 | 1 | dnn | 0.90 | not classified |" in report
    # Written again (after the next run), the table has every column.
    write_partial_trials(trials, tmp_path, "sha256:x")
    assert tuple(next(csv.reader(open(tmp_path / "trials.partial.csv")))) == TRIAL_COLUMNS
    # Any other set of columns is still not a trials table.
    atomic_write_csv(tmp_path / "other.csv", old[:-1], [])
    with pytest.raises(ValueError, match="not a trials table"):
        read_trials(tmp_path / "other.csv")


def test_table_ii_counts_lifts_at_the_first_attempt_and_within_all(tmp_path):
    config = EvaluationConfig(mode="lift", touches=(1,), trials=3, scorers=("dnn", "baseline"))
    trials = lift_trials()
    for trial in trials:
        trial.attempts = 1 if trial.failure_class != lf.NO_GRASP else 0
    trials[0].attempts, trials[0].first_failure, trials[0].felt_kept = 2, "object slipped", "1/3"  # the second lifted
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    report = markdown_report(result, config)
    assert "## Attempts (Table II: lifted at the first grasp and within 2)" in report
    dnn = report[report.index("dnn, 1 touch:"):report.index("baseline, 1 touch:")]
    assert "| can | 3 | 0/3 (0%)" in dnn and "| 1/3 (33%)" in dnn and dnn.rstrip().endswith("| 1 | 1/3 |")
    baseline = report[report.index("baseline, 1 touch:"):]
    assert "| can | 3 | 1/3 (33%)" in baseline
    # Written and read back, the attempts stay; one attempt each: no Table II.
    write_partial_trials(trials, tmp_path)
    again = read_trials(tmp_path / "trials.partial.csv")
    assert [(t.attempts, t.first_failure, t.felt_kept) for t in again] == [
        (t.attempts, t.first_failure, t.felt_kept) for t in trials]
    for trial in trials:
        trial.attempts = min(trial.attempts, 1)
    assert "Table II" not in markdown_report(SimpleNamespace(trials=trials, rows=result.rows), config)


def test_the_lift_report_counts_the_runs_whose_touches_fed_a_contact():
    config = EvaluationConfig(mode="lift", touches=(1,), trials=3, scorers=("dnn", "baseline"))
    trials = lift_trials()
    for trial, outcome in zip(trials, ("contact", "no contact", "contact; dropped", "none planned", "contact",
                                       "unreachable")):
        trial.touch_outcome = outcome
    report = markdown_report(SimpleNamespace(trials=trials, rows=summarise(trials, config)), config)
    line = next(l for l in report.splitlines() if l.startswith("Runs whose touches fed a contact"))
    assert line.startswith("Runs whose touches fed a contact to the fusion: 2/6 (33%)")
    assert "contact; dropped x1" in line and "no contact x1" in line and "none planned x1" in line
    for trial in trials:
        trial.touch_outcome = ""
    assert "Runs whose touches" not in markdown_report(SimpleNamespace(trials=trials, rows=summarise(trials, config)),
                                                       config)


def test_a_runs_touch_outcome_is_read_from_its_pipeline_report():
    from apps.lift_evaluation import touch_outcome
    from systems.control import ControllerReport
    from systems.pipeline import PipelineReport, StageRecord

    def report(stages, touches=(), results=()):
        return PipelineReport(stages=[StageRecord(name, 0.0, note=note) for name, note in stages],
                              touches=list(touches), controller=ControllerReport(touch_results=list(results)))

    assert touch_outcome(report([("perceive", ""), ("plan", "no touches asked for")])) == ""
    assert touch_outcome(report([("perceive", ""), ("plan", "0 of 1 touches reachable")])) == "none planned"
    touched = [("perceive", ""), ("touch", "1 of 1 touches reachable"), ("plan", "1 contacts")]
    assert touch_outcome(report(touched, touches=[object()], results=["contact"])) == "contact"
    dropped = touched[:2] + [("plan", "0 contacts; the object moved 1.2 cm during the touches: seen again, "
                                      "contacts dropped")]
    assert touch_outcome(report(dropped, touches=[object()], results=["contact"])) == "contact; dropped"
    moved = touched[:2] + [("plan", "1 contacts; the object moved 1.2 cm during the touches: seen again, "
                                    "contacts moved with it")]
    assert touch_outcome(report(moved, touches=[object()], results=["contact"])) == "contact; moved"


def test_a_trials_table_without_the_hold_drift_is_read_with_nan(tmp_path):
    """The tables written before the hold's load drift was recorded (every other column there)
    are read, and resumed, with it NaN; written again they carry it."""
    from vhgrasp.atomic import atomic_write_csv

    without = [c for c in TRIAL_COLUMNS if c not in HOLD_COLUMNS]
    made = lift_trials()[:2]
    made[0].hold_load_drift = 0.004
    atomic_write_csv(tmp_path / "trials.csv", without,
                     ({k: v for k, v in dataclasses.asdict(t).items() if k in without} for t in made))
    again = read_trials(tmp_path / "trials.csv")
    assert [t.failure_class for t in again] == [t.failure_class for t in made]
    assert all(np.isnan(t.hold_load_drift) for t in again)
    atomic_write_csv(tmp_path / "new.csv", TRIAL_COLUMNS, (dataclasses.asdict(t) for t in made))
    assert read_trials(tmp_path / "new.csv")[0].hold_load_drift == pytest.approx(0.004)
