"""Training-data generation: plans, atomic shards, resume after a kill, workers, Ray, reading back."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from vhgrasp.learning import dataset
from vhgrasp.learning.dataset import (
    DatasetError, SceneSpec, generate_dataset, plan_scenes, read_dataset, scene_feature_extractor, scene_gpis,
    select_objects, shard_path, synthetic_scene, write_shard,
)
from vhgrasp.paths import shared_objects_dir

OBJECTS = ["ball-a", "ball-b", "unseeable-c"]
GENERATION = {"seed": 7, "objects": OBJECTS}


def make(out, n=20, workers=1, **kwargs):
    specs = plan_scenes(OBJECTS, n, seed=7, scenes_per_variant=2)
    return generate_dataset(out, specs, kwargs.pop("scene_fn", synthetic_scene), scenes_per_shard=6,
                            workers=workers, progress=False, generation=GENERATION, **kwargs)


def assert_same_tables(a, b):
    assert a.arrays.keys() == b.arrays.keys()
    for key, value in a.arrays.items():
        assert value.shape == b.arrays[key].shape, key
        assert np.array_equal(value, b.arrays[key], equal_nan=value.dtype.kind == "f"), key
    assert a.skipped == b.skipped


_calls = {"count": 0}


def dying_scene(spec: SceneSpec) -> dict:
    """synthetic_scene that kills the process (SystemExit) at its 9th scene."""
    _calls["count"] += 1
    if _calls["count"] == 9:
        raise SystemExit("killed")
    return synthetic_scene(spec)


# The killed run must look like the same generator to the resume check (it runs in-process,
# so nothing pickles it by name).
dying_scene.__module__, dying_scene.__qualname__ = synthetic_scene.__module__, synthetic_scene.__qualname__
dying_scene.settings = synthetic_scene.settings


def test_plan_is_deterministic_extends_and_groups_variants():
    a = plan_scenes(OBJECTS, 12, seed=3, scenes_per_variant=3)
    assert a == plan_scenes(OBJECTS, 12, seed=3, scenes_per_variant=3)
    assert plan_scenes(OBJECTS, 20, seed=3, scenes_per_variant=3)[:12] == a  # longer plans extend shorter ones
    assert a != plan_scenes(OBJECTS, 12, seed=4, scenes_per_variant=3)
    assert [s.index for s in a] == list(range(12))
    for group in range(4):
        members = a[3 * group:3 * group + 3]
        assert len({(s.object_name, s.object_seed) for s in members}) == 1
        assert len({s.seed for s in members}) == 3
    # each cycle of 3 groups visits every object once
    assert sorted(a[3 * g].object_name for g in range(3)) == sorted(OBJECTS)
    assert all(1 <= s.touches <= 5 for s in plan_scenes(OBJECTS, 200, seed=1))
    assert {s.touches for s in plan_scenes(OBJECTS, 200, seed=1)} == {1, 2, 3, 4, 5}


def test_plan_refuses_bad_input():
    with pytest.raises(DatasetError, match="no objects"):
        plan_scenes([], 3, 0)
    with pytest.raises(DatasetError, match="touches"):
        plan_scenes(OBJECTS, 3, 0, touches=(3, 1))


def test_round_trip_shards_skips_and_manifest(tmp_path):
    summary = make(tmp_path)
    tables = read_dataset(tmp_path)
    assert sorted(p.name for p in tmp_path.glob("shard_*.npz")) == [f"shard_{k:05d}.npz" for k in range(4)]
    assert summary.scenes_done + summary.scenes_skipped == 20
    assert summary.scenes_skipped > 0 and all("not seen" in s["reason"] for s in tables.skipped)
    assert {s["object"] for s in tables.skipped} == {"unseeable-c"}
    assert tables.num_scenes == summary.scenes_done and tables.num_samples == summary.samples
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["format_version"] == 1 and manifest["samples"] == summary.samples
    assert len(manifest["skipped"]) == summary.scenes_skipped
    assert "gpis_config" in manifest and manifest["scenes_per_shard"] == 6
    # scene indices made global: each sample's scene matches the record it came from
    specs = {s.index: s for s in plan_scenes(OBJECTS, 20, seed=7, scenes_per_variant=2)}
    for i in range(tables.num_scenes):
        spec = specs[int(tables.scene_index[i])]
        record = synthetic_scene(spec)
        rows = tables.sample_scene == i
        assert tables.scene_object[i] == spec.object_name and tables.scene_seed[i] == spec.seed
        np.testing.assert_array_equal(tables.sample_label[rows], record["label"])
        np.testing.assert_array_equal(tables.sample_pose[rows], record["pose"])
        n = tables.surface_count[i]
        np.testing.assert_array_equal(tables.surface_points[i, :n], record["surface_points"])
        assert np.all(np.isnan(tables.surface_points[i, n:]))
        assert tables.contact_count[i] == min(spec.touches, 5)
    assert tables.sample_pose.dtype == np.float32 and tables.sample_planner.dtype == np.uint8


def test_killed_run_resumes_to_the_same_samples(tmp_path):
    make(tmp_path / "whole")
    _calls["count"] = 0
    with pytest.raises(SystemExit):
        make(tmp_path / "killed", scene_fn=dying_scene)
    # the shard in progress was never written; only complete shards are there
    written = sorted((tmp_path / "killed").glob("shard_*.npz"))
    assert [p.name for p in written] == ["shard_00000.npz"]
    assert not [p for p in (tmp_path / "killed").iterdir() if "tmp" in p.name]
    before = written[0].stat().st_mtime_ns
    summary = make(tmp_path / "killed")
    assert summary.shards_reused == 1 and summary.shards_written == 3
    assert written[0].stat().st_mtime_ns == before  # complete shards are not redone
    assert_same_tables(read_dataset(tmp_path / "whole"), read_dataset(tmp_path / "killed"))


def test_first_shards_then_the_rest_equals_one_run(tmp_path):
    make(tmp_path / "whole")
    make(tmp_path / "parts", max_shards=2)
    assert len(list((tmp_path / "parts").glob("shard_*.npz"))) == 2
    make(tmp_path / "parts")
    assert_same_tables(read_dataset(tmp_path / "whole"), read_dataset(tmp_path / "parts"))


def test_resume_with_other_settings_is_refused(tmp_path):
    make(tmp_path, n=6)
    specs = plan_scenes(OBJECTS, 6, seed=8)
    with pytest.raises(DatasetError, match="seed"):
        generate_dataset(tmp_path, specs, synthetic_scene, scenes_per_shard=6, progress=False,
                         generation={"seed": 8, "objects": OBJECTS})


def test_interrupted_write_leaves_no_partial_shard(tmp_path, monkeypatch):
    path = shard_path(tmp_path, 0)

    def broken_save(file, **arrays):
        file.write(b"half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset.np, "savez_compressed", broken_save)
    with pytest.raises(KeyboardInterrupt):
        write_shard(path, {"a": np.zeros(3)})
    assert list(tmp_path.iterdir()) == []


def test_two_workers_equal_serial(tmp_path, monkeypatch):
    make(tmp_path / "serial")
    monkeypatch.setattr(dataset, "WORKER_SHARDS", 1)  # a fresh pool every 2 shards: 2 pools here
    make(tmp_path / "pool", workers=2)
    assert_same_tables(read_dataset(tmp_path / "serial"), read_dataset(tmp_path / "pool"))


def test_ray_backend_equals_local(tmp_path):
    ray = pytest.importorskip("ray")
    make(tmp_path / "local", n=12)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        make(tmp_path / "ray", n=12, backend="ray")
    finally:
        ray.shutdown()
    assert_same_tables(read_dataset(tmp_path / "local"), read_dataset(tmp_path / "ray"))


def test_read_dataset_names_missing_folders(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        read_dataset(tmp_path)


def test_scene_gpis_and_features_from_a_synthetic_record(tmp_path):
    make(tmp_path, n=4)
    tables = read_dataset(tmp_path)
    gpis = scene_gpis(tables, 1)
    n = tables.surface_count[1]
    on_surface = tables.surface_points[1, :n].astype(float)
    assert np.max(np.abs(gpis.mean(on_surface))) < 0.05  # the surface observations are the 0 level
    extractor = scene_feature_extractor(tables, 1)
    grids, codes = extractor.extract(tables.sample_pose[tables.sample_scene == 1][:3].astype(float))
    assert grids.shape[0] == 3 and np.all(np.isfinite(grids)) and codes.shape == (3, 12)


def test_split_keeps_objects_disjoint():
    train = select_objects(None, "train")
    validation = select_objects(None, "validation")
    assert not set(train) & set(validation) and set(train) | set(validation) == set(select_objects(None, "all"))
    assert "cylinder" in train + validation


@pytest.mark.skipif(shared_objects_dir() is None, reason="../shared/objects is absent")
def test_real_split_is_object_disjoint_and_keeps_pairs():
    from vhgrasp.scene.objects import SAME_PHYSICAL_OBJECT

    train = set(select_objects(shared_objects_dir(), "train"))
    validation = set(select_objects(shared_objects_dir(), "validation"))
    assert not train & validation and len(validation) > 0.1 * len(train)
    for a, b in SAME_PHYSICAL_OBJECT:
        assert (a in train) == (b in train)


@pytest.mark.slow
def test_real_scene_record_rebuilds_its_gpis(tmp_path):
    """generate_scene on the procedural can: the record's GPIS is the generation's, labels in [0, 1]."""
    from apps import scenes

    fitted = {}
    original_fit = scenes.Gpis.fit

    def recording_fit(*args, **kwargs):
        gpis = original_fit(*args, **kwargs)
        fitted["last"] = gpis
        return gpis

    spec = plan_scenes(["cylinder"], 1, seed=2)[0]
    scenes.Gpis.fit = recording_fit
    try:
        record = scenes.generate_scene(spec)
    finally:
        scenes.Gpis.fit = original_fit
    arrays = dataset._assemble_shard([spec], [record], [None])
    write_shard(shard_path(tmp_path, 0), arrays)
    (tmp_path / "manifest.json").write_text(json.dumps(
        {"format_version": 1, "gpis_config": scenes.DEFAULT_SETTINGS.to_dict()["gpis"]}))
    tables = read_dataset(tmp_path)
    rebuilt = scene_gpis(tables, 0)
    rng = np.random.default_rng(0)
    lo, hi = np.nanmin(record["surface_points"], 0), np.nanmax(record["surface_points"], 0)
    points = rng.uniform(lo - 0.03, hi + 0.03, size=(200, 3))
    assert np.max(np.abs(rebuilt.mean(points) - fitted["last"].mean(points))) < 1e-9
    labels = tables.sample_label
    assert len(labels) > 10 and np.all((labels >= 0) & (labels <= 1))
    assert set(np.unique(tables.sample_planner)) <= {0, 1}
    # hypotheses passed the cheap S5 rules: approach from above, within 65 degrees of -z
    approach_z = tables.sample_pose[:, 2, 2]
    assert np.all(approach_z <= -np.cos(np.deg2rad(65)) + 1e-4)


def test_a_paper_view_scene_is_labelled_on_the_turned_object_the_station_showed():
    """generate_scene in a station of object_orientation "any": the labels' variant is the
    station's (the same turned mesh), the camera's points lie on it where the station held it,
    and the hypotheses planned on that view hold it in a share of the samples."""
    from apps import scenes
    from systems.station import StationConfig, build_station

    station = StationConfig(object_orientation="any")
    spec = plan_scenes(["cylinder"], 1, seed=3)[0]
    config = scenes.scene_station_config(spec, np.random.default_rng(spec.seed), station=station)
    shown = build_station(config).grasp_object
    labelled = scenes._variant_object(spec, "any")
    assert shown.orientation == labelled.orientation == "any"
    np.testing.assert_array_equal(shown.mesh.vertices, labelled.mesh.vertices)
    assert not np.allclose(labelled.mesh.extents, scenes._variant_object(spec).mesh.extents)

    record = scenes.generate_scene(spec, station=station)
    X_WO = scenes.resting_pose(labelled, xy=config.object_xy, yaw=config.object_yaw, clearance=0.0).GetAsMatrix4()
    truth = labelled.mesh.copy().apply_transform(X_WO)
    points = record["surface_points"].astype(float)
    points = points[np.isfinite(points).all(axis=1)]
    assert np.median(np.abs(trimesh.proximity.signed_distance(truth, points))) < 0.005
    labels = np.asarray(record["label"])
    assert len(labels) > 20 and 0.05 < (labels >= 0.8).mean() < 0.95


def test_a_longer_run_extends_a_shorter_one(tmp_path):
    make(tmp_path / "whole", n=20)
    make(tmp_path / "grown", n=14)  # its last shard holds scenes 12, 13 only: redone below
    summary = make(tmp_path / "grown", n=20)
    assert summary.shards_reused == 2 and summary.shards_written == 2
    assert_same_tables(read_dataset(tmp_path / "whole"), read_dataset(tmp_path / "grown"))


def _perfect_observation_dataset(out, spec):
    """A one-scene dataset whose observation is the true mesh's surface at the scene's nominal pose."""
    from apps import scenes
    from vhgrasp.scene.objects import ObjectLibrary, resting_pose

    config = scenes.scene_station_config(spec, np.random.default_rng(spec.seed))
    grasp_object = ObjectLibrary().load(spec.object_name, seed=spec.object_seed)
    X_WO = resting_pose(grasp_object, xy=config.object_xy, yaw=config.object_yaw, clearance=0.0).GetAsMatrix4()
    mesh = grasp_object.mesh.copy()
    mesh.apply_transform(X_WO)
    points, faces = mesh.sample(400, return_index=True, seed=3)
    record = {"object": spec.object_name, "seed": spec.seed, "touches": spec.touches,
              "surface_points": points.astype(np.float32),
              "surface_normals": mesh.face_normals[faces].astype(np.float32),
              "contact_points": np.zeros((0, 3), np.float32), "camera_position": np.array([0.2, -0.2, 0.6], np.float32),
              "object_centre": mesh.bounds.mean(axis=0).astype(np.float32),
              "pose": np.zeros((0, 4, 4), np.float32), "label": np.zeros(0, np.float32),
              "planner": np.zeros(0, np.uint8), "baseline": np.zeros(0, np.float32)}
    write_shard(shard_path(out, 0), dataset._assemble_shard([spec], [record], [None]))
    (out / "manifest.json").write_text(json.dumps(
        {"format_version": 1, "objects_dir": None, "gpis_config": scenes.DEFAULT_SETTINGS.to_dict()["gpis"]}))
    return mesh


def test_replan_labels_the_stored_observation_against_the_true_object(tmp_path):
    """ReplanScene plans on the stored observation and labels on the object at the scene's pose."""
    from apps.scenes import ReplanScene
    from vhgrasp.learning.dataset import source_scene_specs

    spec = plan_scenes(["cylinder"], 1, seed=4)[0]
    source = tmp_path / "source"
    source.mkdir()
    truth = _perfect_observation_dataset(source, spec)
    specs = source_scene_specs(read_dataset(source))
    assert specs == [spec]
    summary = dataset.generate_dataset(tmp_path / "replanned", specs, ReplanScene(str(source)),
                                       scenes_per_shard=1, progress=False)
    assert summary.scenes_done == 1 and summary.samples > 20
    tables = read_dataset(tmp_path / "replanned")
    assert tables.manifest["scene_settings"]["replanned_from"] == str(source)
    np.testing.assert_array_equal(tables.surface_points[0, :400], read_dataset(source).surface_points[0, :400])
    # The hypotheses sit at the object (nearly all GCPs within 2 cm of the true surface; a
    # tilted hand may back off farther, never beyond the planner's limit) and a share of them
    # hold it: labels against a misplaced object would all be 0.
    gcp = tables.sample_pose[:, :3, 3].astype(float)
    distance = np.abs(trimesh.proximity.signed_distance(truth, gcp))
    assert np.quantile(distance, 0.95) < 0.02 and distance.max() < 0.15
    assert (tables.sample_label >= 0.8).mean() > 0.1
    # A folder cannot be replanned into itself from the command line.
    from apps.cli import main

    assert main(["generate", "--replan-from", str(source), "--out", str(source)]) == 2


def test_replan_with_retouch_touches_the_true_object_again(tmp_path):
    """--retouch: S2 is redone on the stored camera points; the contacts lie on the true surface."""
    from apps.scenes import ReplanScene
    from vhgrasp.learning.dataset import source_scene_specs

    spec = dataclasses.replace(plan_scenes(["cylinder"], 1, seed=4)[0], touches=2)
    source = tmp_path / "source"
    source.mkdir()
    truth = _perfect_observation_dataset(source, spec)
    assert read_dataset(source).contact_count[0] == 0
    dataset.generate_dataset(tmp_path / "retouched", source_scene_specs(read_dataset(source)),
                             ReplanScene(str(source), retouch=True), scenes_per_shard=1, progress=False)
    tables = read_dataset(tmp_path / "retouched")
    assert tables.contact_count[0] == 2
    contacts = tables.contact_points[0, :2].astype(float)
    assert np.all(np.abs(trimesh.proximity.signed_distance(truth, contacts)) < 2e-3)
    assert "touches_redone" in tables.manifest["scene_settings"]
    from apps.cli import main

    assert main(["generate", "--retouch", "--out", str(tmp_path / "x")]) == 2


def test_relabel_keeps_the_hypotheses_and_redoes_only_the_labels(tmp_path):
    """--relabel: the stored poses and planners stay, the labels are the current ground truth
    of those poses (here: against the truth, whatever the stored labels said)."""
    from apps.scenes import ReplanScene
    from vhgrasp.learning.dataset import source_scene_specs

    spec = plan_scenes(["cylinder"], 1, seed=4)[0]
    source = tmp_path / "source"
    source.mkdir()
    _perfect_observation_dataset(source, spec)
    replanned = tmp_path / "replanned"
    dataset.generate_dataset(replanned, source_scene_specs(read_dataset(source)), ReplanScene(str(source)),
                             scenes_per_shard=1, progress=False)
    # Spoil the labels of the replanned set: a relabel of it must restore the ground truth.
    original = read_dataset(replanned)
    shard = next(replanned.glob("shard_*.npz"))
    with np.load(shard, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["sample_label"] = np.full_like(arrays["sample_label"], 0.55)  # no k/10
    np.savez_compressed(shard, **arrays)
    dataset.generate_dataset(tmp_path / "relabelled", source_scene_specs(read_dataset(replanned)),
                             ReplanScene(str(replanned), relabel=True), scenes_per_shard=1, progress=False)
    relabelled = read_dataset(tmp_path / "relabelled")
    np.testing.assert_array_equal(relabelled.sample_pose, original.sample_pose)
    np.testing.assert_array_equal(relabelled.sample_planner, original.sample_planner)
    assert relabelled.manifest["scene_settings"]["labels_only"]
    labels, truth = relabelled.sample_label, original.sample_label
    assert not np.any(np.isclose(labels, 0.55))
    # Same poses, same ground truth up to the draw of 10 perturbations.
    assert abs(labels.mean() - truth.mean()) < 0.05 and np.corrcoef(labels, truth)[0, 1] > 0.8
    with pytest.raises(DatasetError, match="choose one"):
        ReplanScene(str(source), retouch=True, relabel=True)
    from apps.cli import main

    assert main(["generate", "--relabel", "--out", str(tmp_path / "x")]) == 2


def test_replan_from_with_scenes_takes_the_first_scenes_of_the_source(tmp_path, monkeypatch):
    make(tmp_path / "source", n=8)
    planned = []
    monkeypatch.setattr(dataset, "_generate_into", lambda config, specs, scene_fn, generation: planned.append(specs) or 0)
    for scenes in (3, None):
        config = dataset.GenerationConfig(out=str(tmp_path / "out"), replan_from=str(tmp_path / "source"), scenes=scenes)
        assert dataset.run_generate(config, scene_fn=None) == 0
    stored = [s.index for s in dataset.source_scene_specs(read_dataset(tmp_path / "source"))]
    assert len(stored) > 3
    assert [s.index for s in planned[0]] == stored[:3]
    assert [s.index for s in planned[1]] == stored  # all of them by default
    with pytest.raises(DatasetError, match="'scenes' is 0, outside its range"):
        dataset.GenerationConfig(out="x", replan_from=str(tmp_path / "source"), scenes=0)


def test_generate_with_names_plans_those_objects_alone_and_records_them(tmp_path, monkeypatch):
    from apps.cli import main
    from vhgrasp.scene.objects import TRAINING_SHAPE_NAMES

    planned = []
    monkeypatch.setattr(dataset, "_generate_into",
                        lambda config, specs, scene_fn, generation: planned.append((specs, generation)) or 0)
    names = ",".join(TRAINING_SHAPE_NAMES[:3])
    config = dataset.GenerationConfig(out=str(tmp_path / "out"), names=names, scenes=9, scenes_per_variant=1)
    assert dataset.run_generate(config, scene_fn=None) == 0
    specs, generation = planned[0]
    assert sorted({s.object_name for s in specs}) == sorted(TRAINING_SHAPE_NAMES[:3])
    assert generation["split"] == "names" and generation["objects"] == list(TRAINING_SHAPE_NAMES[:3])
    monkeypatch.undo()
    # An unknown name is refused before anything is generated.
    assert main(["generate", "--names", "small_ball,no_such_thing", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_generate_passes_its_sample_cap_to_the_scenes_and_the_manifest(tmp_path, monkeypatch):
    """--max-samples-per-scene reaches the scene function (simulated and replanned) and its
    recorded settings, so that a resumed run with another cap is refused; 0 is refused."""
    from apps.cli import main
    from apps.scenes import ReplanScene, SceneGenerator
    from vhgrasp.learning import dataset as dataset_module

    seen = []
    monkeypatch.setattr(dataset_module, "run_generate", lambda config, scene_fn: seen.append(scene_fn) or 0)
    monkeypatch.setattr(dataset_module, "check_generation_inputs", lambda config: None)  # no source folder here
    assert main(["generate", "--out", str(tmp_path / "a"), "--max-samples-per-scene", "37"]) == 0
    assert main(["generate", "--replan-from", str(tmp_path / "src"), "--out", str(tmp_path / "b"),
                 "--max-samples-per-scene", "41"]) == 0
    simulated, replanned = seen
    assert isinstance(simulated, SceneGenerator) and simulated.settings()["max_samples_per_scene"] == 37
    assert isinstance(replanned, ReplanScene) and replanned.settings()["max_samples_per_scene"] == 41
    monkeypatch.undo()
    assert main(["generate", "--out", str(tmp_path / "c"), "--max-samples-per-scene", "0"]) == 2
