"""Parameters in dataclasses, overridable from YAML, and the checks of what a user passes in.

`apply_overrides(config, mapping)` returns a copy of a (nested) dataclass with the mapping's
values put in. Every value is checked against its field's annotation (a number where a
float belongs, a list of the right length where a tuple does, a mapping for a nested
dataclass) and unknown keys are refused with the valid ones, so a typo or a wrong type in a
YAML file is an error naming the file and the setting, not a silently ignored setting or a
failure deep inside Drake. Range checks live in the dataclasses' `__post_init__` (a
ValueError there is reported with the file and the setting too). Lists become tuples where
the field is a tuple.

The command line's own checks are here as well, so that every bad input ends as a
`ConfigError` (exit code 2 in `vhgrasp.cli`) before any work: `int_in_range` and
`float_in_range` (argparse types), `check_output_folder` and `check_output_file`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import tempfile
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A bad setting, option or output path; the message names it and says what is allowed."""


# ---------------------------------------------------------------------------------------
# Dataclasses from YAML


def _field_types(config) -> dict[str, Any]:
    """The resolved annotations of a dataclass's fields ({} where they cannot be resolved)."""
    try:
        return typing.get_type_hints(type(config), vars(sys.modules[type(config).__module__]))
    except Exception:  # an annotation naming something its module does not import: no type check
        return {}


def _type_name(hint) -> str:
    if hint is float:
        return "a number"
    if hint is int:
        return "an integer"
    if hint is bool:
        return "true or false"
    if hint is str:
        return "a string"
    if hint is type(None):
        return "null"
    return str(hint).replace("typing.", "")


def _checked_value(value, hint, current, setting: str):
    """`value` as the type `hint` wants (ints as floats, lists as tuples), or ConfigError."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _checked_value(value, option, current, setting)
            except ConfigError as error:
                errors.append(error)
        allowed = " or ".join(_type_name(o) for o in options)
        raise ConfigError(f"'{setting}' must be {allowed}, got {value!r}")
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, dict):
            raise ConfigError(f"'{setting}' is a group of settings ({', '.join(f.name for f in dataclasses.fields(hint))}): "
                              f"give a mapping, got {value!r}")
        base = current if isinstance(current, hint) else hint()
        return _apply(base, value, setting + ".")
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{setting}' must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{setting}' must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"'{setting}' must be a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"'{setting}' must be a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"'{setting}' must be a list, e.g. [{', '.join('...' for _ in args[:3])}], got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_checked_value(v, args[0], None, f"{setting}[{i}]") for i, v in enumerate(value))
        if args and len(value) != len(args):
            raise ConfigError(f"'{setting}' must be a list of {len(args)} values, got {len(value)}: {list(value)!r}")
        if not args:
            return tuple(value)
        return tuple(_checked_value(v, a, None, f"{setting}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    # Another annotation (a Literal, Any, a class): as given; __post_init__ checks what it needs.
    if isinstance(current, tuple) and isinstance(value, list):
        return tuple(value)
    return value


def _apply(config: T, overrides: dict, prefix: str) -> T:
    fields = {f.name: f for f in dataclasses.fields(config)}
    hints = _field_types(config)
    changes = {}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(f"unknown setting '{prefix}{key}'; valid settings: {', '.join(sorted(fields))}")
        current = getattr(config, key)
        if key in hints:
            changes[key] = _checked_value(value, hints[key], current, prefix + key)
        elif dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = _apply(current, value, f"{prefix}{key}.")
        elif isinstance(current, tuple) and isinstance(value, list):
            changes[key] = tuple(value)
        else:
            changes[key] = value
    try:
        return dataclasses.replace(config, **changes)
    except ConfigError:
        raise
    except (ValueError, TypeError) as error:  # a range check of the dataclass's __post_init__
        where = f" in '{prefix.rstrip('.')}'" if prefix else ""
        raise ConfigError(f"{error}{where}") from error


def apply_overrides(config: T, overrides: dict[str, Any] | None, where: str = "config") -> T:
    if not overrides:
        return config
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: expected a mapping of settings (name: value lines), "
                          f"got {type(overrides).__name__}")
    try:
        return _apply(config, overrides, "")
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None


def load_yaml_overrides(config: T, path: str | Path) -> T:
    """`config` with the settings of the YAML file at `path` applied."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"configuration file not found: {path}")
    try:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{at} ({problem}); fix the file's syntax") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot be read ({error})") from None
    return apply_overrides(config, data, where=str(path))


def positive(value: float, name: str, unit: str = "") -> None:
    """ConfigError unless `value` is a finite number > 0 (for __post_init__ checks)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"'{name}' must be a positive number{' (' + unit + ')' if unit else ''}, got {value!r}")


# ---------------------------------------------------------------------------------------
# Command-line values


def int_in_range(low: int | None = None, high: int | None = None):
    """An argparse type: an integer in [low, high] (None: unbounded)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{value} is outside {_range_text(low, high)}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in_range(low: float | None = None, high: float | None = None, *, low_open: bool = False,
                   high_open: bool = False):
    """An argparse type: a finite number in the range (open ends where asked)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        bad = not math.isfinite(value)
        bad |= low is not None and (value <= low if low_open else value < low)
        bad |= high is not None and (value >= high if high_open else value > high)
        if bad:
            raise argparse.ArgumentTypeError(f"{text} is outside {_range_text(low, high, low_open, high_open)}")
        return value

    parse.__name__ = "number"
    return parse


def _range_text(low, high, low_open: bool = False, high_open: bool = False) -> str:
    if low is None and high is None:
        return "the finite numbers"
    if high is None:
        return f"{'>' if low_open else '>='} {low}"
    if low is None:
        return f"{'<' if high_open else '<='} {high}"
    return f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


# ---------------------------------------------------------------------------------------
# Output paths, checked before the work that would write them


def _creatable_folder(folder: Path, option: str, given: Path) -> None:
    """ConfigError unless `folder` is a folder or can be made (its nearest existing ancestor
    is a writable folder); the message names `given`, the option's value."""
    folder = Path(os.path.abspath(folder))
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(f"{option} {given}: {probe} is a file, not a folder; choose another path")
    # Tried rather than asked (os.access says yes to root, also on read-only file systems):
    # an empty folder made and removed at once.
    try:
        os.rmdir(tempfile.mkdtemp(dir=probe, prefix=".vhgrasp-write-check-"))
    except OSError as error:
        what = f"{probe} is not writable" if probe == folder else f"{folder} cannot be created in {probe}"
        raise ConfigError(f"{option} {given}: {what} ({error.strerror}); choose another path") from None


def check_output_folder(path: str | Path | None, option: str) -> None:
    """The output folder of `option` exists as a folder or can be created (nothing is made)."""
    if path is None:
        return
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path} is an existing file, not a folder; choose a folder")
    _creatable_folder(path, option, path)


def check_output_file(path: str | Path | None, option: str) -> None:
    """The output file of `option` can be written: not a folder, its folder creatable."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option} {path} is a folder; give a file name (e.g. {path / 'out.html'})")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(f"{option} {path} is not writable; choose another path")
    _creatable_folder(path.parent, option, path)
