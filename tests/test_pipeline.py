"""The whole pipeline, S1..S8, in one Diagram: outcomes and the reasons runs end."""

import dataclasses

import numpy as np
import pytest
import trimesh

from apps.cli import main
from systems.pipeline import PipelineConfig, Stage, run_pipeline
from systems.station import StationConfig
from vhgrasp.grasping.decision import PlanningConfig
from vhgrasp.grasping.filtering import FilterConfig


def baseline_config(**station):
    return PipelineConfig(station=dataclasses.replace(StationConfig(), **station), touches=1, scorer="baseline")


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    replay = tmp_path_factory.mktemp("pipeline") / "run.html"
    return run_pipeline(baseline_config(), replay=replay)


def test_pipeline_touches_plans_and_lifts_the_can(can_run):
    report = can_run.report
    assert [r.stage for r in report.stages][:4] == ["perceive", "touch", "plan", "grasp"]
    assert report.controller.touch_results == ["contact"], "one touch asked for, one contact"
    # The middle fingertip, not a finger beside it, meets the can: the can stays where it stood
    # (a ring finger leading tipped it over) and the contact is kept.
    assert "the object moved" not in report.stages[2].note
    assert len(report.contacts) == 1
    assert report.hypotheses > 0 and report.selected is not None
    assert can_run.lifted, can_run.outcome
    assert can_run.lift_height > 0.10
    assert report.controller.held_load > 0.3
    # Stage timings are recorded: simulated spans and computing time.
    assert all(r.sim_end is not None and r.sim_end >= r.sim_start for r in report.stages)
    assert report.stages[2].wall > 0.0


def test_the_run_records_how_its_grasp_went(can_run):
    """The true can at the grasp's moments and the grasp frame at closing, for the lift
    evaluation's failure class (`vhgrasp.evaluation.lift_failures`): a lifted can, closed on
    within 2.5 cm of the plan, standing where it was selected until the fingers closed."""
    from vhgrasp.evaluation.lift_failures import LIFTED, classify_lift

    moments = can_run.moments
    assert all(X is not None for X in (moments.X_WO_at_selection, moments.X_WO_at_approach, moments.X_WO_at_close,
                                       moments.X_WO_at_lift))
    assert moments.bottom_rise_in_lift > 0.10 and moments.z_after_lift - can_run.z_rest > 0.10
    classified = classify_lift(can_run.lift_evidence())
    assert classified.failure_class == LIFTED
    assert classified.position_error < 0.025 and classified.angle_error < 3.0 and classified.object_shift < 0.01
    assert "lift class: lifted; grasp at closing" in can_run.summary()


def test_the_lifted_grasp_is_judged_on_the_object_where_it_lay(can_run):
    """A lift trial's static ground truth: the selected grasp closed on the true can where it lay
    at the selection. A can that was lifted was grasped well; the mesh in a wrong frame (or a
    moved object) would give no contact at all."""
    import numpy as np

    from apps.lift_evaluation import static_ground_truth
    from vhgrasp.evaluation.evaluate import EvaluationConfig, parse_pose_text, pose_text

    truth = can_run.truth_at_selection
    assert truth is not None and truth.bounds[0, 2] == pytest.approx(0.0, abs=0.003)  # resting on the table
    X = can_run.report.selected.X_WG
    np.testing.assert_allclose(parse_pose_text(pose_text(X)), X, atol=1e-5)
    p_g, free = static_ground_truth(X, truth, seed=0, touches=1, config=EvaluationConfig(scorers=("baseline",)))
    assert p_g >= 0.5 and free > 0.5
    far = X.copy()
    far[:3, 3] += [0.0, 0.0, 0.3]  # the same grasp 30 cm above the can closes on nothing
    assert static_ground_truth(far, truth, seed=0, touches=1, config=EvaluationConfig(scorers=("baseline",)))[0] == 0


def test_pipeline_writes_a_replay(can_run):
    html = can_run.replay.read_text()
    assert "set_animation" in html and len(html) > 100_000


def test_the_replay_shows_what_the_robot_knew_when_it_knew_it(can_run):
    """Every layer under its fixed path, shown from the time it became known: the camera's points
    at perception, the estimate replaced after the touch, the hypotheses and the selection at
    the grasp; a colour legend in the page."""
    from systems.layers import LAYERS, layer_path
    from systems.replay import replay_commands, visibility_keys

    html = can_run.replay.read_text()
    commands = replay_commands(html)
    for layer in LAYERS:
        assert any(layer_path(layer).encode() in c and b"set_object" in c for c in commands), layer
    keys = visibility_keys(html)
    stages = {r.stage: r for r in can_run.report.stages}
    first, fused = keys["/vhgrasp/estimate/0"], keys["/vhgrasp/estimate/1"]
    assert first[0] == (0.0, False) and fused[0] == (0.0, False)
    shown_first = [t for t, visible in first if visible][0]
    hidden_first = [t for t, visible in first[1:] if not visible][0]
    shown_fused = [t for t, visible in fused if visible][0]
    assert stages["perceive"].sim_start <= shown_first < stages["touch"].sim_end
    assert hidden_first == pytest.approx(shown_fused, abs=0.02)  # the touch's estimate replaces the first
    assert stages["touch"].sim_end - 0.02 <= shown_fused <= stages["grasp"].sim_start + 0.02
    selected = [t for t, visible in keys["/vhgrasp/selected"] if visible][0]
    assert selected == pytest.approx(stages["grasp"].sim_start, abs=0.1)
    assert "vhgrasp-legend" in html and "GPIS posterior std" in html


def test_the_replay_plays_in_a_headless_browser(can_run, tmp_path):
    """Debian's chromium (scripts/check_system_libs.sh installs it) opens the replay offline,
    runs the viewer without a JavaScript error and draws a scene, not a blank page."""
    from matplotlib.image import imread

    from systems.replay import screenshot_replay

    screenshot = tmp_path / "replay.png"
    console = screenshot_replay(can_run.replay, screenshot, size=(800, 600))
    assert not [line for line in console if "Uncaught" in line or "Error" in line], console
    image = imread(screenshot)[..., :3]
    assert image.shape[:2] == (600, 800)
    # A blank page is one colour; the scene has the table, the robot and the layers' colours.
    assert image.reshape(-1, 3).std(axis=0).max() > 0.05
    assert len(np.unique((image.reshape(-1, 3) * 15).round(), axis=0)) > 50


def test_empty_table_ends_with_no_object_found(capsys):
    assert main(["run", "--object", "none", "--touches", "0", "--scorer", "baseline"]) == 2  # unknown name
    result = run_pipeline(PipelineConfig(station=dataclasses.replace(StationConfig(), object_name=None),
                                         touches=1, scorer="baseline"))
    assert not result.lifted and result.report.stage == Stage.FAILED
    assert "no object found" in result.report.failure


def test_no_grasp_surviving_the_filter_is_the_reason():
    impossible = PlanningConfig(filter=FilterConfig(max_approach_angle_deg=0.0))
    config = dataclasses.replace(baseline_config(), touches=0, planning=impossible)
    result = run_pipeline(config)
    assert not result.lifted
    assert result.report.failure == "no grasp hypothesis survived the filter"


@pytest.mark.slow
def test_object_out_of_reach_is_reported():
    result = run_pipeline(dataclasses.replace(baseline_config(object_xy=(1.2, 0.4)), touches=0))
    assert not result.lifted and result.report.failure is not None


@pytest.mark.slow
def test_lift_evaluation_writes_the_results_table(tmp_path):
    import numpy as np

    from apps.lift_evaluation import evaluate_lift
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.evaluation.report import write_report

    config = EvaluationConfig(touches=(0,), trials=2, scorers=("baseline",), mode="lift")
    seen = []
    result = evaluate_lift(["cylinder"], config, progress=False, workers=2, on_trial=lambda t: seen.append(len(t)))
    (row,) = result.rows
    assert list(row) == ["mode", "object", "scorer", "touches", "trials", "successes", "success_rate", "ci_low",
                         "ci_high"]
    assert row["mode"] == "lift" and row["trials"] == 2
    assert seen == [1, 2] and [t.trial for t in result.trials] == [0, 1]  # plan order, whatever finished first
    assert all(t.reason for t in result.trials)  # lifted or not, with the reason
    for t in result.trials:  # the selected grasp is recorded with its static ground truth
        if t.selected_planner:
            assert len(t.selected_pose.split()) == 12 and 0.0 <= t.p_g <= 1.0 and np.isfinite(t.selected_score)
            assert t.ik_checked >= 1  # S7 asked the arm about the selected grasp at least
    files = write_report(result, dataclasses.replace(config, mode="lift"), tmp_path)
    assert (tmp_path / "results.csv").read_text().splitlines()[0] == \
        "mode,object,scorer,touches,trials,successes,success_rate,ci_low,ci_high"
    # The report names the lift criterion, not the force-closure one.
    heading = files["markdown"].read_text().splitlines()[0]
    assert "10 cm above the table" in heading and "P_G" not in heading


def test_a_lift_run_the_station_cannot_take_fails_alone_with_its_reason(monkeypatch):
    from apps import lift_evaluation
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.scene.objects import ObjectError

    def too_large(pipeline):
        raise ObjectError(f"object {pipeline.station.object_name!r}: larger than the station takes")

    monkeypatch.setattr(lift_evaluation, "run_pipeline", too_large)
    config = EvaluationConfig(touches=(1,), trials=2, scorers=("dnn",), mode="lift")
    result = lift_evaluation.evaluate_lift(["cereal"], config, progress=False)
    assert [t.trial for t in result.trials] == [0, 1]  # every run, none aborting the others
    assert all(not t.success and t.reason.startswith("ObjectError: object 'cereal': larger") for t in result.trials)
    assert result.rows[0]["successes"] == 0 and result.rows[0]["trials"] == 2


def test_an_interrupted_lift_evaluation_resumes_with_the_runs_it_lacks(monkeypatch, tmp_path, capsys):
    """`vhgrasp evaluate --mode lift --resume` takes the partial trials as they are and runs the
    rest; without --resume an unfinished evaluation is not overwritten, and one made with other
    settings (here another seed) is not resumed. Runs are faked: the resume is what is tested."""
    from apps import lift_evaluation

    made = []

    def fake_run(name, trial, touches, scorer, config, pipeline=None):
        if len(made) == 3 and not fake_run.resumed:
            raise KeyboardInterrupt  # the machine goes away after three runs
        made.append((name, trial))
        return lift_evaluation.TrialResult(mode="lift", object=name, trial=trial, object_seed=7 * trial,
                                           touches=touches, scorer=scorer, success=trial % 2 == 0, p_g=0.25,
                                           reason="lifted" if trial % 2 == 0 else "not lifted: object slipped",
                                           seconds=1.5, selected_pose="1 0 0 0.5 0 1 0 0 0 0 1 0.1")

    fake_run.resumed = False
    monkeypatch.setattr(lift_evaluation, "lift_trial", fake_run)
    out = tmp_path / "lift"
    command = ["evaluate", "--mode", "lift", "--names", "cylinder,sphere", "--trials", "2", "--touches", "0",
               "--scorer", "baseline", "--no-progress", "--out", str(out)]
    assert main(command) == 130 and "go on with --resume" in capsys.readouterr().err  # Ctrl-C: exit code 130
    assert (out / "trials.partial.csv").is_file() and (out / "trials.partial.settings").is_file()
    assert main(command) == 2 and "add --resume" in capsys.readouterr().err
    assert main(command + ["--resume", "--seed", "5"]) == 2 and "other settings" in capsys.readouterr().err
    fake_run.resumed = True
    assert main(command + ["--resume"]) == 0
    assert made == [("cylinder", 0), ("cylinder", 1), ("sphere", 0), ("sphere", 1)]  # each run once
    lines = (out / "trials.csv").read_text().splitlines()
    assert len(lines) == 5 and ",cylinder,1,7,0,baseline," in lines[2] and ",1 0 0 0.5 0 1 0 0 0 0 1 0.1," in lines[2]
    assert "1.5" in lines[1].split(",") and not (out / "trials.partial.csv").exists()
    assert "successes" in (out / "results.csv").read_text() and ",2,1,0.5" in (out / "results.csv").read_text()


def test_an_object_pushed_by_the_touches_is_seen_again_its_contacts_moved_with_it_or_dropped():
    """Slid or turned on the table (the new view a motion on the table of the old): the contacts
    go along; tipped over: they no longer describe the object and are dropped."""
    import numpy as np

    from systems.pipeline import CONTACTS_DROPPED, CONTACTS_MOVED, PipelineSequencer, _SequencerState
    from vhgrasp.geometry import visible_surface_samples
    from vhgrasp.perception.surface import ObservedSurface

    sequencer = PipelineSequencer(PipelineConfig())
    context = sequencer.CreateDefaultContext()
    camera = np.array([0.3, -0.1, 0.5])
    box = trimesh.creation.box((0.10, 0.07, 0.06))
    box.apply_translation([0.65, -0.2, 0.03])
    seen = ObservedSurface(*visible_surface_samples(box, camera, 100, noise=0.001, seed=1), camera)
    touched = np.array([0.70, -0.2, 0.04])  # on the box's back face

    def look_again(transform):
        state = _SequencerState(surface=seen)
        state.report.contacts = [touched]
        moved = box.copy()
        moved.apply_transform(transform)
        now = ObservedSurface(*visible_surface_samples(moved, camera, 100, noise=0.001, seed=2), camera)
        sequencer.GetInputPort("observed_surface_live").FixValue(context, now)
        return state, now, sequencer._look_again(state, context)

    state, _, note = look_again(np.eye(4))  # at rest: what was seen and touched stays
    assert note == "" and state.surface is seen and len(state.report.contacts) == 1
    slid = trimesh.transformations.translation_matrix([0.03, 0.02, 0.0])
    turned = slid @ trimesh.transformations.rotation_matrix(np.radians(25.0), [0, 0, 1], [0.65, -0.2, 0.0])
    for motion in (slid, turned):  # pushed about 3.6 cm
        state, now, note = look_again(motion)
        assert "the object moved" in note and note.endswith(CONTACTS_MOVED)
        np.testing.assert_array_equal(state.surface.points, now.points)  # the new view replaces the old
        np.testing.assert_allclose(state.report.contacts[0], motion[:3, :3] @ touched + motion[:3, 3], atol=0.004)
    tipped = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0], [0.70, -0.2, 0.0])
    state, now, note = look_again(tipped)
    assert note.endswith(CONTACTS_DROPPED) and state.report.contacts == []
    np.testing.assert_array_equal(state.surface.points, now.points)


def test_an_object_pushed_out_of_view_by_the_touches_ends_the_run_instead_of_a_grasp_on_air():
    """A touched ball rolled out of the camera's view (lift evaluation, baseball trial 1): the
    sequencer planned on the first view and closed the hand where the ball had been."""
    from types import SimpleNamespace

    import numpy as np

    from systems.control import Phase
    from systems.pipeline import PipelineSequencer, Stage, _SequencerState
    from vhgrasp.perception.surface import ObservedSurface, PerceptionError

    sequencer = PipelineSequencer(PipelineConfig())
    context = sequencer.CreateDefaultContext()
    points = np.random.default_rng(0).uniform([0.6, -0.25, 0.0], [0.7, -0.15, 0.08], (100, 3))
    state = _SequencerState(surface=ObservedSurface(points, np.tile([0.0, 0.0, 1.0], (100, 1)), np.zeros(3)))

    def nothing_on_the_table(context):
        raise PerceptionError("no object found", {"input": 307200, "above_plane": 0})

    sequencer._surface_in = SimpleNamespace(Eval=nothing_on_the_table)
    with pytest.raises(PerceptionError):
        sequencer._look_again(state, context)
    # At the touch stage's end: the run fails and says why; no grasp is planned.
    sequencer._touches_ended(state, context, 15.0, SimpleNamespace(phase=Phase.DONE, contacts=[[0.7, -0.2, 0.04]]))
    assert state.report.stage == Stage.FAILED
    assert "out of view after the touches" in state.report.failure and "above_plane 0" in state.report.failure


@pytest.mark.slow
def test_dnn_check_lifts_the_can_with_a_checked_executable_grasp():
    """The shipped network with S7's estimate check, in the closed loop: the executed grasp is
    one of the checked ones (the check compares grasps the controller can execute)."""
    import math

    result = run_pipeline(PipelineConfig(touches=1, scorer="dnn+check"))
    selected = result.report.selected
    assert selected is not None and math.isfinite(selected.metadata["estimate_p_g"])
    assert selected.metadata["selection_value"] == pytest.approx(
        selected.metadata["p_g"] * selected.metadata["estimate_p_g"])
    assert result.lifted, result.outcome


def test_the_controller_is_asked_once_per_grasp():
    """dnn+check's eligibility and S7 ask about the same grasps: the motion plan runs once per pose."""
    import numpy as np

    from vhgrasp.robot.arm_queries import ArmQueries

    asked = []

    class Motion:
        def can_execute(self, task):
            asked.append(task)
            return task.X_WG[2, 3] > 0.1

    arm = ArmQueries(Motion(), max_travel=0.15, estimate_resolution=40)
    high, low = np.eye(4), np.eye(4)
    high[2, 3], low[2, 3] = 0.2, 0.05
    assert arm.can_grasp(high.copy()) and arm.can_grasp(high.copy())
    assert not arm.can_grasp(low) and not arm.can_grasp(low)
    moved = high.copy()
    moved[0, 3] = 0.01  # another pose: asked again
    assert arm.can_grasp(moved)
    assert len(asked) == 3


def test_with_a_keep_out_margin_the_arms_tasks_keep_out_of_the_estimates_box():
    """`keep_out_margin`: the grasp and touch tasks S7, S2 and the sequencer make carry the box of
    the estimate's 0-level mesh grown by the margin (not below the table top); asked once per
    pose and box; without a margin none, as the tasks always were."""
    import numpy as np

    from vhgrasp.geometry import fibonacci_sphere
    from vhgrasp.perception.gpis import Gpis
    from vhgrasp.robot.arm_queries import ArmQueries

    asked = []

    class Motion:
        def can_execute(self, task):
            asked.append(task.keep_out)
            return True

    directions = fibonacci_sphere(80)
    centre = np.array([0.6, -0.2, 0.05])
    gpis = Gpis.fit(centre + 0.04 * directions, directions)
    lo, hi = gpis.surface_mesh(40).bounds
    arm = ArmQueries(Motion(), max_travel=0.15, estimate_resolution=40, keep_out_margin=0.01)
    box = arm.keep_out(gpis)
    np.testing.assert_allclose(np.asarray(box.centre)[:2], ((lo + hi) / 2)[:2], atol=1e-9)
    np.testing.assert_allclose(np.asarray(box.size)[:2], (hi - lo + 0.02)[:2], atol=1e-9)
    assert np.asarray(box.centre)[2] - np.asarray(box.size)[2] / 2 == pytest.approx(max(lo[2] - 0.01, 0.0))
    X = np.eye(4)
    assert arm.can_grasp(X, gpis) and arm.can_grasp(X.copy(), gpis) and arm.can_grasp(X)
    assert asked == [box, None]  # once per pose and box
    assert arm.grasp_task(X, gpis, recover=True).keep_out is box and arm.grasp_task(X, gpis).recover is False
    assert ArmQueries(Motion(), 0.15, 40).keep_out(gpis) is None


def test_the_run_seed_reaches_the_touch_planning(monkeypatch):
    """S2 draws its candidates with PipelineConfig.seed (not ExplorationConfig' own default), and
    its feasibility check asks the controller's motion planning about the task the controller
    will be given."""
    import numpy as np

    import systems.exploration
    from systems.control import TouchTask
    from systems.pipeline import build_pipeline
    from vhgrasp.perception.exploration import ExplorationConfig, TouchCandidate
    from vhgrasp.geometry import fibonacci_sphere
    from vhgrasp.perception.gpis import Gpis
    from vhgrasp.robot.motion import MotionPlanner
    from vhgrasp.perception.surface import ObservedSurface

    asked = []
    monkeypatch.setattr(MotionPlanner, "touch_start", lambda self, task: asked.append(task))  # None: cannot start
    config = PipelineConfig(seed=11, touches=2, scorer="baseline",
                            exploration=ExplorationConfig(seed=0, n_candidates=77, max_travel=0.12))
    exploration = build_pipeline(config).diagram.GetSubsystemByName("exploration")
    candidate = TouchCandidate(np.array([0.7, -0.2, 0.05]), np.array([0.0, 1.0, 0.0]), np.zeros(3), 0.0)
    seen = []

    def plan(gpis, camera, n, params, feasible, targets=None):
        seen.append((n, params.seed, params.n_candidates, feasible(candidate), targets))
        return [candidate]

    monkeypatch.setattr(systems.exploration, "plan_touches", plan)
    context = exploration.CreateDefaultContext()
    directions = fibonacci_sphere(40)
    points = np.array([0.66, -0.2, 0.05]) + 0.04 * directions
    exploration.GetInputPort("gpis").FixValue(context, Gpis.fit(points, directions))
    exploration.GetInputPort("observed_surface").FixValue(
        context, ObservedSurface(points, directions, np.array([0.3, -0.1, 0.5])))
    assert exploration.GetOutputPort("touches").Eval(context) == [candidate]
    assert seen == [(2, 11, 77, False, None)]  # the paper's rule: no targets
    (task,) = asked
    assert isinstance(task, TouchTask) and task.max_travel == 0.12
    np.testing.assert_array_equal(task.start, candidate.start)


@pytest.mark.slow
def test_the_same_seed_selects_the_same_grasp():
    """Two runs of one seed (object variant, S1 sampling, S2 candidates) select one grasp."""
    import numpy as np

    config = dataclasses.replace(baseline_config(object_seed=3), seed=3)
    first, second = run_pipeline(config), run_pipeline(config)
    assert first.report.selected is not None, first.outcome
    np.testing.assert_array_equal(first.report.selected.X_WG, second.report.selected.X_WG)
    assert [t.start.tolist() for t in first.report.touches] == [t.start.tolist() for t in second.report.touches]


def test_the_run_figure_marks_the_best_hypotheses_by_their_ground_truth(can_run, tmp_path):
    from matplotlib.image import imread

    from systems.figures import write_run_figure

    run = write_run_figure(can_run, tmp_path / "run.png")
    image = imread(run.path)
    assert image.shape[:2] == (950, 1500) and np.any(image[:, :, :3] < 0.9, axis=2).mean() > 0.05
    drawn = len(run.figure.drawn)
    assert 1 <= drawn <= 11  # the best 10, and the selected grasp where it ranks lower
    assert run.truth_quality.shape == (drawn,) and run.success.any(), "a lifted can had a good grasp among the best"


def test_a_grasp_that_fails_is_retried_from_what_was_seen_and_felt_and_lifts(tmp_path):
    """The object pushed 8 cm sideways under the plan (after S7 chose, before the hand arrived):
    the first grasp closes beside it and lifts nothing (pushed 8 cm along x instead, away from the
    robot, it is lifted at the first grasp under the default keep-out box). The hand opens, the arm goes home, the camera
    looks again, the contacts the fingers felt are checked on the new view's estimate, S7
    passes over the failed grasp's neighbourhood, and the second grasp lifts the object."""
    from systems.pipeline import offset_object
    from systems.scenario import load_scenario

    pipeline = load_scenario(["configs/demo.yaml"]).pipeline
    assert pipeline.attempts == 2
    result = run_pipeline(pipeline, replay=tmp_path / "retry.html",
                          disturb_after_selection=offset_object([0.0, 0.08, 0.0]))
    report = result.report
    print(result.summary())
    assert result.lifted and result.attempts == 2, result.outcome
    (failed,) = report.failed_attempts
    assert failed.failure == "object slipped"
    assert len(failed.felt_distance) == len(failed.felt)
    assert failed.kept == int(np.sum(failed.felt_distance <= pipeline.felt_contact_tolerance))
    stages = [r.stage for r in report.stages]
    assert stages[stages.index("grasp") + 1:] == ["retry", "plan", "grasp", "finished"]
    assert "the object moved" in report.stages[stages.index("retry")].note  # the old contact dropped
    assert not pipeline.exclusion.excludes(report.selected.X_WG, [failed.X_WG])
    # The replay shows the failed attempt and the grasp that lifted.
    from systems.replay import replay_commands

    commands = replay_commands(result.replay.read_text())
    assert any(b"/vhgrasp/attempts/0" in c for c in commands)


def test_the_run_times_each_phase_of_the_arm(can_run):
    """Simulated and wall seconds per controller phase, for the demo's real-time rate during the
    approach and the lift (`benchmarks/bench_demo.py`)."""
    seconds = can_run.phase_seconds
    assert {"approach", "close", "lift", "hold", "move"} <= set(seconds)
    assert sum(sim for sim, _ in seconds.values()) == pytest.approx(can_run.sim_time, abs=0.02)
    assert sum(wall for _, wall in seconds.values()) <= can_run.wall_time
    rates = can_run.phase_real_time_rates()
    assert all(rate > 0.0 for rate in rates.values())
    assert "real-time rate by phase: " in can_run.summary() and " lift " in can_run.summary()


def test_a_simulation_that_diverges_fails_the_run_instead_of_ending_the_process():
    """A non-finite state fails a Drake check inside a Python system's output, which pydrake
    raises as SystemExit (seen: a flat box knocked off the table, a lift evaluation's worker
    gone and the whole evaluation with it). The witness turns it into the run's RuntimeError."""
    from types import SimpleNamespace

    from systems.control import Phase
    from systems.pipeline import GraspWitness, SimulationDiverged

    def diverge(t):
        raise SystemExit("Failure at multibody_plant.h in SetPositionsAndVelocities(): condition "
                         "'AllFinite(q_v)' failed.")

    witness = GraspWitness.__new__(GraspWitness)
    witness._context = SimpleNamespace(get_time=lambda: 21.15)
    witness._simulator = SimpleNamespace(AdvanceTo=diverge)
    witness._period, witness.phase_seconds, witness.moments = 0.01, {}, None
    witness._phase = lambda: Phase.MOVE
    with pytest.raises(SimulationDiverged, match="diverged at t = 21.15 s: .*AllFinite") as raised:
        witness.advance_to(22.0)
    assert isinstance(raised.value, RuntimeError)  # a failed trial of `apps.lift_evaluation.lift_trial`
