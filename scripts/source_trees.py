"""Running one script's work with the code of another source tree (a checkout or git worktree).

`scripts/compare_decisions.py` and `scripts/compare_touch_plans.py` answer "does a code change
alter what is decided?" by doing the same work twice, once per tree, and comparing the JSON.
Each has three commands built by `comparison_parser`: `run` (checks the tree, then starts the
script again as `_child` in a process with PYTHONPATH=TREE and cwd=TREE, `run_child`), `_child`
(imports the tree's `vhgrasp` and `systems`, `import_tree_packages`, and does the work), and
`compare OLD NEW`. Imports nothing of the project itself: the child must get the tree's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path


def source_tree_problem(tree: Path) -> str | None:
    """Why `tree` is not a vhgrasp source tree (no vhgrasp/__init__.py or systems/), or None."""
    if not (tree / "vhgrasp" / "__init__.py").is_file() or not (tree / "systems").is_dir():
        return f"{tree} is not a vhgrasp source tree (no vhgrasp/__init__.py or systems/)"
    return None


def run_child(script: str | Path, tree: Path, arguments: list[str]) -> int:
    """`script _child ARGUMENTS` with this Python (the venv: the trees share its packages),
    PYTHONPATH=TREE and cwd=TREE, so that the child imports TREE's code; its exit code."""
    command = [sys.executable, str(Path(script).resolve()), "_child", *arguments]
    return subprocess.run(command, cwd=str(tree), env=dict(os.environ, PYTHONPATH=str(tree))).returncode


def import_tree_packages(tree: Path):
    """(vhgrasp, systems) imported from `tree`, or None (said on stderr) when either came from
    elsewhere.

    The venv's editable install (setuptools' __editable__ finder, appended to sys.meta_path)
    maps `vhgrasp.X` to the installed checkout's vhgrasp/X.py whenever TREE has no X.py: an
    older tree would import a newer module without a word. That finder is removed first."""
    sys.meta_path[:] = [finder for finder in sys.meta_path
                        if not getattr(finder, "__module__", "").startswith("__editable__")]
    import systems
    import vhgrasp

    for module in (vhgrasp, systems):
        where = Path(module.__file__).resolve()
        if tree not in where.parents:
            print(f"{module.__name__} was imported from {where}, not from {tree}; refusing", file=sys.stderr)
            return None
    return vhgrasp, systems


def comparison_parser(description: str, what: str, data_default: str | None,
                      scenes_default: int | None, add_options=None) -> argparse.ArgumentParser:
    """The commands `run` (and its internal twin `_child`) and `compare` of a comparison script.

    Args:
        description: the script's one-line description.
        what: what `run` computes on every stored observation (its help).
        data_default: the dataset folder `--data` defaults to (None: required).
        scenes_default: how many of its scenes `--scenes` takes by default (None: all).
        add_options: `add_options(subparser)` adds the script's own options to `run` and `_child`.
    """
    parser = argparse.ArgumentParser(description=description)
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "_child"):
        # `_child` is the internal half of `run`: listed without a help of its own.
        sub = commands.add_parser(name, **({"help": f"{what}, with TREE's code"} if name == "run" else {}))
        sub.add_argument("--tree", required=True, help="the source tree whose vhgrasp/systems do the work")
        sub.add_argument("--data", required=data_default is None, default=data_default,
                         help="a `vhgrasp generate` folder")
        sub.add_argument("--out", required=True, help="the JSON to write")
        sub.add_argument("--scenes", type=int, default=scenes_default,
                         help=f"the first N scenes only (default {scenes_default or 'all'})")
        if add_options is not None:
            add_options(sub)
    sub = commands.add_parser("compare", help="two runs side by side")
    sub.add_argument("old")
    sub.add_argument("new")
    return parser
