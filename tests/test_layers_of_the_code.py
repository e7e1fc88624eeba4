"""The code's floors hold: vhgrasp/ (algorithms) imports neither systems/ nor apps/, systems/
(LeafSystems and Diagram builders) does not import apps/ (the commands, apps/__init__.py);
argparse is the commands' alone (no module below apps/ imports it); and no module imports
itself through others (no import cycle among the three packages' modules).

Each module is parsed, not imported: every import statement counts, the lazy ones inside
functions included, and so do `importlib.import_module("...")` / `__import__("...")` of a
literal name. The cycle check leaves out the imports under `if TYPE_CHECKING:` (annotations
only, never run).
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


def _type_checking_lines(tree: ast.Module) -> set[int]:
    """The lines of the statements under `if TYPE_CHECKING:` (or `typing.TYPE_CHECKING`)."""
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            for statement in node.body:
                lines.update(range(statement.lineno, statement.end_lineno + 1))
    return lines


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, dict[str, int]]:
    """module -> {project module it imports: the line of the first such import} for `sources`
    (module name -> (source, is_package)). `from vhgrasp import x` is an import of the package
    vhgrasp (its __init__) and of the module vhgrasp.x; a name that is no module of `sources`
    (a class, a function, another library) is left out."""
    graph = {}
    for module, (source, is_package) in sources.items():
        skipped = _type_checking_lines(ast.parse(source))
        edges = graph[module] = {}
        for line, name in sorted(imported_modules(source, module, is_package)):
            if name in sources and name != module and line not in skipped:
                edges.setdefault(name, line)
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One shortest cycle [a, b, ..., a] through each group of modules that import each other
    (each strongly connected component of more than one module), in module order."""
    reaches = {module: _reachable(graph, module) for module in graph}
    cycles, seen = [], set()
    for module in sorted(graph):
        if module in seen or module not in reaches[module]:
            continue
        component = {other for other in reaches[module] if module in reaches[other]}
        seen |= component
        cycles.append(_shortest_path_back(graph, module, component))
    return cycles


def _reachable(graph: dict[str, dict[str, int]], start: str) -> set[str]:
    found, stack = set(), list(graph[start])
    while stack:
        module = stack.pop()
        if module not in found:
            found.add(module)
            stack.extend(graph[module])
    return found


def _shortest_path_back(graph: dict[str, dict[str, int]], start: str, within: set[str]) -> list[str]:
    came_from, frontier = {}, [start]
    while frontier:
        following = []
        for module in frontier:
            for target in sorted(graph[module]):
                if target == start:
                    path = [module]
                    while path[-1] != start:
                        path.append(came_from[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if target in within and target not in came_from:
                    came_from[target] = module
                    following.append(target)
        frontier = following
    raise AssertionError(f"{start} is on no cycle")


def _cycle_text(graph: dict[str, dict[str, int]], cycle: list[str]) -> str:
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"


def _project_sources() -> dict[str, tuple[str, bool]]:
    return {_module_name(path): (path.read_text(), path.name == "__init__.py")
            for floor in FORBIDDEN for path in _modules(floor)}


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
    ("import systems.station\n", "vhgrasp.robot.kinematics"),
    ("from systems import station\n", "vhgrasp.robot.kinematics"),
    ("def f():\n    from apps.reconstruct import observe\n", "vhgrasp.evaluation.evaluate"),
    ("import importlib\nimportlib.import_module('systems.world')\n", "vhgrasp.learning.dataset"),
    ("from apps import cli\n", "systems.pipeline"),
    ("import apps.cli as cli\n", "systems.scenario"),
    ("import systems\n", "vhgrasp.grasping.planners.common"),
])
def test_the_check_finds_a_forbidden_import(source, module):
    assert violations(source, module), (source, module)


@pytest.mark.parametrize("source, module", [
    ("import pydrake.systems.framework\nfrom pydrake.systems.analysis import Simulator\n", "vhgrasp.robot.kinematics"),
    ("from vhgrasp.perception.gpis import Gpis\nfrom . import station\n", "systems.pipeline"),
    ("from systems.station import build_station\nfrom vhgrasp.perception.gpis import Gpis\n", "apps.world"),
    ("from .common import stack_poses\n", "vhgrasp.grasping.planners.surface"),
    ("from .. import gpis\n", "vhgrasp.grasping.planners.surface"),
])
def test_the_check_lets_allowed_imports_through(source, module):
    assert not violations(source, module), (source, module)


def test_no_module_below_the_applications_imports_argparse():
    """Options and their parsing are the commands' (apps/); the floors below take typed values."""
    found = [f"{_module_name(path)}:{line} imports {name}"
             for floor in FORBIDDEN if floor != "apps" for path in _modules(floor)
             for line, name in imported_modules(path.read_text(), _module_name(path), path.name == "__init__.py")
             if name.split(".")[0] == "argparse"]
    assert not found, "\n".join(found)


def test_no_import_cycle():
    """No module of vhgrasp/, systems/ or apps/ imports itself through others: each cycle is
    named with the line of each import on it (break it by moving what both need to the lower
    module)."""
    graph = import_graph(_project_sources())
    assert len(graph) > 50
    cycles = import_cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(_cycle_text(graph, cycle) for cycle in cycles)


@pytest.mark.parametrize("sources, cycle", [
    ({"vhgrasp.a": "from vhgrasp import b\n", "vhgrasp.b": "def f():\n    import vhgrasp.a\n",
      "vhgrasp": ""}, ["vhgrasp.a", "vhgrasp.b", "vhgrasp.a"]),
    ({"vhgrasp.a": "from vhgrasp.b import f\n", "vhgrasp.b": "from .c import g\n",
      "vhgrasp.c": "from vhgrasp.a import h\n"}, ["vhgrasp.a", "vhgrasp.b", "vhgrasp.c", "vhgrasp.a"]),
    ({"vhgrasp.p": "from vhgrasp.p.q import x\n", "vhgrasp.p.q": "import vhgrasp.p\n"},
     ["vhgrasp.p", "vhgrasp.p.q", "vhgrasp.p"]),
])
def test_the_check_finds_an_import_cycle(sources, cycle):
    sources = {name: (text, name in ("vhgrasp", "vhgrasp.p")) for name, text in sources.items()}
    assert import_cycles(import_graph(sources)) == [cycle]


@pytest.mark.parametrize("sources", [
    {"vhgrasp.a": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from vhgrasp.b import B\n",
     "vhgrasp.b": "from vhgrasp.a import f\n"},
    {"vhgrasp.a": "from vhgrasp.b import f\n", "vhgrasp.b": "import numpy\nfrom vhgrasp.c import g\n",
     "vhgrasp.c": "def g():\n    from vhgrasp.d import h\n", "vhgrasp.d": ""},
])
def test_the_check_lets_an_acyclic_graph_through(sources):
    assert import_cycles(import_graph({name: (text, False) for name, text in sources.items()})) == []
