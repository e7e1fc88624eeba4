"""argparse types of the commands' options: a number in its range (`int_in_range`,
`float_in_range`), checked by `vhgrasp.config`'s value checks.

argparse shows the message of an `ArgumentTypeError` (`argument --seed: -1 is outside >= 0`)
but replaces that of any other error by its own (`invalid integer value: '-1'`), so the
checks' ConfigError is raised as one.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from vhgrasp.config import ConfigError, parse_float_in_range, parse_int_in_range

__all__ = ["float_in_range", "int_in_range"]


def int_in_range(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high] (None: unbounded)."""

    def parse(text: str) -> int:
        try:
            return parse_int_in_range(text, low, high)
        except ConfigError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parse.__name__ = "integer"
    return parse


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
