"""Configuration dataclasses loaded from YAML with Drake's loader, and the checks of what a
user passes in.

`load_config(schema, filename=..., data=..., defaults=...)` is the one loader of YAML
settings (a scenario, a station file): `pydrake.common.yaml.yaml_load_typed`, with Drake's
semantics (the document is merged into `defaults`: a mapping changes only the keys it
names, a list replaces the list; Drake's own structs such as `MultibodyPlantConfig` and
`CameraConfig` load as Drake loads them, `!Tag` variants included). Two things around it:

* The document is checked against the schema first (`_check`), so that every wrong key or
  type is one error naming the file and the whole setting (`'station.camera.sensor.width'
  must be an integer, got 'big'`, `unknown setting 'station.time_stepp'; valid settings:
  ...`). yaml_load_typed's own messages name neither ("Expected a <class 'int'> value for
  'width'"); they remain the answer for anything the check does not know.
* yaml_load_typed fills a mutable twin of the schema (`_twin_class`): it sets attributes
  one by one (a frozen dataclass refuses), reads `field.type` as written (a string under
  `from __future__ import annotations`) and knows lists, not tuples. The frozen
  dataclasses are then built from the twin, so each `__post_init__` range check runs (a
  ValueError there is reported with the file and the setting too).

The checks of the values a user passes in are here as well, so that every bad input ends as
a `ConfigError` (exit code 2 in `apps.cli`) before any work: `parse_int_in_range` and
`parse_float_in_range` (a number in its range; `apps.argument_types` makes the options' types
of them), `check_output_folder` and `check_output_file`.
Nothing here imports pydrake before a file is loaded (the `vhgrasp` parser imports this
module).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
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


def _is_dataclass_type(hint) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _drake_fields(hint) -> dict[str, Any] | None:
    """The fields of one of Drake's bound config structs (`__fields__`), or None."""
    fields = getattr(hint, "__fields__", None) if isinstance(hint, type) else None
    if fields is None or _is_dataclass_type(hint):
        return None
    return {f.name: f.type for f in fields}


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    """The resolved annotations of a dataclass's fields."""
    return typing.get_type_hints(cls, vars(sys.modules[cls.__module__]))


def _type_name(hint) -> str:
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string", type(None): "null"}
    if hint in names:
        return names[hint]
    if typing.get_origin(hint) is tuple:
        return "a list"
    if _is_dataclass_type(hint) or _drake_fields(hint) is not None:
        return "a mapping"
    return str(hint).replace("typing.", "")


def _union_option_by_tag(options, tag: str):
    for option in options:
        if getattr(option, "__name__", None) == tag.lstrip("!"):
            return option
    return None


def _check(value, hint, setting: str, refused: dict[str, str]) -> None:
    """ConfigError unless the YAML `value` fits the annotation `hint` (unknown keys, wrong
    types, lists of the wrong length); `setting` is its dotted path, `refused` the paths a
    document may not set, with the reason."""
    if setting in refused:
        raise ConfigError(f"'{setting}' cannot be set here; {refused[setting]}")
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [o for o in typing.get_args(hint) if o is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return
        if isinstance(value, dict) and "_tag" in value:
            chosen = _union_option_by_tag(options, value["_tag"])
            if chosen is None:
                tags = ", ".join("!" + getattr(o, "__name__", str(o)) for o in options)
                raise ConfigError(f"'{setting}': unknown tag {value['_tag']}; use one of {tags}")
            return _check({k: v for k, v in value.items() if k != "_tag"}, chosen, setting, refused)
        if len(options) == 1:
            return _check(value, options[0], setting, refused)
        for option in options:
            try:
                return _check(value, option, setting, refused)
            except ConfigError:
                continue
        allowed = " or ".join(_type_name(o) for o in typing.get_args(hint))
        raise ConfigError(f"'{setting}' must be {allowed}, got {value!r}")
    fields = _field_types(hint) if _is_dataclass_type(hint) else _drake_fields(hint)
    if fields is not None:
        if not isinstance(value, dict):
            raise ConfigError(f"'{setting}' is a group of settings ({', '.join(fields)}): give a mapping, "
                              f"got {value!r}")
        prefix = setting + "." if setting else ""
        for key, item in value.items():
            if key not in fields:
                raise ConfigError(f"unknown setting '{prefix}{key}'; valid settings: {', '.join(sorted(fields))}")
            _check(item, fields[key], prefix + key, refused)
        return
    if origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"'{setting}' must be one of {', '.join(map(repr, typing.get_args(hint)))}, "
                              f"got {value!r}")
        return
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{setting}' must be true or false, got {value!r}")
        return
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{setting}' must be an integer, got {value!r}")
        return
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"'{setting}' must be a finite number, got {value!r}")
        return
    if hint in (str, Path):
        if not isinstance(value, str):
            raise ConfigError(f"'{setting}' must be a string, got {value!r}")
        return
    if origin in (tuple, list):
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"'{setting}' must be a list, e.g. [{', '.join('...' for _ in args[:3])}], "
                              f"got {value!r}")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis) and len(value) != len(args):
            raise ConfigError(f"'{setting}' must be a list of {len(args)} values, got {len(value)}: {value!r}")
        items = args[:1] * len(value) if origin is list or (len(args) == 2 and args[1] is Ellipsis) else args
        for i, (item, item_hint) in enumerate(zip(value, items)):
            _check(item, item_hint, f"{setting}[{i}]", refused)
        return
    if origin in (dict, typing.Mapping, typing.get_origin(typing.Mapping[str, int])):
        if not isinstance(value, dict):
            raise ConfigError(f"'{setting}' must be a mapping, got {value!r}")
        for key, item in value.items():
            _check(item, typing.get_args(hint)[1], f"{setting}.{key}", refused)
    # Other annotations (numpy arrays of Drake's structs, ...): yaml_load_typed decides.


# The twins: non-frozen dataclasses of the same fields, lists where the schema has tuples.
_TWINS: dict[type, type] = {}


def _twin_type(hint):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return typing.Union[tuple(_twin_type(a) for a in args)]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis or (args and all(a == args[0] for a in args)):
            return list[_twin_type(args[0])]
        return hint  # a mixed tuple: not settable from YAML (none of the configs has one)
    if origin is typing.Literal:
        return type(args[0])
    if _is_dataclass_type(hint):
        return _twin_class(hint)
    return hint


def _twin_class(cls: type) -> type:
    if cls not in _TWINS:
        hints = _field_types(cls)
        _TWINS[cls] = None  # a schema that holds itself would recurse: none does
        defaults = cls()

        def default(name):
            return lambda: _to_twin(getattr(defaults, name), hints[name])

        _TWINS[cls] = dataclasses.make_dataclass(
            cls.__name__, [(f.name, _twin_type(hints[f.name]), dataclasses.field(default_factory=default(f.name)))
                           for f in dataclasses.fields(cls)])
    return _TWINS[cls]


def _to_twin(value, hint):
    """A schema value as the twin holds it (dataclasses as twins, tuples as lists)."""
    if value is None:
        return None
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        hints = _field_types(type(value))
        return _twin_class(type(value))(**{f.name: _to_twin(getattr(value, f.name), hints[f.name])
                                           for f in dataclasses.fields(value)})
    if isinstance(value, tuple):
        item_hints = [a for a in typing.get_args(hint) if a is not Ellipsis] or [Any]
        return [_to_twin(v, item_hints[min(i, len(item_hints) - 1)]) for i, v in enumerate(value)]
    return copy.deepcopy(value)


def _from_twin(value, hint, setting: str):
    """The schema's (frozen) value of a twin's value: each dataclass built anew, so that its
    `__post_init__` checks run; a failed check is a ConfigError naming the setting."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if value is None:
        return None
    if origin in (typing.Union, types.UnionType):
        for option in args:
            option_origin = typing.get_origin(option) or option
            if _is_dataclass_type(option) and isinstance(value, _twin_class(option)):
                return _from_twin(value, option, setting)
            if option_origin is tuple and isinstance(value, list):
                return _from_twin(value, option, setting)
        return value
    if _is_dataclass_type(hint):
        hints = _field_types(hint)
        prefix = setting + "." if setting else ""
        kwargs = {f.name: _from_twin(getattr(value, f.name), hints[f.name], prefix + f.name)
                  for f in dataclasses.fields(hint)}
        try:
            return hint(**kwargs)
        except ConfigError:
            raise
        except (ValueError, TypeError) as error:  # a range check of the dataclass's __post_init__
            raise ConfigError(f"{error}" + (f" in '{setting}'" if setting else "")) from error
    if origin is tuple:
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        return tuple(_from_twin(v, h, f"{setting}[{i}]") for i, (v, h) in enumerate(zip(value, items)))
    return value


def _read_document(filename, data, where: str):
    """The YAML document (Drake's reading: a `!Tag` becomes a `_tag` key) or ConfigError."""
    import yaml
    from pydrake.common.yaml import yaml_load

    try:
        return yaml_load(filename=str(filename)) if filename is not None else yaml_load(data=data)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML{at} ({problem}); fix its syntax") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{where}: cannot be read ({error})") from None


def load_config(schema: type[T], *, filename: str | Path | None = None, data: str | None = None,
                defaults: T | None = None, child_name: str | None = None,
                refused: dict[str, str] | None = None, where: str | None = None) -> T:
    """`defaults` (default `schema()`) with the YAML settings of `filename` xor `data` put in,
    loaded by `yaml_load_typed` (see the module docstring).

    Args:
        schema: a dataclass (frozen or not) whose fields are dataclasses, Drake's config
            structs, primitives, Optional, tuples or Literals.
        child_name: read this key of the document's root instead of the root.
        refused: dotted settings the document may not set, with the reason (e.g. a field
            another one of the schema sets).
        where: how messages name the source (default: the file name, or "text").

    Raises:
        ConfigError: a missing or unreadable file, YAML syntax, a wrong key or type, a
            failed range check: one line naming the file and the setting.
    """
    from pydrake.common.yaml import yaml_load_typed

    if (filename is None) == (data is None):
        raise ValueError("give exactly one of filename= and data=")
    where = where or (str(filename) if filename is not None else "text")
    if filename is not None and not Path(filename).is_file():
        raise ConfigError(f"configuration file not found: {filename}")
    defaults = schema() if defaults is None else defaults
    if data is not None and not data.strip():
        return defaults
    document = _read_document(filename, data, where)
    if child_name is not None:
        if not isinstance(document, dict) or child_name not in document:
            found = ", ".join(document) if isinstance(document, dict) else "none"
            raise ConfigError(f"{where}: no '{child_name}' in the document (its keys: {found})")
        document = document[child_name]
    if document is None:  # an empty document (or only comments) changes nothing
        return defaults
    if not isinstance(document, dict):
        raise ConfigError(f"{where}: expected a mapping of settings (name: value lines), "
                          f"got {type(document).__name__}")
    try:
        _check(document, schema, "", refused or {})
        twin = yaml_load_typed(schema=_twin_class(schema), filename=None if filename is None else str(filename),
                               data=data, child_name=child_name, defaults=_to_twin(defaults, schema))
        return _from_twin(twin, schema, "")
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    except (RuntimeError, ValueError, TypeError, NotImplementedError) as error:  # what the check let through
        raise ConfigError(f"{where}: {' '.join(str(error).split())}") from None


def dataclass_from_dict(cls: type[T], data: dict, error: type[Exception] = ConfigError) -> T:
    """`cls(**data)` for a dataclass stored as a plain mapping (a checkpoint's settings), refusing
    keys that are not its fields with `error`, which names them and the known ones."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise error(f"unknown {cls.__name__} fields {sorted(unknown)}; known: {sorted(names)}")
    return cls(**data)


def positive(value: float, name: str, unit: str = "") -> None:
    """ConfigError unless `value` is a finite number > 0 (for __post_init__ checks)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"'{name}' must be a positive number{' (' + unit + ')' if unit else ''}, got {value!r}")


# ---------------------------------------------------------------------------------------
# Command-line values


def parse_int_in_range(text: str, low: int | None = None, high: int | None = None) -> int:
    """`text` as an integer in [low, high] (None: unbounded); ConfigError saying what is wrong
    otherwise."""
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(f"expected an integer, got {text!r}") from None
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(f"{value} is outside {_range_text(low, high)}")
    return value


def parse_float_in_range(text: str, low: float | None = None, high: float | None = None, *,
                         low_open: bool = False, high_open: bool = False) -> float:
    """`text` as a finite number in the range (open ends where asked); ConfigError saying what is
    wrong otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"expected a number, got {text!r}") from None
    bad = not math.isfinite(value)
    bad |= low is not None and (value <= low if low_open else value < low)
    bad |= high is not None and (value >= high if high_open else value > high)
    if bad:
        raise ConfigError(f"{text} is outside {_range_text(low, high, low_open, high_open)}")
    return value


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
