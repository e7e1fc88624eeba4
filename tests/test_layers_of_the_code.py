"""The code's floors hold: vhgrasp/ (algorithms) imports neither systems/ nor apps/, systems/
(LeafSystems and Diagram builders) does not import apps/ (the commands, apps/__init__.py).

Each module is parsed, not imported: every import statement counts, the lazy ones inside
functions included, and so do `importlib.import_module("...")` / `__import__("...")` of a
literal name.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Each floor and the floors it must not import.
FORBIDDEN = {"vhgrasp": {"systems", "apps"}, "systems": {"apps"}, "apps": set()}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in `source`, the module `module`."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package, `level` - 1 packages up
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            found.append((node.lineno, name))
            # `from systems import station` imports systems.station
            found += [(node.lineno, f"{name}.{alias.name}") for alias in node.names if alias.name != "*"]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            called = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
            if called in ("import_module", "__import__"):
                found.append((node.lineno, node.args[0].value))
    return found


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """The imports of `module` (its floor: the first part of its name) that its floor forbids."""
    forbidden = FORBIDDEN[module.split(".")[0]]
    found = {}  # one per statement: its line
    for line, name in imported_modules(source, module, is_package):
        if name.split(".")[0] in forbidden:
            found.setdefault(line, f"{module}:{line} imports {name}")
    return list(found.values())


def _modules(floor: str) -> list[Path]:
    return sorted(path for path in (ROOT / floor).rglob("*.py") if "__pycache__" not in path.parts)


@pytest.mark.parametrize("floor", sorted(FORBIDDEN))
def test_no_floor_imports_one_above_it(floor):
    modules = _modules(floor)
    assert modules, f"no modules under {floor}/"
    found = [problem for path in modules
             for problem in violations(path.read_text(), _module_name(path), path.name == "__init__.py")]
    assert not found, "\n".join(found)


def test_the_packages_are_the_three_floors():
    """pyproject.toml's packages are the floors' (a new top-level package needs its rule here),
    and the console script is an application's."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = project["tool"]["setuptools"]["packages"]
    assert {name.split(".")[0] for name in packages} == set(FORBIDDEN)
    assert project["project"]["scripts"]["vhgrasp"].startswith("apps.")


@pytest.mark.parametrize("source, module", [
    ("import systems.station\n", "vhgrasp.robot"),
    ("from systems import station\n", "vhgrasp.robot"),
    ("def f():\n    from apps.reconstruct import observe\n", "vhgrasp.evaluate"),
    ("import importlib\nimportlib.import_module('systems.world')\n", "vhgrasp.dataset"),
    ("from apps import cli\n", "systems.pipeline"),
    ("import apps.cli as cli\n", "systems.scenario"),
    ("import systems\n", "vhgrasp.planners.common"),
])
def test_the_check_finds_a_forbidden_import(source, module):
    assert violations(source, module), (source, module)


@pytest.mark.parametrize("source, module", [
    ("import pydrake.systems.framework\nfrom pydrake.systems.analysis import Simulator\n", "vhgrasp.robot"),
    ("from vhgrasp.gpis import Gpis\nfrom . import station\n", "systems.pipeline"),
    ("from systems.station import build_station\nfrom vhgrasp.gpis import Gpis\n", "apps.world"),
    ("from .common import stack_poses\n", "vhgrasp.planners.surface"),
    ("from .. import gpis\n", "vhgrasp.planners.surface"),
])
def test_the_check_lets_allowed_imports_through(source, module):
    assert not violations(source, module), (source, module)
