"""One scenario: what every command runs, as one YAML document, as Drake's
`examples/hardware_sim/hardware_sim.py` loads its `Scenario`.

    random_seed: 0                # the seed the others derive from (below)
    station:                      # StationConfig (vhgrasp.robot.station_config)
      object_name: drill
      plant: {time_step: 0.002}   # Drake's MultibodyPlantConfig
      camera: {depth_noise: {enabled: false}}   # perfect depth (noise is the default)
    pipeline: {touches: 2, scorer: baseline}   # PipelineConfig: `vhgrasp run` and `demo`
    evaluation: {trials: 10, scorers: [dnn, baseline]}   # EvaluationConfig: `vhgrasp evaluate`
    generation: {touches: [1, 5], scene: {max_samples_per_scene: 200}}   # `vhgrasp generate`
    training: {epochs: 10, batch_size: 32}     # TrainConfig: `vhgrasp train`
    objects: [drill, ele-YcbMustardBottle]     # what `vhgrasp evaluate` evaluates
    checkpoint: models/scorer/scorer.pt        # the network of run, demo and evaluate

`load_scenario(files, text)` merges the files in order into the defaults, then the text
(`--scenario FILE` and `--scenario-text '{...}'` of the commands), each with
`vhgrasp.config.load_config` (`pydrake.common.yaml.yaml_load_typed`): a mapping changes
only the settings it names. The commands then put their options over it. The committed
scenarios are in configs/ (`configs/demo.yaml`, `configs/paper_evaluation.yaml`, ...).

Here, in systems/, because the pipeline's configuration is a systems/ one; the station's,
the evaluation's, the generation's and the training's are vhgrasp/'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from systems.pipeline import PipelineConfig, check_liftable
from vhgrasp.config import SEED_RANGE, ConfigError, check_count, check_ranges, check_yaml_input, counted, load_config
from vhgrasp.evaluation.evaluate import EvaluationConfig
from vhgrasp.learning.generation_config import GenerationSettings
from vhgrasp.learning.scorer_names import PIPELINE_SCORERS
from vhgrasp.learning.train_config import TrainConfig
from vhgrasp.messages import abbreviate
from vhgrasp.robot.station_config import StationConfig

__all__ = ["DERIVED_SEEDS", "Scenario", "derive_seeds", "load_scenario"]

MAX_PIPELINE_TOUCHES = 5
# The pipeline's counts (its dataclass is systems/pipeline.py's; the evaluation's and the
# station's declare theirs on their fields, `vhgrasp.config.counted`).
PIPELINE_RANGES = {"touches": (0, MAX_PIPELINE_TOUCHES), "seed": SEED_RANGE, "select_top_k": (1, 1_000),
                   "select_deeper_top_k": (1, 1_000)}

# Settings a scenario document may not set: they are the scenario's own, set once.
REFUSED = {
    "pipeline.station": "the pipeline runs the scenario's station: set it under 'station:'",
    "pipeline.checkpoint": "set the network once, as the scenario's 'checkpoint:'",
}

# The seeds that `random_seed` sets where no document sets them: (section, field).
DERIVED_SEEDS = (("pipeline", "seed"), ("evaluation", "seed"), ("generation", "seed"), ("training", "seed"))


@dataclass(frozen=True)
class Scenario:
    """What a run of the commands is made of.

    Args:
        random_seed: the seed of everything random in a run: `pipeline.seed`,
            `evaluation.seed`, `generation.seed` and `training.seed` are this number unless a
            scenario document sets them (`pipeline: {seed: 3}` keeps 3, whatever the
            `random_seed`, in whichever file), and a command's `--seed` goes over both. With
            the default 0 every seed is 0. The object's pose (`station.object_seed`, None:
            canonical) and the depth noise's own seed (`station.camera.depth_noise.seed`) are
            the station's, not derived.
        station: the station (robot, table, camera, plant, object). `run`, `demo`, `world`
            and `reconstruct` use it as it is; `evaluate` puts each of its objects into it
            (name, pose seed) and reads the meshes of its `objects_dir`; `generate` observes
            each scene in it with the scene's object (of its --objects folder), variant, spot
            (within `generation.scene.xy_jitter` of `object_xy`) and yaw put in.
        pipeline: S1..S8 of `run` and `demo` (touches, scorer, seed, controller, S4 and S5:
            `planning`, ...); its `station` and `checkpoint` are the scenario's (set here, not
            in the pipeline).
        evaluation: the protocol of `evaluate` (touch counts, trials, scorers, seed, mode).
        generation: what `generate` makes (`GenerationSettings`: the plan's seed and touch
            counts, the object variants, each scene's settings and labels).
        training: the settings of `train` (`TrainConfig`; its --config files and options go
            over them).
        objects: the objects `evaluate` evaluates: names (of `station.objects_dir` or the
            procedural set), or one CSV with a `name` column (configs/paper_kinds.csv);
            empty: every mesh of `station.objects_dir`, or the procedural set without one.
        checkpoint: the scorer network of `run`, `demo` and `evaluate` (None: the shipped
            models/scorer/scorer.pt).
    """

    random_seed: int = counted(0, *SEED_RANGE)
    station: StationConfig = field(default_factory=StationConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    generation: GenerationSettings = field(default_factory=GenerationSettings)
    training: TrainConfig = field(default_factory=TrainConfig)
    objects: tuple[str, ...] = ()
    checkpoint: str | None = None

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.pipeline.scorer not in PIPELINE_SCORERS:
            raise ConfigError(f"'pipeline.scorer' must be one of {', '.join(PIPELINE_SCORERS)}, "
                              f"got {abbreviate(self.pipeline.scorer)}; use one of them")
        for name, bounds in PIPELINE_RANGES.items():
            check_count(getattr(self.pipeline, name), bounds, f"pipeline.{name}")
        csvs = [name for name in self.objects if name.endswith(".csv")]
        if csvs and len(self.objects) > 1:
            raise ConfigError(f"'objects' is either names or one CSV of names, got {abbreviate(list(self.objects))}; "
                              "give one of them")
        if self.evaluation.mode == "lift":
            check_liftable(self.station)
        object.__setattr__(self, "pipeline", dataclasses.replace(self.pipeline, station=self.station,
                                                                 checkpoint=self.checkpoint))


def derive_seeds(scenario: Scenario, given: Collection[str] = ()) -> Scenario:
    """`scenario` with each seed of DERIVED_SEEDS that is not in `given` (dotted settings, e.g.
    "pipeline.seed": the ones a document set) put to its `random_seed`."""
    changes = {}
    for section, name in DERIVED_SEEDS:
        if f"{section}.{name}" not in given:
            changes[section] = dataclasses.replace(getattr(scenario, section), **{name: scenario.random_seed})
    return dataclasses.replace(scenario, **changes)


def _given_seeds(text: str) -> set[str]:
    """Which of `random_seed` and the DERIVED_SEEDS the YAML document `text` (read and checked
    already, by `load_config`) sets."""
    from pydrake.common.yaml import yaml_load

    document = yaml_load(data=text) if text.strip() else None
    if not isinstance(document, dict):
        return set()
    given = {"random_seed"} if "random_seed" in document else set()
    for section, name in DERIVED_SEEDS:
        if isinstance(document.get(section), dict) and name in document[section]:
            given.add(f"{section}.{name}")
    return given


def load_scenario(files: Sequence[str | Path] = (), text: str | None = None,
                  defaults: Scenario | None = None) -> Scenario:
    """`defaults` (default `Scenario()`) with each file's settings, then `text`'s, put in;
    where one of them sets `random_seed`, the seeds none of them sets derived from it
    (`derive_seeds`).

    Raises:
        ConfigError: a missing file, bad YAML, a wrong key or type, a failed range check
            (one line naming the file, or --scenario-text, and the setting).
    """
    scenario = Scenario() if defaults is None else defaults
    given: set[str] = set()
    documents = [(check_yaml_input(filename=path), str(path)) for path in files]
    if text is not None:
        documents.append((text, "--scenario-text"))
    for document, where in documents:
        # The text read once: what is loaded is what the seeds are looked up in.
        scenario = load_config(Scenario, data=document, defaults=scenario, refused=REFUSED, where=where)
        given |= _given_seeds(document)
    return derive_seeds(scenario, given) if "random_seed" in given else scenario
