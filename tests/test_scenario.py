"""Scenarios (systems/scenario.py) and the configuration loader (vhgrasp/config.py).

The committed scenario files hold what they claim; `--scenario` and `--scenario-text` layer
over them and the options over both; `vhgrasp run --scenario configs/demo.yaml` builds the
demo's configuration and `vhgrasp evaluate --scenario configs/paper_evaluation.yaml` the
model card's; a bad file is one line and exit code 2; the station holds Drake's plant and
camera structs with the values the station always had; every configuration is frozen.
"""

from __future__ import annotations

import dataclasses
import pickle
import re
import shlex
import typing
from pathlib import Path

import pytest
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from apps import cli
from systems.pipeline import PipelineConfig
from systems.scenario import Scenario, load_scenario
from vhgrasp.config import ConfigError, load_config
from vhgrasp.perception.depth_noise import DepthNoiseConfig
from vhgrasp.evaluation.evaluate import EvaluationConfig
from vhgrasp.paths import CONFIGS_DIR, REPO_ROOT
from vhgrasp.robot.station_config import HeadCameraConfig, StationConfig

PAPER_OBJECTS = ("cob-yellowsaltcube", "drill", "ele-YcbChipsCan-vhacd", "ele-YcbMustardBottle",
                 "gag-ddg-ycb_077_rubiks_cube", "gag-mujoco-Threshold_Porcelain_Teapot_White", "ele-YcbPear-vhacd",
                 "gag-ddg-kit_Deodorant", "gag-ddg-ycb_055_baseball", "rl-004_sugar_box", "ele-YcbHammer-vhacd",
                 "gag-mujoco-Lutein")
FOUR_SCORERS = ("dnn", "dnn+check", "baseline", "oracle")


def parse(argv: list[str]):
    return cli.build_parser().parse_args(argv)


# -- the committed files -------------------------------------------------------------------

def test_the_demo_scenario_is_the_default_scenario():
    """configs/demo.yaml spells out the demo (the can, canonical pose, one touch, the network,
    seed 0): every setting it does not name is the default."""
    demo = load_scenario([CONFIGS_DIR / "demo.yaml"])
    assert demo == Scenario()
    assert demo.station.object_name == "cylinder" and demo.station.object_seed is None
    assert (demo.pipeline.touches, demo.pipeline.scorer, demo.pipeline.seed, demo.checkpoint) == (1, "dnn", 0, None)


def test_the_paper_evaluation_scenario_holds_the_protocol_and_the_twelve_objects():
    scenario = load_scenario([CONFIGS_DIR / "paper_evaluation.yaml"])
    assert scenario.evaluation == EvaluationConfig(touches=(1,), trials=10, scorers=FOUR_SCORERS, seed=0, mode="fc")
    assert scenario.objects == PAPER_OBJECTS
    assert scenario.station == dataclasses.replace(StationConfig(), objects_dir="../shared/objects")
    assert scenario.pipeline == PipelineConfig(station=scenario.station)
    kinds = load_scenario([CONFIGS_DIR / "paper_kinds_evaluation.yaml"])
    assert kinds.evaluation == scenario.evaluation
    assert kinds.objects == ("configs/paper_kinds.csv",) and (REPO_ROOT / kinds.objects[0]).is_file()


def test_depth_noise_is_the_default_and_perfect_depth_a_scenario_that_changes_it_alone():
    assert Scenario().station.camera.depth_noise.enabled and Scenario().pipeline.station.camera.depth_noise.enabled
    perfect = load_scenario([CONFIGS_DIR / "perfect_depth.yaml"])
    camera = StationConfig().camera
    expected = dataclasses.replace(StationConfig(), camera=dataclasses.replace(
        camera, depth_noise=dataclasses.replace(DepthNoiseConfig(), enabled=False)))
    assert perfect == dataclasses.replace(Scenario(), station=expected)
    assert not perfect.pipeline.station.camera.depth_noise.enabled  # the pipeline runs the scenario's station


# -- layering ------------------------------------------------------------------------------

def test_scenario_text_overrides_the_files_and_the_options_override_both():
    files = [CONFIGS_DIR / "demo.yaml", CONFIGS_DIR / "perfect_depth.yaml"]
    text = "{station: {object_name: box, plant: {time_step: 0.001}}, pipeline: {touches: 3, scorer: baseline}}"
    scenario = load_scenario(files, text)
    assert (scenario.station.object_name, scenario.pipeline.touches, scenario.pipeline.scorer) == ("box", 3, "baseline")
    assert scenario.station.plant.time_step == 0.001
    assert scenario.station.plant.contact_model == "hydroelastic_with_fallback"  # a mapping changes what it names
    assert not scenario.station.camera.depth_noise.enabled  # the second file's setting is kept
    argv = ["run", *[a for f in files for a in ("--scenario", str(f))], "--scenario-text", text]
    config = cli.pipeline_config_from_arguments(parse(argv))
    assert config == scenario.pipeline
    config = cli.pipeline_config_from_arguments(parse([*argv, "--touches", "2", "--seed", "7", "--object", "drill"]))
    assert (config.touches, config.seed, config.station.object_seed, config.station.object_name) == (2, 7, 7, "drill")
    assert config.scorer == "baseline" and not config.station.camera.depth_noise.enabled


def test_a_station_file_of_config_goes_over_the_scenarios_station(tmp_path):
    station_file = tmp_path / "station.yaml"
    station_file.write_text("friction:\n  object_table: 0.5\n")
    config = cli.pipeline_config_from_arguments(parse(
        ["run", "--scenario-text", "{station: {object_name: box}}", "--config", str(station_file)]))
    assert config.station.object_name == "box" and config.station.friction.object_table == 0.5


def test_world_and_reconstruct_run_the_scenarios_station(monkeypatch, tmp_path):
    from apps import reconstruct, world

    seen = {}

    class Done(Exception):
        pass

    def stop(name):
        def record(config, *args, **kwargs):
            seen[name] = (config, args, kwargs)
            raise Done

        return record

    monkeypatch.setattr(world, "run_world", stop("world"))
    monkeypatch.setattr(reconstruct, "reconstruct", stop("reconstruct"))
    with pytest.raises(Done):
        cli.main(["world", "--scenario-text", "{station: {object_name: box, object_yaw: 0.5}}", "--seed", "3"])
    station = seen["world"][0]
    assert (station.object_name, station.object_yaw, station.object_seed) == ("box", 0.5, 3)
    with pytest.raises(Done):
        cli.main(["reconstruct", "--scenario-text", "{pipeline: {touches: 2, seed: 4}, station: {object_name: box}}",
                  "--out", str(tmp_path / "r")])
    station, _, kwargs = seen["reconstruct"]
    assert station.object_name == "box" and kwargs == {"touches": 2, "seed": 4}


# -- the commands' configurations ------------------------------------------------------------

def test_run_with_the_demo_scenario_builds_the_demos_configuration():
    demo = cli.pipeline_config_from_arguments(parse(["demo"]))
    assert cli.pipeline_config_from_arguments(parse(["run", "--scenario", "configs/demo.yaml"])) == demo
    assert demo == PipelineConfig()
    # A setting the demo's file does not hold reaches the run as well: the files are not
    # ignored (the comparison above would also hold for a loader that read nothing).
    other = cli.pipeline_config_from_arguments(parse(["demo", "--scenario-text", "{pipeline: {settle_time: 0.7}}"]))
    assert other != demo and other.settle_time == 0.7


def model_card_command() -> list[str]:
    """The force-closure evaluation command of models/scorer/MODEL_CARD.md ("Metrics"), as argv."""
    card = (REPO_ROOT / "models" / "scorer" / "MODEL_CARD.md").read_text()
    match = re.search(r"^vhgrasp evaluate (--objects .*?)(?:#.*)?$", card.replace("\\\n", " "), re.MULTILINE)
    assert match, "the model card lost its evaluation command"
    return ["evaluate", *shlex.split(match.group(1))]


def test_evaluate_with_the_paper_scenario_is_the_model_cards_command(monkeypatch):
    # The commands check their object folder (the scenario's, relative to the repository root) up front.
    if not Path("../shared/objects/index.csv").is_file():
        pytest.skip("../shared/objects, the paper scenario's object folder, is not on this machine")
    card = cli.evaluation_scenario_from_arguments(parse(model_card_command()))
    scenario = cli.evaluation_scenario_from_arguments(parse(["evaluate", "--scenario", "configs/paper_evaluation.yaml"]))
    assert scenario.evaluation == card.evaluation
    assert scenario.objects == card.objects == PAPER_OBJECTS
    assert scenario.station == card.station and scenario.checkpoint == card.checkpoint
    # The Fig. 4 kinds: the same command with --names configs/paper_kinds.csv.
    argv = model_card_command()
    argv[argv.index("--names") + 1] = "configs/paper_kinds.csv"
    kinds = cli.evaluation_scenario_from_arguments(parse(["evaluate", "--scenario",
                                                          "configs/paper_kinds_evaluation.yaml"]))
    assert kinds == cli.evaluation_scenario_from_arguments(parse(argv))
    # And the command hands it over, its report in out/paper_evaluation unless --out says otherwise.
    from vhgrasp.evaluation import evaluate

    seen = {}
    monkeypatch.setattr(evaluate, "run_evaluate", lambda config, observe_fn, **kwargs: seen.update(
        config=config, **kwargs) or 0)
    # Whatever a real run left in out/paper_evaluation is not this test's (nothing is read from it).
    monkeypatch.setattr(cli, "_unfinished_trials", lambda out, settings, resume: [])
    assert cli.main(["evaluate", "--scenario", "configs/paper_evaluation.yaml", "--workers", "2"]) == 0
    assert seen["config"] == card.evaluation and seen["objects"] == PAPER_OBJECTS and seen["workers"] == 2
    assert str(seen["out"]) == "out/paper_evaluation" and seen["objects_dir"] == "../shared/objects"
    assert seen["station_config_fn"](object_name="drill", objects_dir=None, object_seed=1) == dataclasses.replace(
        scenario.station, object_name="drill", objects_dir=None, object_seed=1)


# -- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "demo", "world", "evaluate"])
def test_a_bad_key_is_one_line_and_exit_code_2(tmp_path, capsys, command):
    bad = tmp_path / "scenario.yaml"
    bad.write_text("pipeline:\n  touches: 1\n  scorrer: dnn\n")
    out = ["--out", str(tmp_path / "r")] if command == "evaluate" else ["--replay", str(tmp_path / "r.html")]
    assert cli.main([command, "--scenario", str(bad), *out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"vhgrasp {command}: {bad}: unknown setting 'pipeline.scorrer'; use one of the valid settings: ")
    assert cli.main([command, "--scenario-text", "{evaluation: {touches: [0, one]}}", *out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"vhgrasp {command}: --scenario-text: 'evaluation.touches[1]' must be an integer, got 'one'")
    assert not (tmp_path / "r").exists() and not (tmp_path / "r.html").exists()


def test_the_paper_view_turns_and_holds_the_object_and_the_closed_loop_refuses_it(tmp_path, capsys):
    """configs/paper_view.yaml sets the object's orientation alone; a lift evaluation, `run`,
    `demo` and `world` with it (they lift the object, which it holds) and an unknown orientation
    are each one line and exit code 2, before any simulation."""
    view = load_scenario([CONFIGS_DIR / "paper_view.yaml"])
    assert view.station == dataclasses.replace(StationConfig(), object_orientation="any")
    assert dataclasses.replace(view, station=StationConfig()) == Scenario()
    assert load_scenario([CONFIGS_DIR / "paper_kinds_evaluation.yaml", CONFIGS_DIR / "paper_view.yaml"]).station.holds_object
    refusals = [["evaluate", "--mode", "lift", "--scenario", "configs/paper_view.yaml", "--out", str(tmp_path / "e")],
                ["run", "--scenario", "configs/paper_view.yaml", "--replay", str(tmp_path / "r.html")],
                ["demo", "--scenario", "configs/paper_view.yaml", "--replay", str(tmp_path / "d.html")],
                ["world", "--scenario", "configs/paper_view.yaml", "--replay", str(tmp_path / "w.html")]]
    for argv in refusals:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "'station.object_orientation' 'any' holds the object in place" in err, err
    assert cli.main(["evaluate", "--scenario-text", "{station: {object_orientation: sideways}}",
                     "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'object_orientation' must be one of stable, any, got 'sideways'" in err, err
    assert not any((tmp_path / name).exists() for name in ("e", "r.html", "d.html", "w.html"))


def test_the_loader_names_the_whole_setting_and_leaves_its_defaults_alone():
    defaults = Scenario()
    with pytest.raises(ConfigError, match=r"^x\.yaml: 'station\.camera\.sensor\.width' must be an integer, got 'big'; "
                                          r"give a whole number$"):
        load_config(Scenario, data="{station: {camera: {sensor: {width: big}}}}", defaults=defaults, where="x.yaml")
    with pytest.raises(ConfigError, match=r"'station\.table\.size' must be a list of 3 values, got 2"):
        load_config(Scenario, data="{station: {table: {size: [1, 2]}}}")
    with pytest.raises(ConfigError, match="'pipeline.checkpoint' cannot be set here"):
        load_scenario(text="{pipeline: {checkpoint: other.pt}}")
    changed = load_config(Scenario, data="{station: {object_name: box}}", defaults=defaults)
    assert changed.station.object_name == "box" and defaults == Scenario()  # a copy, not the defaults changed
    assert load_config(Scenario, data="# only a comment\n", defaults=defaults) is defaults


def test_drakes_loader_needs_the_twin_for_a_frozen_schema():
    """Why load_config fills a mutable twin: yaml_load_typed alone sets attributes, which a
    frozen dataclass refuses (and reads `from __future__` annotations as strings). The day it
    takes frozen dataclasses, the twin can go."""
    from pydrake.common.yaml import yaml_load_typed

    from vhgrasp.robot.station_config import TableConfig

    with pytest.raises(Exception):
        yaml_load_typed(schema=TableConfig, data="{resolution_hint: 0.02}", defaults=TableConfig())
    assert load_config(TableConfig, data="{resolution_hint: 0.02, size: [1, 1, 0.1]}") == TableConfig(
        resolution_hint=0.02, size=(1.0, 1.0, 0.1))


# -- the schema ------------------------------------------------------------------------------

def test_the_station_holds_drakes_plant_and_camera_with_the_stations_values():
    plant = StationConfig().plant
    assert isinstance(plant, MultibodyPlantConfig)
    assert (plant.time_step, plant.contact_model, plant.discrete_contact_approximation) == \
        (2e-3, "hydroelastic_with_fallback", "sap")
    assert repr(plant) == repr(MultibodyPlantConfig(time_step=2e-3, contact_model="hydroelastic_with_fallback",
                                                    discrete_contact_approximation="sap"))
    sensor = StationConfig().camera.sensor
    assert isinstance(sensor, CameraConfig)
    color, depth = sensor.MakeCameras()
    intrinsics = depth.core().intrinsics()
    # 640 x 480 at a 58 degree horizontal field of view: f = 320 / tan(29 deg), square pixels.
    assert (intrinsics.width(), intrinsics.height()) == (640, 480)
    assert intrinsics.focal_x() == pytest.approx(577.2952816868556, abs=1e-9) == intrinsics.focal_y()
    assert (intrinsics.center_x(), intrinsics.center_y()) == (319.5, 239.5)
    assert (depth.depth_range().min_depth(), depth.depth_range().max_depth()) == (0.35, 3.5)
    assert (depth.core().clipping().near(), depth.core().clipping().far()) == (0.05, 6.0)
    assert depth.core().renderer_name() == color.core().renderer_name() == "vtk" and not color.show_window()


def test_the_station_config_compares_hashes_and_pickles_by_value():
    a, b = StationConfig(), StationConfig()
    assert a.plant is not b.plant and a == b and hash(a) == hash(b)
    other = dataclasses.replace(a, plant=MultibodyPlantConfig(time_step=1e-3, contact_model="hydroelastic_with_fallback",
                                                               discrete_contact_approximation="sap"))
    assert other != a
    copy = pickle.loads(pickle.dumps(other))  # evaluation workers receive the station so
    assert copy == other and copy.plant.time_step == 1e-3
    assert pickle.loads(pickle.dumps(Scenario())) == Scenario()
    with pytest.raises(ConfigError, match="'camera.sensor.lcm_bus' does not apply"):
        HeadCameraConfig(sensor=CameraConfig(lcm_bus="robot"))


def _dataclasses_of(schema: type, seen: dict[type, None]) -> dict[type, None]:
    """Every dataclass a schema holds, itself included (in a stable order)."""
    if schema in seen:
        return seen
    seen[schema] = None
    for hint in typing.get_type_hints(schema).values():
        for part in (hint, *typing.get_args(hint)):
            if isinstance(part, type) and dataclasses.is_dataclass(part):
                _dataclasses_of(part, seen)
    return seen


# Configuration dataclasses of the scenario that are not frozen yet, in files of other work
# in progress (issue 18): this list only shrinks.
NOT_FROZEN_YET: set[str] = set()


def test_every_configuration_of_a_scenario_is_frozen():
    classes = _dataclasses_of(Scenario, {})
    assert len(classes) > 15
    not_frozen = {cls.__name__ for cls in classes if not cls.__dataclass_params__.frozen}
    assert not_frozen == NOT_FROZEN_YET, "freeze these, or take the frozen ones off NOT_FROZEN_YET"
    scenario = Scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        scenario.checkpoint = "x"
    with pytest.raises(dataclasses.FrozenInstanceError):
        scenario.station.object_name = "box"
