"""Configuration dataclasses loaded from YAML with Drake's loader, and the checks of what a
user passes in.

`load_config(schema, filename=..., data=..., defaults=...)` is the one loader of YAML
settings (a scenario, a station file): `pydrake.common.yaml.yaml_load_typed`, with Drake's
semantics (the document is merged into `defaults`: a mapping changes only the keys it
names, a list replaces the list; Drake's own structs such as `MultibodyPlantConfig` and
`CameraConfig` load as Drake loads them, `!Tag` variants included). Three things around it:

* The text is read and walked as YAML events first (`check_yaml_input`,
  `vhgrasp.input_files`: a regular UTF-8 file of a bounded size, a bounded depth and a
  bounded size with its aliases expanded), so that neither PyYAML's recursive composer nor
  anything after it meets a document nested thousands deep or an alias bomb.
* The document is checked against the schema (`_check`), so that every wrong key or
  type is one error naming the file and the whole setting (`'station.camera.sensor.width'
  must be an integer, got 'big'`, `unknown setting 'station.time_stepp'; use one of the valid
  settings: ...`), and every count against the range its field declares (`counted`).
  yaml_load_typed's own messages name neither ("Expected a <class 'int'> value for
  'width'"); they remain the answer for anything the check does not know. The same check
  serves the other files a user hands in (`check_layout`: a checkpoint's metadata, a dataset
  manifest, a training state).
* yaml_load_typed fills a mutable twin of the schema (`_twin_class`): it sets attributes
  one by one (a frozen dataclass refuses), reads `field.type` as written (a string under
  `from __future__ import annotations`) and knows lists, not tuples. The frozen
  dataclasses are then built from the twin, so each `__post_init__` range check runs (a
  ValueError there is reported with the file and the setting too).

The checks of the values a user passes in are here as well, so that every bad input ends as
a `ConfigError` (exit code 2 in `apps.cli`) before any work: `parse_int_in_range` and
`parse_float_in_range` (a number in its range; `apps.argument_types` makes the options' types
of them and of the `counted` fields' ranges), `check_output_folder` and `check_output_file`
(`check_path_text`: not empty, within the file system's name and path lengths, not under the
kernel's /proc, /sys or /dev; only a regular file or a new name is written, never a device or
a pipe). Every value a message shows is abbreviated (`vhgrasp.messages.abbreviate`).
Nothing here imports pydrake before a file is loaded (the `vhgrasp` parser imports this
module).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import numbers
import os
import sys
import tempfile
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from vhgrasp.messages import abbreviate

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
        raise ConfigError(f"'{setting}' must be {allowed}, got {abbreviate(value)}; give {allowed}")
    fields = _field_types(hint) if _is_dataclass_type(hint) else _drake_fields(hint)
    if fields is not None:
        if not isinstance(value, dict):
            raise ConfigError(f"'{setting}' is a group of settings: give a mapping of them, got {abbreviate(value)}")
        prefix = setting + "." if setting else ""
        ranges = field_ranges(hint) if _is_dataclass_type(hint) else {}
        for key, item in value.items():
            if key not in fields:
                shown = key if isinstance(key, str) and len(key) <= 40 else abbreviate(key, 40).strip("'\"")
                raise ConfigError(f"unknown setting '{prefix}{shown}'; use one of the valid settings: "
                                  f"{', '.join(sorted(fields))}")
            _check(item, fields[key], prefix + key, refused)
            if key in ranges:
                check_count(item, ranges[key], prefix + key)
        return
    if origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"'{setting}' must be one of {', '.join(map(repr, typing.get_args(hint)))}, "
                              f"got {abbreviate(value)}; use one of them")
        return
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{setting}' must be true or false, got {abbreviate(value)}; write true or false")
        return
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{setting}' must be an integer, got {abbreviate(value)}; give a whole number")
        return
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"'{setting}' must be a finite number, got {abbreviate(value)}; give a number")
        return
    if hint in (str, Path):
        if not isinstance(value, str):
            raise ConfigError(f"'{setting}' must be a string, got {abbreviate(value)}; quote it")
        return
    if hint in (dict, list):  # a mapping or a list of anything (free metadata)
        if not isinstance(value, hint):
            raise ConfigError(f"'{setting}' must be a {'mapping' if hint is dict else 'list'}, "
                              f"got {abbreviate(value)}; give one")
        return
    if origin in (tuple, list):
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"'{setting}' must be a list, e.g. [{', '.join('...' for _ in args[:3])}], "
                              f"got {abbreviate(value)}; give a list")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis) and len(value) != len(args):
            raise ConfigError(f"'{setting}' must be a list of {len(args)} values, got {len(value)}: "
                              f"{abbreviate(value)}; give {len(args)}")
        items = args[:1] * len(value) if origin is list or (len(args) == 2 and args[1] is Ellipsis) else args
        for i, (item, item_hint) in enumerate(zip(value, items)):
            _check(item, item_hint, f"{setting}[{i}]", refused)
        return
    if origin in (dict, typing.Mapping, typing.get_origin(typing.Mapping[str, int])):
        if not isinstance(value, dict):
            raise ConfigError(f"'{setting}' must be a mapping, got {abbreviate(value)}; give one (name: value)")
        for key, item in value.items():
            _check(item, typing.get_args(hint)[1], f"{setting}.{key}", refused)
    # Other annotations (numpy arrays of Drake's structs, ...): yaml_load_typed decides.


def check_value(value, hint, setting: str, error: type[Exception] = ConfigError) -> None:
    """`error` (a ConfigError's message: the dotted `setting`, what it must be, what it is)
    unless the plain `value` (from YAML, JSON or a checkpoint's metadata) fits the annotation
    `hint`: the check of the YAML settings, for the other files a user hands in."""
    try:
        _check(value, hint, setting, {})
    except ConfigError as failure:
        if error is ConfigError:
            raise
        raise error(str(failure)) from None


def check_layout(value, layout: dict[str, Any], where: str, error: type[Exception] = ConfigError,
                 remedy: str | None = None) -> None:
    """`error` unless `value` is a mapping whose entries named in `layout` (name -> annotation)
    fit their annotations (`check_value`); other entries are free. `where` names the source;
    `remedy` replaces the check's own (which is for a file a person writes)."""
    if not isinstance(value, dict):
        raise error(f"{where} holds {abbreviate(value)}, not a mapping of its fields"
                    + (f"; {remedy}" if remedy else ""))
    for name, hint in layout.items():
        if name in value:
            try:
                _check(value[name], hint, name, {})
            except ConfigError as failure:
                text = str(failure).rsplit("; ", 1)[0] + f"; {remedy}" if remedy else str(failure)
                raise error(f"{where}: {text}") from None


# ---------------------------------------------------------------------------------------
# Counts in their ranges: one declaration per field, read by every boundary
#
# A count or index of a settings dataclass declares its range on the field
# (`dataclasses.field(metadata={RANGE: (low, high)})`, made by `counted`); the YAML check
# above refuses a value outside it naming the dotted setting, the options of the commands
# take their option types from it (`field_range`, `apps.argument_types.field_option`), and
# the dataclass's __post_init__ checks it for every other caller (`check_ranges`).

RANGE = "vhgrasp_range"
# Seeds: numpy's SeedSequence and torch take larger ones, 32 bits is the documented range.
MAX_SEED = 2**32 - 1
SEED_RANGE = (0, MAX_SEED)


def counted(default, low: int, high: int):
    """A dataclass field of integers (an int, an Optional int or a tuple of ints) in [low, high]."""
    if isinstance(default, (list, tuple)):
        return dataclasses.field(default=tuple(default), metadata={RANGE: (low, high)})
    return dataclasses.field(default=default, metadata={RANGE: (low, high)})


@functools.cache
def field_ranges(cls: type) -> dict[str, tuple[int, int]]:
    """{field name: (low, high)} of the counted fields of the dataclass `cls`."""
    return {f.name: f.metadata[RANGE] for f in dataclasses.fields(cls) if RANGE in f.metadata}


def field_range(cls: type, name: str) -> tuple[int, int]:
    """The (low, high) a counted field of `cls` declares."""
    return field_ranges(cls)[name]


def check_count(value, bounds: tuple[int, int], setting: str, error: type[Exception] = ConfigError) -> None:
    """`error` naming `setting` unless `value` (an int, None, or a list or tuple of ints) lies in
    `bounds` (low, high), both included."""
    low, high = bounds
    for item in (value if isinstance(value, (list, tuple)) else (value,)):
        if item is None:
            continue
        if isinstance(item, bool) or not isinstance(item, numbers.Integral) or not low <= item <= high:
            raise error(f"'{setting}' is {abbreviate(item)}, outside its range {low}..{high}; "
                        f"give a whole number in {low}..{high}")


def check_ranges(instance, error: type[Exception] = ConfigError) -> None:
    """`error` naming the field unless every counted field of the dataclass `instance` lies
    in its range (for __post_init__)."""
    for name, bounds in field_ranges(type(instance)).items():
        check_count(getattr(instance, name), bounds, name, error)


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


def check_yaml_input(*, filename: str | Path | None = None, data: str | None = None,
                     where: str | None = None) -> str:
    """The text of the YAML file `filename` xor of `data`, checked as `load_config` checks it
    before parsing (`vhgrasp.input_files`: a regular UTF-8 file of a bounded size, YAML of a
    bounded depth and expanded size, its syntax); ConfigError naming `where` (default: the
    file) otherwise. Imports no pydrake: the commands check their files with it up front."""
    from vhgrasp.input_files import MAX_TEXT_BYTES, check_yaml_text, read_text

    where = where or str(filename)
    if filename is not None:
        text = read_text(filename, "configuration file", ConfigError)
    else:
        text = data
        if len(text) > MAX_TEXT_BYTES:
            raise ConfigError(f"{where} is longer than {MAX_TEXT_BYTES // 2**20} MiB; put the settings in a "
                              "--scenario file")
    check_yaml_text(text, where, ConfigError)
    return text


def _read_document(filename, data, where: str):
    """(the YAML document, its text): Drake's reading (a `!Tag` becomes a `_tag` key) of the text
    of `filename` xor `data`, after `check_yaml_input`; ConfigError naming `where` otherwise."""
    import yaml

    text = check_yaml_input(filename=filename, data=data, where=where)
    if not text.strip():
        return None, text
    from pydrake.common.yaml import yaml_load

    try:
        return yaml_load(data=text), text
    except yaml.YAMLError as error:  # what the event stream accepts: an undefined alias, a duplicate key, ...
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML{at} ({problem}); fix its syntax") from None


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
    if (filename is None) == (data is None):
        raise ValueError("give exactly one of filename= and data=")
    where = where or (str(filename) if filename is not None else "text")
    defaults = schema() if defaults is None else defaults
    if data is not None and not data.strip():
        return defaults
    document, text = _read_document(filename, data, where)
    if child_name is not None:
        if not isinstance(document, dict) or child_name not in document:
            found = ", ".join(map(str, document))[:200] if isinstance(document, dict) else "none"
            raise ConfigError(f"{where}: no '{child_name}' in the document (its keys: {found}); add it")
        document = document[child_name]
    if document is None:  # an empty document (or only comments) changes nothing
        return defaults
    if not isinstance(document, dict):
        raise ConfigError(f"{where}: expected a mapping of settings (name: value lines), "
                          f"got {type(document).__name__}; write one setting a line, e.g. 'station: {{...}}'")
    from pydrake.common.yaml import yaml_load_typed

    try:
        _check(document, schema, "", refused or {})
        # The text already read and checked, not the file again: what is loaded is what was checked.
        twin = yaml_load_typed(schema=_twin_class(schema), data=text, child_name=child_name,
                               defaults=_to_twin(defaults, schema))
        return _from_twin(twin, schema, "")
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    except (RuntimeError, ValueError, TypeError, NotImplementedError) as error:  # what the check let through
        raise ConfigError(f"{where}: {' '.join(str(error).split())}; fix that setting") from None


def dump_config(value, defaults=None) -> str:
    """The YAML of the settings dataclass `value` that `load_config` reads back (Drake's
    `yaml_dump_typed`, through the twin as loading goes); with `defaults` (of the same class)
    only the settings that differ from them ("{}" when none does)."""
    from pydrake.common.yaml import yaml_dump_typed

    schema = type(value)
    return yaml_dump_typed(_to_twin(value, schema), schema=_twin_class(schema),
                           defaults=None if defaults is None else _to_twin(defaults, schema))


def dataclass_from_dict(cls: type[T], data: dict, error: type[Exception] = ConfigError) -> T:
    """`cls(**data)` for a dataclass stored as a plain mapping (a checkpoint's settings), refusing
    keys that are not its fields with `error`, which names them and the known ones."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise error(f"unknown {cls.__name__} fields {abbreviate(sorted(map(str, unknown)))}; use the known ones: "
                    f"{', '.join(sorted(names))}")
    return cls(**data)


def positive(value: float, name: str, unit: str = "") -> None:
    """ConfigError unless `value` is a finite number > 0 (for __post_init__ checks)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"'{name}' must be a positive number{' (' + unit + ')' if unit else ''}, "
                          f"got {abbreviate(value)}; give one above 0")


# ---------------------------------------------------------------------------------------
# Command-line values


def parse_int_in_range(text: str, low: int | None = None, high: int | None = None) -> int:
    """`text` as an integer in [low, high] (None: unbounded); ConfigError saying what is wrong
    otherwise."""
    try:
        value = int(text)
    except ValueError:  # also a number of more than 4300 digits
        raise ConfigError(f"expected an integer, got {abbreviate(text)}; give a whole number "
                          f"{_range_text(low, high)}") from None
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(f"{abbreviate(value)} is out of range; give a whole number {_range_text(low, high)}")
    return value


def parse_float_in_range(text: str, low: float | None = None, high: float | None = None, *,
                         low_open: bool = False, high_open: bool = False) -> float:
    """`text` as a finite number in the range (open ends where asked); ConfigError saying what is
    wrong otherwise."""
    allowed = _range_text(low, high, low_open, high_open)
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"expected a number, got {abbreviate(text)}; give a number {allowed}") from None
    bad = not math.isfinite(value)
    bad |= low is not None and (value <= low if low_open else value < low)
    bad |= high is not None and (value >= high if high_open else value > high)
    if bad:
        raise ConfigError(f"{abbreviate(text)} is out of range; give a number {allowed}")
    return value


def _range_text(low, high, low_open: bool = False, high_open: bool = False) -> str:
    if low is None and high is None:
        return "(finite)"
    if high is None:
        return f"{'>' if low_open else '>='} {low}"
    if low is None:
        return f"{'<' if high_open else '<='} {high}"
    if not (low_open or high_open) and isinstance(low, int) and isinstance(high, int):
        return f"in {low}..{high}"
    return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


# ---------------------------------------------------------------------------------------
# Output paths, checked before the work that would write them
#
# A command writes regular files and the folders it creates, nothing else: an output path
# that is a device (/dev/null), a named pipe or a socket would be replaced by the atomic
# writes (a temporary file renamed over it) or block, and the kernel's file systems (/proc,
# /sys, /dev) are interfaces, not storage (as root, writing /proc/sys changes the system).

# Kernel interfaces: nothing is ever written under them (/dev/shm is memory storage).
KERNEL_FILE_SYSTEMS = ("/proc", "/sys", "/dev")
STORAGE_UNDER_KERNEL = ("/dev/shm",)


def _under(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip("/") + "/")


def check_path_text(text: str | os.PathLike, option: str) -> Path:
    """`text` as a Path, refused when it cannot name a file to write: empty (which Path would
    make the working folder), a NUL byte, a name longer than the file system takes, or a place
    under the kernel's file systems."""
    raw = os.fspath(text)
    if not str(raw).strip():
        raise ConfigError(f"{option} is empty; give a path, e.g. {option} out/run")
    if "\0" in str(raw):
        raise ConfigError(f"{option} {abbreviate(raw)} holds a NUL character; give a path without it")
    absolute = os.path.abspath(raw)
    name_max, path_max = _name_limits(absolute)
    longest = max(Path(absolute).parts, key=lambda part: len(os.fsencode(part)))
    if len(os.fsencode(longest)) > name_max:
        raise ConfigError(f"{option} {abbreviate(raw)}: a name of {len(os.fsencode(longest))} bytes is longer than "
                          f"the file system takes ({name_max}); shorten it")
    if len(os.fsencode(absolute)) >= path_max:
        raise ConfigError(f"{option} {abbreviate(raw)}: the path is {len(os.fsencode(absolute))} bytes, longer than "
                          f"the file system takes ({path_max - 1}); shorten it")
    real = os.path.realpath(absolute)
    for folder in KERNEL_FILE_SYSTEMS:
        if (_under(real, folder) or _under(absolute, folder)) and not any(
                _under(real, storage) for storage in STORAGE_UNDER_KERNEL):
            raise ConfigError(f"{option} {abbreviate(raw)} is under {folder}, a kernel interface, not storage; "
                              "choose a path on a disk")
    return Path(raw)


def _name_limits(absolute: str) -> tuple[int, int]:
    """(longest name, longest path) in bytes of the file system holding `absolute`'s nearest
    existing folder (255 and 4096 where it does not say)."""
    probe = absolute
    while not os.path.isdir(probe) and os.path.dirname(probe) != probe:
        probe = os.path.dirname(probe)
    try:
        return os.pathconf(probe, "PC_NAME_MAX"), os.pathconf(probe, "PC_PATH_MAX")
    except (OSError, ValueError):
        return 255, 4096


def _creatable_folder(folder: Path, option: str, given: Path) -> None:
    """ConfigError unless `folder` is a folder or can be made (its nearest existing ancestor
    is a writable folder); the message names `given`, the option's value."""
    from vhgrasp.input_files import file_kind

    folder = Path(os.path.abspath(folder))
    probe = folder
    while file_kind(probe) is None:
        if probe.parent == probe:
            break
        probe = probe.parent
    kind = file_kind(probe)
    if kind != "a folder":
        raise ConfigError(f"{option} {abbreviate(str(given))}: {abbreviate(str(probe))} is {kind or 'missing'}, "
                          "not a folder; choose another path")
    # Tried rather than asked (os.access says yes to root, also on read-only file systems):
    # an empty folder made and removed at once.
    try:
        os.rmdir(tempfile.mkdtemp(dir=probe, prefix=".vhgrasp-write-check-"))
    except OSError as error:
        what = f"{probe} is not writable" if probe == folder else f"{folder} cannot be created in {probe}"
        raise ConfigError(f"{option} {abbreviate(str(given))}: {what} ({error.strerror}); "
                          "choose another path") from None


def check_output_folder(path: str | Path | None, option: str) -> None:
    """The output folder of `option` exists as a folder or can be created (nothing is made)."""
    from vhgrasp.input_files import file_kind

    if path is None:
        return
    path = check_path_text(path, option)
    kind = file_kind(path)
    if kind == "a file":
        raise ConfigError(f"{option} {path} is an existing file, not a folder; choose a folder")
    if kind not in (None, "a folder"):
        raise ConfigError(f"{option} {path} is {kind}, not a folder (it is left alone); choose a folder")
    _creatable_folder(path, option, path)


def check_output_file(path: str | Path | None, option: str) -> None:
    """The output file of `option` can be written: a regular file or a new name (never a
    folder, a device, a pipe or a socket), its folder creatable."""
    from vhgrasp.input_files import file_kind

    if path is None:
        return
    path = check_path_text(path, option)
    kind = file_kind(path)
    if kind == "a folder":
        raise ConfigError(f"{option} {path} is a folder; give a file name (e.g. {path / 'out.html'})")
    if kind not in (None, "a file"):
        raise ConfigError(f"{option} {path} is {kind}, not a regular file (it is left alone); give the path of "
                          "a regular file or a new one")
    if kind == "a file" and not os.access(path, os.W_OK):
        raise ConfigError(f"{option} {path} is not writable; choose another path")
    _creatable_folder(path.parent, option, path)
