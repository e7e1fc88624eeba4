"""Start-up of the `vhgrasp` command (issue 17): the parser, every `--help` and `vhgrasp objects`
import none of the heavy libraries; each command imports what it runs.

Each case runs in a fresh interpreter and reads its sys.modules at the end, so an import
that comes back at the top of apps.cli, the commands' options (apps.generate, apps.train,
apps.evaluate, apps.argument_types), vhgrasp.evaluation.evaluate (and its evaluation_report,
evaluation_cache and scorer_names), vhgrasp.learning.dataset, vhgrasp.workers,
vhgrasp.learning.train_config, vhgrasp.learning.feature_config, vhgrasp.grasping.quality, vhgrasp.grasping.selection or
vhgrasp.scene.objects fails here. (The wall time is benchmarks/bench_startup.py's.)
"""

from __future__ import annotations

import csv
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from apps.cli import USER_ERRORS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
# torch, pydrake, numba, matplotlib, and trimesh and scipy (a second each with their
# dependencies): none of them is needed to define the options or to list the objects.
HEAVY = ("torch", "pydrake", "numba", "matplotlib", "trimesh", "scipy", "skimage")

_PROBE = """
import json, sys
{body}
heavy = sorted({{name.split(".")[0] for name in sys.modules}} & set({heavy!r}))
print(json.dumps({{"heavy": heavy, "vhgrasp": sorted(n for n in sys.modules if n.startswith(("vhgrasp", "systems", "apps")))}}))
"""


def _imports_after(body: str) -> dict:
    """What a fresh interpreter has imported after running `body` (its last stdout line)."""
    result = subprocess.run([sys.executable, "-c", _PROBE.format(body=body, heavy=HEAVY)], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def _main_body(argv: list[str]) -> str:
    """Run `vhgrasp ARGV` in the probe (--help exits 0 through SystemExit)."""
    return ("from apps.cli import main\n"
            "try:\n"
            f"    code = main({argv!r})\n"
            "except SystemExit as exit:\n"
            "    code = exit.code\n"
            "assert code in (0, None), code\n")


def _subcommands() -> list[str]:
    parser = build_parser()
    (commands,) = [a for a in parser._actions if a.dest == "command"]
    return list(commands.choices)


def test_the_parser_imports_no_heavy_library():
    imported = _imports_after("import apps.cli\napps.cli.build_parser()")
    assert imported["heavy"] == [], imported
    assert not [name for name in imported["vhgrasp"] if name.startswith("systems")], imported
    # of the applications, the command line and the commands' options alone (each command
    # imports its own module)
    assert [name for name in imported["vhgrasp"] if name.startswith("apps")] == [
        "apps", "apps.argument_types", "apps.cli", "apps.evaluate", "apps.generate", "apps.train"], imported


@pytest.mark.parametrize("argv", [["--help"], ["objects"]] + [[name, "--help"] for name in _subcommands()],
                         ids=lambda argv: " ".join(argv))
def test_help_and_objects_import_no_heavy_library(argv):
    imported = _imports_after(_main_body(argv))
    assert imported["heavy"] == [], imported


def test_objects_of_a_folder_import_no_heavy_library(tmp_path):
    """Listing a mesh folder reads its index.csv, not the meshes."""
    with open(tmp_path / "index.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["name", "file", "category"])
        writer.writerow(["mug", "mug.obj", "cylinder"])
    (tmp_path / "mug.obj").write_text("not parsed when listing\n")
    imported = _imports_after(_main_body(["objects", "--objects", str(tmp_path)]))
    assert imported["heavy"] == [], imported


def test_the_user_errors_are_exception_classes():
    """USER_ERRORS are looked up by name when an error happens: each must exist."""
    for module, name in USER_ERRORS:
        error = getattr(importlib.import_module(module), name)
        assert isinstance(error, type) and issubclass(error, Exception), (module, name)


def test_a_user_error_still_ends_with_exit_code_2(tmp_path, capsys):
    assert main(["objects", "--objects", str(tmp_path / "missing")]) == 2
    assert "vhgrasp objects:" in capsys.readouterr().err
