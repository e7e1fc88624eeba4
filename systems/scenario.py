"""One scenario: the station, the pipeline and the evaluation of a run as one YAML document,
as Drake's `examples/hardware_sim/hardware_sim.py` loads its `Scenario`.

    station:                      # StationConfig (vhgrasp.robot.station_config)
      object_name: drill
      plant: {time_step: 0.002}   # Drake's MultibodyPlantConfig
      camera: {depth_noise: {enabled: false}}   # perfect depth (noise is the default)
    pipeline: {touches: 2, scorer: baseline}   # PipelineConfig: `vhgrasp run` and `demo`
    evaluation: {trials: 10, scorers: [dnn, baseline]}   # EvaluationConfig: `vhgrasp evaluate`
    objects: [drill, ele-YcbMustardBottle]     # what `vhgrasp evaluate` evaluates
    checkpoint: models/scorer/scorer.pt        # the network of run, demo and evaluate

`load_scenario(files, text)` merges the files in order into the defaults, then the text
(`--scenario FILE` and `--scenario-text '{...}'` of the commands), each with
`vhgrasp.config.load_config` (`pydrake.common.yaml.yaml_load_typed`): a mapping changes
only the settings it names. The commands then put their options over it. The committed
scenarios are in configs/ (`configs/demo.yaml`, `configs/paper_evaluation.yaml`, ...).

Here, in systems/, because the pipeline's configuration is a systems/ one; the station's
and the evaluation's are vhgrasp/'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from systems.pipeline import PipelineConfig
from vhgrasp.config import SEED_RANGE, ConfigError, check_count, load_config
from vhgrasp.evaluation.evaluate import EvaluationConfig
from vhgrasp.learning.scorer_names import PIPELINE_SCORERS
from vhgrasp.messages import abbreviate
from vhgrasp.robot.station_config import StationConfig

__all__ = ["Scenario", "load_scenario"]

MAX_PIPELINE_TOUCHES = 5
# The pipeline's counts (its dataclass is systems/pipeline.py's; the evaluation's and the
# station's declare theirs on their fields, `vhgrasp.config.counted`).
PIPELINE_RANGES = {"touches": (0, MAX_PIPELINE_TOUCHES), "seed": SEED_RANGE, "select_top_k": (1, 1_000)}

# Settings a scenario document may not set: they are the scenario's own, set once.
REFUSED = {
    "pipeline.station": "the pipeline runs the scenario's station: set it under 'station:'",
    "pipeline.checkpoint": "set the network once, as the scenario's 'checkpoint:'",
}


@dataclass(frozen=True)
class Scenario:
    """What a run of the commands is made of.

    Args:
        station: the station (robot, table, camera, plant, object). `run`, `demo`, `world`
            and `reconstruct` use it as it is; `evaluate` puts each of its objects into it
            (name, pose seed) and reads the meshes of its `objects_dir`.
        pipeline: S1..S8 of `run` and `demo` (touches, scorer, seed, controller, ...); its
            `station` and `checkpoint` are the scenario's (set here, not in the pipeline).
        evaluation: the protocol of `evaluate` (touch counts, trials, scorers, seed, mode).
        objects: the objects `evaluate` evaluates: names (of `station.objects_dir` or the
            procedural set), or one CSV with a `name` column (configs/paper_kinds.csv);
            empty: every mesh of `station.objects_dir`, or the procedural set without one.
        checkpoint: the scorer network of `run`, `demo` and `evaluate` (None: the shipped
            models/scorer/scorer.pt).
    """

    station: StationConfig = field(default_factory=StationConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    objects: tuple[str, ...] = ()
    checkpoint: str | None = None

    def __post_init__(self) -> None:
        if self.pipeline.scorer not in PIPELINE_SCORERS:
            raise ConfigError(f"'pipeline.scorer' must be one of {', '.join(PIPELINE_SCORERS)}, "
                              f"got {abbreviate(self.pipeline.scorer)}; use one of them")
        for name, bounds in PIPELINE_RANGES.items():
            check_count(getattr(self.pipeline, name), bounds, f"pipeline.{name}")
        csvs = [name for name in self.objects if name.endswith(".csv")]
        if csvs and len(self.objects) > 1:
            raise ConfigError(f"'objects' is either names or one CSV of names, got {abbreviate(list(self.objects))}; "
                              "give one of them")
        object.__setattr__(self, "pipeline", dataclasses.replace(self.pipeline, station=self.station,
                                                                 checkpoint=self.checkpoint))


def load_scenario(files: Sequence[str | Path] = (), text: str | None = None,
                  defaults: Scenario | None = None) -> Scenario:
    """`defaults` (default `Scenario()`) with each file's settings, then `text`'s, put in.

    Raises:
        ConfigError: a missing file, bad YAML, a wrong key or type, a failed range check
            (one line naming the file, or --scenario-text, and the setting).
    """
    scenario = Scenario() if defaults is None else defaults
    for path in files:
        scenario = load_config(Scenario, filename=path, defaults=scenario, refused=REFUSED)
    if text is not None:
        scenario = load_config(Scenario, data=text, defaults=scenario, refused=REFUSED, where="--scenario-text")
    return scenario
