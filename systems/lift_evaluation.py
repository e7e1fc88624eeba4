"""`vhgrasp evaluate --mode lift`: the full closed loop (S1..S8 in contact) over objects and trials.

Success: the object is at least 10 cm above the table at the end of the 2 s hold, still in
the hand (`systems.pipeline.run_pipeline`). The report has the force-closure evaluation's
files and `results.csv` columns, with mode `lift`; each trial's object pose comes from
the same seed rule (`vhgrasp.evaluate.object_seed`), so the two modes see the same objects.
"""

from __future__ import annotations

import dataclasses
import time

from tqdm import tqdm

from systems.pipeline import PipelineConfig, run_pipeline
from systems.station import StationConfig
from vhgrasp.evaluate import EvaluationConfig, EvaluationResult, TrialResult, object_seed, summarise


def evaluate_lift(objects: list[str], config: EvaluationConfig, objects_dir=None, checkpoint=None,
                  progress: bool = True) -> EvaluationResult:
    config = dataclasses.replace(config, mode="lift")
    runs = [(name, trial, touches, scorer) for name in objects for trial in range(config.trials)
            for touches in config.touches for scorer in config.scorers]
    trials = []
    for name, trial, touches, scorer in tqdm(runs, desc="lift evaluation", unit="run", disable=not progress):
        seed = object_seed(config.seed, name, trial)
        station = dataclasses.replace(StationConfig(), object_name=name, object_seed=seed,
                                      objects_dir=str(objects_dir) if objects_dir else None)
        start = time.perf_counter()
        result = run_pipeline(PipelineConfig(station=station, touches=touches, scorer=scorer,
                                             checkpoint=str(checkpoint) if checkpoint else None, seed=config.seed))
        report = result.report
        trials.append(TrialResult(
            mode="lift", object=name, trial=trial, object_seed=seed, touches=touches, scorer=scorer,
            contacts=len(report.contacts), after_filter=report.hypotheses,
            selected_planner=report.selected.planner if report.selected is not None else "",
            success=result.lifted, reason=result.outcome, seconds=time.perf_counter() - start))
    return EvaluationResult(trials=trials, rows=summarise(trials, config))
