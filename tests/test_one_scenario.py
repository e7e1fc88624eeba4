"""One scenario, one root: `generate` and `train` start from the Scenario that `run`, `demo`
and `evaluate` start from (systems/scenario.py), one `random_seed` sets the seeds no document
sets, the scenes are observed in the scenario's station and the manifest records it, and
the generation's settings (touch counts, the labels' closing) are the scenario's.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import sys
import types

import numpy as np
import pytest

from apps import cli
from apps import scenes
from systems.pipeline import PipelineConfig
from systems.scenario import Scenario, load_scenario
from vhgrasp.config import dump_config, load_config
from vhgrasp.grasping.filter_config import FilterConfig
from vhgrasp.evaluation.evaluate import EvaluationConfig
from vhgrasp.learning import dataset
from vhgrasp.learning.dataset import DatasetError, SceneSpec, generate_dataset, plan_scenes, synthetic_scene
from vhgrasp.learning.generation_config import GenerationSettings, SceneConfig
from vhgrasp.learning.train_config import TrainConfig
from vhgrasp.paths import CONFIGS_DIR
from vhgrasp.perception.depth_noise import DepthNoiseConfig
from vhgrasp.robot.hand import ClosingConfig, default_hand
from vhgrasp.robot.station_config import StationConfig

PERFECT_DEPTH = CONFIGS_DIR / "perfect_depth.yaml"
# What the manifest's scene_settings of a default `vhgrasp generate` hold (a resumed or
# extended dataset compares them: a new key would refuse every existing dataset).
DEFAULT_SCENE_SETTINGS = {"xy_jitter", "mesh_resolution", "max_samples_per_scene", "surface_planner", "filter",
                          "gpis", "planners", "labels", "touch_contacts", "depth_noise"}


def parse(argv: list[str]):
    return cli.build_parser().parse_args(argv)


def seeds(scenario: Scenario) -> tuple[int, int, int, int]:
    return (scenario.pipeline.seed, scenario.evaluation.seed, scenario.generation.seed, scenario.training.seed)


# -- random_seed -----------------------------------------------------------------------------

def test_random_seed_sets_the_derived_seeds_and_its_default_leaves_them_as_they_are():
    assert Scenario().random_seed == 0 and seeds(Scenario()) == (0, 0, 0, 0)
    assert load_scenario(text="{random_seed: 0}") == Scenario()
    seven = load_scenario(text="{random_seed: 7}")
    assert seeds(seven) == (7, 7, 7, 7)
    assert seven.pipeline.station == seven.station  # still the scenario's station
    # Nothing but the seeds changes.
    assert seven == dataclasses.replace(Scenario(), random_seed=7, pipeline=PipelineConfig(seed=7),
                                        evaluation=EvaluationConfig(seed=7), generation=GenerationSettings(seed=7),
                                        training=TrainConfig(seed=7))


def test_a_seed_a_document_sets_wins_over_random_seed_in_any_order(tmp_path):
    explicit = tmp_path / "explicit.yaml"
    explicit.write_text("pipeline: {seed: 3}\n")
    random = tmp_path / "random.yaml"
    random.write_text("random_seed: 7\n")
    for files in ([explicit, random], [random, explicit]):
        assert seeds(load_scenario(files)) == (3, 7, 7, 7)
    assert seeds(load_scenario([random], "{evaluation: {seed: 0}, training: {seed: 2}}")) == (7, 0, 7, 2)
    assert seeds(load_scenario(text="{pipeline: {seed: 3}}")) == (3, 0, 0, 0)  # no random_seed: nothing derived


def test_a_seed_option_wins_over_the_scenario(monkeypatch, tmp_path):
    text = "{random_seed: 7}"
    assert cli.pipeline_config_from_arguments(parse(["run", "--scenario-text", text])).seed == 7
    assert cli.pipeline_config_from_arguments(parse(["run", "--scenario-text", text, "--seed", "5"])).seed == 5
    evaluation = cli.evaluation_scenario_from_arguments(parse(["evaluate", "--scenario-text", text])).evaluation
    assert evaluation.seed == 7
    assert cli.evaluation_scenario_from_arguments(parse(["evaluate", "--scenario-text", text, "--seed", "4"])
                                                  ).evaluation.seed == 4
    generated = _generate_configs(monkeypatch, tmp_path, [["--scenario-text", text], ["--scenario-text", text,
                                                                                     "--seed", "3"], []])
    assert [config.seed for config, _ in generated] == [7, 3, 0]
    net = tmp_path / "seed.yaml"
    net.write_text("seed: 9\n")
    trained = _train_configs(monkeypatch, tmp_path, [["--scenario-text", text],
                                                    ["--scenario-text", text, "--seed", "2"],
                                                    ["--scenario-text", text, "--config", str(net)], []])
    assert [config.seed for config in trained] == [7, 2, 9, 0]


# -- generate: the scenario's station and generation --------------------------------------------

def _generate_configs(monkeypatch, tmp_path, argvs) -> list[tuple]:
    """(GenerationConfig, scene function) that `vhgrasp generate` hands to run_generate, per argv."""
    seen = []
    monkeypatch.setattr(dataset, "run_generate", lambda config, scene_fn: seen.append((config, scene_fn)) or 0)
    for i, argv in enumerate(argvs):
        assert cli.main(["generate", "--names", "cylinder", "--out", str(tmp_path / f"g{i}"), *argv]) == 0
    return seen


def test_generate_observes_in_the_scenarios_station_and_records_its_depth_noise(monkeypatch, tmp_path):
    """A perfect-depth scenario: every scene's station has the noise off (the one `observe`
    receives), and the manifest says so; resuming that folder with the default (noisy)
    station is refused. The default station's manifest holds what it always held."""
    observed = []

    def observe(config, touches, seed, gpis_config):
        observed.append(config)
        raise ValueError("the test's stand-in for the camera sees nothing (a scene error: the scene is skipped)")

    monkeypatch.setattr(scenes, "observe", observe)
    perfect, noisy = tmp_path / "perfect", tmp_path / "noisy"
    argv = ["generate", "--names", "cylinder", "--scenes", "2", "--no-progress"]
    assert cli.main([*argv, "--out", str(perfect), "--scenario", str(PERFECT_DEPTH)]) == 0
    assert len(observed) == 2 and not any(config.camera.depth_noise.enabled for config in observed)
    assert {config.object_name for config in observed} == {"cylinder"}
    settings = dataset.read_manifest(perfect)["scene_settings"]
    assert settings["depth_noise"] == dict(dataclasses.asdict(DepthNoiseConfig()), enabled=False)
    assert load_config(StationConfig, data=settings["station"]) == load_scenario([PERFECT_DEPTH]).station

    assert cli.main([*argv, "--out", str(noisy)]) == 0
    assert observed[-1].camera.depth_noise.enabled
    settings = dataset.read_manifest(noisy)["scene_settings"]
    assert set(settings) == DEFAULT_SCENE_SETTINGS and settings["depth_noise"]["enabled"]
    assert settings["labels"]["closing"] == dataclasses.asdict(ClosingConfig())

    assert cli.main([*argv, "--out", str(perfect)]) == 2  # the noisy station over the perfect-depth data


def test_each_scene_puts_its_object_spot_and_yaw_into_the_scenarios_station():
    station = load_scenario([PERFECT_DEPTH], "{station: {object_name: box, object_yaw: 1.0, object_seed: 5, "
                                             "object_xy: [0.70, -0.10], friction: {object_table: 0.5}}}").station
    spec = SceneSpec(object_name="cylinder", objects_dir=None, seed=11, touches=1, object_seed=3)
    config = scenes.scene_station_config(spec, np.random.default_rng(1), scenes.DEFAULT_SETTINGS, station)
    assert (config.object_name, config.object_seed, config.objects_dir) == ("cylinder", 3, None)
    assert not config.camera.depth_noise.enabled and config.friction.object_table == 0.5
    assert np.all(np.abs(np.subtract(config.object_xy, (0.70, -0.10))) <= 0.03) and config.object_yaw != 1.0
    # The default station is StationConfig(): the same draws give the same station.
    assert scenes.scene_station_config(spec, np.random.default_rng(1)) == scenes.scene_station_config(
        spec, np.random.default_rng(1), station=StationConfig())
    # The manifest's station: what the scenes share, not what each sets.
    recorded = scenes.station_settings(station)["station"]
    assert "object_xy" in recorded and "object_table" in recorded and "enabled: false" in recorded
    assert "object_name" not in recorded and "object_yaw" not in recorded and "object_seed" not in recorded
    assert "station" not in scenes.station_settings(load_scenario([CONFIGS_DIR / "demo.yaml"]).station)
    # Worker processes and Ray tasks receive the scene function with its station.
    generator = scenes.SceneGenerator(scenes.DEFAULT_SETTINGS, station)
    assert pickle.loads(pickle.dumps(generator)) == generator


def test_generation_settings_are_the_scenarios_and_the_options_go_over_them(monkeypatch, tmp_path):
    text = ("{generation: {touches: [2, 3], scenes_per_variant: 2, scene: {max_samples_per_scene: 17, "
            "closing: {fingers_stop_at_table: true}}}}")
    (config, scene_fn), (optioned, optioned_fn), (default, default_fn) = _generate_configs(
        monkeypatch, tmp_path, [["--scenario-text", text],
                                ["--scenario-text", text, "--max-samples-per-scene", "5", "--scenes-per-variant", "1"],
                                []])
    assert (config.touches, config.scenes_per_variant, scene_fn.scene_settings.max_samples_per_scene) == ((2, 3), 2, 17)
    assert scene_fn.settings()["labels"]["closing"]["fingers_stop_at_table"] and "closing" not in scene_fn.settings()
    assert (optioned.scenes_per_variant, optioned_fn.scene_settings.max_samples_per_scene) == (1, 5)
    assert (default.touches, default.scenes_per_variant, default.seed) == ((1, 5), 4, 0)
    assert default_fn.scene_settings == SceneConfig() and default_fn.station == StationConfig()
    # The plan draws each scene's touches from the range, and the manifest records it.
    monkeypatch.undo()
    planned = []
    monkeypatch.setattr(dataset, "_generate_into", lambda config, specs, scene_fn, generation:
                        planned.append((specs, generation)) or 0)
    assert dataset.run_generate(config, scene_fn=None) == 0
    specs, generation = planned[0]
    assert generation["touches"] == [2, 3] and {spec.touches for spec in specs} <= {2, 3}


def test_fingers_stop_at_table_reaches_the_labels_hand():
    assert scenes._hand(ClosingConfig()) is default_hand()
    hand = scenes._hand(load_scenario(text="{generation: {scene: {closing: {fingers_stop_at_table: true}}}}")
                        .generation.scene.closing)
    assert hand.params.fingers_stop_at_table and hand is not default_hand()


def test_a_replan_in_another_station_than_its_source_is_refused(tmp_path, capsys):
    source = tmp_path / "source"
    generate_dataset(source, plan_scenes(["cylinder"], 2, seed=1), synthetic_scene, scenes_per_shard=2,
                     progress=False, generation={"seed": 1, "objects": ["cylinder"]})
    perfect = load_scenario([PERFECT_DEPTH]).station
    noisy = {"scene_settings": scenes.station_settings(StationConfig())}
    scenes.ReplanScene(str(source)).check_source(json.loads(json.dumps(noisy)))
    with pytest.raises(DatasetError, match="observed in another station"):
        scenes.ReplanScene(str(source), station=perfect).check_source(json.loads(json.dumps(noisy)))
    out = tmp_path / "replanned"
    argv = ["generate", "--replan-from", str(source), "--out", str(out), "--scenario", str(PERFECT_DEPTH)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "observed in another station" in err and "--scenario FILE" in err
    assert not out.exists()


# -- train: the scenario's training ------------------------------------------------------------

def _train_configs(monkeypatch, tmp_path, argvs) -> list[TrainConfig]:
    """The TrainConfig that `vhgrasp train` hands to run_train, per argv (no torch imported)."""
    from vhgrasp.learning import train_config

    seen = []
    fake = types.ModuleType("vhgrasp.learning.train")
    fake.run_train = lambda config, data, out, **kwargs: seen.append(config) or 0
    monkeypatch.setitem(sys.modules, "vhgrasp.learning.train", fake)
    monkeypatch.setattr(train_config, "check_train_inputs", lambda **kwargs: None)
    for argv in argvs:
        assert cli.main(["train", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run"), *argv]) == 0
    return seen


def test_train_starts_from_the_scenarios_training(monkeypatch, tmp_path):
    net = tmp_path / "net.yaml"
    net.write_text("batch_size: 8\n")
    text = "{training: {epochs: 3, batch_size: 16}}"
    scenario, over_it, optioned = _train_configs(monkeypatch, tmp_path, [
        ["--scenario-text", text], ["--scenario-text", text, "--config", str(net)],
        ["--scenario-text", text, "--config", str(net), "--batch-size", "4"]])
    assert (scenario.epochs, scenario.batch_size) == (3, 16)
    assert (over_it.epochs, over_it.batch_size) == (3, 8)
    assert (optioned.epochs, optioned.batch_size) == (3, 4)
    # Without a scenario train takes TrainConfig() without loading one: the default scenario's.
    assert Scenario().training == TrainConfig() == _train_configs(monkeypatch, tmp_path, [[]])[0]


# -- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["generate", "train"])
def test_a_bad_scenario_is_one_line_and_exit_code_2(tmp_path, capsys, command):
    data = tmp_path / "data"
    generate_dataset(data, plan_scenes(["cylinder", "box"], 2, seed=1), synthetic_scene, scenes_per_shard=2,
                     progress=False, generation={"seed": 1, "objects": ["cylinder", "box"]})
    out = tmp_path / "out"
    argv = [command, "--out", str(out), *(["--data", str(data)] if command == "train" else ["--names", "cylinder"])]
    bad = tmp_path / "scenario.yaml"
    bad.write_text("generation:\n  scenez: 3\n")
    for extra, start in ((["--scenario", str(bad)], f"{bad}: unknown setting 'generation.scenez'; use one of the valid "
                                                    "settings: "),
                         (["--scenario-text", "{random_seed: -1}"], "--scenario-text: 'random_seed' is -1, outside "
                                                                     "its range 0..4294967295"),
                         (["--scenario-text", "{generation: {touches: [3, 1]}}"], "--scenario-text: "
                                                                                  "'generation.touches' [3, 1] is not "
                                                                                  "a range"),
                         (["--scenario-text", "{training: {epochs: 0}}"], "--scenario-text: 'training.epochs' is 0")):
        assert cli.main([*argv, *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert err.startswith(f"vhgrasp {command}: {start}"), err
        assert not out.exists()


def test_dump_config_is_what_load_config_reads_back():
    station = load_scenario([PERFECT_DEPTH], "{station: {plant: {time_step: 0.001}, table: {size: [1, 1, 0.05]}}}"
                            ).station
    text = dump_config(station, defaults=StationConfig())
    assert "time_step: 0.001" in text and "object_name" not in text
    assert load_config(StationConfig, data=text) == station
    assert dump_config(StationConfig(), defaults=StationConfig()).strip() == "{}"


def test_the_fc_evaluations_filter_is_a_scenario_setting():
    from vhgrasp.evaluation import cache
    from vhgrasp.evaluation.evaluate import EvaluationError, evaluation_planning

    default = load_scenario().evaluation
    assert evaluation_planning(default, 3).filter == FilterConfig(reachability="none")
    steep = load_scenario(text="{evaluation: {filter: {max_approach_angle_deg: 30.0}}}").evaluation
    planning = evaluation_planning(steep, 3)
    assert planning.filter.max_approach_angle_deg == 30.0 and planning.filter.reachability == "none"
    # Another filter is another planning: cached hypotheses of the default one are redone.
    assert cache.planning_key(steep.filter) != cache.planning_key(default.filter) == cache.planning_key()
    with pytest.raises(EvaluationError, match="filter.reachability must be 'none'"):
        EvaluationConfig(filter=FilterConfig(reachability="ik"))


def test_the_judges_fingers_stopping_at_the_table_is_a_scenario_setting(can):
    import numpy as np

    from grasp_frames import top_down
    from vhgrasp.evaluation import cache
    from vhgrasp.evaluation.evaluate import judge_selection
    from vhgrasp.grasping.sdf import ObjectSdf

    sliding = load_scenario().evaluation
    stopping = load_scenario(text="{evaluation: {fingers_stop_at_table: true}}").evaluation
    assert stopping.judge_hand.params.fingers_stop_at_table and not sliding.judge_hand.params.fingers_stop_at_table
    assert cache.oracle_key(stopping) != cache.oracle_key(sliding)
    # A top-down grasp at 8 cm on the 10 cm can: in some perturbations the fingertips reach the
    # table, where the two rules part (P_G 0.75 sliding, 0.74 stopped).
    sdf = ObjectSdf.from_mesh(can)
    sliding_p_g, stopping_p_g = (judge_selection(top_down(0.08), sdf, 3, 1, config)[0]
                                 for config in (sliding, stopping))
    assert stopping_p_g < sliding_p_g
    assert np.isclose(judge_selection(top_down(0.11), sdf, 3, 1, stopping)[0],
                      judge_selection(top_down(0.11), sdf, 3, 1, sliding)[0])  # high on the can: no table
