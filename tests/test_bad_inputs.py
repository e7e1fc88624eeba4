"""Every bad input is one clear line on stderr and exit code 2, before the work starts.

The table below runs the `vhgrasp` command in this process (`apps.cli.main`) on one bad
input of each kind for each command it applies to (options out of range, output paths that
cannot be written, broken YAML configurations, broken meshes, broken datasets, checkpoints
that do not fit their features) and checks: exit code 2, exactly one line on stderr naming
the problem, no traceback, no output file or folder left behind, and for the checks that
belong before any work an answer within a few seconds (no simulation or training ran).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from apps import cli
from vhgrasp.learning.dataset import generate_dataset, plan_scenes, read_dataset, shard_path, synthetic_scene

# Seconds within which an up-front check answers (imports of pydrake and torch included;
# the simulations these commands would run take 20-80 s).
QUICK_SECONDS = 15.0
OBJECTS = ["ball-a", "ball-b", "unseeable-c"]


# -- the inputs ---------------------------------------------------------------------------

def _mesh_folder(root: Path) -> Path:
    """Meshes: one with a NaN vertex, one 100 m across, one 5 mm across, one not watertight."""
    folder = root / "meshes"
    folder.mkdir()
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    vertices = box.vertices.copy()
    vertices[0] = np.nan
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in box.faces]
    (folder / "nan_box.obj").write_text("\n".join(lines) + "\n")
    trimesh.creation.box(extents=(100.0, 100.0, 100.0)).export(folder / "huge_box.ply")
    trimesh.creation.box(extents=(0.005, 0.005, 0.005)).export(folder / "tiny_box.ply")
    open_box = trimesh.creation.box(extents=(0.06, 0.05, 0.04))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    open_box.export(folder / "open_box.ply")
    (folder / "index.csv").write_text("name,file,category\nnan_box,nan_box.obj,box\nhuge_box,huge_box.ply,box\n"
                                      "tiny_box,tiny_box.ply,box\nopen_box,open_box.ply,box\n")
    return folder


def _synthetic_dataset(out: Path) -> Path:
    specs = plan_scenes(OBJECTS, 12, seed=7, scenes_per_variant=2)
    generate_dataset(out, specs, synthetic_scene, scenes_per_shard=6, progress=False,
                     generation={"seed": 7, "objects": OBJECTS})
    return out


def _checkpoint(path: Path, **feature_changes) -> Path:
    """A scorer checkpoint (random weights) whose recorded feature settings are changed."""
    import torch

    from vhgrasp.learning.feature_config import FeatureConfig
    from vhgrasp.learning.scorer import GraspScorer, save_checkpoint

    save_checkpoint(path, GraspScorer(), FeatureConfig())
    payload = torch.load(path, weights_only=True)
    payload["feature_config"].update(feature_changes)
    torch.save(payload, path)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad_inputs")
    (root / "a_file.txt").write_text("not a folder\n")
    (root / "a_folder").mkdir()
    yaml = {
        "syntax.yaml": "plant:\n  time_step: [0.002\n",
        "wrong_type.yaml": "plant:\n  time_step: fast\n",
        "scalar_for_list.yaml": "camera:\n  look_at: 0.5\n",
        "negative_step.yaml": "plant:\n  time_step: -0.001\n",
        "unknown_key.yaml": "plant:\n  time_stepp: 0.002\n",
        # scenarios
        "scenario_unknown_key.yaml": "station:\n  object_nam: box\n",
        "scenario_wrong_type.yaml": "pipeline:\n  touches: two\n",
        "scenario_bad_range.yaml": "evaluation:\n  trials: 0\n",
        "scenario_pipeline_station.yaml": "pipeline:\n  station:\n    object_name: box\n",
    }
    for name, text in yaml.items():
        (root / name).write_text(text)
    meshes = _mesh_folder(root)
    data = _synthetic_dataset(root / "data")
    broken_manifest = _synthetic_dataset(root / "broken_manifest")
    (broken_manifest / "manifest.json").write_text('{"format_version": 1, "seed": ')
    truncated = _synthetic_dataset(root / "truncated_shard")
    shard = shard_path(truncated, 1)
    shard.write_bytes(shard.read_bytes()[:200])
    empty = _synthetic_dataset(root / "empty_shard")
    shard_path(empty, 0).write_bytes(b"")
    mismatched = _checkpoint(root / "grid16.pt", grid_size=16)
    return {"root": root, "file": root / "a_file.txt", "folder": root / "a_folder", "meshes": meshes, "data": data,
            "broken_manifest": broken_manifest, "truncated": truncated, "empty": empty, "mismatched": mismatched,
            **{name.split(".")[0]: root / name for name in yaml}}


# (id, argv with {placeholders} from `inputs` and {out} a fresh path, words the message must hold)
CASES = [
    # options out of their range
    ("reconstruct-touches-negative", "reconstruct --touches -1 --out {out}", "--touches"),
    ("reconstruct-touches-too-many", "reconstruct --touches 99 --out {out}", "--touches"),
    ("run-touches-too-many", "run --touches 6 --replay {out}", "--touches"),
    ("run-seed-negative", "run --seed -1 --replay {out}", "--seed"),
    ("world-seed-negative", "world --seed -2 --replay {out}", "--seed"),
    ("world-yaw-not-finite", "world --grasp-yaw nan --replay {out}", "--grasp-yaw"),
    ("generate-workers-zero", "generate --workers 0 --out {out}", "--workers"),
    ("generate-seed-negative", "generate --seed -1 --out {out}", "--seed"),
    ("generate-scenes-zero", "generate --scenes 0 --out {out}", "--scenes"),
    ("train-epochs-zero", "train --data {data} --epochs 0 --out {out}", "--epochs"),
    ("train-lr-negative", "train --data {data} --lr -1 --out {out}", "--lr"),
    ("train-dropout-one", "train --data {data} --dropout 1 --out {out}", "--dropout"),
    ("evaluate-workers-zero", "evaluate --workers 0 --out {out} --no-progress", "workers"),
    # output paths
    ("reconstruct-out-is-a-file", "reconstruct --out {file}", "existing file"),
    ("reconstruct-out-under-a-file", "reconstruct --out {file}/sub", "is a file, not a folder"),
    ("run-replay-under-a-file", "run --replay {file}/sub/run.html", "is a file, not a folder"),
    ("run-replay-is-a-folder", "run --replay {folder}", "is a folder"),
    ("world-replay-under-a-file", "world --replay {file}/world.html", "is a file, not a folder"),
    ("generate-out-is-a-file", "generate --out {file}", "existing file"),
    ("train-out-is-a-file", "train --data {data} --out {file}", "existing file"),
    ("average-out-is-a-folder", "average {mismatched} {mismatched} --out {folder}", "is a folder"),
    ("evaluate-out-is-a-file", "evaluate --out {file} --no-progress", "existing file"),
    # YAML configurations
    ("world-yaml-syntax", "world --config {syntax} --replay {out}", "not valid YAML"),
    ("world-yaml-wrong-type", "world --config {wrong_type} --replay {out}", "'plant.time_step'"),
    ("reconstruct-yaml-scalar-for-list", "reconstruct --config {scalar_for_list} --out {out}",
     "'camera.look_at' must be a list"),
    ("reconstruct-yaml-negative-step", "reconstruct --config {negative_step} --out {out}", "'plant.time_step'"),
    ("run-yaml-wrong-type", "run --config {wrong_type} --scorer baseline --replay {out}", "'plant.time_step'"),
    ("run-yaml-unknown-key", "run --config {unknown_key} --scorer baseline --replay {out}", "'plant.time_stepp'"),
    ("run-yaml-missing-file", "run --config {root}/absent.yaml --scorer baseline --replay {out}", "not found"),
    # scenarios (--scenario FILE, --scenario-text YAML)
    ("run-scenario-syntax", "run --scenario {syntax} --replay {out}", "not valid YAML"),
    ("run-scenario-unknown-key", "run --scenario {scenario_unknown_key} --replay {out}",
     "unknown setting 'station.object_nam'"),
    ("demo-scenario-wrong-type", "demo --scenario {scenario_wrong_type} --replay {out}",
     "'pipeline.touches' must be an integer"),
    ("world-scenario-missing-file", "world --scenario {root}/absent.yaml --replay {out}", "not found"),
    ("reconstruct-scenario-pipeline-station", "reconstruct --scenario {scenario_pipeline_station} --out {out}",
     "'pipeline.station' cannot be set"),
    ("evaluate-scenario-bad-range", "evaluate --scenario {scenario_bad_range} --out {out} --no-progress",
     "'evaluation.trials' is 0, outside its range 1..10000"),
    ("evaluate-scenario-text-unknown-key", "evaluate --scenario-text {{\"evaluation\":{{\"trialz\":1}}}} --out {out}",
     "--scenario-text: unknown setting 'evaluation.trialz'"),
    ("run-scenario-text-not-a-mapping", "run --scenario-text [1,2] --replay {out}", "expected a mapping"),
    ("world-scenario-text-syntax", "world --scenario-text {{station:[ --replay {out}", "not valid YAML"),
    # meshes
    ("world-mesh-nan", "world --objects {meshes} --object nan_box --replay {out}", "NaN"),
    ("reconstruct-mesh-nan", "reconstruct --objects {meshes} --object nan_box --out {out}", "NaN"),
    ("run-mesh-huge", "run --objects {meshes} --object huge_box --scorer baseline --replay {out}", "100 x 100 x 100 m"),
    ("reconstruct-mesh-tiny", "reconstruct --objects {meshes} --object tiny_box --out {out}", "0.005 x 0.005 x 0.005 m"),
    ("world-unknown-object", "world --object teapot --replay {out}", "unknown object"),
    # datasets
    ("generate-resume-broken-manifest", "generate --out {broken_manifest} --scenes 2", "manifest.json is broken"),
    ("train-broken-manifest", "train --data {broken_manifest} --out {out}", "manifest.json is broken"),
    ("train-truncated-shard", "train --data {truncated} --out {out}", "shard_00001.npz is unreadable"),
    ("train-empty-shard", "train --data {empty} --out {out}", "shard_00000.npz is empty"),
    ("train-missing-data", "train --data {root}/absent --out {out}", "no such dataset folder"),
    # checkpoints
    ("run-checkpoint-mismatch", "run --checkpoint {mismatched} --replay {out}", "16^3"),
    ("average-checkpoint-mismatch", "average {mismatched} {mismatched} --out {out}", "16^3"),
    ("train-init-mismatch", "train --data {data} --init {mismatched} --out {out}", "16^3"),
]


@pytest.mark.parametrize("argv, words", [pytest.param(argv, words, id=name) for name, argv, words in CASES])
def test_a_bad_input_is_one_line_and_exit_code_2_before_any_work(inputs, tmp_path, capsys, argv, words):
    out = tmp_path / "out"
    before = _snapshot(inputs["root"])
    start = time.perf_counter()
    code = cli.main(argv.format(out=out, **inputs).split())
    seconds = time.perf_counter() - start
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured.err
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert lines[0].startswith("vhgrasp ") and words in lines[0], lines[0]
    assert captured.out == ""
    assert not out.exists(), "a refused command left output behind"
    assert _snapshot(inputs["root"]) == before, "a refused command changed its inputs"
    assert seconds < QUICK_SECONDS, f"the answer took {seconds:.1f} s"


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_bad_option_is_one_line_in_a_subprocess_too(tmp_path):
    """The installed command (not only main()): argparse's usage block is not printed."""
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "apps.cli", "reconstruct", "--touches", "-1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "--touches" in result.stderr and "usage" not in result.stderr


def test_a_mesh_that_is_not_watertight_is_one_warning_line(inputs):
    """In a child process: pytest records warnings itself, the command prints them."""
    import subprocess
    import sys

    code = ("from apps import cli\nfrom vhgrasp.scene.objects import ObjectLibrary\n"
            f"with cli._one_line_warnings('world'):\n    ObjectLibrary({str(inputs['meshes'])!r}).load('open_box')\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vhgrasp world: warning:") and "not watertight" in lines[0]


def test_checkpoint_shapes_are_checked_at_load(inputs):
    from vhgrasp.learning.scorer import CheckpointError, load_checkpoint

    with pytest.raises(CheckpointError, match="16\\^3"):
        load_checkpoint(inputs["mismatched"])


# -- resume after a broken shard ---------------------------------------------------------

def _generate(out: Path):
    specs = plan_scenes(OBJECTS, 20, seed=7, scenes_per_variant=2)
    return generate_dataset(out, specs, synthetic_scene, scenes_per_shard=6, progress=False,
                            generation={"seed": 7, "objects": OBJECTS})


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_a_resumed_generation_after_a_broken_shard_equals_a_clean_run(tmp_path, damage):
    clean, resumed = tmp_path / "clean", tmp_path / "resumed"
    _generate(clean)
    _generate(resumed)
    broken = shard_path(resumed, 2)
    broken.write_bytes(broken.read_bytes()[:300] if damage == "truncated" else b"")
    manifest_before = (resumed / "manifest.json").read_text()
    with pytest.warns(UserWarning, match="shard_00002.npz"):
        summary = _generate(resumed)
    assert summary.shards_written == 1 and summary.shards_reused == 3
    names = sorted(p.name for p in clean.glob("shard_*.npz"))
    assert names == sorted(p.name for p in resumed.glob("shard_*.npz"))
    for name in names:
        with np.load(clean / name, allow_pickle=False) as a, np.load(resumed / name, allow_pickle=False) as b:
            assert a.files == b.files
            for key in a.files:
                assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), (name, key)
    assert (resumed / "manifest.json").read_text() == manifest_before == (clean / "manifest.json").read_text()
    assert read_dataset(resumed).num_samples == json.loads(manifest_before)["samples"]


def test_a_resume_that_fails_leaves_the_manifest_with_its_totals(tmp_path):
    out = tmp_path / "data"
    _generate(out)
    shard_path(out, 3).unlink()
    manifest_before = (out / "manifest.json").read_text()
    assert "samples" in json.loads(manifest_before)

    def failing_scene(spec):
        raise RuntimeError("the machine went away")

    failing_scene.__module__, failing_scene.__qualname__ = synthetic_scene.__module__, synthetic_scene.__qualname__
    failing_scene.settings = synthetic_scene.settings
    with pytest.raises(RuntimeError):
        generate_dataset(out, plan_scenes(OBJECTS, 20, seed=7, scenes_per_variant=2), failing_scene,
                         scenes_per_shard=6, progress=False, generation={"seed": 7, "objects": OBJECTS})
    assert (out / "manifest.json").read_text() == manifest_before


# -- configuration checks of the dataclasses ----------------------------------------------

def test_station_config_fields_are_checked_against_their_types(tmp_path):
    from systems.station import StationConfig
    from vhgrasp.config import ConfigError, load_config

    good = tmp_path / "good.yaml"
    good.write_text("plant:\n  time_step: 0.001\ncamera:\n  sensor:\n    z_near: 0.4\n    z_far: 3\n"
                    "  look_at: null\nfriction:\n  pad_table: 1\n")
    config = load_config(StationConfig, filename=good)
    assert config.plant.time_step == 0.001 and config.camera.look_at is None
    assert (config.camera.sensor.z_near, config.camera.sensor.z_far) == (0.4, 3.0)
    assert config.plant.contact_model == "hydroelastic_with_fallback"  # the rest of the plant as it was
    assert isinstance(config.friction.pad_table, float)
    bad = tmp_path / "bad.yaml"
    for text, words in (("table:\n  size: [1, 2]\n", "'table.size' must be a list of 3"),
                        ("robot: 3\n", "'robot' is a group of settings"),
                        ("meshcat: 1\n", "'meshcat' must be true or false"),
                        ("object_xy: [3, 0]\n", "off the table"),
                        ("plant:\n  contact_model: soft\n", "'plant.contact_model' must be one of"),
                        ("plant:\n  time_step: 0.05\n", "'plant.time_step' must be at most"),
                        ("camera:\n  sensor:\n    fps: 30\n", "'camera.sensor.fps' does not apply"),
                        ("camera:\n  sensor:\n    z_near: 4\n", "depth range"),
                        ("camera:\n  sensor:\n    focal: !Fov {x: 50}\n", "unknown tag !Fov"),
                        ("time_step: 0.001\n", "unknown setting 'time_step'")):
        bad.write_text(text)
        with pytest.raises(ConfigError, match=words) as error:
            load_config(StationConfig, filename=bad)
        assert str(bad) in str(error.value) and "\n" not in str(error.value)
