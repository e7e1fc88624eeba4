"""The text files a user hands in (scenario and station YAML, object lists and index.csv,
dataset manifests), read one way: a regular file, at most `MAX_TEXT_BYTES`, UTF-8; YAML
at most `MAX_YAML_DEPTH` levels deep and `MAX_YAML_VALUES` values once its aliases are
expanded.

Why each bound:

* a regular file: a FIFO or a device (/dev/zero, /dev/stdin) would block or never end;
* the size: every settings file of the project is a few KB; 4 MiB is room for object lists of
  tens of thousands of names and bounds what a mistaken path (a mesh, a log) costs;
* UTF-8 (a BOM accepted): the files are written by people in editors; a file in another
  encoding is named with the first byte that is not UTF-8 and its line, instead of failing
  somewhere in the CSV reader with a byte offset;
* the YAML depth: PyYAML's composer recurses once per level, so thousands of levels end in
  a RecursionError; no schema here nests more than about 6;
* the expanded size: an alias stands for a whole subtree, so a document of a few hundred
  bytes can stand for 10^9 values ("billion laughs"); every later step (the schema check,
  Drake's typed loader, a message showing the value) walks the expanded tree.

The YAML checks walk PyYAML's event stream (`yaml.parse`, a state machine: no recursion, and
lazy: it stops at the first value over a bound) before anything builds the document. YAML is
only ever read with safe loaders (Drake's `yaml_load` is a SafeLoader): nothing read runs code.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["MAX_TEXT_BYTES", "MAX_YAML_DEPTH", "MAX_YAML_VALUES", "check_yaml_text", "file_kind", "read_text",
           "regular_file"]

MAX_TEXT_BYTES = 4 * 2**20
MAX_YAML_DEPTH = 64
MAX_YAML_VALUES = 100_000

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"))


def file_kind(path: str | Path) -> str | None:
    """What `path` is (symbolic links followed): "a file" (regular), "a folder", "a character
    device", "a named pipe", ...; None when nothing is there (or it cannot be looked at)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):  # ValueError: a NUL byte in the path
        return None
    if stat.S_ISREG(mode):
        return "a file"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _label(what: str, path: Path) -> str:
    return f"{what} {path}" if what else str(path)


def regular_file(path: str | Path, what: str, error: type[Exception], remedy: str = "check the path") -> Path:
    """`path` as a Path when it is a regular file, else `error` naming `what` (e.g. the option,
    or "" for the path alone) and what it is."""
    path = Path(path)
    kind = file_kind(path)
    if kind is None:
        raise error(f"{_label(what, path)}: not found; {remedy}")
    if kind != "a file":
        raise error(f"{_label(what, path)} is {kind}, not a regular file; give the path of a file")
    return path


def read_text(path: str | Path, what: str, error: type[Exception], *, max_bytes: int = MAX_TEXT_BYTES,
              remedy: str = "check the path") -> str:
    """The text of the regular file `path` (UTF-8, a BOM removed); `error` naming `what`, the
    path and the fault when it is not one, is larger than `max_bytes` or is not UTF-8."""
    path = regular_file(path, what, error, remedy)
    try:
        with open(path, "rb") as stream:
            data = stream.read(max_bytes + 1)
    except OSError as failure:
        raise error(f"{_label(what, path)} cannot be read ({failure.strerror}); check its permissions") from None
    if len(data) > max_bytes:
        raise error(f"{_label(what, path)} is larger than {max_bytes // 2**20} MiB, more than a settings file holds; "
                    "check the path")
    return decode_text(data, _label(what, path), error)


def decode_text(data: bytes, where: str, error: type[Exception]) -> str:
    """`data` as UTF-8 text (a BOM removed); `error` naming the first byte that is not."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as failure:
        line = data[:failure.start].count(b"\n") + 1
        raise error(f"{where} is not UTF-8 text (byte 0x{data[failure.start]:02x} on line {line}); "
                    "save it as UTF-8") from None
    if "\x00" in text:
        raise error(f"{where} holds NUL characters, so it is not a text file; check the path")
    return text


def check_yaml_text(text: str, where: str, error: type[Exception]) -> None:
    """`error` naming `where` unless `text` is YAML within the depth and expanded-size bounds
    (its syntax errors named with their line and column)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    sizes: list[list] = []  # per open collection: [anchor, values so far]
    anchors: dict[str, int] = {}
    total = 0
    try:
        for event in yaml.parse(text, Loader=loader):
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                sizes.append([event.anchor, 1])
                if len(sizes) > MAX_YAML_DEPTH:
                    raise error(f"{where} nests deeper than {MAX_YAML_DEPTH} levels (line {event.start_mark.line + 1}),"
                                " deeper than any setting; flatten it")
                continue
            if isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                anchor, size = sizes.pop()
            elif isinstance(event, yaml.ScalarEvent):
                anchor, size = event.anchor, 1
            elif isinstance(event, yaml.AliasEvent):
                anchor, size = None, anchors.get(event.anchor, 1)
            else:
                continue
            if anchor is not None:
                anchors[anchor] = size
            if sizes:
                sizes[-1][1] += size
            else:
                total += size
            if total + sum(s for _, s in sizes) > MAX_YAML_VALUES:
                raise error(f"{where} expands to more than {MAX_YAML_VALUES} values (aliases of aliases, line "
                            f"{event.start_mark.line + 1}); write the settings out without nested aliases")
    except yaml.YAMLError as failure:
        if "nesting depth" in str(getattr(failure, "problem", "")):  # libyaml's own bound, at 1000 levels
            raise error(f"{where} nests deeper than {MAX_YAML_DEPTH} levels, deeper than any setting; "
                        "flatten it") from None
        mark = getattr(failure, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(failure, "problem", None) or str(failure).splitlines()[0]
        raise error(f"{where}: not valid YAML{at} ({problem}); fix its syntax") from None
