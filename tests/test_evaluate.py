"""Evaluation protocol: touch parsing, results.csv columns, a tiny end-to-end run with a fake observe_fn."""

from __future__ import annotations

import argparse
import csv
import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh
from scipy.stats import binomtest

from vhgrasp.evaluation.evaluate import (
    EvaluationConfig,
    EvaluationError,
    parse_scorers,
    parse_touches,
    run_evaluate,
)
from apps.evaluate import add_evaluate_arguments, evaluation_config_from_arguments
from vhgrasp.evaluation.report import (
    RESULT_COLUMNS, TrialResult, judges_agreement, markdown_report, paired_comparisons, summarise, write_report,
)
from systems.station import StationConfig, station_kinematics
from vhgrasp.learning.features import FeatureConfig
from vhgrasp.perception.gpis import Gpis
from vhgrasp.scene.objects import ObjectError
from vhgrasp.learning.scorer import (CheckpointNotFoundError, FeatureConfigMismatchError, GraspScorer,
                                     ScorerConfig, save_checkpoint)
from vhgrasp.grasping.selection import EstimateCheck
from vhgrasp.signed_files import read_signed

from planted_pickles import RunsCodeWhenLoaded

TINY_FEATURES = FeatureConfig(grid_size=16, cache_spacing=0.02, cache_margin=0.12, cache_far_factor=2)


@dataclass
class FakeStation:
    object_name: str = "sphere"
    objects_dir: str | None = None
    object_seed: int | None = None


CALLS = []


def fake_observe(config: FakeStation, touches: int, seed: int = 0, gpis_config=None):
    """A sphere on the table seen from above, with `touches` contacts on its lower half; its
    `after_touches(k)` is the fake of k touches (not an observation of its own: no CALLS)."""
    CALLS.append((config.object_name, config.object_seed, touches, seed))
    return fake_observation(config, touches)


def fake_observation(config: FakeStation, touches: int):
    rng = np.random.default_rng(config.object_seed)
    radius = 0.035 + 0.01 * rng.random()
    centre = np.array([0.66, -0.20, radius])
    directions = rng.normal(size=(70, 3))
    directions[:, 2] = np.abs(directions[:, 2]) + 0.2
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    angles = np.linspace(0, 2 * np.pi, touches, endpoint=False)
    contacts = centre + radius * np.column_stack([np.cos(angles), np.sin(angles), -0.3 * np.ones(touches)]) / np.hypot(1, 0.3)
    gpis = Gpis.fit(centre + radius * directions, directions, contacts=contacts.reshape(-1, 3))
    truth = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    truth.apply_translation(centre)
    return SimpleNamespace(gpis=gpis, truth=truth, contacts=contacts.reshape(-1, 3),
                           after_touches=lambda k: fake_observation(config, k))


def station_arm(station_config: FakeStation):
    """The evaluation's arm: the station's, with its table (the fake station places no robot).
    Module-level, so that worker processes unpickle it by reference."""
    return station_kinematics(StationConfig())


def tiny_checkpoint(path, features=TINY_FEATURES):
    torch.manual_seed(0)
    return save_checkpoint(path, GraspScorer(ScorerConfig.for_features(features)), features)


def test_parse_touches_forms_and_errors():
    assert parse_touches("1") == [1]
    assert parse_touches("0,1,5") == [0, 1, 5]
    assert parse_touches("0..5") == [0, 1, 2, 3, 4, 5]
    assert parse_touches(" 2..2 ") == [2]
    for bad in ("", "a", "1,,2", "5..0", "-1", "0..", "1,1", "1.5", "0...2", "99"):
        with pytest.raises(EvaluationError, match="touches"):
            parse_touches(bad)


def test_parse_scorers():
    assert parse_scorers("dnn,baseline") == ["dnn", "baseline"]
    assert parse_scorers("dnn+check,dnn") == ["dnn+check", "dnn"]
    with pytest.raises(EvaluationError, match="dnn,baseline"):
        parse_scorers("dnn,random")


def test_results_csv_has_exactly_the_columns(tmp_path):
    config = EvaluationConfig(touches=(0, 1), trials=2, scorers=("dnn", "baseline"))
    trials = [TrialResult("fc", "box", t, 7, k, s, p_g=p, success=p >= 0.8)
              for t, p in ((0, 0.9), (1, 0.5)) for k in (0, 1) for s in ("dnn", "baseline")]
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    files = write_report(result, config, tmp_path)
    with open(files["results"]) as handle:
        reader = csv.reader(handle)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == RESULT_COLUMNS == ("mode", "object", "scorer", "touches", "trials", "successes",
                                               "success_rate", "ci_low", "ci_high")
    assert len(rows) == 4 and rows[0] == ["fc", "box", "dnn", "0", "2", "1", "0.5", "0.0945", "0.9055"]
    for name in ("comparisons", "trials", "markdown", "fig5", "table1"):
        assert files[name].is_file() and files[name].stat().st_size > 0


def test_the_report_pairs_scorers_and_touch_counts_on_the_same_trials(tmp_path):
    """20 object poses; at 1 touch the network fails 7 (trials 0..6) where it succeeded without
    a touch and the baseline fails the first 2: each comparison is McNemar's exact test on the
    (object, trial) pairs, with Newcombe's interval (`vhgrasp.evaluation.statistics`)."""
    config = EvaluationConfig(touches=(0, 1), trials=20, scorers=("dnn", "baseline"))
    trials = [TrialResult("fc", "box", t, 7, k, s, success=not (s == "dnn" and k == 1 and t < 7)
                          and not (s == "baseline" and t < 2)) for k in (0, 1) for t in range(20)
              for s in ("dnn", "baseline")]
    comparisons = {(c["scorer_a"], c["touches_a"], c["scorer_b"], c["touches_b"]): c
                   for c in paired_comparisons(trials, config)}
    assert set(comparisons) == {("dnn", 0, "baseline", 0), ("dnn", 1, "baseline", 1), ("dnn", 1, "dnn", 0),
                                ("baseline", 1, "baseline", 0)}
    touch = comparisons[("dnn", 1, "dnn", 0)]
    assert (touch["pairs"], touch["a_only"], touch["b_only"], touch["difference"]) == (20, 0, 7, -0.35)
    assert touch["mcnemar_p"] == pytest.approx(binomtest(0, 7).pvalue, rel=1e-3) and touch["ci_high"] < 0
    sight = comparisons[("dnn", 0, "baseline", 0)]
    assert (sight["a_only"], sight["b_only"], sight["mcnemar_p"]) == (2, 0, 0.5) and sight["ci_low"] < 0
    assert comparisons[("baseline", 1, "baseline", 0)]["difference"] == 0
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    report = markdown_report(result, config)
    assert "| dnn @ 1 | dnn @ 0 | 20 | 0 | 7 | -35.0 [" in report
    assert "Resolution: 20 paired trials per cell" in report and "30.0 points (6 one-way discordant" in report
    assert "13/20 (65%) [43, 82]" in report  # the network at 1 touch with its Wilson interval
    files = write_report(result, config, tmp_path)
    with open(files["comparisons"]) as handle:
        assert len(list(csv.DictReader(handle))) == 4


def test_the_lift_report_sets_the_static_judge_against_the_lift():
    config = EvaluationConfig(mode="lift", touches=(1,), trials=5, scorers=("dnn",))
    # (P_G, lifted, outcome): agree, agree, a slip of a closing grasp, a lift of an open one, no grasp
    # selected, a grasp whose approach the arm could not make (never closed: not judged by the lift).
    slipped, unreachable = "not lifted: object slipped", "not lifted: unreachable"
    outcomes = ((0.95, True, ""), (0.10, False, slipped), (0.90, False, slipped), (0.20, True, ""),
                (float("nan"), False, "not lifted: no grasp survived"), (0.90, False, unreachable))
    trials = [TrialResult("lift", "can", t, 7, 1, "dnn", p_g=p, success=lifted, reason=reason)
              for t, (p, lifted, reason) in enumerate(outcomes)]
    agreement = judges_agreement(trials, config.success_threshold)
    assert (agreement.both_success, agreement.static_only, agreement.lift_only, agreement.both_failure,
            agreement.unjudged) == (1, 1, 1, 1, 2)
    assert agreement.judged == 4 and agreement.agreement == 0.5
    assert [(name, trial) for name, trial, _, _ in agreement.disagreements] == [("can", 2), ("can", 3)]
    result = SimpleNamespace(trials=trials, rows=summarise(trials, config), out_dir=None, files={})
    report = markdown_report(result, config)
    assert "They agree on 2 of 4 trials (50%); 2 closed the hand on no grasp" in report
    assert "can #2 P_G 0.90 not lifted: object slipped; can #3 P_G 0.20 lifted" in report
    fc = dataclasses.replace(config, mode="fc")
    assert "two judges" not in markdown_report(result, fc)


def evaluate_options(argv: list[str], observe_fn=fake_observe, kinematics_fn=station_arm) -> int:
    """`vhgrasp evaluate ARGV` on the fake observations: the options read as the command reads
    them over the default evaluation (`evaluation_config_from_arguments`), then `run_evaluate`."""
    parser = argparse.ArgumentParser()
    add_evaluate_arguments(parser)
    args = parser.parse_args(argv)
    return run_evaluate(evaluation_config_from_arguments(args, EvaluationConfig()), observe_fn, objects=args.names,
                        objects_dir=args.objects, out=args.out, kinematics_fn=kinematics_fn, checkpoint=args.checkpoint,
                        station_config_fn=FakeStation, cache_dir=args.cache, progress=not args.no_progress)


def test_the_options_over_a_scenario_change_only_what_they_name():
    parser = argparse.ArgumentParser()
    add_evaluate_arguments(parser)
    base = EvaluationConfig(touches=(0, 1), trials=7, scorers=("dnn", "oracle"), seed=4)
    assert evaluation_config_from_arguments(parser.parse_args([]), base) == base
    changed = evaluation_config_from_arguments(parser.parse_args(["--trials", "2", "--check-top", "3",
                                                                  "--scorer", "baseline"]), base)
    assert changed == EvaluationConfig(touches=(0, 1), trials=2, scorers=("baseline",), seed=4,
                                       estimate_check=EstimateCheck(top_k=3))


def test_tiny_evaluation_end_to_end(tmp_path):
    checkpoint = tiny_checkpoint(tmp_path / "tiny.pt")
    CALLS.clear()
    assert evaluate_options(["--names", "sphere", "--touches", "0,1", "--trials", "1", "--scorer", "dnn,baseline",
                             "--seed", "3", "--out", str(tmp_path / "report"), "--checkpoint", str(checkpoint),
                             "--reachability", "none", "--no-progress"]) == 0
    # One observation per trial, with the most touches: each touch count takes its first k
    # touches, and both scorers share it (paired).
    assert [c[2] for c in CALLS] == [1]
    with open(tmp_path / "report" / "results.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["scorer"], r["touches"]) for r in rows] == [("dnn", "0"), ("dnn", "1"), ("baseline", "0"),
                                                            ("baseline", "1")]
    assert all(r["mode"] == "fc" and r["trials"] == "1" for r in rows)
    with open(tmp_path / "report" / "trials.csv") as handle:
        trials = list(csv.DictReader(handle))
    assert len(trials) == 4
    for trial in trials:
        assert int(trial["after_filter"]) > 0, trial["reason"]
        assert 0.0 <= float(trial["p_g"]) <= 1.0
        assert (trial["success"] == "True") == (float(trial["p_g"]) >= 0.8)
    assert {t["contacts"] for t in trials if t["touches"] == "1"} == {"1"}


def test_observation_cache_replays_the_same_trials(tmp_path):
    checkpoint = tiny_checkpoint(tmp_path / "tiny.pt")
    common = ["--names", "sphere", "--touches", "1", "--trials", "1", "--seed", "5", "--checkpoint", str(checkpoint),
              "--reachability", "none", "--no-progress", "--cache", str(tmp_path / "cache")]
    CALLS.clear()
    # First the baseline alone fills the cache, then both scorers reuse it without observing again.
    assert evaluate_options(common + ["--scorer", "baseline", "--out", str(tmp_path / "a")]) == 0
    assert len(CALLS) == 1 and len(list((tmp_path / "cache").glob("*.pkl"))) == 1
    assert evaluate_options(common + ["--out", str(tmp_path / "b")]) == 0
    assert len(CALLS) == 1

    def rows(folder):
        with open(tmp_path / folder / "trials.csv") as handle:
            return {r["scorer"]: r for r in csv.DictReader(handle)}

    first, second = rows("a"), rows("b")
    assert set(second) == {"dnn", "baseline"}
    for key in ("p_g", "selected_score", "after_filter", "hypotheses"):
        assert first["baseline"][key] == second["baseline"][key]
    assert not (tmp_path / "b" / "trials.partial.csv").exists()


def test_s7_reachability_uses_the_station_kinematics_built_once(tmp_path):
    """`kinematics_fn` (the CLI passes systems.station.station_kinematics) decides S7's IK."""
    from vhgrasp.robot.kinematics import ObstacleBox

    built = []

    def walled_in(station_config):
        built.append(station_config.object_name)
        # A box over the sphere's place: no hand pose near the object keeps clear of it.
        return station_kinematics(StationConfig(), extra_obstacles=(ObstacleBox((0.5, 0.5, 0.6), (0.66, -0.20, 0.2)),))

    common = ["--names", "sphere", "--touches", "1", "--trials", "2", "--seed", "5", "--scorer", "baseline",
              "--reachability", "ik", "--top-k", "5", "--no-progress", "--cache", str(tmp_path / "cache")]

    def trials(folder):
        with open(tmp_path / folder / "trials.csv") as handle:
            return list(csv.DictReader(handle))

    assert evaluate_options(common + ["--out", str(tmp_path / "free")]) == 0
    assert any(t["selected_planner"] for t in trials("free"))
    assert evaluate_options(common + ["--out", str(tmp_path / "walled")], kinematics_fn=walled_in) == 0
    assert built == ["sphere"]  # once for the run, not per observation
    assert all(not t["selected_planner"] and "reachable" in t["reason"] for t in trials("walled"))


def test_missing_or_mismatched_checkpoint_gives_the_scorer_error(tmp_path):
    base = ["--names", "sphere", "--out", str(tmp_path / "r"), "--no-progress"]
    with pytest.raises(CheckpointNotFoundError, match="vhgrasp train"):
        evaluate_options(base + ["--checkpoint", str(tmp_path / "none.pt")])
    from vhgrasp.learning.scorer import DnnScorer

    other = tiny_checkpoint(tmp_path / "other.pt")
    with pytest.raises(FeatureConfigMismatchError, match="grid_size"):
        DnnScorer(other, expected_feature_config=FeatureConfig())
    with pytest.raises(ObjectError, match="unknown object"):
        evaluate_options(["--names", "no-such-object", "--out", str(tmp_path / "r"), "--checkpoint", str(other)])


def evaluate_cached_baseline(tmp_path, out: str) -> int:
    """`vhgrasp evaluate` (run_evaluate) of one baseline observation of the fake sphere, cached in
    tmp_path/cache, its report in tmp_path/out."""
    return evaluate_options(["--names", "sphere", "--touches", "1", "--trials", "1", "--seed", "5", "--scorer",
                             "baseline", "--reachability", "none", "--no-progress", "--cache", str(tmp_path / "cache"),
                             "--out", str(tmp_path / out)])


def test_a_planted_cache_entry_is_not_loaded_but_observed_again(tmp_path):
    import pickle

    CALLS.clear()
    assert evaluate_cached_baseline(tmp_path, "a") == 0
    entry = next((tmp_path / "cache").glob("*.pkl"))
    marker = tmp_path / "the planted file ran"
    entry.write_bytes(pickle.dumps({"evil": RunsCodeWhenLoaded(marker)}))
    with pytest.warns(UserWarning, match="not signed"):
        assert evaluate_cached_baseline(tmp_path, "b") == 0
    assert not marker.exists()
    assert len(CALLS) == 2  # observed again, and the entry written again, signed
    assert read_signed(entry)["kept"]


def test_cached_observation_is_replanned_when_the_planning_settings_change(tmp_path, monkeypatch):
    from vhgrasp.evaluation import cache as evaluation_cache
    from vhgrasp.grasping import filtering

    plans = []
    original_plan = filtering.plan_and_filter
    monkeypatch.setattr(filtering, "plan_and_filter", lambda *a, **k: plans.append(1) or original_plan(*a, **k))
    CALLS.clear()
    for out in ("a", "b"):  # the second run replays the cache: no observation, no planning
        assert evaluate_cached_baseline(tmp_path, out) == 0
    assert len(CALLS) == 1 and len(plans) == 1
    # Other planning settings (a hand, planner or label change): the cached simulation is
    # reused and the hypotheses are planned again, once.
    monkeypatch.setattr(evaluation_cache, "planning_key", lambda filter_config=None: "other hand")
    for out in ("c", "d"):
        assert evaluate_cached_baseline(tmp_path, out) == 0
    assert len(CALLS) == 1 and len(plans) == 2
    assert read_signed(next((tmp_path / "cache").glob("*.pkl")))["planning_key"] == "other hand"


def test_cached_observation_is_observed_again_when_the_touches_would_go_elsewhere(tmp_path, monkeypatch):
    import dataclasses

    from vhgrasp.perception import exploration

    CALLS.clear()
    assert evaluate_cached_baseline(tmp_path, "a") == 0
    assert len(CALLS) == 1

    @dataclasses.dataclass(frozen=True)
    class OtherTouches(exploration.ExplorationConfig):
        aim_at_observed_surface: bool = False

    monkeypatch.setattr(exploration, "ExplorationConfig", OtherTouches)
    assert evaluate_cached_baseline(tmp_path, "b") == 0
    assert len(CALLS) == 2 and len(list((tmp_path / "cache").glob("*.pkl"))) == 2


def test_oracle_selects_by_the_ground_truth_and_is_the_ceiling(tmp_path):
    """The oracle picks the survivor of the highest true P_G: never worse than a scorer that
    does not see the truth, on the same observation; lift mode refuses it."""
    checkpoint = tiny_checkpoint(tmp_path / "tiny.pt")
    common = ["--names", "sphere", "--touches", "1", "--trials", "2", "--seed", "2", "--checkpoint", str(checkpoint),
              "--reachability", "none", "--no-progress", "--perturbations", "40", "--cache", str(tmp_path / "cache")]
    assert evaluate_options(common + ["--scorer", "dnn,baseline,oracle", "--out", str(tmp_path / "report")]) == 0
    with open(tmp_path / "report" / "trials.csv") as handle:
        trials = list(csv.DictReader(handle))
    by_trial = {}
    for row in trials:
        by_trial.setdefault(row["trial"], {})[row["scorer"]] = row
    assert len(by_trial) == 2
    for rows in by_trial.values():
        oracle = rows["oracle"]
        # Its own estimate of the chosen grasp's P_G is the best of all survivors', and the
        # shared re-judgement agrees with it up to the draw of 40 perturbations.
        assert float(oracle["selected_score"]) >= max(float(rows[s]["p_g"]) for s in ("dnn", "baseline")) - 0.15
        assert float(oracle["p_g"]) >= float(oracle["selected_score"]) - 0.25
    # Without the arm check the oracle takes the survivor of the highest cached ground truth.
    best = sorted(max(read_signed(p)["oracle_scores"]) for p in (tmp_path / "cache").glob("*.pkl"))
    assert sorted(float(rows["oracle"]["selected_score"]) for rows in by_trial.values()) == pytest.approx(best)
    # The cached labels are reused (same perturbation count): the same selection again.
    assert evaluate_options(common + ["--scorer", "oracle", "--out", str(tmp_path / "again")]) == 0
    with open(tmp_path / "again" / "trials.csv") as handle:
        again = {r["trial"]: r for r in csv.DictReader(handle)}
    assert all(again[t]["selected_score"] == by_trial[t]["oracle"]["selected_score"] for t in by_trial)
    assert "oracle" in (tmp_path / "report" / "results.md").read_text()
    with pytest.raises(EvaluationError, match="only in fc mode"):
        EvaluationConfig(scorers=("dnn", "oracle"), mode="lift")


def test_dnn_check_shares_the_network_and_reorders_its_best_by_the_estimate(tmp_path):
    """dnn+check selects max(network P_G x P_G on the estimate) among the network's best
    --check-top, recomputed here from the cached observation; its selected_score is the network's."""
    from vhgrasp.evaluation.evaluate import parse_pose_text
    from vhgrasp.learning.scorer import DnnScorer
    from vhgrasp.grasping.selection import EstimateCheck, checked_selection_values, select_best

    checkpoint = tiny_checkpoint(tmp_path / "tiny.pt")
    assert evaluate_options(["--names", "sphere", "--touches", "1", "--trials", "2", "--seed", "4", "--checkpoint",
                             str(checkpoint), "--reachability", "none", "--no-progress", "--check-top", "8",
                             "--scorer", "dnn,dnn+check", "--out", str(tmp_path / "report"),
                             "--cache", str(tmp_path / "cache")]) == 0
    with open(tmp_path / "report" / "trials.csv") as handle:
        trials = list(csv.DictReader(handle))
    assert {t["scorer"] for t in trials} == {"dnn", "dnn+check"}
    dnn = DnnScorer(checkpoint, device="cpu")
    for path in sorted((tmp_path / "cache").glob("*.pkl")):
        prepared = read_signed(path)
        seed = int(path.name.split("_")[1])
        rows = {t["scorer"]: t for t in trials if int(t["object_seed"]) == seed}
        scores = dnn.score_poses(prepared["gpis"], prepared["poses"])
        values, on_estimate = checked_selection_values(scores, prepared["poses"], prepared["mesh"],
                                                       EstimateCheck(top_k=8, seed=seed))
        index, _ = select_best(values)
        np.testing.assert_allclose(parse_pose_text(rows["dnn+check"]["selected_pose"]), prepared["poses"][index],
                                   atol=1e-5)
        assert float(rows["dnn+check"]["estimate_p_g"]) == pytest.approx(on_estimate[index])
        assert float(rows["dnn+check"]["selected_score"]) == pytest.approx(scores[index], abs=1e-6)
        assert float(rows["dnn+check"]["selected_score"]) <= float(rows["dnn"]["selected_score"]) + 1e-9
        assert rows["dnn"]["estimate_p_g"] == "nan"


def seen_only_as_a_box(config: FakeStation, touches: int, seed: int = 0, gpis_config=None):
    """fake_observe of the object named "box"; any other object is not seen (a pipeline failure,
    at once). Module-level, so that worker processes unpickle it by reference."""
    if config.object_name != "box":
        raise ValueError("nothing seen (fake)")
    return fake_observe(config, touches, seed, gpis_config)


def test_workers_give_the_rows_and_partial_reports_of_one_worker_in_its_order(tmp_path):
    """Observations in 2 "spawn" workers (a DnnScorer built from the checkpoint path in the
    worker): the same trial rows, every field but `seconds`, in the one-worker order; each
    partial report in that order too (the instant failures usually finish before the
    observation with a grasp); the worker writes the cache file."""
    import dataclasses

    from vhgrasp.evaluation.evaluate import evaluate_objects
    from vhgrasp.learning.scorer import DnnScorer

    dnn = DnnScorer(tiny_checkpoint(tmp_path / "tiny.pt"), device="cpu")
    # One observation with a grasp (a small marching-cubes grid, few perturbations), two without.
    config = EvaluationConfig(touches=(0, 1), trials=1, scorers=("dnn", "baseline"), seed=3, reachability="none",
                              mesh_resolution=16, perturbations=20)
    runs = {}
    for workers in (1, 2):
        partial, logged = [], []
        result = evaluate_objects(["sphere", "box", "cylinder"], seen_only_as_a_box, config, dnn=dnn, progress=False,
                                  kinematics_fn=station_arm, log=logged.append, on_observation=partial.append,
                                  workers=workers,
                                  cache_dir=tmp_path / "cache" if workers == 2 else None)
        runs[workers] = dict(
            # repr: NaN equals NaN, and a float only its exact self.
            trials=[{k: repr(v) for k, v in dataclasses.asdict(t).items() if k != "seconds"} for t in result.trials],
            partial=[[(t.object, t.touches, t.scorer) for t in rows] for rows in partial], log=sorted(logged), rows=result.rows)
    one, two = runs[1], runs[2]
    assert [(r["object"], r["touches"], r["scorer"]) for r in one["trials"]] == [
        (repr(name), repr(k), repr(s)) for name in ("sphere", "box", "cylinder") for k in (0, 1)
        for s in ("dnn", "baseline")]
    assert [r["reason"] for r in one["trials"] if r["object"] != "'box'"] == [repr("ValueError: nothing seen (fake)")] * 8
    assert all(int(r["after_filter"]) > 0 and r["selected_pose"] != "''" and float(r["p_g"]) >= 0
               for r in one["trials"] if r["object"] == "'box'")
    assert two["trials"] == one["trials"]  # every field, float for float, but the seconds
    assert two["rows"] == one["rows"] and two["log"] == one["log"]  # results.csv; the log lines, in any order
    # A partial report after each observation: the rows finished so far, in the one-worker order.
    order = one["partial"][-1]
    assert len(two["partial"]) == 3 and two["partial"][-1] == order
    assert all(rows == sorted(rows, key=order.index) for rows in two["partial"])
    assert len(list((tmp_path / "cache").glob("*.pkl"))) == 2  # the observation with a grasp, at 0 and 1 touch


def test_bad_workers_is_a_one_line_error_before_any_work(tmp_path, capsys):
    from apps.cli import main
    from vhgrasp.evaluation.evaluate import evaluate_objects, parse_workers

    assert parse_workers("2") == 2 and parse_workers(1) == 1
    for bad in ("0", "-1", "two", "1.5", "", 0, 1.5, True):
        with pytest.raises(EvaluationError, match="--workers"):
            parse_workers(bad)
    for mode in ("fc", "lift"):
        for bad in ("0", "two"):
            code = main(["evaluate", "--mode", mode, "--workers", bad, "--out", str(tmp_path / "r"), "--no-progress"])
            error = capsys.readouterr().err
            assert code == 2 and error.count("\n") == 1 and error.startswith("vhgrasp evaluate: --workers")
    assert not (tmp_path / "r").exists()
    CALLS.clear()
    with pytest.raises(EvaluationError, match="workers"):
        evaluate_objects(["sphere"], fake_observe, EvaluationConfig(scorers=("baseline",)), workers=0,
                         kinematics_fn=station_arm)
    # A function workers cannot import (a lambda) is refused before any observation too.
    with pytest.raises(EvaluationError, match="module-level"):
        evaluate_objects(["sphere"], fake_observe, EvaluationConfig(scorers=("baseline",), trials=2), workers=2,
                         station_config_fn=lambda **kwargs: FakeStation(**kwargs), progress=False,
                         kinematics_fn=station_arm)
    assert CALLS == []


def test_the_cache_key_holds_the_station_so_a_noisy_camera_is_not_served_a_perfect_view(tmp_path):
    import dataclasses

    from systems.station import StationConfig
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.evaluation.cache import cache_path

    noisy = StationConfig()
    plain = dataclasses.replace(noisy, camera=dataclasses.replace(
        noisy.camera, depth_noise=dataclasses.replace(noisy.camera.depth_noise, enabled=False)))
    config = EvaluationConfig()
    paths = {cache_path(tmp_path, "cylinder", 3, 1, None, config, station) for station in (plain, noisy, plain)}
    assert len(paths) == 2


def test_evaluate_takes_a_station_file_and_refuses_a_bad_one_up_front(tmp_path, capsys, monkeypatch):
    import functools

    from apps import lift_evaluation
    from apps.cli import main
    from vhgrasp.evaluation import evaluate
    from vhgrasp.evaluation import report as evaluation_report

    noisy = tmp_path / "perfect.yaml"  # the file's setting against the default (noise on)
    noisy.write_text("camera:\n  depth_noise:\n    enabled: false\n")
    seen = {}

    def recording_run(config, observe_fn, *, station_config_fn, **kwargs):
        seen["station"] = station_config_fn(object_name="cylinder", objects_dir=None, object_seed=4)
        assert isinstance(station_config_fn, functools.partial)  # workers can receive it
        return 0

    monkeypatch.setattr(evaluate, "run_evaluate", recording_run)
    assert main(["evaluate", "--config", str(noisy), "--out", str(tmp_path / "report")]) == 0
    assert not seen["station"].camera.depth_noise.enabled and seen["station"].object_seed == 4
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera:\n  depth_noise:\n    axial_base: -1\n")
    assert main(["evaluate", "--config", str(bad), "--out", str(tmp_path / "report2")]) == 2
    assert "axial_base" in capsys.readouterr().err
    # The closed loop runs the same station: the scenario's pipeline, with the file's camera.
    monkeypatch.setattr(lift_evaluation, "evaluate_lift", lambda objects, config, pipeline, **kwargs:
                        seen.update(lift=pipeline) or SimpleNamespace(trials=[], rows=[]))
    monkeypatch.setattr(evaluation_report, "write_report", lambda result, config, out: {})
    monkeypatch.setattr(evaluation_report, "markdown_report", lambda result, config: "")
    assert main(["evaluate", "--mode", "lift", "--config", str(noisy), "--names", "cylinder", "--scorer", "baseline",
                 "--out", str(tmp_path / "r3")]) == 0
    assert not seen["lift"].station.camera.depth_noise.enabled


def test_observations_use_the_networks_gpis_settings_with_the_stations_table():
    """The kernel and noises of the network's training data make the features; the support plane
    bounds only the mesh, and is the station's table top whatever the training data recorded."""
    from vhgrasp.evaluation.evaluate import observation_gpis_config
    from vhgrasp.perception.gpis import GpisConfig

    recorded = dict(dataclasses.asdict(GpisConfig()), floor_z=None, surface_noise=0.02)
    used = observation_gpis_config(recorded)
    assert used["floor_z"] == GpisConfig().floor_z == 0.0
    assert used["surface_noise"] == 0.02 and recorded["floor_z"] is None  # the rest kept, the record untouched
    assert observation_gpis_config(None) is None


def test_cached_baseline_scores_and_oracle_labels_carry_the_hands_closing_rule(monkeypatch):
    """A cache written while the fingers stopped at the table must not serve its baseline scores
    and oracle labels to a hand whose fingers slide along it (and the other way round)."""
    import functools

    from vhgrasp.robot import hand
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.evaluation.cache import oracle_key, planning_key

    config = EvaluationConfig()
    sliding = (planning_key(), oracle_key(config))
    monkeypatch.setattr(hand, "ClosingConfig", functools.partial(hand.ClosingConfig, fingers_stop_at_table=True))
    stopping = (planning_key(), oracle_key(config))
    assert sliding[0] != stopping[0] and sliding[1] != stopping[1]
    monkeypatch.undo()
    assert (planning_key(), oracle_key(config)) == sliding


class Interrupted(Exception):
    """A run ending in the middle (kill -9 leaves what the partial report had written)."""


def test_an_fc_run_resumed_from_its_partial_trials_equals_an_uninterrupted_one(tmp_path):
    """The partial trials are written (atomically) after each observation; a run killed after its
    second goes on from `trials.partial.csv` (`made`), observing only the third, and its report
    equals the uninterrupted run's, row for row but the seconds."""
    from vhgrasp.evaluation.evaluate import evaluate_objects
    from vhgrasp.evaluation.report import read_partial_trials, write_partial_trials

    config = EvaluationConfig(touches=(0, 1), trials=3, scorers=("baseline",), seed=2, reachability="none",
                              mesh_resolution=16, perturbations=10)
    run = dict(progress=False, log=lambda line: None, kinematics_fn=station_arm)
    CALLS.clear()
    whole = evaluate_objects(["sphere"], fake_observe, config, **run)
    assert len(CALLS) == 3

    def partial_then_die(trials):
        write_partial_trials(trials, tmp_path, "settings")
        if len(trials) == 4:  # two observations of two touch counts
            raise Interrupted

    with pytest.raises(Interrupted):
        evaluate_objects(["sphere"], fake_observe, config, on_observation=partial_then_die, **run)
    made, settings = read_partial_trials(tmp_path)
    assert settings == "settings" and [(t.trial, t.touches) for t in made] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    CALLS.clear()
    resumed = evaluate_objects(["sphere"], fake_observe, config, made=made, **run)
    assert [c[1] for c in CALLS] == [whole.trials[-1].object_seed]  # the third observation only
    strip = lambda trials: [{k: repr(v) for k, v in dataclasses.asdict(t).items() if k != "seconds"} for t in trials]
    assert strip(resumed.trials) == strip(whole.trials) and resumed.rows == whole.rows
    # With another scorer the made rows are incomplete: every observation is made again.
    CALLS.clear()
    evaluate_objects(["sphere"], fake_observe, dataclasses.replace(config, scorers=("baseline", "oracle")),
                     made=made, **run)
    assert len(CALLS) == 3


def test_vhgrasp_evaluate_resumes_an_interrupted_fc_run(monkeypatch, tmp_path, capsys):
    """`vhgrasp evaluate --resume` in fc mode: the run dies (KeyboardInterrupt, the machine going
    away) at its third observation; without --resume its folder is not overwritten, with another
    seed it is not resumed, and with --resume only the missing observation is made and
    results.csv and trials.csv equal those of an uninterrupted run (but the seconds)."""
    from apps import reconstruct
    from apps.cli import main

    calls = []

    def observe_until_killed(config, touches, seed=0, gpis_config=None):
        if len(calls) == 2 and not observe_until_killed.resumed:
            raise KeyboardInterrupt
        calls.append(config.object_seed)
        return fake_observation(config, touches)

    observe_until_killed.resumed = False
    monkeypatch.setattr(reconstruct, "observe", observe_until_killed)
    command = ["evaluate", "--names", "sphere", "--trials", "3", "--touches", "0,1", "--scorer", "baseline",
               "--reachability", "none", "--perturbations", "10", "--seed", "2", "--no-progress"]
    out = tmp_path / "fc"
    assert main(command + ["--out", str(out)]) == 130  # Ctrl-C: exit code 130
    assert "go on with --resume" in capsys.readouterr().err
    assert (out / "trials.partial.csv").is_file() and (out / "trials.partial.settings").is_file()
    assert main(command + ["--out", str(out)]) == 2 and "add --resume" in capsys.readouterr().err
    assert main(command + ["--out", str(out), "--resume", "--seed", "5"]) == 2
    assert "other settings" in capsys.readouterr().err
    observe_until_killed.resumed = True
    assert main(command + ["--out", str(out), "--resume"]) == 0
    assert len(calls) == 3 and not (out / "trials.partial.csv").exists()
    assert main(command + ["--out", str(tmp_path / "whole")]) == 0

    def table(path):
        with open(path) as handle:
            return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(handle)]

    for name in ("results.csv", "trials.csv", "comparisons.csv"):
        assert table(out / name) == table(tmp_path / "whole" / name), name


ASKED = []


def observe_asked(config: FakeStation, touches: int, seed: int = 0, gpis_config=None, exploration=None,
                  touch_targets=None):
    """`fake_observe`, keeping what S2 was asked: its rule and the targets of the camera's view."""
    observation = fake_observe(config, touches, seed, gpis_config)
    targets = None if touch_targets is None else touch_targets(fake_observation(config, 0).gpis)
    ASKED.append((None if exploration is None else exploration.rule, targets))
    return observation


@pytest.mark.parametrize("rule", ["variance", "random", "grasp_contacts"])
def test_the_touch_rule_reaches_s2_and_aims_at_the_networks_best_grasps(tmp_path, rule):
    """`--touch-rule`: the paper's rule leaves the observation as it always was; "random" and
    "grasp_contacts" reach S2, the latter with targets where the fingers of the network's best
    grasps on the camera's estimate meet it."""
    from vhgrasp.grasping.sdf import ObjectSdf

    checkpoint = tiny_checkpoint(tmp_path / "tiny.pt")
    ASKED.clear()
    assert evaluate_options(["--names", "sphere", "--touches", "0,1", "--trials", "1", "--scorer", "dnn",
                             "--out", str(tmp_path / "report"), "--checkpoint", str(checkpoint), "--reachability",
                             "none", "--no-progress", "--touch-rule", rule], observe_fn=observe_asked) == 0
    ((asked_rule, targets),) = ASKED
    assert asked_rule == (None if rule == "variance" else rule)
    if rule != "grasp_contacts":
        assert targets is None
        return
    # On the 0-touch estimate (the camera's), as the evaluation planned it (mesh resolution 48).
    estimate = fake_observation(FakeStation(object_seed=fake_seed(tmp_path)), 0).gpis.surface_mesh(48)
    assert len(targets) >= 3
    assert np.abs(ObjectSdf.from_mesh(estimate).distance(targets)).max() < 0.005


def fake_seed(tmp_path) -> int:
    with open(tmp_path / "report" / "trials.csv") as handle:
        return int(next(csv.DictReader(handle))["object_seed"])


def test_aiming_the_touches_at_grasps_needs_a_network():
    with pytest.raises(EvaluationError, match="touch_rule 'grasp_contacts' aims"):
        EvaluationConfig(scorers=("baseline",), touch_rule="grasp_contacts")
    with pytest.raises(EvaluationError, match="touch_rule must be one of"):
        EvaluationConfig(touch_rule="best")


def test_a_report_folders_trials_file_is_the_whole_table_before_the_partial_one(tmp_path):
    from vhgrasp.evaluation.report import PARTIAL_TRIALS, report_trials_file

    assert report_trials_file(tmp_path) is None
    (tmp_path / PARTIAL_TRIALS).write_text("")
    assert report_trials_file(tmp_path) == tmp_path / PARTIAL_TRIALS  # a run still going
    (tmp_path / "trials.csv").write_text("")
    assert report_trials_file(tmp_path) == tmp_path / "trials.csv"


def test_the_settings_fingerprint_of_a_run_whose_touches_aim_at_the_networks_grasps():
    """`vhgrasp evaluate --touch-rule grasp_contacts` fingerprints its settings (for --resume)
    with the key's fields neutral, and that neutral form still holds a network scorer."""
    from vhgrasp.evaluation.evaluate import fc_settings

    aimed = fc_settings(EvaluationConfig(scorers=("dnn", "baseline"), touch_rule="grasp_contacts"), "station")
    assert aimed == fc_settings(EvaluationConfig(scorers=("dnn+check",), touch_rule="grasp_contacts"), "station")
    assert aimed != fc_settings(EvaluationConfig(scorers=("dnn", "baseline")), "station")
