"""Interrupts of a command: Ctrl-C (SIGINT) and SIGTERM end it the same way.

Python raises KeyboardInterrupt for SIGINT; `sigterm_raises` makes SIGTERM raise `Terminated`
likewise, so that both unwind through the same cleanup: a worker pool ends its processes
(`vhgrasp.workers`), an atomic write removes its temporary file (`vhgrasp.atomic`), and what
was finished stays on disk for a resume. `apps/cli.py`'s `main` turns either into one line on
stderr and the shell's exit code of the signal, 128 + its number: 130 for SIGINT, 143 for
SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["INTERRUPTS", "Terminated", "interrupt_exit_code", "sigterm_raises"]


class Terminated(BaseException):
    """SIGTERM as an exception. Not an `Exception`, as KeyboardInterrupt is not: an `except
    Exception` meant for a failed scene or trial must not take it and go on with the work."""


INTERRUPTS = (KeyboardInterrupt, Terminated)


def interrupt_exit_code(interrupt: BaseException) -> int:
    """The exit code of a command ended by `interrupt` (one of INTERRUPTS): 128 + the signal."""
    return 128 + (signal.SIGTERM if isinstance(interrupt, Terminated) else signal.SIGINT)


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f"signal {signum}")


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """SIGTERM raises `Terminated` in the main thread while the block runs (elsewhere, where
    Python lets only the main thread set handlers, nothing changes); the previous handler
    afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        # None: a handler set outside Python, which cannot be put back; the default then.
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
