"""Worker processes of the commands that run in parallel (`generate --workers`, `evaluate
--workers` in both modes): pools of "spawn" processes, one thread per numerical library each,
whose workers exit when their parent does.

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
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence

__all__ = ["WORKER_END_SECONDS", "WORKER_THREAD_VARIABLES", "end_processes", "exit_with_parent",
           "ignore_interrupts", "interrupts_blocked_for_children", "one_thread_per_worker", "run_in_workers"]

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


# A worker's state for its SIGTERM: whether it runs a job (whose cleanup the signal's exception
# unwinds) and whether it has been told to end.
_running_job = False
_ending = False


class _WorkerEnded(BaseException):
    """A worker's SIGTERM, raised in the job it runs (not an `Exception`: the job's `except
    Exception` does not take it for a failure and go on)."""


def _end_worker(signum, frame) -> None:
    global _ending
    _ending = True
    if _running_job:
        raise _WorkerEnded
    os._exit(128 + signum)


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
