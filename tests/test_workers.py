"""The worker pools of `generate --workers` and `evaluate --workers` (vhgrasp/workers.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from vhgrasp.workers import WORKER_THREAD_VARIABLES, run_in_workers, run_jobs


def test_workers_run_every_job_with_one_thread_per_library(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    seen = {}
    run_in_workers(os.getenv, [(name,) for name in WORKER_THREAD_VARIABLES], 2, seen.__setitem__)
    assert seen == {index: "1" for index in range(len(WORKER_THREAD_VARIABLES))}
    assert os.environ["OMP_NUM_THREADS"] == "4"  # this process's environment is restored


def test_a_jobs_error_is_raised_here():
    with pytest.raises(ValueError, match="invalid literal"):
        run_in_workers(int, [("1",), ("x",)], 2, lambda *_: None)


def job_and_process(job: int) -> tuple[int, int]:
    """A job's own number and the process that ran it (module-level: workers import it)."""
    return job, os.getpid()


def test_worker_processes_are_replaced_after_jobs_per_process():
    """Each pool of 2 workers takes 2 x 2 jobs in the jobs' order; every result reaches its job's
    index, and no process runs jobs of two pools."""
    seen = {}
    run_jobs(job_and_process, [(job,) for job in range(9)], seen.__setitem__, workers=2, jobs_per_process=2)
    assert {index: job for index, (job, _) in seen.items()} == {job: job for job in range(9)}
    pools = [{seen[index][1] for index in range(first, min(first + 4, 9))} for first in (0, 4, 8)]
    assert all(1 <= len(pool) <= 2 for pool in pools)
    assert not (pools[0] & pools[1]) and not (pools[1] & pools[2]) and not (pools[0] & pools[2])
    unlimited = {}
    run_jobs(job_and_process, [(job,) for job in range(6)], unlimited.__setitem__, workers=1)
    assert len({pid for _, pid in unlimited.values()}) == 1  # one pool, one process
    with pytest.raises(ValueError, match="jobs_per_process"):
        run_jobs(job_and_process, [(0,)], seen.__setitem__, jobs_per_process=0)


def test_drakes_python_leaf_systems_outlive_their_diagram():
    """Why worker processes are replaced: pydrake keeps a LeafSystem written in Python (and so
    its Diagram) alive after the last reference is gone. When a Drake release collects them,
    this fails: the evaluations' and the generator's jobs_per_process can then go."""
    import gc
    import weakref

    from pydrake.systems.framework import DiagramBuilder, LeafSystem

    class PythonSystem(LeafSystem):
        pass

    builder = DiagramBuilder()
    system = builder.AddSystem(PythonSystem())
    alive = weakref.ref(system)
    diagram = builder.Build()
    del builder, system, diagram
    gc.collect()
    assert alive() is not None


def test_a_worker_exits_when_its_parent_is_gone():
    """Workers of a killed `vhgrasp generate` must not go on with their queued shards."""
    code = ("import time; from vhgrasp.workers import exit_with_parent; "
            "exit_with_parent(-1, poll_seconds=0.05); time.sleep(60)")  # -1: never this process's parent
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], timeout=30)
    assert done.returncode == 3 and time.perf_counter() - started < 25
    # With its real parent alive it keeps running.
    code = ("import os, time; from vhgrasp.workers import exit_with_parent; "
            "exit_with_parent(os.getppid(), poll_seconds=0.05); time.sleep(0.5); print('alive')")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30).stdout.strip() == "alive"


def write_slowly(path: str, seconds: float) -> str:
    """A job that holds an atomic write open for `seconds` (module-level: workers import it)."""
    from vhgrasp.atomic import atomic_open

    with atomic_open(path, "w") as handle:
        handle.write("partial")
        time.sleep(seconds)
    return path


def test_workers_leave_sigint_to_their_parent():
    import signal

    seen = {}
    run_in_workers(signal.getsignal, [(signal.SIGINT,)], 1, seen.__setitem__)
    assert seen == {0: signal.SIG_IGN}


def test_an_interrupt_ends_the_workers_at_once_after_their_jobs_cleanup(tmp_path):
    """The running jobs are not waited for, the queued ones not started; a running job's
    atomic write removes its temporary file."""
    import multiprocessing

    interrupted = []

    def interrupt(index, result):  # once the slow job is inside its write
        # A spawn takes a second on an idle machine and can take a minute on a loaded one.
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob(".slow.*.tmp")) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert list(tmp_path.glob(".slow.*.tmp"))
        interrupted.append(time.perf_counter())
        raise KeyboardInterrupt

    jobs = [(str(tmp_path / "quick"), 0.0), (str(tmp_path / "slow"), 120.0), (str(tmp_path / "queued"), 120.0)]
    others = set(multiprocessing.active_children())  # another test's workers, still on their way out
    with pytest.raises(KeyboardInterrupt):
        run_in_workers(write_slowly, jobs, 2, interrupt)
    assert interrupted and time.perf_counter() - interrupted[0] < 20  # the slow job had most of 120 s to go
    assert set(multiprocessing.active_children()) - others == set()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quick"]  # no temporary file of "slow"


def test_a_sigterm_that_finds_the_job_in_a_finalizer_is_raised_after_it(monkeypatch):
    """An exception raised in `__del__` is printed as a traceback and dropped, so a worker's
    SIGTERM that lands there must not raise in it: it is raised again once the finalizer returns,
    and unwinds the job."""
    import signal

    from vhgrasp import workers

    monkeypatch.setattr(workers, "_running_job", True)
    monkeypatch.setattr(workers, "_ending", False)
    previous = signal.getsignal(signal.SIGALRM)
    raised_in_finalizer = []

    class Handle:
        def __del__(self):
            try:
                workers._end_worker(signal.SIGTERM, sys._getframe())
            except BaseException as error:  # what Python would drop
                raised_in_finalizer.append(error)

    try:
        with pytest.raises(workers._WorkerEnded):
            Handle()  # freed at once: its __del__ meets the signal
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                time.sleep(0.01)
        assert raised_in_finalizer == []
        assert workers._ending
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
