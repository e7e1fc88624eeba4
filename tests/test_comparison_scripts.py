"""The two "does a code change alter what is decided?" scripts, run on this tree against itself.

`scripts/compare_touch_plans.py` and `scripts/compare_decisions.py` are the instrument a speed
change is checked with; a tree that no longer matches what their child half calls (a changed
signature) must fail here, not on the day the check is needed. Run on two synthetic scenes
(`synthetic_scene`: a ball on the table in the real format, named for two procedural objects, whose
nominal meshes the decision's ground truth rebuilds), each comparison of the tree with
itself must report every answer the same.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vhgrasp.learning.dataset import generate_dataset, plan_scenes, synthetic_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def balls(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("balls")
    specs = plan_scenes(["sphere", "cylinder"], 2, seed=3, scenes_per_variant=1)
    generate_dataset(out, specs, synthetic_scene, scenes_per_shard=2, progress=False,
                     generation={"seed": 3, "objects": ["sphere", "cylinder"]})
    return out


def _script(name: str, *arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *arguments], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def _run_twice_and_compare(name: str, data: Path, out: Path) -> str:
    for label in ("old", "new"):
        done = _script(name, "run", "--tree", str(ROOT), "--data", str(data), "--out", str(out / f"{label}.json"))
        assert done.returncode == 0, done.stderr[-2000:]
    compared = _script(name, "compare", str(out / "old.json"), str(out / "new.json"))
    assert compared.returncode == 0, compared.stderr[-2000:]
    return compared.stdout


def test_the_touch_plans_of_a_tree_compared_with_itself_are_the_same(balls, tmp_path):
    stdout = _run_twice_and_compare("compare_touch_plans.py", balls, tmp_path)
    scenes = json.loads((tmp_path / "new.json").read_text())["scenes"]
    assert len(scenes) == 2 and all(scene["asked"] for scene in scenes)  # S2 asked the arm about candidates
    # Each answer carries the pipeline's refusal reason (None for the touch it can make).
    assert all((answer["refusal"] is None) == answer["feasible"] for scene in scenes for answer in scene["asked"])
    assert "same_answers: 2/2" in stdout and "same_touch: 2/2" in stdout and "same_plan: 2/2" in stdout


def test_the_decisions_of_a_tree_compared_with_itself_are_the_same(balls, tmp_path):
    stdout = _run_twice_and_compare("compare_decisions.py", balls, tmp_path)
    totals = {line.split(":")[0]: line.split(":", 1)[1].strip() for line in stdout.splitlines() if ":" in line}
    same, total = totals["same_selection"].split()[0].split("/")
    assert same == total and int(total) >= 2, stdout[-2000:]  # every scene's selection, each scorer
