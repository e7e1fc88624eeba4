"""`vhgrasp evaluate`: the paper's evaluation protocol (section VI) for the DNN and the baseline.

For every object of a folder in the ``index.csv`` format (or procedural names) and
every trial, the object rests on the table in a random stable pose, yaw and scale
(``StationConfig.object_seed``, drawn from the run's seed, the object and the trial);
one observation is made with the most touches of ``--touches``
(``observe_fn(StationConfig, touches, seed)``: the camera view S1, the touches S2
and the GPIS S3), and each touch count k takes the first k touches of its sequence
(``observation.after_touches(k)``; S2's plan is greedy, so this is the k-touch observation):
the touch counts of a trial are paired, sharing the view and S2's plan. On each, the
decision of `vhgrasp.grasping.decision` (S4 + S5 by `plan_grasps_on`, scorer-independent and cached;
one `GraspDecision` for every scorer):

* S4: both planners on the GPIS 0-level mesh (``Gpis.surface_mesh``);
* S5, cheap rules first: approach from above and the open hand clear of the
  table (``filter_hypotheses`` with reachability off);
* S6: each scorer scores the survivors: ``dnn`` (the checkpoint's P_G on the
  grasp-aligned features) and ``baseline`` (``vhgrasp.grasping.baseline.baseline_scores``:
  the Ferrari-Canny epsilon of the hand closed on the ESTIMATED mesh);
* S5's reachability, lazily: the arm's IK (``filtering.ik_reachable``, home seed
  plus restarts, 7-20 ms a pose) is asked only for the best-scored candidates, in
  score order, until one is reachable, for at most ``top_k_reachability`` of
  them (IK answers are shared by both scorers). This selects exactly the grasp
  that filtering all hypotheses first would, unless none of the top k is
  reachable: then the trial has no grasp and fails;
* S7: the best reachable grasp of each scorer. ``dnn+check`` (opt-in) is the network with
  the S7 of ``vhgrasp.grasping.selection``: its best few (``--check-top``, default 5) are closed on
  the ESTIMATED mesh under the ground truth's pose perturbations and re-ranked by network
  P_G x that P_G on the estimate (``checked_selection_values``); it shares the network's
  scores with ``dnn``, so the two differ only in S7;
* ``oracle`` (opt-in, ``--scorer dnn,baseline,oracle``): a third "scorer" that ranks the
  survivors by their ground-truth P_G (every survivor closed against the TRUE mesh,
  ``perturbations`` poses each, its own perturbation seed), then S5's reachability and S7 as
  for the others. Its success rate is the ceiling of the observation's hypotheses: what a
  perfect scorer could select. It costs one ground-truth label per survivor (5-20 s an
  observation) and exists only in fc mode;
* S8 replaced by the ground truth, as the paper does: P_G of the selected grasp
  closed against the TRUE mesh under pose perturbations
  (``ground_truth.grasp_quality_details``, 100 perturbations); success when P_G >= 0.8. Both scorers draw the
  perturbations from the same seed, so the same grasp gets the same P_G.

Both scorers see the same observation (a paired comparison). A trial whose
pipeline fails before scoring (nothing seen, no GPIS inside, no hypothesis
left) counts as a failure for every scorer, with its reason in the per-trial CSV;
a scorer that fails on one scene (e.g. its features) fails that trial alone.

Cost: an observation takes 5-8 s on this 2-core machine with dnn and baseline (the
oracle adds its labels), most of it the station's simulation, S4 and the network;
``--cache DIR`` keeps the scorer-independent part of every observation, so a
baseline-only run can prepare them while the network trains and the DNN run replays
them in seconds. ``--workers N`` makes the observations in N
"spawn" processes (one thread each; each loads its own network and arm kinematics once), and
``--backend ray [--address A]`` as Ray tasks on a cluster (or a local Ray instance) the same
way (`vhgrasp.workers.run_jobs`): the report is that of one worker, row for row and in its
order, except the ``seconds``.

Report folder: ``results.csv`` (one row per object, scorer and touch count,
columns ``mode,object,scorer,touches,trials,successes,success_rate``, mode
``fc``: force-closure ground truth), ``trials.csv`` (one row per trial, touch
count and scorer), ``results.md`` (the tables), ``fig5_success_by_object.png``
(per object, DNN against baseline, like Fig. 5) and ``table1_success_by_touches.png``
(success against touches per object and scorer, like Table I), written by
`vhgrasp.evaluation.report`; the cache is `vhgrasp.evaluation.cache`, the scorers' names
`vhgrasp.learning.scorer_names` and the network as a scorer `vhgrasp.learning.scorer.DnnScorer`.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from vhgrasp.config import SEED_RANGE, check_ranges, counted
from vhgrasp.messages import abbreviate
from vhgrasp.evaluation import cache as evaluation_cache
from vhgrasp.evaluation.report import (
    EvaluationResult, TrialResult, summarise, write_and_print_report, write_partial_trials,
)
from vhgrasp.scene.objects import resolve_objects
from vhgrasp.grasping.success import SUCCESS_THRESHOLD
from vhgrasp.learning.scorer_names import (BASELINE, DEFAULT_CHECKPOINT, DNN_CHECKED, KNOWN_SCORERS, ORACLE,
                                           SCORERS, uses_network)
from vhgrasp.grasping.filter_config import FilterConfig
from vhgrasp.perception.touch_rules import PAPER_RULE, TOUCH_RULES
from vhgrasp.grasping.selection import EstimateCheck
from vhgrasp.workers import check_backend, run_jobs

if TYPE_CHECKING:
    from vhgrasp.learning.scorer import DnnScorer

# The documented maxima of the protocol's counts (BUILD.md, "Limits"): a trial is an
# observation of 5-8 s a worker, so 10,000 trials of one object are about a day of one
# worker; the judge's and IK's counts beyond these cost minutes per trial for no resolution.
MAX_TOUCHES = 20
MAX_TRIALS = 10_000
MAX_TOP_K = 1_000
MAX_PERTURBATIONS = 10_000
MAX_WORKERS = 256
# Observations a worker process makes before a fresh one takes its place: each leaves 30-40 MB of
# Drake Diagrams behind (`vhgrasp.workers`), so 60 bound a worker's growth to about 2 GB; a
# fresh process costs seconds against the 5 minutes of its observations. A run of more
# observations than this with one worker runs them in such a process too, not in this one.
OBSERVATIONS_PER_PROCESS = 60


class EvaluationError(ValueError):
    """Bad evaluation input (touch counts, scorer names, objects); the message says what to pass."""


def parse_touches(text: str) -> list[int]:
    """Touch counts from one count ``"1"``, a list ``"0,1,5"`` or a range ``"0..5"`` (inclusive).

    Raises:
        EvaluationError: anything else (empty, negative, above MAX_TOUCHES, a reversed
            range, repeated counts, non-integers).
    """
    raw = str(text).strip()
    shown = abbreviate(raw)
    hint = f"give one count (1), a list (0,1,5) or an inclusive range (0..5) of counts in 0..{MAX_TOUCHES}"
    if not raw:
        raise EvaluationError(f"--touches is empty; {hint}")
    try:
        if ".." in raw:
            low, high = (int(part) for part in raw.split(".."))
            bounds = [low, high]
        else:
            bounds = [int(part) for part in raw.split(",")]
    except ValueError:
        raise EvaluationError(f"--touches {shown} is not understood; {hint}") from None
    bad = [c for c in bounds if not 0 <= c <= MAX_TOUCHES]
    if bad:  # checked ahead of making the range: 0..10**9 would be a list of a billion counts
        raise EvaluationError(f"--touches {shown}: counts must lie in 0..{MAX_TOUCHES}, got "
                              f"{abbreviate(bad)}; {hint}")
    if ".." in raw:
        if bounds[1] < bounds[0]:
            raise EvaluationError(f"--touches range {shown} runs backwards; {hint}")
        return list(range(bounds[0], bounds[1] + 1))
    if len(set(bounds)) != len(bounds):
        raise EvaluationError(f"--touches {shown} repeats a count; {hint}")
    return bounds


def parse_scorers(text: str) -> list[str]:
    names = [part.strip() for part in str(text).split(",") if part.strip()]
    unknown = [n for n in names if n not in KNOWN_SCORERS]
    if not names or unknown or len(set(names)) != len(names):
        raise EvaluationError(f"--scorer {abbreviate(str(text))}: give distinct names from "
                              f"{', '.join(KNOWN_SCORERS)}, e.g. dnn,baseline")
    return names


# ---------------------------------------------------------------------------
# The protocol
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class EvaluationConfig:
    """Settings of an evaluation run.

    Args:
        touches: touch counts, each observed once per trial.
        trials: random object poses per object.
        scorers: "dnn" and/or "baseline", optionally "dnn+check" (the network with the
            estimate check of `vhgrasp.grasping.selection`) and "oracle" (fc mode: the ceiling).
        seed: the run's seed (object poses, planners, ground-truth perturbations).
        mesh_resolution: marching-cubes resolution of the GPIS mesh the planners use
            (48: as the training data of apps/scenes.py).
        reachability: "ik" (lazy IK on the best candidates, see the module docstring) or
            "none" (skip the arm; for tests and speed).
        top_k_reachability: at most this many candidates per scorer get the IK check.
        success_threshold: P_G of a successful grasp (paper: 0.8).
        perturbations: perturbed poses of the selected grasp's ground truth (default 100).
            The training labels use 10 (a soft target); judging P_G >= 0.8 from 10 draws
            would call a grasp of true P_G 0.8 a failure one time in three.
        mode: "fc" (force-closure ground truth, S8 replaced) or "lift" (the closed loop in
            contact, `apps.lift_evaluation`); the `mode` column.
        estimate_check: how the "dnn+check" scorer checks the network's best on the estimate
            (its seed is replaced by each observation's).
        filter: S5's rules of an fc observation (from above within an angle, clear of the table);
            its arm check is `reachability`, asked of the best candidates by S7, so its own
            `reachability` is "none". The lift mode's S5 is the pipeline's (`pipeline.planning`).
        touch_rule: S2's rule of an fc observation (`vhgrasp.perception.touch_rules`: "variance",
            the paper's; "grasp_contacts", aimed at the network's best grasps on the camera's
            estimate, which needs a network scorer; "random"). The lift mode's S2 is the
            pipeline's (`pipeline.exploration.rule`).
        fingers_stop_at_table: the judge's kinematic hand (the selected grasps' P_G, the oracle's
            labels, a lift trial's static check) stops its closing fingers at the table instead
            of letting them slide along it as the simulated ones do (`ClosingConfig`), for
            comparisons; S5..S7 keep the sliding fingers.
    """

    touches: tuple[int, ...] = counted((1,), 0, MAX_TOUCHES)
    trials: int = counted(5, 1, MAX_TRIALS)
    scorers: tuple[str, ...] = SCORERS
    seed: int = counted(0, *SEED_RANGE)
    mesh_resolution: int = counted(48, 4, 256)
    reachability: str = "ik"
    top_k_reachability: int = counted(40, 1, MAX_TOP_K)
    success_threshold: float = SUCCESS_THRESHOLD
    perturbations: int = counted(100, 1, MAX_PERTURBATIONS)
    mode: str = "fc"
    estimate_check: EstimateCheck = EstimateCheck()
    filter: FilterConfig = FilterConfig(reachability="none")
    touch_rule: str = PAPER_RULE
    fingers_stop_at_table: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "touches", tuple(int(t) for t in self.touches))
        object.__setattr__(self, "scorers", tuple(self.scorers))
        check_ranges(self, EvaluationError)
        if not self.touches:
            raise EvaluationError("no touch counts given; give at least one, e.g. touches: [1]")
        if len(set(self.touches)) != len(self.touches):
            raise EvaluationError(f"touches {list(self.touches)} repeats a count; give each count once")
        parse_scorers(",".join(self.scorers))
        if self.reachability not in ("ik", "none"):
            raise EvaluationError(f"reachability must be 'ik' or 'none', got {abbreviate(self.reachability)}; "
                                  "use one of them")
        if self.filter.reachability != "none":
            raise EvaluationError(f"filter.reachability must be 'none', got {abbreviate(self.filter.reachability)}: "
                                  "the evaluation asks the arm of the best candidates itself; set "
                                  "'evaluation.reachability' (ik or none) instead")
        if self.touch_rule not in TOUCH_RULES:
            raise EvaluationError(f"touch_rule must be one of {', '.join(TOUCH_RULES)}, got "
                                  f"{abbreviate(self.touch_rule)}; use one of them")
        if self.touch_rule == "grasp_contacts" and not uses_network(self.scorers):
            raise EvaluationError("touch_rule 'grasp_contacts' aims the touches at the network's best grasps: "
                                  "add dnn or dnn+check to the scorers, or use another rule")
        if self.mode not in ("fc", "lift"):
            raise EvaluationError(f"mode must be 'fc' or 'lift', got {abbreviate(self.mode)}; use one of them")
        if ORACLE in self.scorers and self.mode != "fc":
            raise EvaluationError(f"the {ORACLE} scorer selects by the force-closure ground truth and exists only "
                                  f"in fc mode; drop it from --scorer for mode {self.mode!r}")

    @property
    def judge_hand(self):
        """The kinematic hand of the ground truth (`fingers_stop_at_table`)."""
        from vhgrasp.robot.hand import default_hand

        return _hand_stopped_at_the_table() if self.fingers_stop_at_table else default_hand()

    @property
    def ground_truth(self):
        """The `PoseUncertainty` of the selected grasps' P_G (and of the oracle's labels)."""
        from vhgrasp.grasping.success import PoseUncertainty

        return PoseUncertainty(num_perturbations=self.perturbations)


def object_seed(seed: int, name: str, trial: int) -> int:
    """The reproducible object_seed of one trial (pose, yaw and scale of the object)."""
    state = np.random.SeedSequence([int(seed), zlib.crc32(name.encode()), int(trial)]).generate_state(1)
    return int(state[0] % (2**31 - 1))


def pose_text(X: np.ndarray) -> str:
    """A grasp pose for trials.csv: the top three rows of the 4x4 X, row-major, space-separated
    (`parse_pose_text` reads it back)."""
    return " ".join(f"{v:.6g}" for v in np.asarray(X, float)[:3].ravel())


def parse_pose_text(text: str) -> np.ndarray:
    X = np.eye(4)
    X[:3] = np.array(text.split(), float).reshape(3, 4)
    return X


def observation_gpis_config(recorded: dict | None) -> dict | None:
    """The GpisConfig (as a dict) the evaluation's observations use: the network's training data's
    (`DnnScorer.gpis_config`: the kernel and noises that make its features), with the station's
    support plane (`GpisConfig().floor_z`). The plane only bounds the estimate's mesh (what S2,
    S4 and the baseline work on); the GPIS mean, and so the features, is the same with any."""
    if recorded is None:
        return None
    from vhgrasp.perception.gpis import GpisConfig

    return dict(recorded, floor_z=GpisConfig().floor_z)


def _observe(observe_fn, station_config, touches: int, seed: int, gpis_config: dict | None,
             touch_rule: str = PAPER_RULE, touch_targets: Callable | None = None):
    """`observe_fn` with the options that differ from its defaults: the GPIS settings, S2's rule
    (`ExplorationConfig.rule`, its seed the observation's) and the rule's targets."""
    options = {}
    if gpis_config is not None:
        from vhgrasp.perception.gpis import GpisConfig

        options["gpis_config"] = GpisConfig(**gpis_config)
    if touch_rule != PAPER_RULE:
        from vhgrasp.perception.exploration import ExplorationConfig

        options["exploration"] = ExplorationConfig(rule=touch_rule)
    if touch_targets is not None:
        options["touch_targets"] = touch_targets
    return observe_fn(station_config, touches, seed, **options)


@functools.cache
def _hand_stopped_at_the_table():
    from vhgrasp.robot.hand import ClosingConfig, KinematicHand

    return KinematicHand(ClosingConfig(fingers_stop_at_table=True))


def parse_workers(value) -> int:
    """``--workers``: a whole number >= 1 (the processes that make the observations).

    Raises:
        EvaluationError: anything else ("0", "-1", "two", "1.5").
    """
    text = str(value).strip()
    try:
        if isinstance(value, (bool, float)):
            raise ValueError
        workers = int(text)
    except ValueError:
        raise EvaluationError(f"--workers {abbreviate(text)} is not a whole number; give the number of worker "
                              "processes, e.g. --workers 2 (default 1: this process)") from None
    if not 1 <= workers <= MAX_WORKERS:
        raise EvaluationError(f"--workers {abbreviate(text)} is outside 1..{MAX_WORKERS}; give a number of worker "
                              f"processes in 1..{MAX_WORKERS} (1: this process)")
    return workers


@dataclass(frozen=True)
class _Observation:
    """One observation of the run (an object pose, its view and one touch sequence, judged at
    each touch count): its place in the one-worker loop's order and its trial."""

    index: int
    name: str
    trial: int
    object_seed: int
    touches: tuple[int, ...]


@dataclass(frozen=True)
class _RunConfig:
    """What every observation of a run shares; sent once to each worker process or Ray worker
    (picklable: functions and classes by module-level reference, paths, dataclasses)."""

    observe_fn: Callable
    make_config: Callable
    objects_dir: str | None
    config: EvaluationConfig
    gpis_config: dict | None
    checkpoint: str | None  # the DNN's checkpoint (None: no network scorer)
    device: str | None
    kinematics_fn: Callable
    cache_dir: Path | None


class _TouchSequence:
    """The one observation of a trial, made at the first touch count that needs it (one not
    cached) with the trial's most touches; each touch count then takes the first k touches of
    its sequence (`after_touches`), so the touch counts of a trial share the view and S2's plan."""

    def __init__(self, observe_fn, station_config, most_touches: int, seed: int, gpis_config: dict | None,
                 touch_rule: str = PAPER_RULE, touch_targets: Callable | None = None):
        self.make = lambda: _observe(observe_fn, station_config, most_touches, seed, gpis_config, touch_rule,
                                     touch_targets)
        self.observation, self.failure, self.seconds = None, None, 0.0

    def __call__(self, touches: int):
        if self.failure is not None:  # the observation failed for every touch count: not made again
            raise self.failure
        if self.observation is None:
            started = time.perf_counter()
            try:
                self.observation = self.make()
            except (ValueError, RuntimeError) as error:
                self.failure = error
                raise
            finally:
                self.seconds = time.perf_counter() - started
        return self.observation.after_touches(touches)


def _observation_rows(settings: _RunConfig, job: _Observation, dnn: DnnScorer | None,
                      get_kinematics: Callable) -> list[TrialResult]:
    """The trial rows (one per touch count and scorer, in that order) of one observation; a
    pipeline failure (ValueError, RuntimeError) fails the trials of its touch count with its
    reason (those of every touch count when the observation itself fails). Each row's
    ``seconds``: its touch count's S4..S7 and judge, and an equal share of the observation."""
    config = settings.config
    station_config = settings.make_config(object_name=job.name, objects_dir=settings.objects_dir,
                                          object_seed=job.object_seed)
    def aimed_at(gpis, planning=evaluation_planning(config, job.object_seed)):
        """S2's targets of the rule "grasp_contacts": the network's best grasps on the camera's
        estimate, planned as the observation's 0-touch cell plans them."""
        from vhgrasp.grasping.decision import touch_targets

        return touch_targets(gpis, planning, dnn)

    sequence = _TouchSequence(settings.observe_fn, station_config, max(job.touches), job.object_seed,
                              settings.gpis_config, config.touch_rule,
                              aimed_at if config.touch_rule == "grasp_contacts" else None)
    all_rows, own_seconds = [], []
    for touches in job.touches:
        started, observing = time.perf_counter(), sequence.seconds
        base = dict(mode=config.mode, object=job.name, trial=job.trial, object_seed=job.object_seed,
                    touches=touches)
        rows = {s: TrialResult(scorer=s, **base) for s in config.scorers}
        try:
            outcome = _one_observation(sequence, station_config, touches, job.object_seed, settings.gpis_config,
                                       config, dnn, lambda: get_kinematics(station_config), settings.cache_dir,
                                       job.name)
            for scorer, row in rows.items():
                for key, value in outcome["common"].items():
                    setattr(row, key, value)
                for key, value in outcome["per_scorer"].get(scorer, {}).items():
                    setattr(row, key, value)
        except (ValueError, RuntimeError) as error:  # pipeline failure: a failed trial
            for row in rows.values():
                row.reason = f"{type(error).__name__}: {str(error)[:160]}"
        all_rows.append(list(rows.values()))
        own_seconds.append(time.perf_counter() - started - (sequence.seconds - observing))
    share = sequence.seconds / len(job.touches)
    for rows, seconds in zip(all_rows, own_seconds):
        for row in rows:
            row.seconds = seconds + share
    return [row for rows in all_rows for row in rows]


class _Kinematics:
    """S7's IK, built at its first question and kept for the run (or, in a worker, for the
    worker's observations): the station is the same for all observations."""

    def __init__(self, kinematics_fn: Callable):
        self.kinematics_fn, self.kinematics = kinematics_fn, None

    def __call__(self, station_config):
        if self.kinematics is None:
            self.kinematics = self.kinematics_fn(station_config)
        return self.kinematics


# A worker process's run: its settings, and its DnnScorer and kinematics once built.
_WORKER: dict = {}


def _load_worker(settings: _RunConfig) -> None:
    """A worker process's setup for a run (`run_jobs`' setup, once per process and run): one
    thread for torch (the environment did the other libraries), the run's settings."""
    if uses_network(settings.config.scorers):
        import torch

        torch.set_num_threads(1)
    _WORKER.clear()
    _WORKER.update(settings=settings, dnn=None, kinematics=_Kinematics(settings.kinematics_fn))


def _worker_observation(job: _Observation) -> tuple[int, list[TrialResult]]:
    """One observation in a worker; its DnnScorer (from the checkpoint path) is built at the
    worker's first observation, its kinematics at its first IK question."""
    settings = _WORKER["settings"]
    if settings.checkpoint is not None and _WORKER["dnn"] is None:
        from vhgrasp.learning.scorer import DnnScorer

        _WORKER["dnn"] = DnnScorer(settings.checkpoint, device=settings.device)
    return job.index, _observation_rows(settings, job, _WORKER["dnn"], _WORKER["kinematics"])


def _run_in_workers(settings: _RunConfig, jobs: list[_Observation], finished: Callable, *, backend: str,
                    workers: int, address: str | None) -> None:
    """`jobs` in `workers` "spawn" processes (Drake and torch are not fork-safe after import) or
    as Ray tasks (`vhgrasp.workers.run_jobs`); `finished(index, rows)` in this process as each
    observation ends, in any order."""
    import pickle

    try:
        pickle.dumps(settings)
    except (pickle.PicklingError, AttributeError, TypeError) as error:
        raise EvaluationError(
            "--workers > 1 and --backend ray send observe_fn, station_config_fn and kinematics_fn to worker "
            "processes: each must be a module-level function or class (not a lambda or a local one): "
            f"{error}") from None
    # Every result is in when it returns: the workers' exits need not hold up the report.
    run_jobs(_worker_observation, [(job,) for job in jobs], lambda _, observation: finished(*observation),
             backend=backend, workers=min(workers, len(jobs)), address=address, setup=_load_worker,
             setup_args=(settings,), wait_for_exits=False, jobs_per_process=OBSERVATIONS_PER_PROCESS)


def _default_station_config() -> Callable:
    from vhgrasp.robot.station_config import StationConfig

    return StationConfig


def evaluate_objects(objects: Sequence[str], observe_fn: Callable, config: EvaluationConfig,
                     objects_dir: str | Path | None = None, dnn: DnnScorer | None = None,
                     station_config_fn: Callable | None = None, progress: bool = True,
                     log: Callable[[str], None] = print, cache_dir: str | Path | None = None,
                     on_observation: Callable[[list], None] | None = None,
                     *, kinematics_fn: Callable, workers: int = 1, backend: str = "local",
                     address: str | None = None, made: Sequence[TrialResult] = ()) -> EvaluationResult:
    """Run the protocol on `objects` (names of the library of `objects_dir`).

    Args:
        objects: object names.
        observe_fn: ``observe_fn(station_config, touches, seed[, gpis_config=])`` -> an
            observation with ``gpis``, ``truth`` (the world-frame true mesh), ``contacts`` and
            ``after_touches(k)`` (the same observation with its first k touches), e.g.
            ``apps.reconstruct.observe``; called once per object and trial, with the most
            touches. `gpis_config` is passed when the checkpoint records the training data's
            GPIS settings.
        config: the settings.
        objects_dir: the index.csv folder (None: procedural objects).
        dnn: the DNN scorer (required when "dnn" is among the scorers). Workers load their
            own from ``dnn.checkpoint`` (on ``dnn.device``).
        station_config_fn: ``fn(object_name=, objects_dir=, object_seed=)`` -> the station
            config; default `vhgrasp.robot.station_config.StationConfig` (the default station),
            e.g. ``functools.partial(dataclasses.replace, station)`` for another one.
        progress: a tqdm bar over the observations.
        log: where one line per observation goes (with workers, in the order they finish).
        cache_dir: keep each observation's scorer-independent part here (the GPIS, the
            filtered hypotheses, the baseline scores, the true object's distance grid;
            signed pickles (`vhgrasp.signed_files`) keyed by object, object seed, touches, GPIS
            settings, mesh resolution
            and run seed) and reuse it: a run with only the baseline can prepare the
            observations while the network trains, and the DNN run then only scores.
            The hypotheses and baseline scores are redone when `evaluation_cache.planning_key(config.filter)` differs
            from the cached one; delete the cache when the code of S1..S3 changes. Each
            observation writes its own file, atomically (workers share the folder).
        on_observation: called with the trial rows so far after every observation
            (e.g. to write a partial report), in the one-worker order.
        kinematics_fn: ``fn(station_config)`` -> the `ArmKinematics` of S7's reachability
            check: ``systems.station.station_kinematics`` (the arm kept clear of the table,
            as the controller plans it). Required: an arm without its table reaches grasps
            the robot cannot execute.
            Built once, at the first IK question (the station is the same for all), once
            per worker process with workers.
        workers: the observations (object x trial, each judged at every touch count) in this
            many "spawn" processes, each with one thread per library and replaced after
            OBSERVATIONS_PER_PROCESS observations (1: in this process, unless there are more
            observations than that). The rows, the partial reports and the results are those of
            one worker, in its order; only ``seconds`` differs. In worker processes,
            `observe_fn`, `station_config_fn` and `kinematics_fn` must be module-level (they are
            pickled by reference).
        backend, address: "local" (this process, or `workers` processes) or "ray": every
            observation a Ray task on the cluster at `address` (None: the Ray this process is
            connected to, else Ray's default, e.g. a local instance for the run), each Ray
            worker process loading the network and kinematics once (`vhgrasp.workers.run_jobs`);
            the same rows, partial reports and results as "local".
        made: trial rows already made with the same settings (`fc_settings`; the partial trials
            of an interrupted run): an observation whose rows (every touch count and scorer)
            are all among them is taken as it is, not observed again; the other rows are left out.
    """
    from tqdm.auto import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise EvaluationError(f"workers must be a whole number >= 1, got {workers!r}")
    check_backend(backend, address)
    if not callable(kinematics_fn):
        raise EvaluationError("kinematics_fn must build the station's arm from its config "
                              f"(systems.station.station_kinematics), got {kinematics_fn!r}")
    cache_dir = Path(cache_dir) if cache_dir is not None else None
    if uses_network(config.scorers) and dnn is None:
        raise EvaluationError("the dnn scorers need a checkpoint (DnnScorer); pass dnn= or drop them from scorers")
    settings = _RunConfig(
        observe_fn=observe_fn, make_config=station_config_fn or _default_station_config(),
        objects_dir=None if objects_dir is None else str(objects_dir), config=config,
        gpis_config=observation_gpis_config(dnn.gpis_config if dnn is not None else None),
        checkpoint=str(dnn.checkpoint) if dnn is not None and uses_network(config.scorers) else None,
        device=dnn.device if dnn is not None else None,
        kinematics_fn=kinematics_fn, cache_dir=cache_dir)
    jobs = []  # the one-worker loop's order
    for name in objects:
        for trial in range(config.trials):
            jobs.append(_Observation(len(jobs), name, trial, object_seed(config.seed, name, trial), config.touches))

    by_key = {(t.object, int(t.trial), int(t.touches), t.scorer): t for t in made}
    done: dict[int, list[TrialResult]] = {}
    for job in jobs:
        keys = [(job.name, job.trial, touches, scorer) for touches in job.touches for scorer in config.scorers]
        if all(key in by_key for key in keys):
            done[job.index] = [by_key[key] for key in keys]
    bar = tqdm(total=len(jobs), initial=len(done), desc="evaluate", unit="observation", disable=not progress)

    def finished(index: int, rows: list[TrialResult]) -> None:
        done[index] = rows
        if on_observation is not None:
            on_observation([row for k in sorted(done) for row in done[k]])
        bar.update(1)
        job = jobs[index]
        for touches in job.touches:
            log(f"{job.name} trial {job.trial} touches {touches}: " + ", ".join(
                f"{r.scorer} P_G {r.p_g:.2f}{' ok' if r.success else ''}{' (' + r.reason + ')' if r.reason else ''}"
                for r in rows if r.touches == touches))

    try:
        to_run = [job for job in jobs if job.index not in done]
        if backend == "local" and (workers == 1 or len(to_run) <= 1) and len(to_run) <= OBSERVATIONS_PER_PROCESS:
            kinematics = _Kinematics(kinematics_fn)
            for job in to_run:
                finished(job.index, _observation_rows(settings, job, dnn, kinematics))
        elif to_run:
            _run_in_workers(settings, to_run, finished, backend=backend, workers=workers, address=address)
    finally:
        bar.close()
    trials = [row for k in sorted(done) for row in done[k]]
    return EvaluationResult(trials=trials, rows=summarise(trials, config))


def evaluation_planning(config: EvaluationConfig, seed: int):
    """The `PlanningConfig` of an fc observation: both planners at their defaults on the GPIS
    mesh at `config.mesh_resolution`, the surface planner seeded with the observation's seed,
    S5's cheap rules (`config.filter`: the reachability is asked lazily of the best candidates,
    by S7), no baseline in the hypotheses (it is scored, and cached, on its own)."""
    from vhgrasp.grasping.decision import PlanningConfig

    return PlanningConfig(filter=config.filter, baseline=None, mesh_resolution=config.mesh_resolution,
                          seed=int(seed))


def _prepare(observed: Callable, station_config, touches: int, seed: int, gpis_config, config: EvaluationConfig,
             cache_dir: Path | None, name: str) -> dict:
    """The scorer-independent part of one observation after `touches` touches (``observed(touches)``,
    made only when the cache lacks it): S1..S5 (without IK), the baseline scores
    and the true object's distance grid; read from / written to `cache_dir` when given
    (`vhgrasp.evaluation.cache`: pickles signed with this user's key, a file someone else put
    there is not loaded but recomputed)."""
    from vhgrasp.grasping.decision import PlannedGrasps, baseline_scores_or_failure, plan_grasps_on
    from vhgrasp.grasping.sdf import ObjectSdf

    path = evaluation_cache.cache_path(cache_dir, name, seed, touches, gpis_config, config, station_config) \
        if cache_dir is not None else None
    prepared = evaluation_cache.read_prepared(path) if path is not None else None
    dirty = prepared is None
    if prepared is None:
        observation = observed(touches)
        prepared = {"gpis": observation.gpis, "truth": observation.truth,
                    "contacts": int(len(np.asarray(observation.contacts).reshape(-1, 3)))}
    # The observation (the simulation) is reused across hand and planner changes; what was
    # planned on it is redone when the planning settings differ from the cached ones.
    key = evaluation_cache.planning_key(config.filter)
    if prepared.get("planning_key") != key or "filter_report" not in prepared:
        dirty = True
        planned = plan_grasps_on(prepared["gpis"], evaluation_planning(config, seed))
        prepared.update(mesh=planned.mesh, hypotheses=planned.report.total, kept=planned.hypotheses,
                        filter_report=planned.report, baseline_scores=None, planning_key=key, oracle_scores=None)
    planned = PlannedGrasps(prepared["mesh"], prepared["kept"], prepared["filter_report"])
    if "baseline" in config.scorers and prepared["baseline_scores"] is None and prepared["kept"]:
        dirty = True
        # A str when the baseline failed on this estimate: its failure only.
        prepared["baseline_scores"] = baseline_scores_or_failure(planned)
    if prepared["kept"] and prepared.get("truth_sdf") is None:
        prepared["truth_sdf"] = ObjectSdf.from_mesh(prepared["truth"])
        dirty = True
    prepared["poses"] = planned.poses
    if ORACLE in config.scorers and prepared["kept"] and (
            prepared.get("oracle_scores") is None or prepared.get("oracle_key") != evaluation_cache.oracle_key(config)):
        from vhgrasp.grasping.ground_truth import grasp_quality_labels

        dirty = True
        # Its own perturbation seed: the selected grasp is judged afresh below with the seed all
        # scorers share, so the oracle's rate is not flattered by the draws it chose by.
        prepared["oracle_scores"] = grasp_quality_labels(
            prepared["poses"], prepared["truth_sdf"], np.random.default_rng([int(seed), int(touches), 98]),
            uncertainty=config.ground_truth, hand=config.judge_hand)
        prepared["oracle_key"] = evaluation_cache.oracle_key(config)
    if path is not None and dirty:
        evaluation_cache.write_prepared(path, prepared)
    return prepared


def judge_selection(X_WG: np.ndarray, truth_sdf, seed: int, touches: int,
                    config: EvaluationConfig) -> tuple[float, float]:
    """The ground truth of a selected grasp: (P_G, free share) on the true object's distance
    field (`hand.ObjectSdf`, world frame) under `config.ground_truth`. The perturbations come
    from the observation's seed alone, so every scorer (and a lift trial's static check) that
    selects the same grasp gets the same P_G."""
    from vhgrasp.grasping.ground_truth import grasp_quality_details

    rng = np.random.default_rng([int(seed), int(touches), 99])
    p_g, free = grasp_quality_details(np.asarray(X_WG)[None], truth_sdf, rng, uncertainty=config.ground_truth,
                                      hand=config.judge_hand)
    return float(p_g[0]), float(free[0])


def _one_observation(observed: Callable, station_config, touches, seed, gpis_config, config: EvaluationConfig,
                     dnn: DnnScorer | None, get_kinematics, cache_dir: Path | None = None, name: str = "") -> dict:
    """S1..S7 and the ground truth of the observation after `touches` touches (``observed(touches)``)
    for every scorer: one `GraspDecision` on the prepared observation, whose scorers share the
    network's scores and the IK answers."""
    from vhgrasp.grasping.decision import GraspDecision, PlannedGrasps
    from vhgrasp.grasping.filtering import ik_reachability

    prepared = _prepare(observed, station_config, touches, seed, gpis_config, config, cache_dir, name)
    kept, poses = prepared["kept"], prepared["poses"]
    common = {"contacts": prepared["contacts"], "hypotheses": prepared["hypotheses"], "after_filter": len(kept)}
    result = {"common": common, "per_scorer": {}}
    if not kept:
        common["reason"] = "no hypothesis passed S5 (direction, table)"
        return result

    given = {scorer: prepared[key] for scorer, key in ((BASELINE, "baseline_scores"), (ORACLE, "oracle_scores"))
             if prepared.get(key) is not None}
    # S5's IK rule, asked lazily of the best candidates (answers remembered per pose).
    reachable = ik_reachability(get_kinematics()) if config.reachability == "ik" else None
    decision = GraspDecision(PlannedGrasps(prepared["mesh"], kept, prepared["filter_report"]), prepared["gpis"],
                             dnn=dnn, scores=given, check=dataclasses.replace(config.estimate_check, seed=int(seed)),
                             eligible=reachable, max_examined=config.top_k_reachability, eligible_means="reachable")
    for scorer in config.scorers:
        decided = decision.decide(scorer)
        if decided.failure is not None:  # this scorer failed on this scene (e.g. FeatureError): its failure only
            result["per_scorer"][scorer] = {"reason": decided.failure}
            continue
        row = {"ik_checked": len(decided.eligible_answers)}
        index = decided.selected
        if index is None:
            row["reason"] = decided.reason
        else:
            p_g, free = judge_selection(poses[index], prepared["truth_sdf"], seed, touches, config)
            if scorer == DNN_CHECKED:
                row["estimate_p_g"] = float(decided.estimate_p_g[index])
            row.update(selected_planner=kept[index].planner, selected_score=float(decided.scores[index]), p_g=p_g,
                       free_share=free, success=bool(p_g >= config.success_threshold),
                       selected_pose=pose_text(poses[index]))
        result["per_scorer"][scorer] = row
    return result


def settings_fingerprint(config: EvaluationConfig, checkpoint: str | Path | None, *made_by: str) -> str:
    """A fingerprint of everything an evaluation's rows depend on besides their key (object,
    trial, touch count, scorer): the evaluation's seed and judging settings (`config` with the
    key's fields neutral), `made_by` (the texts of what else makes a row) and the network's
    weights (`checkpoint`'s content, not its path; None: the shipped network). Equal
    fingerprints make equal rows, so one run may go on from another's partial trials
    (`vhgrasp evaluate --resume`), with more trials, objects, touch counts or scorers."""
    import hashlib

    # The key's fields neutral; a network scorer stays where the touch rule asks for one.
    neutral_scorers = ("dnn",) if config.touch_rule == "grasp_contacts" else ("baseline",)
    judged = dataclasses.replace(config, trials=1, touches=(0,), scorers=neutral_scorers)
    network = Path(checkpoint or DEFAULT_CHECKPOINT)
    weights = hashlib.sha256(network.read_bytes()).hexdigest() if network.is_file() else "missing"
    text = "\n".join((repr(judged), *made_by, f"weights {weights}"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def fc_settings(config: EvaluationConfig, station_config, checkpoint: str | Path | None = None) -> str:
    """`settings_fingerprint` of an fc evaluation: besides the judging settings and the weights,
    the station (`station_config`, the scenario's: its camera and depth noise, table, robot),
    S2's settings and the planning and oracle keys of `vhgrasp.evaluation.cache`."""
    from vhgrasp.perception.exploration import ExplorationConfig

    exploration = ExplorationConfig(rule=config.touch_rule)
    return settings_fingerprint(config, checkpoint, evaluation_cache.station_key(station_config), repr(exploration),
                                evaluation_cache.planning_key(config.filter), evaluation_cache.oracle_key(config))


def run_evaluate(config: EvaluationConfig, observe_fn: Callable, *, objects: str | Sequence[str] | None,
                 objects_dir: str | Path | None, out: str | Path, kinematics_fn: Callable,
                 station_config_fn: Callable | None = None, checkpoint: str | Path | None = None,
                 cache_dir: str | Path | None = None, workers: int = 1, backend: str = "local",
                 address: str | None = None, progress: bool = True, settings: str | None = None,
                 made: Sequence[TrialResult] = ()) -> int:
    """`vhgrasp evaluate` in fc mode: `config` on `objects` (`resolve_objects`) of
    `objects_dir`, the report written to `out` and printed. `observe_fn` is
    `apps.reconstruct.observe`, `kinematics_fn` `systems.station.station_kinematics` and
    `station_config_fn` the scenario's station with each object put in (wired by the CLI;
    see `evaluate_objects`); `checkpoint`: the network (None: the shipped one). `settings`
    (`fc_settings`) is kept beside the partial trials written after each observation, and
    `made` are the partial trials of an interrupted run with those settings, not made again."""
    objects = resolve_objects(Path(objects_dir) if objects_dir is not None else None, objects)
    if uses_network(config.scorers):
        from vhgrasp.learning.scorer import DnnScorer
    dnn = DnnScorer(checkpoint or DEFAULT_CHECKPOINT) if uses_network(config.scorers) else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    result = evaluate_objects(objects, observe_fn, config, objects_dir=objects_dir, dnn=dnn,
                              station_config_fn=station_config_fn, progress=progress, cache_dir=cache_dir,
                              on_observation=lambda trials: write_partial_trials(trials, out, settings),
                              kinematics_fn=kinematics_fn, workers=workers, backend=backend, address=address,
                              made=made)
    write_and_print_report(result, config, out)
    return 0
