"""Every `np.load` of the project refuses pickles: `allow_pickle=False`, written out at each call.

numpy's default is False already; spelled out, a call that needs pickles (and so runs the
code of whoever wrote the file) cannot creep in by a changed default or a copied line, and a
reader sees the rule. The sources are parsed, not imported (as tests/test_layers_of_the_code.py
does): every `np.load` / `numpy.load` and every `from numpy import load` counts.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("vhgrasp", "systems", "apps", "scripts", "benchmarks", "tests")


def unsafe_loads(source: str, filename: str = "<source>") -> list[str]:
    """`file:line` of each numpy load in `source` not called with allow_pickle=False."""
    tree = ast.parse(source)
    numpy_names = {"numpy"} | {alias.asname for node in ast.walk(tree) if isinstance(node, ast.Import)
                               for alias in node.names if alias.name == "numpy" and alias.asname}
    found = []
    safe = set()  # the `np.load` attributes that are the callee of a safe call
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and _is_numpy_load(node.func, numpy_names):
            if any(k.arg == "allow_pickle" and isinstance(k.value, ast.Constant) and k.value.value is False
                   for k in node.keywords):
                safe.add(id(node.func))
    for node in ast.walk(tree):
        if _is_numpy_load(node, numpy_names) and id(node) not in safe:
            found.append(f"{filename}:{node.lineno}")  # an unsafe call, or np.load passed on uncalled
        elif isinstance(node, ast.ImportFrom) and node.module == "numpy" and any(a.name == "load" for a in node.names):
            found.append(f"{filename}:{node.lineno} (from numpy import load)")
    return sorted(found)


def _is_numpy_load(node: ast.AST, numpy_names: set[str]) -> bool:
    return (isinstance(node, ast.Attribute) and node.attr == "load" and isinstance(node.value, ast.Name)
            and node.value.id in numpy_names)


def test_the_check_finds_each_unsafe_form():
    source = ("import numpy as np\nimport numpy\n"
              "np.load('a.npz')\n"                           # 3: the default
              "np.load('a.npz', allow_pickle=True)\n"        # 4
              "numpy.load('a.npz', allow_pickle=flag)\n"     # 5: not the literal False
              "loader = np.load\n"                           # 6: passed on
              "from numpy import load\n"                     # 7
              "np.load('a.npz', allow_pickle=False)\n"       # safe
              "np.loadtxt('a.txt')\n")                       # another function
    assert unsafe_loads(source, "x.py") == ["x.py:3", "x.py:4", "x.py:5", "x.py:6", "x.py:7 (from numpy import load)"]


@pytest.mark.parametrize("folder", FOLDERS)
def test_every_np_load_passes_allow_pickle_false(folder):
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        found += unsafe_loads(path.read_text(), str(path.relative_to(ROOT)))
    assert not found, "np.load without allow_pickle=False: " + ", ".join(found)
