"""Files written atomically: a temporary file in the same folder, then os.replace.

A reader (or a resumed run) never sees half a file: a write either lands whole or leaves
the old file (or none) in place, and a failed write removes its temporary file. Only a regular
file (or a new name) is ever replaced: the rename would put a file in the place of a device
(/dev/null), a named pipe or a socket, so those are refused before the temporary file is made
(`vhgrasp.config.check_output_file` refuses them before any work; this is the last guard).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **open_kwargs):
    """An open temporary file that replaces `path` when the block ends without an error
    (`open_kwargs`, e.g. newline="", go to the file's open)."""
    path = Path(path)
    _refuse_non_regular(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, 0o644)  # mkstemp makes files private; these are results to share
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def _refuse_non_regular(path: Path) -> None:
    from vhgrasp.config import ConfigError
    from vhgrasp.input_files import file_kind

    kind = file_kind(path)
    if kind not in (None, "a file"):
        raise ConfigError(f"{path} is {kind}, not a regular file, and is left alone; remove it or choose "
                          "another output path")


def atomic_write_text(path: str | Path, text: str) -> Path:
    with atomic_open(path, "w") as handle:
        handle.write(text)
    return Path(path)


def atomic_write_csv(path: str | Path, fieldnames, rows) -> Path:
    """A CSV of `rows` (mappings) under the header `fieldnames`, written atomically."""
    import csv

    with atomic_open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(fieldnames))
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


def atomic_save_npz(path: str | Path, compressed: bool = False, **arrays) -> Path:
    with atomic_open(path, "wb") as handle:
        (np.savez_compressed if compressed else np.savez)(handle, **arrays)
    return Path(path)


def atomic_save_figure(figure, path: str | Path, **savefig_kwargs) -> Path:
    """A matplotlib figure saved atomically, in the format of the file's suffix (e.g. .png)."""
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        figure.savefig(handle, format=path.suffix.lstrip(".") or None, **savefig_kwargs)
    return path
