"""Worker processes of the commands that run in parallel (`generate --workers`, `evaluate
--workers` in both modes, and both with `--backend ray`): pools of "spawn" processes, one
thread per numerical library each, whose workers exit when their parent does, or Ray tasks.

"spawn", not fork: the threads of Drake, torch and OpenMP do not survive a fork of a process
that has loaded them. One thread each: W workers on W cores, not W sets of BLAS, OpenMP,
numba and libigl thread pools spinning against each other. torch's own count is set where a
worker loads torch (`torch.set_num_threads(1)` in the caller's initializer).

Interrupts are the parent's to handle (`vhgrasp.interrupts`). Workers ignore SIGINT, which a
terminal's Ctrl-C sends to the whole process group; they start with it blocked
(`interrupts_blocked_for_children`), so that one arriving during their start-up does not
print a traceback from each. An interrupt in the parent ends the pool's processes at once
(`end_processes`: SIGTERM, then SIGKILL for one still running after WORKER_END_SECONDS),
without waiting for the jobs they run or the queued ones. A worker's SIGTERM ends the job it
runs with an exception, so that the job's cleanup (an atomic write's temporary file) runs,
and then the worker.

`run_jobs` is the one entry of the commands (`--backend local|ray`): the local pool above, or
Ray tasks (`run_on_ray`) on a cluster or a local Ray instance, with the same thread counts, the
same once-per-process setup and the same interrupt rule (the tasks cancelled, a Ray instance
started here shut down). Which backend ran a job does not change its result: the commands put
the results in their own order.

A worker process lives for a bounded number of jobs (`run_jobs`' `jobs_per_process`) because
every Drake Diagram built with a LeafSystem written in Python stays in memory until the process
ends: pydrake 1.51's bindings keep such a system alive through reference cycles that Python's
collector cannot see (drake#22515, drake#24162), and the system keeps its Diagram, with the
plant, its meshes and the renderer. Measured here: a station build leaves 26 MB behind, an fc
observation 30-40 MB, so a worker of a 1,200-observation evaluation grew to 12 GB. The local
backend therefore replaces its pool after `workers x jobs_per_process` jobs, Ray its worker
processes after `jobs_per_process` tasks (`max_calls`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence

__all__ = ["BACKENDS", "BackendError", "WORKER_END_SECONDS", "WORKER_THREAD_VARIABLES", "check_backend",
           "end_processes", "exit_with_parent", "ignore_interrupts", "interrupts_blocked_for_children",
           "one_thread_per_worker", "run_in_workers", "run_jobs", "run_on_ray"]

# Where `run_jobs` runs its jobs: "local", processes of this machine; "ray", Ray tasks.
BACKENDS = ("local", "ray")

# How a user gets Ray (pyproject.toml's extra of that name).
RAY_INSTALL = "pip install '.[cluster]'"

# Thread-count variables of the libraries the workers use (BLAS/LAPACK of numpy and scipy,
# OpenMP, numba's kernels, libigl's signed distances). Set in the environment the workers are
# spawned with, so they hold when each library loads (numpy is loaded before any initializer
# runs).
WORKER_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "BLIS_NUM_THREADS",
                           "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS",
                           "IGL_NUM_THREADS")

# How long an interrupted command's workers get to end their jobs' cleanup before SIGKILL: a
# job's Python code sees the SIGTERM at once, one inside a long native call (a Drake
# simulation step, a compiled kernel) only when that returns.
WORKER_END_SECONDS = 3.0


@contextlib.contextmanager
def one_thread_per_worker() -> Iterator[None]:
    """The environment with WORKER_THREAD_VARIABLES at 1 while worker processes are spawned
    (they keep it); restored afterwards."""
    saved = {name: os.environ.get(name) for name in WORKER_THREAD_VARIABLES}
    os.environ.update({name: "1" for name in WORKER_THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextlib.contextmanager
def interrupts_blocked_for_children() -> Iterator[None]:
    """SIGINT blocked in this thread while it starts worker processes: they inherit the signal
    mask and so pass their start-up (the interpreter, the imports) deaf to a Ctrl-C meant for
    the parent, until `ignore_interrupts` at their start. Blocked, not ignored: a SIGINT of
    the meantime reaches this process when the block ends (or at once, on another of its
    threads) instead of being lost. CPython starts its resource tracker the same way."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def ignore_interrupts() -> None:
    """In a worker: SIGINT ignored (the parent decides what an interrupt ends), then unblocked
    (see `interrupts_blocked_for_children`; a pending one is dropped)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def exit_with_parent(parent_pid: int, poll_seconds: float = 1.0, exit_code: int = 3) -> None:
    """Make this process exit when `parent_pid` is no longer its parent (a worker initializer).

    A command killed by a signal gets no chance to shut its pool down, and spawned workers
    would go on with the work already queued for them, minutes of both cores each (seen here:
    two orphans of `vhgrasp generate` ran for 30 min). A daemon thread notices the
    re-parenting."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_seconds)
        os._exit(exit_code)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def end_processes(processes: Sequence, seconds: float = WORKER_END_SECONDS) -> None:
    """End `processes` (multiprocessing's) now: SIGTERM, then SIGKILL for any still running
    after `seconds`; each is gone when this returns."""
    for process in processes:
        process.terminate()  # a process that has ended already is left as it is
    deadline = time.monotonic() + seconds
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
    for process in processes:
        if process.exitcode is None:
            process.kill()
            process.join()
    # The pool's manager thread, on seeing a worker die, may reap it first: this thread's join
    # then returns with no exit code, which that thread sets a moment later.
    deadline = time.monotonic() + seconds
    while any(process.exitcode is None for process in processes) and time.monotonic() < deadline:
        time.sleep(0.01)


# A worker's state for its SIGTERM: whether it runs a job (whose cleanup the signal's exception
# unwinds) and whether it has been told to end.
_running_job = False
_ending = False


class _WorkerEnded(BaseException):
    """A worker's SIGTERM, raised in the job it runs (not an `Exception`: the job's `except
    Exception` does not take it for a failure and go on)."""


# How long after a SIGTERM that found the worker in a finalizer it is raised again.
FINALIZER_RETRY_SECONDS = 0.05


def _in_finalizer(frame) -> bool:
    """Whether `frame` runs inside an object's `__del__` (e.g. a library's handle being freed)."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _end_worker(signum, frame) -> None:
    """A worker's SIGTERM (or the SIGALRM that retries it): unwinds the running job with
    `_WorkerEnded`, or ends an idle worker at once."""
    global _ending
    if _ending:  # a second SIGTERM (the pool's own, after the command's) must not cut the cleanup short
        return
    if _running_job and _in_finalizer(frame):
        # Python prints an exception raised in a finalizer as a traceback and drops it, so the
        # job would run on: raised once the finalizer has returned.
        signal.signal(signal.SIGALRM, _end_worker)
        signal.setitimer(signal.ITIMER_REAL, FINALIZER_RETRY_SECONDS)
        return
    _ending = True
    if _running_job:
        raise _WorkerEnded
    os._exit(128 + signal.SIGTERM)


def _start_worker(initializer: Callable | None, initargs: tuple) -> None:
    """A pool worker's start: interrupts left to the parent, SIGTERM ending the worker after the
    cleanup of its job, then the caller's initializer."""
    ignore_interrupts()
    signal.signal(signal.SIGTERM, _end_worker)
    if initializer is not None:
        initializer(*initargs)


def _run_job(function: Callable, job: tuple):
    """`function(*job)` in a worker; the worker exits here once the job has unwound from a
    SIGTERM (whatever the job made of the exception), not taking the next one."""
    global _running_job
    _running_job = True
    try:
        return function(*job)
    finally:
        _running_job = False
        if _ending:
            os._exit(128 + signal.SIGTERM)


def run_in_workers(function: Callable, jobs: Sequence[tuple], workers: int, finished: Callable[[int, object], None],
                   *, initializer: Callable | None = None, initargs: tuple = (), wait_for_exits: bool = True) -> None:
    """`function(*job)` for every job of `jobs` in a pool of `workers` "spawn" processes, one
    thread per library each (`one_thread_per_worker`), each process starting with
    `initializer(*initargs)`; `finished(i, result)` in this process as job i ends, in any order.

    An error (a job's, `finished`'s) cancels the queued jobs, waits for the running ones only
    and is raised. An interrupt (KeyboardInterrupt, `vhgrasp.interrupts.Terminated`: any
    BaseException that is no Exception) ends the workers at once (`end_processes`) and is
    raised. `function` and `initializer` must be module-level (they are pickled by
    reference). With `wait_for_exits` False it returns once every result is in, without
    waiting for the workers' exits (a second or more each with torch and numba loaded).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                               initargs=(initializer, initargs))
    try:
        # The pool starts its processes at the submits.
        with one_thread_per_worker(), interrupts_blocked_for_children():
            futures = {pool.submit(_run_job, function, job): index for index, job in enumerate(jobs)}
        for future in as_completed(futures):
            finished(futures[future], future.result())
    except Exception:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    except BaseException:
        # ProcessPoolExecutor ends its processes itself only from Python 3.14
        # (terminate_workers); its process table is private before.
        processes = list((pool._processes or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        end_processes(processes)
        raise
    pool.shutdown(wait=wait_for_exits)


class BackendError(ValueError):
    """A --backend / --address the command cannot run on (a user error: one line, exit code 2)."""


def check_backend(backend: str, address: str | None = None) -> None:
    """Refuse, before any work, a backend `run_jobs` cannot use: an unknown one, an address
    without Ray, Ray not installed (looked up, not imported: the check stays cheap).

    Raises:
        BackendError: naming the option and what to do.
    """
    if backend not in BACKENDS:
        raise BackendError(f"--backend {backend!r}: give one of {', '.join(BACKENDS)}")
    if address is not None:
        if backend != "ray":
            raise BackendError(f"--address {address!r} is a Ray cluster's address: use it with --backend ray")
        if not address.strip():
            raise BackendError("--address is empty: give a Ray cluster's address (e.g. HOST:6379), or leave it out "
                               "for a local Ray instance")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise BackendError(f"--backend ray needs the ray package: {RAY_INSTALL}")


def run_jobs(function: Callable, jobs: Sequence[tuple], finished: Callable[[int, object], None], *,
             backend: str = "local", workers: int = 1, address: str | None = None, setup: Callable | None = None,
             setup_args: tuple = (), wait_for_exits: bool = True, jobs_per_process: int | None = None) -> None:
    """`function(*job)` for every job of `jobs` outside this process; `finished(i, result)` in
    this process as job i ends, in any order. Each worker process runs `setup(*setup_args)`
    once, before its first job (loading what its jobs share), with one thread per library.

    backend "local": a pool of `workers` "spawn" processes (`run_in_workers`) that exit with
    this process. "ray": Ray tasks (`run_on_ray`) on the cluster at `address` (None: the Ray
    this process is connected to, else Ray's default); at least `workers` in flight.
    `function` and `setup` must be module-level (a worker imports them). Errors and
    interrupts: as `run_in_workers` and `run_on_ray` say.

    `jobs_per_process`: about how many jobs a worker process runs before a fresh one takes its
    place (None: no limit), which bounds what a job leaves behind in its process (the module
    docstring says why Drake's Diagrams do). Locally a fresh pool every `workers x
    jobs_per_process` jobs, in the jobs' order, each pool's processes gone before the next one
    starts (ProcessPoolExecutor's own max_tasks_per_child hangs on Python 3.11); on Ray each
    worker process's `max_calls`. The results do not depend on it.
    """
    check_backend(backend, address)
    if jobs_per_process is not None and (isinstance(jobs_per_process, bool) or int(jobs_per_process) < 1):
        raise ValueError(f"jobs_per_process must be a whole number >= 1 or None, got {jobs_per_process!r}")
    if not jobs:  # no pool to start, no Ray to start or reach
        return
    if backend == "ray":
        run_on_ray(function, jobs, finished, address=address, setup=setup, setup_args=setup_args, in_flight=workers,
                   jobs_per_process=jobs_per_process)
        return
    batch = len(jobs) if jobs_per_process is None else workers * int(jobs_per_process)
    for first in range(0, len(jobs), batch):
        last = first + batch >= len(jobs)
        run_in_workers(function, jobs[first:first + batch], workers,
                       lambda index, result, first=first: finished(first + index, result),
                       initializer=_start_local_worker, initargs=(os.getpid(), setup, setup_args),
                       wait_for_exits=wait_for_exits or not last)


def _start_local_worker(parent_pid: int, setup: Callable | None, setup_args: tuple) -> None:
    exit_with_parent(parent_pid)
    if setup is not None:
        setup(*setup_args)


# In a Ray worker process: the run whose setup it has made (`_ray_job`). Ray keeps a worker
# process for the tasks of many runs of one driver (one after another).
_ray_run: str | None = None


def _ray_job(function: Callable, run: str, setup: Callable | None, setup_args: tuple, job: tuple):
    """One job as a Ray task: the run's setup first when this process has not made it."""
    global _ray_run
    if setup is not None and _ray_run != run:
        setup(*setup_args)
    _ray_run = run
    return function(*job)


def run_on_ray(function: Callable, jobs: Sequence[tuple], finished: Callable[[int, object], None], *,
               address: str | None = None, setup: Callable | None = None, setup_args: tuple = (),
               in_flight: int = 1, jobs_per_process: int | None = None) -> None:
    """`function(*job)` for every job as a Ray task (one CPU each, started with
    WORKER_THREAD_VARIABLES at 1), `finished(i, result)` here as job i ends, in any order.

    Ray: the one this process is connected to (`ray.init` done by the caller), else
    `ray.init(address)` (None: RAY_ADDRESS, a cluster `ray start` began on this machine, else a
    new local instance), shut down again when this returns (for a local instance that ends its
    processes; for a cluster it disconnects). Twice the cluster's CPUs of tasks (at least
    `in_flight`) are in flight at a time, submitted in the jobs' order, so that the results come
    back about in that order and an interrupt has few to cancel. `setup(*setup_args)` runs once
    per worker process and call of this function (a token of the call, not the settings' value:
    a checkpoint rewritten at the same path between two runs of one driver is loaded again).

    A job's error is raised here as the job raised it (not Ray's wrapper), after the tasks in
    flight are cancelled. `jobs_per_process`: Ray's `max_calls`, the tasks a worker process
    runs before Ray replaces it (None: no limit). An interrupt (KeyboardInterrupt,
    `vhgrasp.interrupts.Terminated`) cancels them as well (a running task gets a KeyboardInterrupt, so that its cleanup runs;
    one still running WORKER_END_SECONDS later is killed) and is raised.
    """
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        _init_ray(ray, address)
    try:
        # max_calls is a property of the remote function, not one of its .options().
        task = ray.remote(_ray_job) if jobs_per_process is None else ray.remote(max_calls=int(jobs_per_process))(_ray_job)
        remote = task.options(num_cpus=1, runtime_env={"env_vars": {name: "1" for name in WORKER_THREAD_VARIABLES}})
        run, setup_args_ref = uuid.uuid4().hex, ray.put(setup_args)  # the settings stored once, not per task
        limit = max(2 * int(ray.cluster_resources().get("CPU", 1)), 2, in_flight)
        queue = list(range(len(jobs)))[::-1]
        running: dict = {}
        try:
            with _sigterm_out_of_ray_waits():
                while queue or running:
                    while queue and len(running) < limit:
                        index = queue.pop()
                        running[remote.remote(function, run, setup, setup_args_ref, jobs[index])] = index
                    ready, _ = ray.wait(list(running), num_returns=1)
                    for ref in ready:
                        index = running.pop(ref)
                        try:
                            result = ray.get(ref)
                        except ray.exceptions.RayTaskError as error:
                            raise (error.cause if isinstance(error.cause, BaseException) else error) from error
                        finished(index, result)
        except BaseException:
            _cancel_ray_tasks(ray, list(running))
            raise
    finally:
        if started_here:
            ray.shutdown()


def _init_ray(ray, address: str | None) -> None:
    """`ray.init` for `run_on_ray`, keeping this process's SIGTERM handler (ray.init sets one
    of its own that exits at once, past the command's interrupt handling). A cluster that
    cannot be reached is a BackendError."""
    keep_handler = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if keep_handler else None
    try:
        # No dashboard for an instance of its own (its start-up time, a port); the workers'
        # output stays in Ray's logs (the command prints each result as it comes).
        local = {"include_dashboard": False} if address is None else {}
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING, **local)
    except (ConnectionError, RuntimeError, ValueError) as error:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise BackendError(f"--backend ray: cannot start or reach {where}: {error}") from error
    finally:
        if keep_handler:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


@contextlib.contextmanager
def _sigterm_out_of_ray_waits() -> Iterator[None]:
    """SIGTERM raised as KeyboardInterrupt inside the block, and handed to its own handler
    (e.g. `vhgrasp.interrupts.sigterm_raises`: Terminated) once out of it. Ray's blocking waits
    end at once on a KeyboardInterrupt from a signal handler; another exception from one they
    keep until the awaited task ends (minutes) and then give as a SystemError."""
    previous = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    if not callable(previous):  # the default (the process ends at once), ignored, or not Python's
        yield
        return
    received = []

    def interrupt(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    except KeyboardInterrupt:
        if not received:
            raise
        signal.signal(signal.SIGTERM, previous)
        try:
            previous(signal.SIGTERM, None)
        except BaseException as own:
            raise own from None
        raise  # a handler that does not raise: the work is interrupted all the same
    finally:
        signal.signal(signal.SIGTERM, previous)


def _cancel_ray_tasks(ray, refs: list, seconds: float = WORKER_END_SECONDS) -> None:
    """Cancel `refs`: the queued ones at once; a running one gets a KeyboardInterrupt (its
    cleanup runs at its next Python line), and is killed if still running after `seconds` (one
    in a long native call: a Drake simulation step, a compiled kernel)."""
    if not refs:
        return
    for ref in refs:
        ray.cancel(ref)
    _, still_running = ray.wait(refs, num_returns=len(refs), timeout=seconds)
    for ref in still_running:
        ray.cancel(ref, force=True)
