"""Parameters in dataclasses, overridable from YAML.

`apply_overrides(config, mapping)` returns a copy of a (nested) dataclass with
the mapping's values put in; unknown keys are refused with the valid ones, so a
typo in a YAML file is an error, not a silently ignored setting. Lists become
tuples where the default is a tuple.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    pass


def apply_overrides(config: T, overrides: dict[str, Any] | None, where: str = "config") -> T:
    if not overrides:
        return config
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: expected a mapping of settings, got {type(overrides).__name__}")
    fields = {f.name: f for f in dataclasses.fields(config)}
    changes = {}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(f"{where}: unknown setting '{key}'; valid settings: {', '.join(sorted(fields))}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = apply_overrides(current, value, f"{where}.{key}")
        elif isinstance(current, tuple) and isinstance(value, list):
            changes[key] = tuple(value)
        else:
            changes[key] = value
    return dataclasses.replace(config, **changes)


def load_yaml_overrides(config: T, path: str | Path) -> T:
    """`config` with the settings of the YAML file at `path` applied."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"configuration file not found: {path}")
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    return apply_overrides(config, data, where=str(path))
