"""The grasp-scoring network (vhgrasp.learning.scorer): shape, learning, checkpoints, scoring."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from vhgrasp.learning.features import FeatureConfig, FeatureError
from vhgrasp.learning.scorer import (
    CHECKPOINT_FORMAT_VERSION,
    CheckpointError,
    CheckpointNotFoundError,
    FeatureConfigMismatchError,
    GraspScorer,
    ScorerConfig,
    average_checkpoints,
    load_checkpoint,
    save_checkpoint,
    score,
)

SMALL_FEATURES = FeatureConfig(grid_size=16, side=0.3)


def random_batch(count, grid_size, seed):
    rng = np.random.default_rng(seed)
    grids = rng.uniform(-1, 1, size=(count, 2, grid_size, grid_size, grid_size)).astype(np.float32)
    codes = rng.normal(size=(count, 12)).astype(np.float32)
    return grids, codes


def test_default_network_matches_fig3_with_voxnet_convolutions():
    model = GraspScorer()
    cfg = model.config
    assert cfg.dropout == 0.5 and cfg.learning_rate == 1e-4
    assert cfg.conv1 == (5, 2, 32) and cfg.conv2 == (3, 1, 32) and cfg.pool == 2
    assert cfg.pooled_size == 6  # 32 -> 14 -> 12 -> 6
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv3d)]
    assert [(c.kernel_size[0], c.stride[0], c.out_channels) for c in convs] == [(5, 2, 32), (3, 1, 32)]
    assert len([m for m in model.pose_branch if isinstance(m, torch.nn.Linear)]) == 2
    assert len([m for m in model.fusion if isinstance(m, torch.nn.Linear)]) == 2
    expected = (
        (2 * 125 * 32 + 32) + (32 * 27 * 32 + 32)  # convolutions
        + (12 * 64 + 64) + (64 * 64 + 64)  # pose layers
        + ((32 * 6**3 + 64) * 128 + 128) + (128 + 1)  # fusion layers
    )
    assert model.parameter_count() == expected == 933_889
    grids, codes = random_batch(3, 32, seed=0)
    model.eval()
    with torch.inference_mode():
        p = model.probability(torch.from_numpy(grids), torch.from_numpy(codes))
    assert p.shape == (3,) and torch.all((p > 0) & (p < 1))


def test_network_overfits_a_small_batch():
    torch.manual_seed(0)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES, dropout=0.0))
    grids, codes = random_batch(64, 16, seed=1)
    labels = torch.from_numpy((np.random.default_rng(2).random(64) < 0.5).astype(np.float32))
    grids_t, codes_t = torch.from_numpy(grids), torch.from_numpy(codes)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    model.train()
    for step in range(300):
        optimiser.zero_grad()
        loss = loss_fn(model(grids_t, codes_t), labels)
        loss.backward()
        optimiser.step()
        if loss.item() < 0.01:
            break
    assert loss.item() < 0.05, f"did not overfit 64 random labels: loss {loss.item():.3f} after {step + 1} steps"
    predicted = score(model, grids, codes, device="cpu") > 0.5
    assert np.all(predicted == labels.numpy().astype(bool))


def test_dropout_is_active_in_training_and_off_in_scoring():
    torch.manual_seed(1)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES))
    grids, codes = random_batch(8, 16, seed=3)
    g, c = torch.from_numpy(grids), torch.from_numpy(codes)
    model.train()
    with torch.no_grad():
        assert not torch.equal(model(g, c), model(g, c))
    first = score(model, grids, codes, device="cpu")
    assert not model.training
    np.testing.assert_array_equal(first, score(model, grids, codes, device="cpu"))


def test_score_is_independent_of_batch_size_and_matches_the_model():
    torch.manual_seed(2)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES)).eval()
    grids, codes = random_batch(10, 16, seed=4)
    whole = score(model, grids, codes, batch_size=256, device="cpu", precision="float32")
    pieces = score(model, grids, codes, batch_size=3, device="cpu", precision="float32")
    assert whole.shape == (10,)
    np.testing.assert_allclose(whole, pieces, atol=1e-6)
    with torch.inference_mode():
        direct = model.probability(torch.from_numpy(grids), torch.from_numpy(codes)).numpy()
    np.testing.assert_allclose(whole, direct, atol=1e-6)


def test_score_takes_grids_in_any_memory_layout():
    """Channel-last views (what FeatureExtractor gives), reversed views and float64 score alike."""
    torch.manual_seed(2)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES)).eval()
    grids, codes = random_batch(6, 16, seed=5)
    expected = score(model, grids, codes, device="cpu", precision="float32")
    channels_last = np.moveaxis(np.ascontiguousarray(np.moveaxis(grids, 1, -1)), -1, 1)
    assert not channels_last.flags.c_contiguous
    reversed_view = grids[::-1]
    for layout, want in ((channels_last, expected), (reversed_view, expected[::-1]),
                         (grids.astype(np.float64), expected)):
        np.testing.assert_allclose(score(model, layout, codes if want is expected else codes[::-1],
                                         device="cpu", precision="float32"), want, atol=1e-6)


def test_bfloat16_scoring_is_close_to_float32():
    torch.manual_seed(4)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES))
    grids, codes = random_batch(16, 16, seed=8)
    exact = score(model, grids, codes, device="cpu", precision="float32")
    fast = score(model, grids, codes, device="cpu", precision="bfloat16")
    np.testing.assert_allclose(fast, exact, atol=0.01)
    automatic = score(model, grids, codes, device="cpu")  # one of the two
    assert np.array_equal(automatic, exact) or np.array_equal(automatic, fast)
    with pytest.raises(ValueError, match="precision"):
        score(model, grids, codes, device="cpu", precision="float16")


def test_score_refuses_bad_features():
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES))
    grids, codes = random_batch(4, 16, seed=5)
    bad = grids.copy()
    bad[2, 1, 3, 3, 3] = np.nan
    with pytest.raises(FeatureError, match=r"NaN.*\[2\]|\[2\].*NaN"):
        score(model, bad, codes, device="cpu")
    bad_codes = codes.copy()
    bad_codes[0, 0] = np.inf
    with pytest.raises(FeatureError, match="pose_codes"):
        score(model, grids, bad_codes, device="cpu")
    with pytest.raises(FeatureError, match=r"\(N, 2, 16, 16, 16\)"):
        score(model, grids[:, :, :8], codes, device="cpu")
    with pytest.raises(FeatureError, match="pose_codes"):
        score(model, grids, codes[:3], device="cpu")


def test_too_small_grid_is_refused():
    with pytest.raises(ValueError, match="too small"):
        ScorerConfig(grid_size=8)


def test_a_network_for_a_24_grid_scores_24_grids_and_refuses_others():
    """configs/networks/grid24.yaml: Fig. 3's layers on 24^3 grids (24 -> 10 -> 8 -> 4)."""
    config = ScorerConfig.for_features(FeatureConfig(grid_size=24))
    assert config.grid_size == 24 and config.pooled_size == 4
    model = GraspScorer(config)
    assert model.fusion[1].in_features == 32 * 4**3 + 64
    grids, codes = random_batch(5, 24, seed=3)
    p = score(model, grids, codes, device="cpu", precision="float32")
    assert p.shape == (5,) and np.all((p > 0) & (p < 1))
    with pytest.raises(FeatureError, match="24, 24, 24"):
        score(model, *random_batch(2, 32, seed=4), device="cpu")


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(3)
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES))
    path = save_checkpoint(
        tmp_path / "models" / "scorer.pt", model, SMALL_FEATURES, extra={"epoch": 7, "auc": 0.91, "objects": ["a"]}
    )
    return path, model


def test_checkpoint_round_trips(saved):
    path, model = saved
    loaded, feature_config, meta = load_checkpoint(path, expected_feature_config=SMALL_FEATURES)
    assert feature_config == SMALL_FEATURES
    assert meta["scorer_config"] == model.config
    assert meta["extra"] == {"epoch": 7, "auc": 0.91, "objects": ["a"]}
    assert meta["format_version"] == CHECKPOINT_FORMAT_VERSION
    assert meta["parameter_count"] == model.parameter_count()
    assert not loaded.training
    grids, codes = random_batch(5, 16, seed=6)
    np.testing.assert_array_equal(score(model, grids, codes, device="cpu"), score(loaded, grids, codes, device="cpu"))
    # Written atomically: nothing but the checkpoint is left in its folder.
    assert os.listdir(path.parent) == [path.name]


def test_checkpoint_after_scoring_in_channels_last_still_round_trips(saved, tmp_path):
    _, model = saved
    grids, codes = random_batch(2, 16, seed=7)
    before = score(model, grids, codes, device="cpu")  # converts the model's memory format
    path = save_checkpoint(tmp_path / "again.pt", model, SMALL_FEATURES)
    loaded, _, _ = load_checkpoint(path)
    np.testing.assert_array_equal(before, score(loaded, grids, codes, device="cpu"))


def test_missing_checkpoint_says_how_to_get_one(tmp_path):
    missing = tmp_path / "nowhere" / "scorer.pt"
    with pytest.raises(CheckpointNotFoundError) as error:
        load_checkpoint(missing)
    message = str(error.value)
    assert str(missing) in message and "vhgrasp train" in message and "models/scorer/" in message
    assert isinstance(error.value, FileNotFoundError)


def test_corrupted_or_foreign_files_are_refused(saved, tmp_path):
    path, _ = saved
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="not a readable scorer checkpoint"):
        load_checkpoint(truncated)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable scorer checkpoint"):
        load_checkpoint(text)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a vhgrasp scorer checkpoint"):
        load_checkpoint(foreign)


def test_other_format_version_is_refused(saved, tmp_path):
    path, _ = saved
    payload = torch.load(path, weights_only=True)
    payload["format_version"] = CHECKPOINT_FORMAT_VERSION + 1
    future = tmp_path / "future.pt"
    torch.save(payload, future)
    with pytest.raises(CheckpointError, match="format version"):
        load_checkpoint(future)
    payload["format_version"] = CHECKPOINT_FORMAT_VERSION
    del payload["state_dict"]["fusion.1.weight"]
    damaged = tmp_path / "damaged.pt"
    torch.save(payload, damaged)
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(damaged)


def test_other_feature_settings_are_refused_with_both_named(saved):
    path, _ = saved
    expected = FeatureConfig(grid_size=16, side=0.25, distance_clip=0.04)
    with pytest.raises(FeatureConfigMismatchError) as error:
        load_checkpoint(path, expected_feature_config=expected)
    message = str(error.value)
    assert "side: checkpoint 0.3 vs expected 0.25" in message
    assert "distance_clip: checkpoint 0.05 vs expected 0.04" in message
    assert "grid_size" not in message  # only the differing settings


def test_save_refuses_inconsistent_or_unloadable_input(tmp_path):
    model = GraspScorer(ScorerConfig.for_features(SMALL_FEATURES))
    with pytest.raises(FeatureError, match="grids"):
        save_checkpoint(tmp_path / "a.pt", model, FeatureConfig())
    with pytest.raises(ValueError, match="ndarray"):
        save_checkpoint(tmp_path / "b.pt", model, SMALL_FEATURES, extra={"losses": np.zeros(3)})
    assert not list(tmp_path.iterdir())


def test_checkpoint_for_another_grasp_frame_is_refused_with_both_frames_named(saved, tmp_path):
    path, _ = saved
    payload = torch.load(path, weights_only=True)
    payload["grasp_frame_in_palm"] = [0.12, -0.07, -0.01]
    other = tmp_path / "other_frame.pt"
    torch.save(payload, other)
    with pytest.raises(CheckpointError, match=r"0\.12, -0\.07, -0\.01.*GCP_IN_PALM.*retrain"):
        load_checkpoint(other)
    del payload["grasp_frame_in_palm"]  # written before the frame was recorded
    torch.save(payload, other)
    with pytest.raises(CheckpointError, match="unrecorded"):
        load_checkpoint(other)


def _saved_network(path, seed, features=SMALL_FEATURES, extra=None, **config):
    torch.manual_seed(seed)
    model = GraspScorer(ScorerConfig.for_features(features, **config))
    return save_checkpoint(path, model, features, extra=extra), model


def test_averaged_checkpoint_holds_the_mean_weights_and_names_its_members(tmp_path):
    gpis = {"kernel": "thin_plate", "length_scale": 0.6}
    a_path, a = _saved_network(tmp_path / "a.pt", 1, extra={"epoch": 3, "gpis_config": gpis})
    b_path, b = _saved_network(tmp_path / "b.pt", 2, extra={"epoch": 5, "gpis_config": gpis}, dropout=0.2)
    c_path, c = _saved_network(tmp_path / "c.pt", 3)  # no GPIS settings recorded: accepted
    out = average_checkpoints([a_path, b_path, c_path], tmp_path / "soup" / "averaged.pt")
    averaged, features, meta = load_checkpoint(out, expected_feature_config=SMALL_FEATURES)
    for key, value in averaged.state_dict().items():
        expected = (a.state_dict()[key] + b.state_dict()[key] + c.state_dict()[key]) / 3
        assert torch.allclose(value, expected, atol=1e-7), key
    assert not torch.allclose(averaged.state_dict()["fusion.1.weight"], a.state_dict()["fusion.1.weight"])
    assert [m["path"] for m in meta["extra"]["averaged_from"]] == [str(a_path), str(b_path), str(c_path)]
    assert [m["epoch"] for m in meta["extra"]["averaged_from"]] == [3, 5, None]
    assert meta["extra"]["gpis_config"] == gpis  # what the evaluation reconstructs with


def test_averaging_refuses_checkpoints_that_do_not_share_features_layers_or_data(tmp_path):
    a_path, _ = _saved_network(tmp_path / "a.pt", 1, extra={"gpis_config": {"length_scale": 0.6}})
    with pytest.raises(CheckpointError, match="at least two"):
        average_checkpoints([a_path], tmp_path / "out.pt")
    other_features = FeatureConfig(grid_size=16, side=0.25)
    wide_path, _ = _saved_network(tmp_path / "wide.pt", 2, features=other_features)
    with pytest.raises(FeatureConfigMismatchError, match="side: 0.3 vs 0.25"):
        average_checkpoints([a_path, wide_path], tmp_path / "out.pt")
    big_path, _ = _saved_network(tmp_path / "big.pt", 3, fusion_hidden=64)
    with pytest.raises(CheckpointError, match="other layer sizes"):
        average_checkpoints([a_path, big_path], tmp_path / "out.pt")
    gpis_path, _ = _saved_network(tmp_path / "gpis.pt", 4, extra={"gpis_config": {"length_scale": 0.3}})
    with pytest.raises(CheckpointError, match="other GPIS settings"):
        average_checkpoints([a_path, gpis_path], tmp_path / "out.pt")
    with pytest.raises(CheckpointNotFoundError):
        average_checkpoints([a_path, tmp_path / "missing.pt"], tmp_path / "out.pt")
    assert not (tmp_path / "out.pt").exists()
