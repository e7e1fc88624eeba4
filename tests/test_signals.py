"""Ctrl-C and SIGTERM at the command boundary (`vhgrasp.interrupts`, `apps/cli.py`'s `main`,
`vhgrasp.workers`): exit code 130 or 143, one line on stderr and no traceback, every worker
process gone within 5 s, no temporary file left, and the command goes on from what it kept.

The commands run as `vhgrasp` subprocesses in their own session (process group), as from a
shell: SIGINT goes to the whole group, as a terminal's Ctrl-C does, SIGTERM to the command
alone, as `kill` and `timeout` send it. The signal comes once the command is under way: its
workers started, or its first results written.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_train import write_synthetic_dataset

ROOT = Path(__file__).resolve().parents[1]
VHGRASP = Path(sys.executable).with_name("vhgrasp")  # this environment's console script
GONE_WITHIN = 5.0  # seconds from the signal until no process of the command's group is left

subprocesses = pytest.mark.skipif(not Path("/proc/self/stat").is_file() or not VHGRASP.is_file(),
                                  reason="reads the processes from /proc; runs the installed `vhgrasp`")


def _processes() -> list[tuple[int, int, int]]:
    """(pid, parent pid, process group) of every live process (zombies are done: left out)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:  # ended meanwhile
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after the name, which may hold spaces
        if fields[0] != "Z":
            found.append((int(entry), int(fields[1]), int(fields[2])))
    return found


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} within {timeout:.0f} s")
        time.sleep(0.05)


class Command:
    """A `vhgrasp` command in its own process group, its stderr in a file."""

    def __init__(self, arguments: list[str], folder: Path):
        self.stderr_path = folder / f"stderr_{arguments[0]}_{time.monotonic_ns()}.txt"
        with open(self.stderr_path, "wb") as stderr:
            self.process = subprocess.Popen([str(VHGRASP), *arguments], cwd=ROOT, stdout=subprocess.DEVNULL,
                                            stderr=stderr, start_new_session=True)
        self.group = self.process.pid  # a session's leader leads its process group
        self.signalled_at = 0  # the stderr written before the signal

    def wait_until(self, condition, timeout: float, what: str) -> None:
        """Wait for `condition` while the command runs (failing with its stderr if it ends first)."""
        wait_for(lambda: condition() or self.process.poll() is not None, timeout, what)
        assert self.process.poll() is None, f"the command ended before its {what}:\n{self.stderr()}"

    def workers(self) -> list[int]:
        return [pid for pid, parent, _ in _processes() if parent == self.process.pid
                and b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]

    def members(self) -> list[int]:
        return [pid for pid, _, group in _processes() if group == self.group]

    def descendants(self) -> list[int]:
        """The command's processes below it, in its group or not."""
        live = _processes()
        below, parents = [], {self.process.pid}
        while parents:
            parents = {pid for pid, parent, _ in live if parent in parents}
            below += parents
        return below

    def interrupt(self, signum: int, *, group: bool, within: float = GONE_WITHIN) -> int:
        """Send `signum` (to the whole group, or the command alone); its exit code, once every
        process of the group and below the command has ended (failing past `within` seconds)."""
        assert self.process.poll() is None, f"the command ended before the signal:\n{self.stderr()}"
        self.signalled_at = self.stderr_path.stat().st_size
        below = self.descendants()
        sent = time.monotonic()
        (os.killpg if group else os.kill)(self.process.pid, signum)
        try:
            code = self.process.wait(timeout=within)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the command still ran {within:.0f} s after the signal:\n{self.stderr()}")
        alive = lambda: self.members() or set(below) & {pid for pid, _, _ in _processes()}
        wait_for(lambda: not alive(), within - (time.monotonic() - sent), "end of every worker")
        return code

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def stderr_after_signal(self) -> str:
        return self.stderr_path.read_bytes()[self.signalled_at:].decode()

    def end(self) -> None:
        """A test that failed midway leaves nothing running."""
        if self.members():
            os.killpg(self.group, signal.SIGKILL)
        self.process.wait()


@pytest.fixture
def command(tmp_path):
    started = []

    def start(*arguments) -> Command:
        started.append(Command([str(a) for a in arguments], tmp_path))
        return started[-1]

    yield start
    for each in started:
        each.end()


def temporary_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name.startswith("."))


def assert_one_line(text: str, expected_start: str) -> None:
    assert "Traceback" not in text, text
    assert text.count("\n") == 1 and text.endswith("\n"), f"not one line:\n{text}"
    assert text.startswith(expected_start), text


def test_ctrl_c_and_sigterm_end_a_command_with_one_line_and_the_signals_exit_code(monkeypatch, capsys):
    from apps import cli

    def interrupted(args):
        raise KeyboardInterrupt

    def terminated(args):
        os.kill(os.getpid(), signal.SIGTERM)  # the handler raises at once, in this (the main) thread
        time.sleep(10)
        pytest.fail("SIGTERM did not end the command")

    handler = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(cli, "_cmd_objects", interrupted)
    assert cli.main(["objects"]) == 130
    assert capsys.readouterr().err == "vhgrasp objects: interrupted\n"
    monkeypatch.setattr(cli, "_cmd_objects", terminated)
    assert cli.main(["objects"]) == 143
    assert capsys.readouterr().err == "vhgrasp objects: interrupted\n"
    assert signal.getsignal(signal.SIGTERM) == handler  # put back after the command


def test_an_interrupted_evaluation_names_its_partial_trials_and_resume(monkeypatch, capsys, tmp_path):
    from apps import cli
    from vhgrasp.evaluation.report import PARTIAL_TRIALS

    def interrupted(args):
        if args.resume:
            (tmp_path / PARTIAL_TRIALS).write_text("trials\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_evaluate", interrupted)
    assert cli.main(["evaluate", "--out", str(tmp_path)]) == 130
    assert capsys.readouterr().err == "vhgrasp evaluate: interrupted before a trial was finished\n"
    assert cli.main(["evaluate", "--out", str(tmp_path), "--resume"]) == 130
    assert capsys.readouterr().err == (f"vhgrasp evaluate: interrupted; the finished trials are kept in "
                                       f"{tmp_path / PARTIAL_TRIALS}, go on with --resume\n")


@subprocesses
def test_generate_ends_its_two_workers_on_ctrl_c_and_the_same_command_goes_on(command, tmp_path):
    out = tmp_path / "data"
    arguments = ["generate", "--names", "cylinder,box", "--scenes", "4", "--scenes-per-shard", "1", "--workers", "2",
                 "--max-samples-per-scene", "3", "--seed", "5", "--out", out, "--no-progress"]
    run = command(*arguments)
    run.wait_until(lambda: list(out.glob("shard_*.npz")), 120, "first shard")
    code = run.interrupt(signal.SIGINT, group=True)
    assert code == 130, run.stderr()
    kept = sorted(p.name for p in out.glob("shard_*.npz"))
    assert_one_line(run.stderr_after_signal(),
                    f"vhgrasp generate: interrupted; the finished shards ({len(kept)}) are kept in {out}, the same "
                    "command goes on from them")
    assert temporary_files(out) == []
    assert len(kept) < 4, "the signal came after the last scene"
    again = command(*arguments)
    assert again.process.wait(timeout=180) == 0, again.stderr()
    assert len(list(out.glob("shard_*.npz"))) == 4 and temporary_files(out) == []
    log = (out / "generate.log").read_text()
    assert f"4 shards planned, {len(kept)} present, {4 - len(kept)} to generate" in log


@subprocesses
def test_train_ends_its_feature_worker_on_sigterm_and_resumes(command, tmp_path):
    train = write_synthetic_dataset(tmp_path / "train", ["sphere_a", "sphere_b"], seed=1)
    val = write_synthetic_dataset(tmp_path / "val", ["sphere_c"], seed=2)
    out = tmp_path / "run"
    arguments = ["train", "--data", train, "--val", val, "--out", out, "--batch-size", "16", "--max-val-samples", "16",
                 "--cpu-threads", "1", "--no-progress"]
    run = command(*arguments, "--epochs", "50", "--loader-workers", "1")
    run.wait_until(lambda: (out / "last.pt").is_file(), 120, "first epoch's state")
    assert run.workers(), "the feature worker is running"
    code = run.interrupt(signal.SIGTERM, group=False)
    assert code == 143, run.stderr()
    assert_one_line(run.stderr_after_signal(), f"vhgrasp train: interrupted; the state of the last finished epoch is "
                                               f"kept in {out / 'last.pt'}, go on with --resume")
    assert temporary_files(out) == []
    import torch

    finished = int(torch.load(out / "last.pt", weights_only=True)["epoch"]) + 1
    resumed = command(*arguments, "--epochs", finished + 1, "--resume")
    assert resumed.process.wait(timeout=120) == 0, resumed.stderr()
    history = torch.load(out / "last.pt", weights_only=True)["history"]
    assert [h["epoch"] for h in history] == list(range(finished + 1))


def lift_arguments(out: Path, trials: int) -> list:
    return ["evaluate", "--mode", "lift", "--names", "cylinder", "--trials", trials, "--touches", "0",
            "--scorer", "baseline", "--workers", "2", "--out", out, "--no-progress"]


@subprocesses
def test_a_two_worker_lift_evaluation_ends_its_runs_on_sigterm(command, tmp_path):
    out = tmp_path / "lift"
    run = command(*lift_arguments(out, trials=2))
    run.wait_until(lambda: len(run.workers()) == 2, 120, "two workers")
    time.sleep(3.0)  # in their runs' simulations
    code = run.interrupt(signal.SIGTERM, group=False)
    assert code == 143, run.stderr()
    assert_one_line(run.stderr_after_signal(), "vhgrasp evaluate: interrupted")
    assert temporary_files(out) == []


@subprocesses
@pytest.mark.slow
def test_a_lift_evaluation_interrupted_by_ctrl_c_goes_on_with_resume(command, tmp_path):
    """Three runs on two workers: the signal comes when the first is in trials.partial.csv."""
    out = tmp_path / "lift"
    run = command(*lift_arguments(out, trials=3))
    partial = out / "trials.partial.csv"
    run.wait_until(partial.is_file, 300, "first finished run")
    code = run.interrupt(signal.SIGINT, group=True)
    assert code == 130, run.stderr()
    assert_one_line(run.stderr_after_signal(), f"vhgrasp evaluate: interrupted; the finished trials are kept in "
                                               f"{partial}, go on with --resume")
    assert temporary_files(out) == []
    done = len(partial.read_text().splitlines()) - 1
    assert 1 <= done < 3
    resumed = command(*lift_arguments(out, trials=3), "--resume")
    assert resumed.process.wait(timeout=300) == 0, resumed.stderr()
    assert len((out / "trials.csv").read_text().splitlines()) == 1 + 3 and not partial.exists()


def ray_tasks(run: Command) -> list[int]:
    """The command's Ray workers running a job (Ray titles them by the task's function; their
    raylet starts each in a process group of its own)."""
    found = []
    for pid in run.descendants():
        with contextlib.suppress(OSError):
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::_ray_job"):
                found.append(pid)
    return found


@subprocesses
@pytest.mark.slow
@pytest.mark.parametrize("signum, group", [(signal.SIGINT, True), (signal.SIGTERM, False)], ids=["ctrl-c", "sigterm"])
def test_a_lift_evaluation_on_ray_cancels_its_tasks_and_ends_its_ray_instance(command, tmp_path, signum, group):
    """`--backend ray` without --address: the tasks in their simulations are cancelled and the
    Ray instance the command started is gone with it (its workers, in process groups of their
    own, too), within 15 s: the cancelled tasks get WORKER_END_SECONDS, then Ray's shutdown."""
    pytest.importorskip("ray")
    out = tmp_path / "lift"
    arguments = ["evaluate", "--mode", "lift", "--names", "cylinder", "--trials", "2", "--touches", "0",
                 "--scorer", "baseline", "--backend", "ray", "--out", out, "--no-progress"]
    run = command(*arguments)
    run.wait_until(lambda: ray_tasks(run), 180, "Ray task")
    time.sleep(3.0)  # in their runs' simulations
    code = run.interrupt(signum, group=group, within=15.0)
    assert code == 128 + signum, run.stderr()
    assert_one_line(run.stderr_after_signal(), "vhgrasp evaluate: interrupted")
    assert temporary_files(out) == []
