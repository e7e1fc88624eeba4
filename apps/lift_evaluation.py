"""`vhgrasp evaluate --mode lift`: the full closed loop (S1..S8 in contact) over objects and trials.

Success: the object is at least 10 cm above the table at the end of the 2 s hold, still in
the hand (`systems.pipeline.run_pipeline`), at the first grasp or a later attempt
(`PipelineConfig.attempts`; the report's Table II counts both). Each trial also records the grasp the closed
loop selected (pose, score) and its static ground truth, judged as fc mode judges its
selections (`vhgrasp.evaluation.evaluate.judge_selection`) on the true object where it lay at the
selection, so that slips can be set against P_G and the free share, and why a lift failed
(`vhgrasp.evaluation.lift_failures`: a failure class from what the controller reported and where
the object was in the plant, and the executed grasp's error against the selected one). The report has the
force-closure evaluation's files and `results.csv` columns, with mode `lift`; each trial's
object pose comes from the same seed rule (`vhgrasp.evaluation.evaluate.object_seed`), so the two
modes see the same objects.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm

from systems.pipeline import CONTACTS_MOVED, PipelineConfig, run_pipeline
from vhgrasp.grasping.decision import ESTIMATE_KEY, SCORE_KEY
from vhgrasp.evaluation.evaluate import (EvaluationConfig, judge_selection, object_seed, pose_text,
                                         settings_fingerprint)
from vhgrasp.evaluation.lift_failures import RUN_ERROR, LiftClassification, classify_lift
from vhgrasp.evaluation.report import EvaluationResult, TrialResult, summarise
from vhgrasp.workers import check_backend, run_jobs

# Closed-loop runs a worker process makes before a fresh one takes its place: every run's
# Diagrams stay in its process's memory (`vhgrasp.workers`); a fresh process costs seconds
# against the 5-10 minutes of its runs.
RUNS_PER_PROCESS = 10


def lift_trial(name: str, trial: int, touches: int, scorer: str, config: EvaluationConfig,
               pipeline: PipelineConfig | None = None) -> TrialResult:
    """One closed-loop run: the object of (`config.seed`, name, trial) on the table of
    `pipeline.station` (its meshes from the station's `objects_dir`), S1..S8 with the rest of
    `pipeline` (its network `pipeline.checkpoint`)."""
    pipeline = pipeline or PipelineConfig()
    seed = object_seed(config.seed, name, trial)
    station = dataclasses.replace(pipeline.station, object_name=name, object_seed=seed)
    start = time.perf_counter()
    try:
        result = run_pipeline(dataclasses.replace(pipeline, station=station, touches=touches, scorer=scorer,
                                                  seed=config.seed))
    except (ValueError, RuntimeError) as error:
        # A failure of this run alone (as in fc mode), e.g. a pose and scale of the object the
        # station cannot take: a failed trial with its reason; the other runs go on.
        return TrialResult(mode="lift", object=name, trial=trial, object_seed=seed, touches=touches, scorer=scorer,
                           reason=f"{type(error).__name__}: {str(error)[:160]}", failure_class=RUN_ERROR,
                           seconds=time.perf_counter() - start)
    report = result.report
    row = TrialResult(
        mode="lift", object=name, trial=trial, object_seed=seed, touches=touches, scorer=scorer,
        contacts=len(report.contacts), after_filter=report.hypotheses, ik_checked=report.examined,
        success=result.lifted, reason=result.outcome, touch_outcome=touch_outcome(report),
        attempts=result.attempts,
        first_failure=report.failed_attempts[0].failure if report.failed_attempts else "",
        felt_kept=(f"{report.failed_attempts[0].kept}/{len(report.failed_attempts[0].felt)}"
                   if report.failed_attempts else ""),
        hold_load_drift=(float("nan") if report.controller is None or report.controller.hold_load_drift is None
                         else report.controller.hold_load_drift))
    with_classification(row, classify_lift(result.lift_evidence()))
    selected = report.selected
    if selected is not None:
        row.selected_planner, row.selected_pose = selected.planner, pose_text(selected.X_WG)
        row.selected_score = float(selected.metadata.get(SCORE_KEY, float("nan")))
        row.estimate_p_g = float(selected.metadata.get(ESTIMATE_KEY, float("nan")))
        if result.truth_at_selection is not None:
            row.p_g, row.free_share = static_ground_truth(selected.X_WG, result.truth_at_selection, seed, touches,
                                                          config)
    row.seconds = time.perf_counter() - start
    return row


def touch_outcome(report) -> str:
    """What the run's touches gave (`TrialResult.touch_outcome`): each touch's result as the
    controller reported it, then "dropped" when a touch moved the object and their contacts
    were dropped, "moved" when they moved with it (`PipelineConfig.moved_tolerance`); "none
    planned" when S2 gave no touch the arm can make."""
    if not report.touches:
        return "none planned" if any(r.stage == "touch" or "touches reachable" in r.note for r in report.stages) \
            else ""
    results = list(report.controller.touch_results) if report.controller is not None else []
    moved = [r.note for r in report.stages if "during the touches" in r.note]
    if moved:
        results.append("moved" if CONTACTS_MOVED in moved[0] else "dropped")
    return "; ".join(results)


def with_classification(row: TrialResult, classified: LiftClassification) -> TrialResult:
    """`row` with the failure class and the executed grasp's errors of `classified` (in place)."""
    row.failure_class, row.failure_note = classified.failure_class, "; ".join(classified.notes)
    row.grasp_position_error, row.grasp_angle_error = classified.position_error, classified.angle_error
    row.approach_offset, row.object_shift = classified.approach_offset, classified.object_shift
    row.closing_shift = classified.closing_shift
    return row


def static_ground_truth(X_WG: np.ndarray, truth, seed: int, touches: int,
                        config: EvaluationConfig) -> tuple[float, float]:
    """(P_G, free share) of one grasp on the true object mesh (world frame), as fc mode judges
    its selections."""
    from vhgrasp.grasping.sdf import ObjectSdf

    return judge_selection(X_WG, ObjectSdf.from_mesh(truth), seed, touches, config)


def _one_torch_thread() -> None:
    """A lift worker's setup: torch on one thread (each run is one process's work; several
    torch threads per process only fight over the cores; the other libraries' counts come
    from `vhgrasp.workers.run_jobs`)."""
    import torch

    torch.set_num_threads(1)


def lift_settings(config: EvaluationConfig, pipeline: PipelineConfig | None = None) -> str:
    """`vhgrasp.evaluation.evaluate.settings_fingerprint` of a lift evaluation: besides the judging settings
    and the network's weights, the station and pipeline each run starts from (`vhgrasp evaluate
    --mode lift --resume`)."""
    pipeline = pipeline or PipelineConfig()
    return settings_fingerprint(dataclasses.replace(config, mode="lift"), pipeline.checkpoint,
                                repr(dataclasses.replace(pipeline, checkpoint=None)))


def run_key(trial: TrialResult) -> tuple[str, int, int, str]:
    """What names one lift run among an evaluation's: (object, trial, touches, scorer)."""
    return trial.object, int(trial.trial), int(trial.touches), trial.scorer


def evaluate_lift(objects: list[str], config: EvaluationConfig, pipeline: PipelineConfig | None = None,
                  progress: bool = True, workers: int = 1,
                  on_trial: Callable[[list[TrialResult]], None] | None = None,
                  done: Sequence[TrialResult] = (), *, backend: str = "local", address: str | None = None,
                  run_trial: Callable[..., TrialResult] | None = None) -> EvaluationResult:
    """Every (object, trial, touch count, scorer) run of `config`, in that order.

    Args:
        pipeline: the station and pipeline each run starts from (`lift_trial`: the object,
            touches, scorer and seed are the run's); default `PipelineConfig()`.
        workers: runs in parallel in this many "spawn" processes, each replaced after
            RUNS_PER_PROCESS runs (<= 1: in this process, unless there are more runs than that).
            The runs are independent simulations, so the results do not depend on it.
        backend, address: "local" (this process, or `workers` processes) or "ray": every run a
            Ray task on the cluster at `address` (None: the Ray this process is connected to,
            else Ray's default, e.g. a local instance for the evaluation; `vhgrasp.workers.run_jobs`),
            with the same results.
        on_trial: called with the trials finished so far after each run (partial reports).
        done: runs already made with the same settings (`lift_settings`; e.g. the partial trials
            of an interrupted evaluation): those of this evaluation are taken as they are, not run
            again; the others are left out.
        run_trial: one run, `lift_trial`'s signature (default `lift_trial`; module-level for
            workers and Ray, which import it).
    """
    check_backend(backend, address)
    run_trial = run_trial or lift_trial
    config = dataclasses.replace(config, mode="lift")
    runs = [(name, trial, touches, scorer) for name in objects for trial in range(config.trials)
            for touches in config.touches for scorer in config.scorers]
    made = {run_key(trial): trial for trial in done}
    results: dict[int, TrialResult] = {index: made[run] for index, run in enumerate(runs) if run in made}
    bar = tqdm(total=len(runs), initial=len(results), desc="lift evaluation", unit="run", disable=not progress)

    def finished(index: int, trial: TrialResult) -> None:
        results[index] = trial
        bar.update(1)
        if on_trial is not None:
            on_trial([results[k] for k in sorted(results)])

    try:
        to_run = [(index, run) for index, run in enumerate(runs) if index not in results]
        if backend == "local" and workers <= 1 and len(to_run) <= RUNS_PER_PROCESS:
            for index, run in to_run:
                finished(index, run_trial(*run, config, pipeline))
        elif to_run:
            run_jobs(run_trial, [(*run, config, pipeline) for _, run in to_run],
                     lambda job, trial: finished(to_run[job][0], trial), backend=backend, workers=max(1, workers),
                     address=address, setup=_one_torch_thread, jobs_per_process=RUNS_PER_PROCESS)
    finally:
        bar.close()
    trials = [results[k] for k in sorted(results)]
    return EvaluationResult(trials=trials, rows=summarise(trials, config))
