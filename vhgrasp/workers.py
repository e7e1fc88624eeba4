"""Worker processes of the commands that run in parallel (`generate --workers`, `evaluate
--workers` in both modes): pools of "spawn" processes, one thread per numerical library each,
whose workers exit when their parent does.

"spawn", not fork: the threads of Drake, torch and OpenMP do not survive a fork of a process
that has loaded them. One thread each: W workers on W cores, not W sets of BLAS, OpenMP,
numba and libigl thread pools spinning against each other. torch's own count is set where a
worker loads torch (`torch.set_num_threads(1)` in the caller's initializer).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence

__all__ = ["WORKER_THREAD_VARIABLES", "exit_with_parent", "one_thread_per_worker", "run_in_workers"]

# Thread-count variables of the libraries the workers use (BLAS/LAPACK of numpy and scipy,
# OpenMP, numba's kernels, libigl's signed distances). Set in the environment the workers are
# spawned with, so they hold when each library loads (numpy is loaded before any initializer
# runs).
WORKER_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "BLIS_NUM_THREADS",
                           "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS",
                           "IGL_NUM_THREADS")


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


def run_in_workers(function: Callable, jobs: Sequence[tuple], workers: int, finished: Callable[[int, object], None],
                   *, initializer: Callable | None = None, initargs: tuple = (), wait_for_exits: bool = True) -> None:
    """`function(*job)` for every job of `jobs` in a pool of `workers` "spawn" processes, one
    thread per library each (`one_thread_per_worker`), each process starting with
    `initializer(*initargs)`; `finished(i, result)` in this process as job i ends, in any order.

    An error (a job's, `finished`'s, an interrupt) cancels the queued jobs, waits for the running
    ones only and is raised. `function` and `initializer` must be module-level (they are
    pickled by reference). With `wait_for_exits` False it returns once every result is in,
    without waiting for the workers' exits (a second or more each with torch and numba loaded).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    # The pool starts its processes at the submits, within the one-thread environment.
    with one_thread_per_worker():
        pool = ProcessPoolExecutor(workers, mp_context=context, initializer=initializer, initargs=initargs)
        try:
            futures = {pool.submit(function, *job): index for index, job in enumerate(jobs)}
            for future in as_completed(futures):
                finished(futures[future], future.result())
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=wait_for_exits)
