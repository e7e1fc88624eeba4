"""argparse types of the commands' options: a number in its range (`int_in_range`,
`float_in_range`, `counted_option`: the range a settings dataclass declares for its field) and a
path (`path_argument`), checked by `vhgrasp.config`'s value checks.

argparse shows the message of an `ArgumentTypeError` (`argument --seed: -1 is outside >= 0`)
but replaces that of any other error by its own (`invalid integer value: '-1'`), so the
checks' ConfigError is raised as one.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from vhgrasp.config import ConfigError, field_range, parse_float_in_range, parse_int_in_range
from vhgrasp.messages import abbreviate

__all__ = ["counted_option", "float_in_range", "int_in_range", "path_argument"]


def int_in_range(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high] (None: unbounded)."""

    def parse(text: str) -> int:
        try:
            return parse_int_in_range(text, low, high)
        except ConfigError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parse.__name__ = "integer"
    return parse


def counted_option(cls: type, name: str) -> Callable[[str], int]:
    """An argparse type: an integer in the range the dataclass `cls` declares for its field
    `name` (`vhgrasp.config.counted`), the one a scenario file's value is checked against too."""
    return int_in_range(*field_range(cls, name))


def float_in_range(low: float | None = None, high: float | None = None, *, low_open: bool = False,
                   high_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in the range (open ends where asked)."""

    def parse(text: str) -> float:
        try:
            return parse_float_in_range(text, low, high, low_open=low_open, high_open=high_open)
        except ConfigError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parse.__name__ = "number"
    return parse


def path_argument(text: str) -> Path:
    """An argparse type: a path, refused when empty (Path("") is the working folder) or holding
    a NUL byte; what the path may be (a file to read, a folder to write) the commands check."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the path is empty; give a file or folder name")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{abbreviate(text)} holds a NUL character; give a path without it")
    return Path(text)


path_argument.__name__ = "path"
