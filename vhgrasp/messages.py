"""Messages of bad input: one line, at most `MAX_MESSAGE` characters, the offending value
abbreviated.

A message names what is wrong and ends with what to do (`what is wrong; what to do`). Values
read from a user's file can be anything (a string of a megabyte, a list that a YAML alias bomb
makes a billion items long), so every value a message shows goes through `abbreviate`, whose
work is bounded by its limits whatever the value's size, and the line as a whole through
`bounded` (`apps.cli.main` prints every error with it), which keeps the remedy: the middle of
the description is cut, not the end.

Imports nothing beyond the standard library (the `vhgrasp` parser uses it).
"""

from __future__ import annotations

import reprlib

__all__ = ["MAX_MESSAGE", "MAX_VALUE", "REMEDY_WORDS", "abbreviate", "bounded", "has_remedy", "one_line"]

MAX_MESSAGE = 300  # characters of one error line, its `vhgrasp CMD: ` included
MAX_VALUE = 60  # characters of one value shown in a message

# The verbs a remedy starts with ("choose another --out", "give an integer in 1..10000"): a
# message without any of them gets the command's help pointer (`bounded(..., fallback=...)`).
REMEDY_WORDS = ("add", "average", "check", "choose", "delete", "drop", "export", "fill", "fix", "flatten",
                "generate", "give", "install", "leave", "lower", "make", "move", "pass", "put", "quote", "raise",
                "regenerate", "remove", "rename", "repair", "re-export", "resume", "retrain", "run", "save", "say",
                "scale", "see", "set", "shorten", "start", "train", "try", "use", "wait", "write")

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxtuple, _REPR.maxlist, _REPR.maxarray = 2, 4, 4, 4
_REPR.maxdict, _REPR.maxset, _REPR.maxfrozenset, _REPR.maxdeque = 3, 4, 4, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = MAX_VALUE, 40, MAX_VALUE


def abbreviate(value, limit: int = MAX_VALUE) -> str:
    """`repr(value)`, shortened to about `limit` characters (containers to their first items, a
    long text cut in the middle); the work is bounded whatever the value's size."""
    if isinstance(value, str):
        text = repr(value[:limit] + value[-limit:]) if len(value) > 2 * limit else repr(value)
    else:
        try:
            text = _REPR.repr(value)
        except Exception:  # a value whose repr fails (a broken object) is named by its type
            text = f"<{type(value).__name__}>"
    return _cut_middle(" ".join(text.split()), limit)


def one_line(text) -> str:
    """A message as one line: its lines joined, runs of white space as one space."""
    return " ".join(str(text).split())


def has_remedy(text: str) -> bool:
    """Whether `text` says what to do (one of REMEDY_WORDS as a word of it)."""
    words = {word.strip("`'\"(),.:;!?[]{}").lower() for word in str(text).split()}
    return any(word in words for word in REMEDY_WORDS)


def bounded(text, limit: int = MAX_MESSAGE, *, prefix: str = "", fallback: str | None = None) -> str:
    """`prefix` + `text` as one line of at most `limit` characters.

    `fallback` (e.g. "see `vhgrasp train --help`") is added when the text says nothing to
    do (`has_remedy`). A longer line keeps the start of its remedy (what follows the last
    "; ") and the start and end of its description, and loses the middle ("...")."""
    # A megabyte of message (an unbounded library error) is cut first, then joined.
    text = str(text)
    if len(text) > 8 * limit:
        text = text[:4 * limit] + " ... " + text[-2 * limit:]
    line = one_line(text)
    if fallback and not has_remedy(line):
        line = f"{line}; {fallback}"
    room = limit - len(prefix)
    if len(line) <= room:
        return prefix + line
    head, separator, remedy = line.rpartition("; ")
    if not separator:
        return prefix + _cut_middle(line, room)
    # The remedy keeps its start (a long one is a list of choices), the description its start
    # and end (the value in its middle is what is long).
    remedy_room = min(len(remedy), max(room - len(head) - 2, room // 3))
    if len(remedy) > remedy_room:
        remedy = remedy[:remedy_room - 4].rstrip() + " ..."
    return prefix + _cut_middle(head, room - len(remedy) - 2) + "; " + remedy


def _cut_middle(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    keep = max(limit - 5, 2)
    return text[:(keep + 1) // 2] + " ... " + text[len(text) - keep // 2:]
