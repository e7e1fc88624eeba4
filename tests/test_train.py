"""Trainer: metrics against hand-computed values, overfitting a tiny dataset, exact resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vhgrasp.learning.features import FeatureConfig
from vhgrasp.learning.scorer import load_checkpoint
from vhgrasp.learning.train import positive_weight, train
from vhgrasp.learning.train_config import TrainConfig
from vhgrasp.learning.train_data import (FeatureWorkers, SceneFeatures, TrainingDataError, check_object_disjoint,
                                         load_tables, read_scenes, shard_paths, split_by_object)
from vhgrasp.learning.train_metrics import bce_with_soft_targets, calibration, roc_auc

# Small grids keep the tests fast; the network adapts to the feature config.
TINY_FEATURES = FeatureConfig(grid_size=16, side=0.30, cache_spacing=0.02, cache_margin=0.12,
                              cache_near_margin=0.03, cache_far_factor=2)


def write_synthetic_dataset(root: Path, objects: list[str], scenes_per_object: int = 2, samples_per_scene: int = 16,
                            seed: int = 0, scenes_per_shard: int = 2) -> Path:
    """A dataset folder in the contract format: spheres seen from above, grasps that succeed when close.

    Each scene is a sphere (radius 3-5 cm) on the table; the observed surface points cover its
    upper half with outward normals, one contact sits on its lower side. Grasp poses approach
    from above along -z; a grasp's label is 1 when its centre lies within 2 cm of the sphere's
    surface, else 0 (so it is learnable from both the grid and the pose code).
    """
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    manifest = {"format_version": 1, "objects_dir": None, "objects": objects, "base_seed": seed,
                "touches": [1, 1], "scenes_per_shard": scenes_per_shard, "gpis_config": {}}
    (root / "manifest.json").write_text(json.dumps(manifest))
    scenes = [(name, k) for name in objects for k in range(scenes_per_object)]
    P = 60
    for shard_index, first in enumerate(range(0, len(scenes), scenes_per_shard)):
        chunk = scenes[first:first + scenes_per_shard]
        S = len(chunk)
        arrays = {
            "scene_object": np.array([c[0] for c in chunk]), "scene_seed": np.arange(first, first + S, dtype=np.int64),
            "scene_touches": np.ones(S, np.int64), "surface_points": np.full((S, P, 3), np.nan, np.float32),
            "surface_normals": np.full((S, P, 3), np.nan, np.float32), "surface_count": np.zeros(S, np.int64),
            "contact_points": np.full((S, 5, 3), np.nan, np.float32), "contact_count": np.ones(S, np.int64),
            "camera_position": np.tile(np.float32([0.0, 0.0, 1.0]), (S, 1)),
            "object_centre": np.zeros((S, 3), np.float32),
        }
        poses, labels, sample_scene = [], [], []
        for s in range(S):
            radius = rng.uniform(0.03, 0.05)
            centre = np.array([0.6 + rng.uniform(-0.05, 0.05), -0.2, radius])
            count = int(rng.integers(40, P + 1))
            direction = rng.normal(size=(count, 3))
            direction[:, 2] = np.abs(direction[:, 2]) + 0.1
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            points = centre + radius * direction
            arrays["surface_points"][s, :count] = points
            arrays["surface_normals"][s, :count] = direction
            arrays["surface_count"][s] = count
            arrays["contact_points"][s, 0] = centre + [0.0, 0.0, -radius]
            observed = np.vstack([points, centre + [0.0, 0.0, -radius]])
            arrays["object_centre"][s] = (observed.min(0) + observed.max(0)) / 2
            for _ in range(samples_per_scene):
                height = rng.uniform(0.0, 0.08)
                X = np.eye(4)
                X[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (z) points down
                X[:3, 3] = centre + [rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), radius + height]
                poses.append(X)
                labels.append(1.0 if height < 0.02 else 0.0)
                sample_scene.append(s)
        arrays.update(sample_scene=np.array(sample_scene, np.int64), sample_pose=np.array(poses, np.float32),
                      sample_label=np.array(labels, np.float32),
                      sample_planner=np.zeros(len(labels), np.uint8),
                      sample_baseline=np.full(len(labels), np.nan, np.float32))
        np.savez(root / f"shard_{shard_index:05d}.npz", **arrays)
    return root


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    base = tmp_path_factory.mktemp("data")
    train_dir = write_synthetic_dataset(base / "train", ["sphere_a", "sphere_b"], seed=1)
    val_dir = write_synthetic_dataset(base / "val", ["sphere_c"], seed=2)
    return train_dir, val_dir


def test_roc_auc_against_hand_computed_values():
    # Positives 0.8, 0.4; negatives 0.6, 0.2: pairs (0.8>0.6, 0.8>0.2, 0.4<0.6, 0.4>0.2) -> 3/4.
    assert roc_auc([1, 0, 1, 0], [0.8, 0.6, 0.4, 0.2]) == pytest.approx(0.75)
    # A tie between a positive and a negative counts one half: (1 + 0.5) / 2.
    assert roc_auc([1, 0, 0], [0.5, 0.5, 0.1]) == pytest.approx(0.75)
    assert roc_auc([1, 1, 0, 0], [0.9, 0.8, 0.2, 0.1]) == pytest.approx(1.0)
    assert roc_auc([1, 1, 0, 0], [0.1, 0.2, 0.8, 0.9]) == pytest.approx(0.0)
    assert np.isnan(roc_auc([1, 1], [0.3, 0.4]))
    with pytest.raises(ValueError, match="labels but"):
        roc_auc([1, 0], [0.3])


def test_calibration_bins_and_ece_against_hand_computed_values():
    predicted = np.array([0.05, 0.15, 0.15, 0.95, 1.0])
    true = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
    result = calibration(predicted, true, bins=10)
    assert result.counts.tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 0, 2]
    assert result.mean_predicted[1] == pytest.approx(0.15)
    assert result.mean_true[1] == pytest.approx(0.5)
    assert np.isnan(result.mean_true[5])
    # ECE = 1/5 |0.05 - 0| + 2/5 |0.15 - 0.5| + 2/5 |0.975 - 1|
    assert result.ece == pytest.approx(0.2 * 0.05 + 0.4 * 0.35 + 0.4 * 0.025)
    with pytest.raises(ValueError, match="probabilities"):
        calibration([1.5], [1.0])


def test_soft_bce_and_positive_weight():
    assert bce_with_soft_targets([0.0], [1.0]) == pytest.approx(np.log(2))
    torch_value = torch.nn.functional.binary_cross_entropy_with_logits(
        torch.tensor([2.0, -1.0, 30.0]), torch.tensor([0.3, 0.9, 1.0]))
    assert bce_with_soft_targets([2.0, -1.0, 30.0], [0.3, 0.9, 1.0]) == pytest.approx(float(torch_value), rel=1e-6)
    assert positive_weight(np.array([0.5, 0.4]), "auto") == 1.0
    assert positive_weight(np.array([0.1, 0.1, 0.1, 0.1]), "auto") == pytest.approx(9.0)
    assert positive_weight(np.array([0.1]), "none") == 1.0


def test_reads_the_contract_format_and_splits_by_object(datasets, tmp_path):
    train_dir, val_dir = datasets
    table = read_scenes(train_dir)
    assert table.num_scenes == 4 and table.num_samples == 64
    assert table.objects() == ["sphere_a", "sphere_b"]
    assert all(len(p) >= 40 and np.all(np.isfinite(p)) for p in table.surface_points)
    assert table.sample_scene.max() == 3  # indices made global across the two shards
    train_part, val_part = split_by_object(table, 0.5, seed=0)
    assert set(train_part.objects()).isdisjoint(val_part.objects())
    assert train_part.num_samples + val_part.num_samples == 64
    check_object_disjoint(table, read_scenes(val_dir))
    with pytest.raises(TrainingDataError, match="share the objects"):
        check_object_disjoint(table, table)
    with pytest.raises(TrainingDataError, match="no manifest"):
        read_scenes(tmp_path)


def test_folders_joined_by_commas_read_as_one_table_with_each_sample_on_its_scene(datasets, tmp_path):
    train_dir, val_dir = datasets
    first, second = read_scenes(train_dir), read_scenes(val_dir)
    joined = read_scenes(f"{train_dir},{val_dir}")
    assert joined.num_scenes == first.num_scenes + second.num_scenes
    assert joined.num_samples == first.num_samples + second.num_samples
    assert joined.objects() == ["sphere_a", "sphere_b", "sphere_c"]
    # A sample of the second folder still refers to its own scene's surface.
    k = first.num_samples
    scene = joined.sample_scene[k]
    np.testing.assert_array_equal(joined.surface_points[scene], second.surface_points[second.sample_scene[0]])
    np.testing.assert_array_equal(joined.sample_pose[k], second.sample_pose[0])
    assert len(shard_paths(f"{train_dir},{val_dir}")) == len(joined.shards) == len(first.shards) + len(second.shards)
    assert joined.describe()["folder"] == f"{train_dir},{val_dir}"
    assert [f["folder"] for f in joined.manifest["joined_folders"]] == [str(train_dir), str(val_dir)]
    # Scenes refitted with other GPIS settings cannot share one feature pipeline.
    other = write_synthetic_dataset(tmp_path / "other", ["sphere_d"], seed=3)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["gpis_config"] = {"surface_noise": 0.05}
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(TrainingDataError, match="gpis_config"):
        read_scenes([train_dir, other])


def test_max_train_scenes_keeps_the_first_scenes_with_their_samples(datasets):
    train_dir, val_dir = datasets
    full = read_scenes(train_dir)
    train, _ = load_tables(train_dir, val_dir, TrainConfig(max_train_scenes=3), allow_overlap=False)
    assert train.num_scenes == 3 and train.num_samples == int((full.sample_scene < 3).sum())
    np.testing.assert_array_equal(train.scene_seed, full.scene_seed[:3])
    np.testing.assert_array_equal(train.sample_pose, full.sample_pose[full.sample_scene < 3])
    np.testing.assert_array_equal(train.surface_points[2], full.surface_points[2])
    everything, _ = load_tables(train_dir, val_dir, TrainConfig(max_train_scenes=100), allow_overlap=False)
    assert everything.num_scenes == full.num_scenes


def test_trainer_overfits_a_tiny_dataset(datasets, tmp_path):
    train_dir, _ = datasets
    config = TrainConfig(epochs=6, batch_size=16, learning_rate=3e-3, dropout=0.0,
                         feature_config=TINY_FEATURES, seed=0, cpu_threads=1)
    # Validate on the training folder itself (overlap allowed): the test is that it can fit.
    result = train(train_dir, tmp_path / "run", config, val=train_dir, progress=False,
                   allow_object_overlap=True, log=lambda _: None)
    last = result.history[-1]
    assert last["val_auc"] > 0.9
    assert last["val_loss"] < 0.5 * result.history[0]["val_loss"]
    for name in ("last.pt", "best.pt", "history.json", "learning_curves.png", "calibration.png"):
        assert (tmp_path / "run" / name).is_file()
    model, feature_config, meta = load_checkpoint(result.best_checkpoint, expected_feature_config=TINY_FEATURES)
    assert feature_config == TINY_FEATURES
    assert meta["extra"]["train_data"]["samples"] == 64


def test_resumed_training_continues_with_identical_state(datasets, tmp_path):
    train_dir, val_dir = datasets
    config = TrainConfig(epochs=2, batch_size=16, feature_config=TINY_FEATURES, seed=3, max_val_samples=16,
                         cpu_threads=1)
    quiet = dict(val=val_dir, progress=False, log=lambda _: None)
    straight = train(train_dir, tmp_path / "straight", config, **quiet)
    train(train_dir, tmp_path / "resumed", TrainConfig(**{**config.__dict__, "epochs": 1}), **quiet)
    first_epoch = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)
    assert first_epoch["epoch"] == 0
    resumed = train(train_dir, tmp_path / "resumed", config, resume=True, **quiet)
    assert [h["epoch"] for h in resumed.history] == [0, 1]
    a = torch.load(straight.last_state, weights_only=True)
    b = torch.load(resumed.last_state, weights_only=True)
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    assert torch.equal(a["torch_rng"], b["torch_rng"])
    assert a["history"][1]["val_loss"] == pytest.approx(b["history"][1]["val_loss"], abs=0)
    step_a = a["optimizer"]["state"][0]["step"]
    assert float(step_a) == float(b["optimizer"]["state"][0]["step"]) == 8  # 2 epochs x 64 / 16


def test_feature_workers_serve_the_batches_and_weights_of_training_without_them(datasets, tmp_path):
    train_dir, val_dir = datasets
    config = TrainConfig(epochs=2, batch_size=8, feature_config=TINY_FEATURES, seed=3, max_val_samples=16,
                         cpu_threads=1, scenes_per_group=1)
    quiet = dict(val=val_dir, progress=False, log=lambda _: None)
    inline = train(train_dir, tmp_path / "inline", config, **quiet)
    # Two workers are dealt alternate scene groups; the batches still come back in order.
    workers = train(train_dir, tmp_path / "workers", dataclasses.replace(config, loader_workers=2), **quiet)
    a = torch.load(inline.last_state, weights_only=True)
    b = torch.load(workers.last_state, weights_only=True)
    for key in a["model"]:
        assert torch.allclose(a["model"][key], b["model"][key], rtol=0, atol=1e-6), key
    assert [h["train_loss"] for h in a["history"]] == pytest.approx([h["train_loss"] for h in b["history"]],
                                                                    rel=1e-6)


def test_validation_features_are_built_once_when_the_cache_holds_every_scene(datasets):
    # Validation reads its subset in scene order each epoch: an LRU smaller than the scenes it
    # spans evicts each scene before its next use, so every epoch rebuilds all of them.
    table = read_scenes(datasets[1])
    samples = np.arange(table.num_samples)
    kept, thrashing = (SceneFeatures(table, TINY_FEATURES, size) for size in (table.num_scenes, table.num_scenes - 1))
    first = kept.features(samples)
    for features in (kept, thrashing):
        for _ in range(2):
            grids, codes = features.features(samples)
            np.testing.assert_array_equal(grids, first[0])
            np.testing.assert_array_equal(codes, first[1])
    assert kept.built == table.num_scenes
    assert thrashing.built == 2 * table.num_scenes
    assert TrainConfig().val_extractor_cache >= 150  # the paper-scale validation set's scenes


def test_a_failing_feature_worker_is_raised_in_the_trainer(datasets):
    table = read_scenes(datasets[0])
    with FeatureWorkers(table, TINY_FEATURES, cache_size=2, workers=1) as workers:
        with pytest.raises(RuntimeError, match="a feature worker failed"):
            list(workers.batches([[np.array([table.num_samples + 5])]]))  # no such sample


def test_resume_refuses_other_settings_and_missing_state(datasets, tmp_path):
    train_dir, val_dir = datasets
    config = TrainConfig(epochs=1, batch_size=32, feature_config=TINY_FEATURES, max_val_samples=8, cpu_threads=1)
    with pytest.raises(TrainingDataError, match="no training state"):
        train(train_dir, tmp_path / "r", config, val=val_dir, resume=True, progress=False, log=lambda _: None)
    train(train_dir, tmp_path / "r", config, val=val_dir, progress=False, log=lambda _: None)
    other = TrainConfig(epochs=2, batch_size=16, feature_config=TINY_FEATURES, max_val_samples=8, cpu_threads=1)
    with pytest.raises(TrainingDataError, match="batch_size"):
        train(train_dir, tmp_path / "r", other, val=val_dir, resume=True, progress=False, log=lambda _: None)
    # The caches change the speed, not what it learns: a resume may size them anew.
    cached = dataclasses.replace(config, epochs=2, extractor_cache=3, val_extractor_cache=2)
    resumed = train(train_dir, tmp_path / "r", cached, val=val_dir, resume=True, progress=False, log=lambda _: None)
    assert len(resumed.history) == 2


def test_kept_epochs_are_the_weights_of_each_epoch_and_average_into_one_scorer(datasets, tmp_path):
    """--keep-epochs writes every epoch's checkpoint (the last is last.pt's weights); `vhgrasp
    average` of them holds the mean weights; without the flag only best.pt is written."""
    from apps.cli import main as cli_main
    from vhgrasp.learning.train import epoch_checkpoint_path

    train_dir, val_dir = datasets
    quiet = dict(val=val_dir, progress=False, log=lambda _: None)
    config = TrainConfig(epochs=2, batch_size=16, feature_config=TINY_FEATURES, max_val_samples=16, cpu_threads=1,
                         class_weighting="none", keep_epochs=True)
    result = train(train_dir, tmp_path / "run", config, **quiet)
    kept = [epoch_checkpoint_path(tmp_path / "run", e) for e in range(2)]
    assert [p.name for p in kept] == ["epoch_001.pt", "epoch_002.pt"] and all(p.is_file() for p in kept)
    models = [load_checkpoint(p)[0].state_dict() for p in kept]
    last = torch.load(result.last_state, weights_only=True)["model"]
    for key in last:  # no class weighting: the kept checkpoint is the trained network itself
        assert torch.equal(models[1][key], last[key]), key
    assert not all(torch.equal(models[0][k], models[1][k]) for k in last)
    averaged_path = tmp_path / "averaged.pt"
    assert cli_main(["average", *map(str, kept), "--out", str(averaged_path)]) == 0
    averaged, feature_config, meta = load_checkpoint(averaged_path, expected_feature_config=TINY_FEATURES)
    for key, value in averaged.state_dict().items():
        assert torch.allclose(value, (models[0][key] + models[1][key]) / 2), key
    assert [m["epoch"] for m in meta["extra"]["averaged_from"]] == [1, 2]
    plain = train(train_dir, tmp_path / "plain", TrainConfig(**{**config.__dict__, "keep_epochs": False}), **quiet)
    assert not list(plain.out_dir.glob("epoch_*.pt"))


def test_cli_arguments_reach_the_trainer(datasets, tmp_path, monkeypatch):
    import argparse

    from apps.train import add_train_arguments, train_config_from_arguments
    from vhgrasp.learning import train as train_module

    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    args = parser.parse_args(["--data", str(datasets[0]), "--val", str(datasets[1]), "--epochs", "3",
                              "--batch-size", "8", "--out", str(tmp_path), "--resume",
                              "--ranking-weight", "0.5", "--ranking-margin", "0.3", "--keep-epochs"])
    seen = {}

    def fake_train(data, out, config, **kwargs):
        seen.update(data=data, out=out, config=config, **kwargs)
        return train_module.TrainResult(out, [{"epoch": 0, "val_loss": 0.1, "val_auc": 0.9, "val_ece": 0.05}],
                                        0, out / "best.pt", out / "last.pt")

    monkeypatch.setattr(train_module, "train", fake_train)
    assert train_module.run_train(train_config_from_arguments(args), args.data, args.out, val=args.val,
                                  resume=args.resume) == 0
    assert seen["config"].epochs == 3 and seen["config"].batch_size == 8 and seen["resume"] is True
    assert seen["config"].ranking_weight == 0.5 and seen["config"].ranking_margin == 0.3
    assert seen["config"].keep_epochs is True
    assert seen["val"] == datasets[1]


def test_training_can_start_from_a_checkpoints_weights(datasets, tmp_path):
    """--init: the run starts at the checkpoint's weights (with a zero learning rate it ends there
    too), and a checkpoint of other features is refused with both named."""
    train_dir, val_dir = datasets
    quiet = dict(val=val_dir, progress=False, log=lambda _: None)
    config = TrainConfig(epochs=1, batch_size=32, feature_config=TINY_FEATURES, max_val_samples=8, cpu_threads=1)
    first = train(train_dir, tmp_path / "first", config, **quiet)
    initial, _, _ = load_checkpoint(first.best_checkpoint)
    frozen = TrainConfig(**{**config.__dict__, "seed": 7, "learning_rate": 1e-30,
                            "init_from": str(first.best_checkpoint)})
    # The trained weights (last.pt; best.pt folds a calibration shift into the last bias).
    tuned = torch.load(train(train_dir, tmp_path / "tuned", frozen, **quiet).last_state, weights_only=True)
    for key, value in initial.state_dict().items():
        assert torch.allclose(tuned["model"][key], value), key
    # Without --init the other seed starts elsewhere.
    fresh = train(train_dir, tmp_path / "fresh", TrainConfig(**{**frozen.__dict__, "init_from": None}), **quiet)
    other = torch.load(fresh.last_state, weights_only=True)["model"]
    assert not all(torch.allclose(other[k], v) for k, v in initial.state_dict().items())
    from vhgrasp.learning.scorer import FeatureConfigMismatchError

    wider = FeatureConfig(**{**TINY_FEATURES.__dict__, "side": 0.25})
    with pytest.raises(FeatureConfigMismatchError, match="side"):
        train(train_dir, tmp_path / "wider", TrainConfig(**{**frozen.__dict__, "feature_config": wider}), **quiet)


def test_the_ranking_loss_orders_pairs_within_a_scene_only():
    from vhgrasp.learning.train import within_scene_ranking_loss

    targets = torch.tensor([0.9, 0.1, 0.9, 0.1])
    scenes = torch.tensor([0, 0, 1, 1])
    right = torch.tensor([5.0, -5.0, 5.0, -5.0])
    wrong = torch.tensor([-5.0, 5.0, -5.0, 5.0])
    assert float(within_scene_ranking_loss(right, targets, scenes, 0.2)) < 1e-3
    assert float(within_scene_ranking_loss(wrong, targets, scenes, 0.2)) > 9.9
    # Across scenes nothing is compared: scene 1 may score everything below scene 0.
    across = torch.tensor([5.0, -5.0, -10.0, -20.0])
    assert float(within_scene_ranking_loss(across, targets, scenes, 0.2)) < 1e-3
    # Pairs closer than the margin are not ranked; the gradient exists even then.
    close = torch.tensor([0.0, 1.0], requires_grad=True)
    loss = within_scene_ranking_loss(close, torch.tensor([0.5, 0.4]), torch.tensor([0, 0]), 0.2)
    loss.backward()
    assert float(loss.detach()) == 0.0 and close.grad is not None
    # The gradient pushes the better sample up and the worse one down.
    logits = torch.zeros(2, requires_grad=True)
    within_scene_ranking_loss(logits, torch.tensor([1.0, 0.0]), torch.tensor([3, 3]), 0.2).backward()
    assert logits.grad[0] < 0 < logits.grad[1]


def test_within_scene_auc_ignores_the_order_across_scenes():
    from vhgrasp.learning.train_metrics import roc_auc, within_scene_auc

    positive = np.array([1, 0, 1, 0, 1, 1], bool)
    scenes = np.array([0, 0, 1, 1, 2, 2])  # scene 2 has one class only: left out
    scores = np.array([0.9, 0.8, 0.2, 0.1, 0.0, 0.0])  # right within each scene, not pooled
    assert within_scene_auc(positive, scores, scenes) == 1.0
    assert roc_auc(positive, scores) < 1.0
    assert np.isnan(within_scene_auc(positive[4:], scores[4:], scenes[4:]))


def test_training_with_the_ranking_loss_records_it(datasets, tmp_path):
    train_dir, val_dir = datasets
    config = TrainConfig(epochs=1, batch_size=16, feature_config=TINY_FEATURES, max_val_samples=32, cpu_threads=1,
                         ranking_weight=1.0)
    record = train(train_dir, tmp_path / "ranked", config, val=val_dir, progress=False,
                   log=lambda _: None).history[-1]
    assert record["train_ranking_loss"] > 0 and 0.0 <= record["val_scene_auc"] <= 1.0
    with pytest.raises(ValueError, match="ranking_weight"):
        TrainConfig(ranking_weight=-1.0)


def test_validation_may_join_several_folders(datasets, tmp_path):
    """--val a,b: both folders checked before any work and read as one validation table."""
    from vhgrasp.config import ConfigError
    from vhgrasp.learning.train_config import check_train_inputs

    train_dir, val_dir = datasets
    other_val = write_synthetic_dataset(tmp_path / "val_other", ["sphere_d"], seed=3)
    joined = f"{val_dir},{other_val}"
    check_train_inputs(data=str(train_dir), val=joined, out=tmp_path / "out")
    absent = tmp_path / "absent"
    with pytest.raises(ConfigError, match=f"--val {absent}: no such dataset folder"):
        check_train_inputs(data=str(train_dir), val=f"{val_dir},{absent}", out=tmp_path / "out")
    _, validation = load_tables(train_dir, Path(joined), TrainConfig(), allow_overlap=False)
    assert validation.num_samples == read_scenes(val_dir).num_samples + read_scenes(other_val).num_samples
    assert validation.num_scenes == read_scenes(val_dir).num_scenes + read_scenes(other_val).num_scenes
