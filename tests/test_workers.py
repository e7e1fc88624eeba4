"""The worker pools of `generate --workers` and `evaluate --workers` (vhgrasp/workers.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from vhgrasp.workers import WORKER_THREAD_VARIABLES, run_in_workers


def test_workers_run_every_job_with_one_thread_per_library(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    seen = {}
    run_in_workers(os.getenv, [(name,) for name in WORKER_THREAD_VARIABLES], 2, seen.__setitem__)
    assert seen == {index: "1" for index in range(len(WORKER_THREAD_VARIABLES))}
    assert os.environ["OMP_NUM_THREADS"] == "4"  # this process's environment is restored


def test_a_jobs_error_is_raised_here():
    with pytest.raises(ValueError, match="invalid literal"):
        run_in_workers(int, [("1",), ("x",)], 2, lambda *_: None)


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
