"""Bad input by kind (issue 31): each kind is one mechanism, and this table tries it on every
command it reaches.

    1  encodings and depth of input files (`vhgrasp.input_files`: a regular UTF-8 file of a
       bounded size; YAML of a bounded depth and expanded size) and bounded messages
       (`vhgrasp.messages.bounded`, every error line of `apps.cli.main`)
    2  meshes and numbers out of range (`vhgrasp.scene.objects.check_mesh`)
    3  damaged checkpoints, training states, shards and manifests (`vhgrasp.config.check_layout`
       on each; `vhgrasp.learning.dataset.read_shard`'s layout table)
    4  counts and indices in their documented ranges (`vhgrasp.config.counted` on the settings'
       fields: the options' types and the scenario check both read them)
    5  paths (`vhgrasp.config.check_path_text`, `check_output_folder`, `check_output_file`:
       empty, too long, under /proc, /sys or /dev, a file where a folder goes, a device or a
       pipe, which are never replaced)
    7  every line says what is wrong and what to do (a remedy besides the help pointer)

(Kinds 6, signals, and 8, secrets: tests/test_signals.py, tests/test_signed_files.py,
tests/test_numpy_loads.py.)

Each case runs `apps.cli.main` in this process, in a fresh working folder, and checks: exit
code 2, exactly one line on stderr, no traceback, at most `MAX_MESSAGE` characters, a remedy
word (`vhgrasp.messages.has_remedy`) before the help pointer, the expected words, nothing new
in the working folder and the inputs unchanged. The cases that need root (a device node made
with mknod) skip where it cannot be made. A few cases run the installed command in a
subprocess to time the up-front checks.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from apps import cli
from test_bad_inputs import _synthetic_dataset
from vhgrasp.messages import MAX_MESSAGE, has_remedy

ROOT = Path(__file__).resolve().parents[1]
# Options that make a case that slips through cheap (no simulation of many scenes or trials).
EVAL = "--trials 1 --touches 0 --scorer baseline --reachability none --no-progress"


# -- the inputs ---------------------------------------------------------------------------

def _ply(path: Path, vertices, faces) -> Path:
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x", "property float y",
             "property float z", f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(repr(float(v)) for v in vertex) for vertex in vertices]
    lines += ["3 " + " ".join(str(int(i)) for i in face) for face in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _meshes(root: Path) -> Path:
    """One mesh of each fault of kind 2, and a mesh name that is a folder."""
    import trimesh

    folder = root / "meshes"
    folder.mkdir()
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    vertices, faces = np.asarray(box.vertices), np.asarray(box.faces)
    bad_face, negative_face = faces.copy(), faces.copy()
    bad_face[3, 1], negative_face[0, 0] = 99, -1
    _ply(folder / "bad_face.ply", vertices, bad_face)
    _ply(folder / "negative_face.ply", vertices, negative_face)
    for name, value in (("huge_coordinate", 1e30), ("nan_coordinate", float("nan")), ("inf_coordinate", float("inf"))):
        changed = vertices.copy()
        changed[2, 1] = value
        _ply(folder / f"{name}.ply", changed, faces)
    _ply(folder / "millimetres.ply", vertices * 6000.0, faces)  # a 30 cm box in millimetres
    _ply(folder / "wider_than_the_table.ply", vertices * 30.0, faces)  # 1.5 m
    (folder / "a_folder.ply").mkdir()
    names = ["bad_face", "negative_face", "huge_coordinate", "nan_coordinate", "inf_coordinate", "millimetres",
             "wider_than_the_table", "a_folder"]
    (folder / "index.csv").write_text("name,file,category\n" + "".join(f"{n},{n}.ply,box\n" for n in names))
    return folder


def _dataset_variant(source: Path, out: Path, shard=None, manifest=None) -> Path:
    """A copy of `source` with shard 0's arrays changed by `shard(arrays)` and its manifest by
    `manifest(dict)`."""
    shutil.copytree(source, out)
    if shard is not None:
        path = out / "shard_00000.npz"
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
        shard(arrays)
        path.unlink()
        np.savez_compressed(path, **arrays)
    if manifest is not None:
        data = json.loads((out / "manifest.json").read_text())
        manifest(data)
        (out / "manifest.json").write_text(json.dumps(data))
    return out


def _checkpoints(root: Path) -> dict[str, Path]:
    """A random network's checkpoint, and copies of it damaged in one field each."""
    import torch

    from vhgrasp.learning.feature_config import FeatureConfig
    from vhgrasp.learning.scorer import GraspScorer, save_checkpoint

    folder = root / "checkpoints"
    good = save_checkpoint(folder / "random.pt", GraspScorer(), FeatureConfig(), extra={"epoch": 1})
    payload = torch.load(good, weights_only=True)

    def variant(name, change):
        damaged = {**payload, "meta": {**payload["meta"], "extra": dict(payload["meta"]["extra"])},
                   "feature_config": dict(payload["feature_config"]), "scorer_config": dict(payload["scorer_config"])}
        change(damaged)
        torch.save(damaged, folder / f"{name}.pt")

    variants = {
        "grid_size_text": lambda p: p["feature_config"].update(grid_size="32"),
        "side_text": lambda p: p["feature_config"].update(side="0.3"),
        "channels_number": lambda p: p["feature_config"].update(channels=5),
        "conv1_text": lambda p: p["scorer_config"].update(conv1="abc"),
        "pose_hidden_floats": lambda p: p["scorer_config"].update(pose_hidden=[64.5, 64.0]),
        "meta_text": lambda p: p.update(meta="not a mapping"),
        "extra_number": lambda p: p["meta"].update(extra=5),
        "epoch_text": lambda p: p["meta"]["extra"].update(epoch="one"),
        "gpis_kernel_number": lambda p: p["meta"]["extra"].update(gpis_config={"kernel": 3}),
        "gpis_unknown_field": lambda p: p["meta"]["extra"].update(gpis_config={"kernal": "thin_plate"}),
        "frame_text": lambda p: p.update(grasp_frame_in_palm="abc"),
        "frame_two_numbers": lambda p: p.update(grasp_frame_in_palm=[0.1, 0.2]),
        "version_text": lambda p: p.update(format_version="1"),
        "version_two": lambda p: p.update(format_version=2),
        "state_dict_number": lambda p: p.update(state_dict=5),
        "feature_config_list": lambda p: p.update(feature_config=[1, 2]),
    }
    for name, change in variants.items():
        variant(name, change)
    (folder / "truncated.pt").write_bytes(good.read_bytes()[:5000])
    (folder / "foreign.pt").write_text("not a checkpoint at all\n")
    np.save(folder / "numpy.npy", np.zeros(3))
    (folder / "a_folder.pt").mkdir()
    return {f"ckpt_{path.stem}": path for path in folder.iterdir()} | {"ckpt_numpy": folder / "numpy.npy"}


def _train_states(root: Path, checkpoint: Path) -> dict[str, Path]:
    """Output folders of a run to go on with (`train --resume`), each with a broken last.pt."""
    import torch

    from vhgrasp.learning.train import TRAIN_STATE_FORMAT, TRAIN_STATE_VERSION
    from vhgrasp.learning.train_config import TrainConfig

    state = {"format": TRAIN_STATE_FORMAT, "version": TRAIN_STATE_VERSION, "epoch": 0, "model": {}, "optimizer": {},
             "torch_rng": torch.get_rng_state(), "cuda_rng": None, "history": [], "best_loss": 1.0, "best_epoch": 0,
             "train_config": TrainConfig().to_dict(), "positive_weight": 1.0}
    folders = {}

    def run(name, write):
        folder = root / "runs" / name
        folder.mkdir(parents=True)
        write(folder / "last.pt")
        folders[f"run_{name}"] = folder

    run("truncated", lambda p: (torch.save(state, p), p.write_bytes(p.read_bytes()[:300])))
    run("foreign", lambda p: p.write_text("last epoch: 3\n"))
    run("scorer_checkpoint", lambda p: shutil.copy(checkpoint, p))
    run("epoch_text", lambda p: torch.save({**state, "epoch": "three"}, p))
    run("history_mapping", lambda p: torch.save({**state, "history": {"a": 1}}, p))
    run("version_two", lambda p: torch.save({**state, "version": 2}, p))
    run("other_settings", lambda p: torch.save({**state, "train_config": TrainConfig(learning_rate=0.5).to_dict()}, p))
    run("no_weights", lambda p: torch.save(state, p))
    run("state_folder", lambda p: p.mkdir())
    empty = root / "runs" / "without_state"
    empty.mkdir()
    folders["run_without_state"] = empty
    return folders


def _datasets(root: Path) -> dict[str, Path]:
    data = _synthetic_dataset(root / "data")
    found = {"data": data}

    def variant(name, shard=None, manifest=None):
        found[f"data_{name}"] = _dataset_variant(data, root / f"data_{name}", shard, manifest)

    def drop(key):
        return lambda arrays: arrays.pop(key)

    variant("pose_3x4", shard=lambda a: a.update(sample_pose=a["sample_pose"][:, :3, :]))
    variant("count_beyond_points", shard=lambda a: a.update(surface_count=a["surface_count"] + 10**6))
    variant("sample_scene_outside", shard=lambda a: a.update(sample_scene=a["sample_scene"] + 1000))
    variant("object_numbers", shard=lambda a: a.update(scene_object=np.arange(len(a["scene_object"]))))
    variant("label_text", shard=lambda a: a.update(sample_label=a["sample_label"].astype(str)))
    variant("missing_array", shard=drop("sample_pose"))
    variant("other_scene_count", shard=lambda a: a.update(scene_seed=a["scene_seed"][:-1]))
    variant("gpis_text", manifest=lambda m: m.update(gpis_config="thin plate"))
    variant("gpis_kernel_number", manifest=lambda m: m["gpis_config"].update(kernel=3))
    variant("touches_three", manifest=lambda m: m.update(touches=[1, 2, 3]))
    variant("objects_text", manifest=lambda m: m.update(objects="ball-a"))
    variant("shards_text", manifest=lambda m: m.update(scenes_per_shard="6"))
    variant("version_two", manifest=lambda m: m.update(format_version=2))
    variant("version_text", manifest=lambda m: m.update(format_version="1"))
    variant("version_missing", manifest=lambda m: m.pop("format_version"))
    shard_folder = _dataset_variant(data, root / "data_shard_folder")
    (shard_folder / "shard_00001.npz").unlink()
    (shard_folder / "shard_00001.npz").mkdir()
    found["data_shard_folder"] = shard_folder
    latin = _dataset_variant(data, root / "data_manifest_latin1")
    (latin / "manifest.json").write_bytes(b'{"format_version": 1, "objects": ["b\xe9b\xe9"]}')
    found["data_manifest_latin1"] = latin
    deep = _dataset_variant(data, root / "data_manifest_deep")
    (deep / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    found["data_manifest_deep"] = deep
    return found


def _yaml_files(root: Path) -> dict[str, Path]:
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(9))
    texts = {
        "latin1": "station:\n  object_name: b\xe9b\xe9\n".encode("latin-1"),
        "utf16": "station:\n  object_name: box\n".encode("utf-16"),
        "deep_flow": ("station: " + "[" * 5000 + "]" * 5000 + "\n").encode(),
        "deep_block": "".join(f"{'  ' * i}k{i}:\n" for i in range(200)).encode() + b"  " * 200 + b"v\n",
        "bomb": ("_templates:\n" + "".join("  " + line + "\n" for line in bomb.splitlines())).encode(),
        "nul": b"station:\n  object_name: box\x00\n",
        "huge": b"# " + b"x" * (5 * 2**20) + b"\n",
        "long_value": ("pipeline:\n  touches: " + "x" * 100_000 + "\n").encode(),
        "long_key": ("station:\n  " + "k" * 50_000 + ": 1\n").encode(),
        "undefined_alias": b"station: *nowhere\n",
    }
    files = {}
    for name, data in texts.items():
        files[f"yaml_{name}"] = root / f"{name}.yaml"
        files[f"yaml_{name}"].write_bytes(data)
    os.mkfifo(root / "fifo.yaml")
    files["yaml_fifo"] = root / "fifo.yaml"
    (root / "folder.yaml").mkdir()
    files["yaml_folder"] = root / "folder.yaml"
    return files


def _csv_files(root: Path) -> dict[str, Path]:
    latin_index = root / "index_latin1"
    latin_index.mkdir()
    (latin_index / "index.csv").write_bytes(b"name,file,category\nb\xe9b\xe9,b.ply,box\n")
    nul_index = root / "index_nul"
    nul_index.mkdir()
    (nul_index / "index.csv").write_bytes(b"name,file,category\nbox,b\x00.ply,box\n")
    index_folder = root / "index_is_a_folder"
    (index_folder / "index.csv").mkdir(parents=True)
    files = {"index_latin1": latin_index, "index_nul": nul_index, "index_folder": index_folder}
    for name, data in (("names_latin1", b"name\ncylinder\nd\xffill\n"), ("names_nul", b"name\ncyl\x00inder\n"),
                       ("names_cp1252", "name\ncylinder\n\u201csphere\u201d\n".encode("cp1252")),
                       ("names_huge_field", b'name\n"' + b"x" * 200_000 + b'"\n')):
        files[name] = root / f"{name}.csv"
        files[name].write_bytes(data)
    os.mkfifo(root / "names_fifo.csv")
    files["names_fifo"] = root / "names_fifo.csv"
    return files


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad_input_kinds")
    (root / "a_file.txt").write_text("not a folder\n")
    (root / "a_folder").mkdir()
    os.mkfifo(root / "a_fifo")
    os.symlink("/dev/null", root / "link_to_dev_null")
    found = {"root": root, "file": root / "a_file.txt", "folder": root / "a_folder", "fifo": root / "a_fifo",
             "link_to_dev_null": root / "link_to_dev_null", "meshes": _meshes(root)}
    found.update(_yaml_files(root))
    found.update(_csv_files(root))
    found.update(_datasets(root))
    found.update(_checkpoints(root))
    found.update(_train_states(root, found["ckpt_random"]))
    return found


# -- the cases ------------------------------------------------------------------------------
# (id, argv: a string split at spaces or a list of strings, each formatted with the inputs and
# {out}, a path in the working folder; words the line must hold)

LONG = "n" * 300
BOMB_TEXT = "{_a: &a [x,x,x,x,x,x,x,x,x],_b: &b [" + ",".join(["*a"] * 9) + "]," + ",".join(
    f"_{chr(99 + i)}: &{chr(99 + i)} [" + ",".join([f"*{chr(98 + i)}"] * 9) + "]" for i in range(8)) + "}"
DEEP_TEXT = "{station: " + "[" * 3000 + "]" * 3000 + "}"

KIND_1 = [
    # a scenario or station file that is not UTF-8, too deep, an alias bomb, not a text file
    *[(f"{c}-scenario-latin1", f"{c} --scenario {{yaml_latin1}} {o}", "not UTF-8 text (byte 0xe9 on line 2)")
      for c, o in (("world", "--replay {out}"), ("run", "--replay {out}"), ("reconstruct", "--out {out}"),
                   ("demo", "--replay {out}"), ("evaluate", "--out {out}"))],
    ("run-scenario-utf16", "run --scenario {yaml_utf16} --replay {out}", "not UTF-8 text"),
    *[(f"{c}-config-latin1", f"{c} --config {{yaml_latin1}} {o}", "not UTF-8 text")
      for c, o in (("world", "--replay {out}"), ("run", "--replay {out}"), ("reconstruct", "--out {out}"),
                   ("evaluate", "--out {out}"))],
    *[(f"{c}-scenario-deep-flow", f"{c} --scenario {{yaml_deep_flow}} {o}", "nests deeper than 64 levels")
      for c, o in (("world", "--replay {out}"), ("run", "--replay {out}"), ("reconstruct", "--out {out}"),
                   ("demo", "--replay {out}"), ("evaluate", "--out {out}"))],
    ("world-scenario-deep-block", "world --scenario {yaml_deep_block} --replay {out}", "nests deeper than 64"),
    ("evaluate-config-deep-block", "evaluate --config {yaml_deep_block} --out {out}", "nests deeper than 64"),
    *[(f"{c}-scenario-alias-bomb", f"{c} --scenario {{yaml_bomb}} {o}", "expands to more than 100000 values")
      for c, o in (("world", "--replay {out}"), ("run", "--replay {out}"), ("reconstruct", "--out {out}"),
                   ("demo", "--replay {out}"), ("evaluate", "--out {out}"))],
    ("run-config-alias-bomb", "run --config {yaml_bomb} --replay {out}", "expands to more than 100000"),
    ("world-scenario-text-alias-bomb", ["world", "--scenario-text", BOMB_TEXT, "--replay", "{out}"],
     "--scenario-text expands to more than 100000"),
    ("evaluate-scenario-text-alias-bomb", ["evaluate", "--scenario-text", BOMB_TEXT, "--out", "{out}"],
     "--scenario-text expands"),
    ("world-scenario-text-deep", ["world", "--scenario-text", DEEP_TEXT, "--replay", "{out}"], "nests deeper"),
    ("evaluate-scenario-text-deep", ["evaluate", "--scenario-text", DEEP_TEXT, "--out", "{out}"], "nests deeper"),
    ("run-scenario-nul", "run --scenario {yaml_nul} --replay {out}", "NUL characters"),
    ("run-scenario-huge", "run --scenario {yaml_huge} --replay {out}", "larger than 4 MiB"),
    ("run-scenario-fifo", "run --scenario {yaml_fifo} --replay {out}", "is a named pipe, not a regular file"),
    ("world-config-fifo", "world --config {yaml_fifo} --replay {out}", "is a named pipe"),
    ("evaluate-scenario-folder", "evaluate --scenario {yaml_folder} --out {out}", "is a folder, not a regular file"),
    ("world-scenario-dev-zero", "world --scenario /dev/zero --replay {out}", "is a character device"),
    ("run-scenario-undefined-alias", "run --scenario {yaml_undefined_alias} --replay {out}", "not valid YAML"),
    # nothing read runs code: Python's tags are not constructed (the folder they would make is not made)
    *[(f"{c}-scenario-text-python-tag-{i}", [c, "--scenario-text", text, *o.split()], "not valid YAML")
      for c, o in (("world", "--replay {out}.html"), ("evaluate", "--out {out}.report"))
      for i, text in enumerate(('{station: !!python/object/apply:os.mkdir ["{out}"]}',
                                '!!python/object/new:os.makedirs ["{out}"]', 'station: !!python/name:os.system'))],
    # values of megabytes, abbreviated in the one line
    ("run-scenario-long-value", "run --scenario {yaml_long_value} --replay {out}",
     "'pipeline.touches' must be an integer, got 'xxx"),
    ("world-scenario-long-key", "world --scenario {yaml_long_key} --replay {out}", "long_key.yaml"),
    ("world-scenario-text-long-object", ["world", "--scenario-text", "{station: {object_name: " + "x" * 20_000 + "}}",
                                         "--replay", "{out}"], "unknown object 'xxx"),
    ("evaluate-long-scorer", ["evaluate", "--scorer", "d" * 100_000, "--out", "{out}"], "--scorer 'ddd"),
    ("evaluate-long-touches", ["evaluate", "--touches", "1," * 50_000, "--out", "{out}"], "--touches '1,1,"),
    ("evaluate-long-names", ["evaluate", "--names", "q" * 50_000, "--out", "{out}"] + EVAL.split(), "unknown object"),
    ("run-long-scorer-choice", ["run", "--scorer", "s" * 100_000, "--replay", "{out}"], "invalid choice"),
    ("world-long-seed", ["world", "--seed", "9" * 5000, "--replay", "{out}"], "expected an integer, got '999"),
    # CSVs: an object index and object lists that are not UTF-8 or not text
    *[(f"{c}-index-latin1", f"{c} --objects {{index_latin1}} {o}", "index.csv is not UTF-8 text (byte 0xe9")
      for c, o in (("world", "--object x --replay {out}"), ("run", "--object x --replay {out}"),
                   ("reconstruct", "--object x --out {out}"), ("evaluate", "--out {out}"),
                   ("generate", "--out {out} --scenes 1"), ("objects", ""))],
    ("objects-index-nul", "objects --objects {index_nul}", "NUL characters"),
    ("world-index-folder", "world --objects {index_folder} --object x --replay {out}", "is a folder, not a regular"),
    ("evaluate-names-latin1", "evaluate --names {names_latin1} --out {out}", "is not UTF-8 text (byte 0xff on line 3)"),
    ("generate-names-latin1", "generate --names {names_latin1} --out {out} --scenes 1", "is not UTF-8 text"),
    ("evaluate-names-cp1252", "evaluate --names {names_cp1252} --out {out}", "is not UTF-8 text (byte 0x93"),
    ("evaluate-names-nul", "evaluate --names {names_nul} --out {out}", "NUL characters"),
    ("evaluate-names-fifo", "evaluate --names {names_fifo} --out {out}", "is a named pipe"),
    ("generate-names-huge-field", "generate --names {names_huge_field} --out {out} --scenes 1", "not a readable CSV"),
    # a manifest that is not UTF-8, or JSON nested a hundred thousand levels
    ("train-manifest-latin1", "train --data {data_manifest_latin1} --out {out}", "is not UTF-8 text"),
    ("train-manifest-deep", "train --data {data_manifest_deep} --out {out}", "manifest.json is broken"),
    ("generate-resume-manifest-latin1", "generate --out {data_manifest_latin1} --scenes 1", "is not UTF-8 text"),
]

MESH_FAULTS = {
    "bad_face": "faces name vertices that do not exist (the first: face 3 names vertex 99",
    "negative_face": "faces name vertices that do not exist (the first: face 0 names vertex -1",
    "huge_coordinate": "coordinates up to 1e+30 m",
    "nan_coordinate": "vertices are NaN or infinite",
    "inf_coordinate": "vertices are NaN or infinite",
    "millimetres": "coordinates up to 150 m",
    "wider_than_the_table": "1.5 x 1.5 x 1.5 m, larger than the station takes",
    "a_folder": "a_folder.ply is a folder, not a mesh file",
}
MESH_COMMANDS = (("world", "--object {name} --replay {{out}}"), ("reconstruct", "--object {name} --out {{out}}"),
                 ("run", "--object {name} --scorer baseline --replay {{out}}"),
                 ("evaluate", "--names {name} --out {{out}} " + EVAL),
                 ("generate", "--names {name} --out {{out}} --scenes 1"))
KIND_2 = [(f"{c}-mesh-{name}", f"{c} --objects {{meshes}} {o.format(name=name)}", [f"{name}.ply", fault])
          for name, fault in MESH_FAULTS.items() for c, o in MESH_COMMANDS]

CHECKPOINT_FAULTS = {
    "grid_size_text": "'feature_config.grid_size' must be an integer, got '32'",
    "side_text": "'feature_config.side' must be a finite number, got '0.3'",
    "channels_number": "'feature_config.channels' must be a list",
    "conv1_text": "'scorer_config.conv1' must be a list",
    "pose_hidden_floats": "'scorer_config.pose_hidden[0]' must be an integer, got 64.5",
    "meta_text": "'meta' must be a mapping",
    "extra_number": "'extra' must be a mapping",
    "epoch_text": "'epoch' must be an integer, got 'one'",
    "gpis_kernel_number": "'gpis_config.kernel' must be a string, got 3",
    "gpis_unknown_field": "unknown setting 'gpis_config.kernal'",
    "frame_text": "'grasp_frame_in_palm' must be a list",
    "frame_two_numbers": "'grasp_frame_in_palm' must be a list of 3 values",
    "version_text": "format version '1'",
    "version_two": "format version 2",
    "state_dict_number": "'state_dict' must be a mapping",
    "feature_config_list": "'feature_config' is a group of settings",
    "truncated": "is not a readable scorer checkpoint (truncated",
    "foreign": "is not a readable scorer checkpoint",
    "numpy": "is not a readable scorer checkpoint",
    "a_folder": "is a folder, not a",
}
KIND_3 = [
    *[(f"run-checkpoint-{name}", f"run --checkpoint {{ckpt_{name}}} --replay {{out}}", words)
      for name, words in CHECKPOINT_FAULTS.items()],
    *[(f"evaluate-checkpoint-{name}", f"evaluate --checkpoint {{ckpt_{name}}} --out {{out}} --scorer dnn --trials 1",
       CHECKPOINT_FAULTS[name]) for name in ("grid_size_text", "meta_text", "truncated", "gpis_kernel_number")],
    *[(f"average-checkpoint-{name}", f"average {{ckpt_random}} {{ckpt_{name}}} --out {{out}}", CHECKPOINT_FAULTS[name])
      for name in ("channels_number", "epoch_text", "foreign", "frame_two_numbers", "version_two")],
    *[(f"train-init-{name}", f"train --data {{data}} --init {{ckpt_{name}}} --out {{out}} --epochs 1 --no-progress",
       CHECKPOINT_FAULTS[name]) for name in ("conv1_text", "extra_number", "truncated")],
    ("train-init-folder", "train --data {data} --init {ckpt_a_folder} --out {out}", "is a folder, not a checkpoint"),
    # train --resume from a last.pt that cannot be gone on with
    ("train-resume-truncated", "train --data {data} --out {run_truncated} --resume --no-progress",
     "is not a readable training state (truncated"),
    ("train-resume-foreign", "train --data {data} --out {run_foreign} --resume --no-progress",
     "is not a readable training state"),
    ("train-resume-scorer-checkpoint", "train --data {data} --out {run_scorer_checkpoint} --resume --no-progress",
     "not a vhgrasp training state of version 1 (a scorer checkpoint goes to --init)"),
    ("train-resume-epoch-text", "train --data {data} --out {run_epoch_text} --resume --no-progress",
     "'epoch' must be an integer, got 'three'"),
    ("train-resume-history-mapping", "train --data {data} --out {run_history_mapping} --resume --no-progress",
     "'history' must be a list"),
    ("train-resume-version-two", "train --data {data} --out {run_version_two} --resume --no-progress",
     "not a vhgrasp training state of version 1"),
    ("train-resume-other-settings", "train --data {data} --out {run_other_settings} --resume --no-progress",
     "--resume with other settings"),
    ("train-resume-no-weights", "train --data {data} --out {run_no_weights} --resume --no-progress",
     "does not fit this network"),
    ("train-resume-state-folder", "train --data {data} --out {run_state_folder} --resume",
     "last.pt is a folder, not a training state"),
    ("train-resume-without-state", "train --data {data} --out {run_without_state} --resume",
     "last.pt is no training state"),
    ("train-resume-fresh-out", "train --data {data} --out {out} --resume", "is no training state"),
    # shards of another layout, a shard that is a folder
    ("train-shard-pose-3x4", "train --data {data_pose_3x4} --out {out}",
     "is of another layout (its sample_pose has shape"),
    ("train-shard-count-beyond", "train --data {data_count_beyond_points} --out {out}",
     "surface_count counts lie outside"),
    ("train-shard-sample-scene", "train --data {data_sample_scene_outside} --out {out}",
     "sample_scene indexes outside its"),
    ("train-shard-object-numbers", "train --data {data_object_numbers} --out {out}",
     "its scene_object holds int64 values, not strings"),
    ("train-shard-label-text", "train --data {data_label_text} --out {out}", "sample_label holds"),
    ("train-shard-missing-array", "train --data {data_missing_array} --out {out}", "lacks the arrays sample_pose"),
    ("train-shard-scene-count", "train --data {data_other_scene_count} --out {out}",
     "scene_seed has shape ("),
    ("train-val-shard-pose-3x4", "train --data {data} --val {data_pose_3x4} --out {out}", "is of another layout"),
    ("train-shard-folder", "train --data {data_shard_folder} --out {out}", "shard_00001.npz is a folder, not a shard"),
    ("train-joined-shard-folder", "train --data {data},{data_shard_folder} --out {out}", "is a folder, not a shard"),
    ("generate-resume-shard-folder", "generate --out {data_shard_folder} --scenes 12", "is a folder, not a shard"),
    ("generate-replan-shard-folder", "generate --replan-from {data_shard_folder} --out {out}", "is a folder"),
    ("generate-replan-pose-3x4", "generate --replan-from {data_pose_3x4} --out {out}", "is of another layout"),
    # manifests with a field of the wrong type or another format version
    ("train-manifest-gpis-text", "train --data {data_gpis_text} --out {out}", "'gpis_config' is a group of settings"),
    ("train-manifest-gpis-kernel", "train --data {data_gpis_kernel_number} --out {out}",
     "'gpis_config.kernel' must be a string"),
    ("train-manifest-touches-three", "train --data {data_touches_three} --out {out}",
     "'touches' must be a list of 2 values"),
    ("train-manifest-objects-text", "train --data {data_objects_text} --out {out}", "'objects' must be"),
    ("train-manifest-shards-text", "train --data {data_shards_text} --out {out}",
     "'scenes_per_shard' must be an integer"),
    ("train-manifest-version-two", "train --data {data_version_two} --out {out}", "dataset format version 2"),
    ("train-manifest-version-text", "train --data {data_version_text} --out {out}",
     "'format_version' must be an integer"),
    ("train-manifest-version-missing", "train --data {data_version_missing} --out {out}",
     "dataset format version None"),
    ("train-val-manifest-version-two", "train --data {data} --val {data_version_two} --out {out}", "format version 2"),
    ("generate-resume-manifest-version-two", "generate --out {data_version_two} --scenes 12", "format version 2"),
    ("generate-replan-manifest-gpis", "generate --replan-from {data_gpis_kernel_number} --out {out}",
     "'gpis_config.kernel' must be a string"),
]

KIND_4 = [
    # options of the command line
    *[(f"evaluate-{option.strip('-')}-{value}", f"evaluate {option} {value} --out {{out}}", f"argument {option}")
      for option, value in (("--trials", "0"), ("--trials", "-1"), ("--trials", "10000000000000"), ("--trials", "1e13"),
                            ("--trials", "two"), ("--top-k", "0"), ("--top-k", "100000"), ("--seed", "-1"),
                            ("--seed", "4294967296"), ("--check-top", "0"), ("--check-top", "1000"),
                            ("--perturbations", "0"), ("--perturbations", "1000000"))],
    *[(f"evaluate-workers-{value}", f"evaluate --workers {value} --out {{out}}", "--workers")
      for value in ("0", "-1", "1000000", "two")],
    *[(f"evaluate-touches-{value}", f"evaluate --touches {value} --out {{out}}", "--touches")
      for value in ("99", "-1", "0..99", "5..1", "1,1", "0..1000000000", "1..", "one")],
    *[(f"generate-{option.strip('-')}-{value}", f"generate {option} {value} --out {{out}}", f"argument {option}")
      for option, value in (("--scenes", "0"), ("--scenes", "10000000000000"), ("--scenes", "1e13"), ("--seed", "-1"),
                            ("--workers", "0"), ("--workers", "1000"), ("--scenes-per-shard", "0"),
                            ("--scenes-per-variant", "0"), ("--max-samples-per-scene", "0"))],
    *[(f"train-{option.strip('-')}-{value}", f"train --data {{data}} {option} {value} --out {{out}}",
       f"argument {option}")
      for option, value in (("--epochs", "0"), ("--epochs", "10000000"), ("--batch-size", "0"), ("--seed", "-1"),
                            ("--max-train-samples", "0"), ("--max-val-samples", "0"), ("--cpu-threads", "0"),
                            ("--loader-workers", "-1"), ("--loader-workers", "10000"), ("--lr", "nan"),
                            ("--dropout", "1"))],
    ("run-touches-99", "run --touches 99 --replay {out}", "argument --touches: invalid choice: 99"),
    ("run-touches-negative", "run --touches -1 --replay {out}", "argument --touches"),
    ("run-seed-negative", "run --seed -1 --replay {out}", "argument --seed"),
    ("run-seed-beyond-32-bits", "run --seed 4294967296 --replay {out}", "argument --seed"),
    ("world-seed-huge", "world --seed 1099511627776 --replay {out}", "argument --seed"),
    ("world-yaw-infinite", "world --grasp-yaw inf --replay {out}", "argument --grasp-yaw"),
    ("reconstruct-touches-six", "reconstruct --touches 6 --out {out}", "argument --touches"),
    # the same counts from a scenario: the ranges their fields declare
    *[(f"evaluate-scenario-{name}", ["evaluate", "--scenario-text", text, "--out", "{out}"], words)
      for name, text, words in (
          ("touches-99", "{evaluation: {touches: [1, 99]}}", "'evaluation.touches' is 99, outside its range 0..20"),
          ("touches-negative", "{evaluation: {touches: [-1]}}", "'evaluation.touches' is -1"),
          ("trials-huge", "{evaluation: {trials: 10000000000000}}", "'evaluation.trials' is 10000000000000"),
          ("trials-zero", "{evaluation: {trials: 0}}", "'evaluation.trials' is 0, outside its range 1..10000"),
          ("top-k-zero", "{evaluation: {top_k_reachability: 0}}", "'evaluation.top_k_reachability' is 0"),
          ("seed-negative", "{evaluation: {seed: -5}}", "'evaluation.seed' is -5"),
          ("perturbations-zero", "{evaluation: {perturbations: 0}}", "'evaluation.perturbations' is 0"),
          ("mesh-resolution-huge", "{evaluation: {mesh_resolution: 100000}}", "'evaluation.mesh_resolution'"),
          ("check-top-zero", "{evaluation: {estimate_check: {top_k: 0}}}", "'evaluation.estimate_check.top_k' is 0"),
          ("object-seed-negative", "{station: {object_seed: -1}}", "'station.object_seed' is -1"))],
    *[(f"run-scenario-{name}", ["run", "--scenario-text", text, "--replay", "{out}"], words)
      for name, text, words in (
          ("touches-99", "{pipeline: {touches: 99}}", "'pipeline.touches' is 99, outside its range 0..5"),
          ("touches-negative", "{pipeline: {touches: -1}}", "'pipeline.touches' is -1"),
          ("seed-negative", "{pipeline: {seed: -1}}", "'pipeline.seed' is -1"),
          ("select-top-k-zero", "{pipeline: {select_top_k: 0}}", "'pipeline.select_top_k' is 0"),
          ("select-deeper-top-k-zero", "{pipeline: {select_deeper_top_k: 0}}", "'pipeline.select_deeper_top_k' is 0"),
          ("approach-extra-travel-negative", "{pipeline: {controller: {approach_extra_travel: -0.01}}}",
           "approach_extra_travel must be in [0, 0.05] m, got -0.01"),
          ("max-hold-load-drift-zero", "{pipeline: {controller: {max_hold_load_drift: 0.0}}}",
           "max_hold_load_drift must be a positive load (N) or null, got 0.0"),
          ("touch-ik-restarts-negative", "{pipeline: {controller: {touch_ik_restarts: -1}}}",
           "controller.touch_ik_restarts must be in 0..100, got -1"),
          ("object-seed-huge", "{station: {object_seed: 99999999999}}", "'station.object_seed' is 99999999999"))],
    ("world-scenario-object-seed", ["world", "--scenario-text", "{station: {object_seed: -3}}", "--replay", "{out}"],
     "'station.object_seed' is -3"),
]

OUT_OPTIONS = {  # command -> (the output option, the rest of a command line that would run)
    "reconstruct": ("--out", ""), "run": ("--replay", "--scorer baseline"), "world": ("--replay", ""),
    "generate": ("--out", "--scenes 1"), "train": ("--out", "--data {data}"),
    "average": ("--out", "{ckpt_random} {ckpt_random}"), "evaluate": ("--out", EVAL),
}
KIND_5 = [
    *[(f"{c}-{option.strip('-')}-empty", [c, *rest.split(), option, ""], "the path is empty")
      for c, (option, rest) in OUT_OPTIONS.items()],
    ("run-figure-empty", ["run", "--figure", "", "--replay", "{out}"], "the path is empty"),
    ("evaluate-cache-empty", ["evaluate", "--cache", "", "--out", "{out}"], "the path is empty"),
    ("evaluate-scenario-empty", ["evaluate", "--scenario", "", "--out", "{out}"], "the path is empty"),
    *[(f"{c}-{option.strip('-')}-too-long", f"{c} {rest} {option} {{root}}/{LONG}", "longer than the file system takes")
      for c, (option, rest) in OUT_OPTIONS.items()],
    ("evaluate-out-path-too-long", "evaluate --out " + "/".join(["d" * 200] * 25), "the path is"),
    *[(f"{c}-{option.strip('-')}-under-proc", f"{c} {rest} {option} /proc/vhgrasp-out", "is under /proc")
      for c, (option, rest) in OUT_OPTIONS.items()],
    ("world-replay-proc-sys", "world --replay /proc/sys/kernel/hostname", "is under /proc"),
    ("evaluate-out-under-sys", "evaluate --out /sys/kernel/vhgrasp", "is under /sys"),
    ("train-out-under-sys", "train --data {data} --out /sys/vhgrasp", "is under /sys"),
    *[(f"{c}-{option.strip('-')}-dev-null", f"{c} {rest} {option} /dev/null", "is under /dev")
      for c, (option, rest) in OUT_OPTIONS.items()],
    ("run-figure-dev-null", "run --figure /dev/null --replay {out}", "is under /dev"),
    ("evaluate-cache-dev-null", "evaluate --cache /dev/null --out {out}", "is under /dev"),
    ("run-replay-dev-stdout", "run --replay /dev/stdout", "is under"),
    ("world-replay-link-to-dev-null", "world --replay {link_to_dev_null}", "is under /dev"),
    *[(f"{c}-{option.strip('-')}-fifo", f"{c} {rest} {option} {{fifo}}", "is a named pipe")
      for c, (option, rest) in OUT_OPTIONS.items()],
    ("run-figure-fifo", "run --figure {fifo} --replay {out}", "is a named pipe, not a regular file"),
    # a regular file where a folder goes (and a folder where a file goes)
    ("generate-out-is-a-file", "generate --out {file} --scenes 1", "is an existing file, not a folder"),
    ("train-out-is-a-file", "train --data {data} --out {file}", "is an existing file, not a folder"),
    ("evaluate-cache-is-a-file", "evaluate --cache {file} --out {out}", "is an existing file, not a folder"),
    ("reconstruct-out-under-a-file", "reconstruct --out {file}/sub", "is a file, not a folder"),
    ("average-out-is-a-folder", "average {ckpt_random} {ckpt_random} --out {folder}", "is a folder"),
    ("run-figure-is-a-folder", "run --figure {folder} --replay {out}", "is a folder"),
]


def _params(kind: int, cases: list) -> list:
    return [pytest.param(argv, words, id=f"kind{kind}-{case_id}") for case_id, argv, words in cases]


CASES = (_params(1, KIND_1) + _params(2, KIND_2) + _params(3, KIND_3) + _params(4, KIND_4) + _params(5, KIND_5))


def _snapshot(root: Path) -> dict[str, tuple]:
    """What is in `root`: each entry's kind, and a file's size and modification time."""
    found = {}
    for path in sorted(root.rglob("*")):
        info = path.lstat()
        found[str(path.relative_to(root))] = (stat.S_IFMT(info.st_mode), info.st_size if path.is_file() else 0,
                                              info.st_mtime_ns if stat.S_ISREG(info.st_mode) else 0)
    return found


def _argv(argv, inputs: dict, out: Path) -> list[str]:
    """`argv` (split at spaces when a string) with each {name} of `inputs` (and {out}) put in;
    other braces (YAML in --scenario-text) stay."""
    values = {**inputs, "out": out}
    parts = argv.split() if isinstance(argv, str) else argv
    return [re.sub(r"\{(\w+)\}", lambda m: str(values[m[1]]) if m[1] in values else m[0], part) for part in parts]


def assert_one_remedied_line(code: int, err: str, words) -> str:
    """The checks of every case: exit code 2 and one bounded line saying what to do."""
    lines = err.strip().splitlines()
    assert code == 2, err[:1000]
    assert len(lines) == 1 and err.endswith("\n"), err[:1000]
    line = lines[0]
    assert "Traceback" not in err and line.startswith("vhgrasp "), line
    assert len(line) <= MAX_MESSAGE, f"{len(line)} characters: {line}"
    described = line.split("; see `vhgrasp")[0]
    assert has_remedy(described), f"no remedy: {line}"
    for word in [words] if isinstance(words, str) else words:
        assert word in line, f"{word!r} not in {line!r}"
    return line


@pytest.mark.parametrize("argv, words", CASES)
def test_a_bad_input_is_one_line_with_a_remedy_and_exit_code_2(inputs, tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    before, inputs_before = _snapshot(tmp_path), _snapshot(inputs["root"])
    code = cli.main(_argv(argv, inputs, out))
    captured = capsys.readouterr()
    assert_one_remedied_line(code, captured.err, words)
    assert _snapshot(tmp_path) == before, "a refused command left something in the working folder"
    assert _snapshot(inputs["root"]) == inputs_before, "a refused command changed its inputs"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_the_table_holds_150_cases_over_the_kinds():
    kinds = {param.id.split("-")[0] for param in CASES}
    assert len(CASES) >= 150 and kinds == {"kind1", "kind2", "kind3", "kind4", "kind5"}, (len(CASES), kinds)
    assert len({param.id for param in CASES}) == len(CASES)


# -- device nodes: never written, never replaced --------------------------------------------

@pytest.fixture
def device_node(tmp_path) -> Path:
    """A character device like /dev/null (1, 3), made in the test's folder (root only)."""
    node = tmp_path / "null-device"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError) as error:
        pytest.skip(f"cannot make a device node here ({error})")
    return node


@pytest.mark.parametrize("command, option, rest", [
    ("evaluate", "--out", EVAL.split()), ("generate", "--out", ["--scenes", "1"]), ("reconstruct", "--out", []),
    ("run", "--replay", ["--scorer", "baseline"]), ("run", "--figure", ["--replay", "{out}"]),
    ("world", "--replay", []), ("average", "--out", ["{ckpt_random}", "{ckpt_random}"]),
    ("train", "--out", ["--data", "{data}"])])
def test_a_device_node_as_an_output_is_left_a_device(inputs, device_node, tmp_path, monkeypatch, capsys, command,
                                                      option, rest):
    monkeypatch.chdir(tmp_path)
    code = cli.main([command, *_argv(rest, inputs, tmp_path / "out"), option, str(device_node)])
    assert_one_remedied_line(code, capsys.readouterr().err, "is a character device")
    assert stat.S_ISCHR(os.lstat(device_node).st_mode), "the device node was replaced"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null-device"]


def test_evaluate_out_dev_null_as_root_leaves_dev_null_a_character_device(capsys, tmp_path, monkeypatch):
    if os.geteuid() != 0:
        pytest.skip("the case of issue 31 is root's (only root could replace /dev/null)")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["evaluate", "--out", "/dev/null", *EVAL.split()]) == 2
    assert_one_remedied_line(2, capsys.readouterr().err, "/dev/null")
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    assert list(tmp_path.iterdir()) == []


def test_the_atomic_writes_refuse_to_replace_a_pipe(tmp_path):
    """The last guard, below the up-front checks: a writer never renames a file over a device,
    a pipe or a socket."""
    from vhgrasp.atomic import atomic_write_text
    from vhgrasp.config import ConfigError

    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(ConfigError, match="is a named pipe, not a regular file"):
        atomic_write_text(tmp_path / "pipe", "text")
    assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe").st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


# -- kind 1 below the commands: the mechanisms themselves -----------------------------------

def test_messages_are_bounded_and_keep_their_remedy():
    from vhgrasp.messages import abbreviate, bounded

    line = bounded("x" * 10_000 + " is wrong; give a shorter one", prefix="vhgrasp run: ")
    assert len(line) <= MAX_MESSAGE and line.startswith("vhgrasp run: xxx") and line.endswith("; give a shorter one")
    assert bounded("a\nb\n  c") == "a b c"
    assert bounded("no advice here", fallback="see `vhgrasp run --help`").endswith("; see `vhgrasp run --help`")
    deep = []
    for _ in range(10_000):
        deep = [deep, deep]  # 2^10000 leaves if expanded
    start = time.perf_counter()
    assert len(abbreviate(deep)) <= 60 and len(abbreviate("y" * 10**7)) <= 60
    assert time.perf_counter() - start < 0.5


def test_yaml_checks_walk_events_without_building_the_document():
    from vhgrasp.config import ConfigError
    from vhgrasp.input_files import MAX_YAML_DEPTH, check_yaml_text

    check_yaml_text("a: [1, 2, {b: 3}]\n_anchors: &x {c: 1}\nd: *x\n", "ok", ConfigError)
    check_yaml_text("a:" + " [" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1), "ok", ConfigError)
    with pytest.raises(ConfigError, match="nests deeper than 64"):
        check_yaml_text("a:" + " [" * MAX_YAML_DEPTH + "]" * MAX_YAML_DEPTH, "x", ConfigError)
    levels = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 10)}]\n" for i in range(9))
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="expands to more than 100000 values"):
        check_yaml_text(levels, "bomb", ConfigError)
    assert time.perf_counter() - start < 0.5


def test_a_bom_is_accepted_and_utf8_names_load(tmp_path):
    from vhgrasp.scene.objects import names_from_csv

    path = tmp_path / "names.csv"
    path.write_bytes("\ufeffname\ncylinder\nsph\u00e8re\n".encode("utf-8"))
    assert names_from_csv(path) == ["cylinder", "sph\u00e8re"]


# -- kind 2 below the commands ---------------------------------------------------------------

def test_one_mesh_check_names_the_file_and_the_fault():
    from vhgrasp.scene.objects import ObjectError, check_mesh

    vertices = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]], float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    check_mesh(vertices, faces, "tetra.ply")
    for changed_vertices, changed_faces, words in (
            (vertices, faces + 4, "face 0 names vertex 4 of 0..3"),
            (vertices * 1e31, faces, r"coordinates up to 5e\+29 m"),
            (np.vstack([vertices[:3], [np.nan, 0, 0]]), faces, "1 of 4 vertices are NaN"),
            (vertices * 20, faces, "larger than the station takes"),
            (vertices, faces[:0], "no triangles")):
        with pytest.raises(ObjectError, match=words) as error:
            check_mesh(changed_vertices, changed_faces, "tetra.ply")
        assert str(error.value).startswith("tetra.ply: ") and "\n" not in str(error.value)


# -- kind 3 below the commands ---------------------------------------------------------------

def test_a_random_network_is_named_when_it_is_used(inputs, tmp_path):
    """A checkpoint that records no training epoch is said to be one (for every command: run,
    demo and evaluate, fc and lift, read the network through `apps.cli._check_network`)."""
    from vhgrasp.learning.scorer import load_checkpoint, save_checkpoint, untrained_note

    _, _, trained_meta = load_checkpoint(inputs["ckpt_random"])  # saved with an epoch
    assert untrained_note(inputs["ckpt_random"], trained_meta) is None
    from vhgrasp.learning.feature_config import FeatureConfig
    from vhgrasp.learning.scorer import GraspScorer

    untrained = save_checkpoint(tmp_path / "untrained.pt", GraspScorer(), FeatureConfig())
    with pytest.warns(UserWarning, match="records no training epoch: its network may hold random weights"):
        cli._check_network(untrained)


# -- kind 7: up-front checks answer quickly, the heavy stack not imported -----------------

UP_FRONT = [
    ["evaluate", "--trials", "-1"], ["evaluate", "--touches", "0..99"], ["evaluate", "--top-k", "0"],
    ["evaluate", "--seed", "-3"], ["evaluate", "--out", "/dev/null"], ["generate", "--scenes", "10000000000000",
                                                                       "--out", "x"],
    ["train", "--data", "d", "--epochs", "0", "--out", "x"], ["run", "--replay", "/proc/x"],
]


@pytest.mark.parametrize("argv", UP_FRONT, ids=lambda argv: " ".join(argv))
def test_an_up_front_check_answers_without_the_heavy_stack(argv, tmp_path):
    """The command in a fresh interpreter: the answer within 2 s (0.25-0.3 s measured beside a running
    evaluation) and none of torch, pydrake, trimesh, scipy imported before it (the child lists its
    modules at exit)."""
    probe = ("import atexit, sys\n"
             "atexit.register(lambda: print(sorted({m.split('.')[0] for m in sys.modules} & "
             "{'torch', 'pydrake', 'trimesh', 'scipy', 'numba', 'matplotlib'}), file=sys.stderr))\n"
             "from apps.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", probe, *argv], cwd=tmp_path, capture_output=True, text=True,
                            timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    seconds = time.perf_counter() - start
    error_line, imported = result.stderr.strip().splitlines()
    assert_one_remedied_line(result.returncode, error_line + "\n", "vhgrasp")
    assert imported == "[]", imported
    assert seconds < 2.0, f"{seconds:.1f} s"  # 0.25-0.3 s measured beside an evaluation on 2 cores
    assert list(tmp_path.iterdir()) == []
