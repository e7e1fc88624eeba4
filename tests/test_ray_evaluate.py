"""`evaluate --backend ray` (and `vhgrasp.workers.run_jobs`' Ray backend): on a local Ray
instance, the same trial rows as the local backend (every field but `seconds`), in the
one-worker order, the partial reports as results arrive and a resume from them, in fc and lift
mode; one thread per library and the setup once per worker process; a job's error as itself;
an interrupt cancelling the tasks and shutting down the Ray instance it started; the CLI's
refusals of a backend that cannot run.

Ray workers import the fakes of this folder's modules by name: the Ray instance starts with
this folder on PYTHONPATH (its processes keep the environment they start with).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from test_evaluate import seen_only_as_a_box, station_arm, tiny_checkpoint
from vhgrasp.evaluation.evaluate import EvaluationConfig, object_seed
from vhgrasp.evaluation.report import TrialResult
from vhgrasp.interrupts import Terminated, sigterm_raises
from vhgrasp.workers import WORKER_THREAD_VARIABLES, BackendError, run_jobs

TESTS = str(Path(__file__).resolve().parent)


@contextlib.contextmanager
def this_folder_on_the_python_path():
    """This folder on PYTHONPATH while a Ray instance starts (and passes it to its workers)."""
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (TESTS, saved) if p)
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = saved


def strip_seconds(trials) -> list[dict]:
    # repr: NaN equals NaN, and a float only its exact self.
    return [{k: repr(v) for k, v in dataclasses.asdict(t).items() if k != "seconds"} for t in trials]


def write_slowly(path: str, seconds: float) -> str:
    """A job that holds an atomic write open for `seconds`, sleeping in short steps: a
    cancelled Ray task gets its KeyboardInterrupt at its next Python line."""
    from vhgrasp.atomic import atomic_open

    with atomic_open(path, "w") as handle:
        handle.write("partial")
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            time.sleep(0.05)
    return path


def _processes_below(pid: int) -> list[int]:
    """The live descendants of `pid` (from /proc; zombies are done: left out)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            if fields[0] != "Z":
                parents[int(entry)] = int(fields[1])
    below, frontier = [], [pid]
    while frontier:
        children = [child for child, parent in parents.items() if parent in frontier]
        below += children
        frontier = children
    return below


# The first test: it needs this process without Ray, to start its own instance.
def test_an_interrupt_cancels_the_tasks_and_shuts_down_the_ray_instance_it_started(tmp_path):
    """SIGTERM (raising Terminated, as in `vhgrasp` commands) while this process waits for the
    tasks: Terminated comes out at once (not when the running task ends, nor as Ray's
    SystemError), the running tasks' atomic writes leave no temporary file, the instance
    run_jobs started is shut down, its processes gone, and this process's SIGTERM handler is
    its own again."""
    import threading

    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("Ray is already running in this process (this test starts its own)")

    signalled = []

    def terminate_once_the_slow_job_writes():
        # Ray's start takes from seconds on an idle machine to minutes on a loaded one; the slow
        # job writes for 60 s once it runs, so the signal lands while it does.
        deadline = time.monotonic() + 300
        while not (list(tmp_path.glob(".slow.*.tmp")) and (tmp_path / "quick").is_file()):
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(0.5)  # this process back in Ray's wait
        signalled.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGTERM)

    jobs = [(str(tmp_path / "quick"), 0.0), (str(tmp_path / "slow"), 60.0), (str(tmp_path / "queued"), 60.0)]
    finished = {}
    others = set(_processes_below(os.getpid()))  # e.g. multiprocessing's resource tracker of other tests
    with sigterm_raises():
        handler = signal.getsignal(signal.SIGTERM)
        threading.Thread(target=terminate_once_the_slow_job_writes, daemon=True).start()
        with this_folder_on_the_python_path(), pytest.raises(Terminated):
            try:
                run_jobs(write_slowly, jobs, finished.__setitem__, backend="ray")
            except BackendError as error:  # no shared memory, no free port, ...
                pytest.skip(f"a local Ray instance does not start here: {error}")
            finally:
                ended = time.perf_counter()
        assert signal.getsignal(signal.SIGTERM) is handler
    assert finished == {0: str(tmp_path / "quick")}
    assert signalled and ended - signalled[0] < 30  # the slow job had most of its 60 s to go
    assert not ray.is_initialized()
    ray_processes = lambda: set(_processes_below(os.getpid())) - others
    deadline = time.monotonic() + 20
    while ray_processes() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert ray_processes() == set()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quick"]  # no temporary file of "slow" or "queued"


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs for the module's other tests (skipped where Ray cannot
    start); run_jobs uses it and leaves it running."""
    ray = pytest.importorskip("ray")
    started = not ray.is_initialized()
    if started:
        try:
            with this_folder_on_the_python_path():
                ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        except Exception as error:  # no shared memory, no free port, ...
            pytest.skip(f"a local Ray instance does not start here: {error}")
    yield ray
    if started:
        ray.shutdown()


_SETUPS: list[str] = []


def record_setup(run: str) -> None:
    _SETUPS.append(run)


def thread_count_and_setups(name: str) -> tuple[str | None, int, list[str]]:
    return os.environ.get(name), os.getpid(), list(_SETUPS)


def test_ray_tasks_run_with_one_thread_per_library_and_their_setup_once_per_process(ray_instance, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "4")  # this process's: not the tasks'
    jobs = [(name,) for name in WORKER_THREAD_VARIABLES] * 2
    for run in ("first", "second"):
        seen = {}
        run_jobs(thread_count_and_setups, jobs, seen.__setitem__, backend="ray", setup=record_setup,
                 setup_args=(run,))
        assert sorted(seen) == list(range(len(jobs)))
        assert [count for count, _, _ in seen.values()] == ["1"] * len(jobs)
        # Each process made this run's setup once, however many of its jobs it ran.
        assert all(setups.count(run) == 1 for _, _, setups in seen.values())
    assert ray_instance.is_initialized()  # a Ray this process had started is left running


def test_ray_replaces_a_worker_process_after_jobs_per_process_tasks(ray_instance):
    seen = {}
    run_jobs(thread_count_and_setups, [("OMP_NUM_THREADS",)] * 4, seen.__setitem__, backend="ray",
             setup=record_setup, setup_args=("recycled",), jobs_per_process=1)
    assert len({pid for _, pid, _ in seen.values()}) == 4  # max_calls 1: a fresh process per task
    # Each made this run's setup (a process of an earlier test's tasks may take the first one).
    assert all(setups.count("recycled") == 1 for _, _, setups in seen.values())


def test_a_jobs_error_is_raised_here_as_the_job_raised_it(ray_instance):
    with pytest.raises(ValueError, match="invalid literal") as raised:
        run_jobs(int, [("1",), ("x",)], lambda *_: None, backend="ray")
    assert type(raised.value) is ValueError  # not Ray's wrapper of it (its message is a traceback)


def test_fc_on_ray_gives_the_rows_and_partial_reports_of_one_worker_in_its_order(ray_instance, tmp_path):
    """Three observations (one with a grasp, two failing at once) with the network and the
    baseline: in this process and as Ray tasks (the network built from its checkpoint in the
    Ray workers, the cache written there), the same rows, float for float but the seconds."""
    from vhgrasp.evaluation.evaluate import evaluate_objects
    from vhgrasp.learning.scorer import DnnScorer

    dnn = DnnScorer(tiny_checkpoint(tmp_path / "tiny.pt"), device="cpu")
    config = EvaluationConfig(touches=(0, 1), trials=1, scorers=("dnn", "baseline"), seed=3, reachability="none",
                              mesh_resolution=16, perturbations=20)
    runs = {}
    for backend in ("local", "ray"):
        partial, logged = [], []
        result = evaluate_objects(["sphere", "box", "cylinder"], seen_only_as_a_box, config, dnn=dnn, progress=False,
                                  kinematics_fn=station_arm, log=logged.append, on_observation=partial.append,
                                  backend=backend, cache_dir=tmp_path / "cache" if backend == "ray" else None)
        runs[backend] = dict(trials=strip_seconds(result.trials), rows=result.rows, log=sorted(logged),
                             partial=[[(t.object, t.touches, t.scorer) for t in rows] for rows in partial])
    local, on_ray = runs["local"], runs["ray"]
    assert any(r["selected_pose"] != "''" for r in local["trials"])  # the box's observation has a grasp
    assert on_ray["trials"] == local["trials"] and on_ray["rows"] == local["rows"] and on_ray["log"] == local["log"]
    # A partial report after each observation: the rows finished so far, in the one-worker order.
    order = local["partial"][-1]
    assert len(on_ray["partial"]) == 3 and on_ray["partial"][-1] == order
    assert all(rows == sorted(rows, key=order.index) for rows in on_ray["partial"])
    assert len(list((tmp_path / "cache").glob("*.pkl"))) == 2  # the box at 0 and 1 touch, by a Ray worker


def test_fc_on_ray_resumes_from_the_partial_trials_of_a_local_run(ray_instance, tmp_path):
    """The partial trials of two observations (`made`): Ray makes the third alone, and the
    report equals the uninterrupted run's."""
    from test_evaluate import fake_observe
    from vhgrasp.evaluation.evaluate import evaluate_objects

    config = EvaluationConfig(touches=(0, 1), trials=3, scorers=("baseline",), seed=2, reachability="none",
                              mesh_resolution=16, perturbations=10)
    run = dict(progress=False, log=lambda line: None, kinematics_fn=station_arm)
    whole = evaluate_objects(["sphere"], fake_observe, config, **run)
    partial = []
    resumed = evaluate_objects(["sphere"], fake_observe, config, made=whole.trials[:4], backend="ray",
                               on_observation=partial.append, **run)
    assert len(partial) == 1  # one observation made
    assert strip_seconds(resumed.trials) == strip_seconds(whole.trials) and resumed.rows == whole.rows


def fake_lift_trial(name: str, trial: int, touches: int, scorer: str, config: EvaluationConfig,
                    pipeline=None) -> TrialResult:
    """A closed-loop run's row made up from its key (module-level: Ray workers import it), with
    the thread count it ran under in its reason."""
    seed = object_seed(config.seed, name, trial)
    p_g = (seed % 1000) / 999 * (1 + touches) / (1 + max(config.touches))
    return TrialResult(mode="lift", object=name, trial=trial, object_seed=seed, touches=touches, scorer=scorer,
                       p_g=p_g, success=p_g > 0.5, seconds=time.perf_counter(),
                       reason=f"OMP_NUM_THREADS {os.environ.get('OMP_NUM_THREADS', 'unset')}")


def test_lift_on_ray_gives_the_runs_of_one_worker_in_its_order_and_resumes(ray_instance, monkeypatch):
    from apps.lift_evaluation import evaluate_lift

    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # as the Ray tasks run: the same reasons
    config = EvaluationConfig(touches=(0, 1), trials=2, scorers=("dnn", "baseline"), seed=4, mode="lift")
    objects = ["cylinder", "sphere"]
    reports = {}
    for backend in ("local", "ray"):
        reports[backend] = []
        result = evaluate_lift(objects, config, progress=False, on_trial=reports[backend].append, backend=backend,
                               run_trial=fake_lift_trial)
        assert strip_seconds(result.trials) == strip_seconds(reports["local"][-1])
    keys = [(t.object, t.trial, t.touches, t.scorer) for t in reports["local"][-1]]
    assert keys == [(name, trial, touches, scorer) for name in objects for trial in range(2) for touches in (0, 1)
                    for scorer in ("dnn", "baseline")]
    assert len(reports["ray"]) == len(keys)  # one partial report per run, as it came in
    for n, trials in enumerate(reports["ray"]):  # the runs finished so far, in the plan's order
        finished = [(t.object, t.trial, t.touches, t.scorer) for t in trials]
        assert len(finished) == n + 1 and finished == sorted(finished, key=keys.index)
    whole = reports["local"][-1]
    partial = []
    resumed = evaluate_lift(objects, config, progress=False, on_trial=partial.append, done=whole[:5],
                            backend="ray", run_trial=fake_lift_trial)
    assert len(partial) == len(keys) - 5  # only the runs it lacked
    assert strip_seconds(resumed.trials) == strip_seconds(whole)
    assert [t.seconds for t in resumed.trials[:5]] == [t.seconds for t in whole[:5]]  # taken as they were


@pytest.mark.parametrize("mode", ["fc", "lift"])
def test_a_backend_that_cannot_run_is_refused_in_one_line_before_any_work(mode, tmp_path, capsys, monkeypatch):
    from apps.cli import main

    out = tmp_path / "report"
    command = ["evaluate", "--mode", mode, "--out", str(out), "--no-progress"]
    refusals = {
        ("--address", "localhost:6379"): "vhgrasp evaluate: --address 'localhost:6379' is a Ray cluster's address: "
                                         "use it with --backend ray",
        ("--backend", "ray", "--address", " "): "vhgrasp evaluate: --address is empty",
        ("--backend", "spark"): "vhgrasp evaluate: argument --backend: invalid choice: 'spark'",
    }
    for options, start in refusals.items():
        assert main(command + list(options)) == 2
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and error.startswith(start), error
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    assert main(command + ["--backend", "ray"]) == 2
    error = capsys.readouterr().err
    assert error == "vhgrasp evaluate: --backend ray needs the ray package: pip install '.[cluster]'\n"
    assert not out.exists()


def test_generate_refuses_the_same_way(tmp_path, capsys, monkeypatch):
    from apps.cli import main

    command = ["generate", "--scenes", "1", "--out", str(tmp_path / "data"), "--no-progress"]
    assert main(command + ["--address", "localhost:6379"]) == 2
    assert capsys.readouterr().err.startswith("vhgrasp generate: --address 'localhost:6379' is a Ray cluster's")
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(command + ["--backend", "ray"]) == 2
    assert capsys.readouterr().err.endswith("pip install '.[cluster]'\n")
    assert not (tmp_path / "data").exists()
