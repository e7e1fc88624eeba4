"""The network as a training setting (`TrainConfig.network`) and the candidates of configs/networks/:
each loads and builds a network of the right input; the default is the paper's, the shipped one grid24; a run trains
the candidate it is given, and resume / --init refuse a checkpoint of another network."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import TINY_FEATURES, write_synthetic_dataset

from vhgrasp.config import ConfigError, load_config
from vhgrasp.learning.feature_config import FeatureConfig
from vhgrasp.learning.network_config import NetworkConfig
from vhgrasp.learning.scorer import GraspScorer, load_checkpoint
from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT
from vhgrasp.learning.train import scorer_config_for, train
from vhgrasp.learning.train_config import TrainConfig
from vhgrasp.learning.train_data import TrainingDataError

NETWORKS = Path(__file__).resolve().parents[1] / "configs" / "networks"
CANDIDATES = ("fig3", "grid24", "narrow", "strided")


def candidate(name: str) -> TrainConfig:
    return load_config(TrainConfig, filename=NETWORKS / f"{name}.yaml")


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    base = tmp_path_factory.mktemp("data")
    return (write_synthetic_dataset(base / "train", ["sphere_a", "sphere_b"], seed=1),
            write_synthetic_dataset(base / "val", ["sphere_c"], seed=2))


def test_the_committed_candidates_are_these_each_with_a_comment():
    assert sorted(path.stem for path in NETWORKS.glob("*.yaml")) == sorted(CANDIDATES)
    for name in CANDIDATES:
        assert (NETWORKS / f"{name}.yaml").read_text().startswith("# "), name


@pytest.mark.parametrize("name", CANDIDATES)
def test_each_candidate_loads_and_builds_a_network_that_scores_a_batch_of_its_grid(name):
    config = candidate(name)
    scorer_config = scorer_config_for(config)
    n = config.feature_config.grid_size
    assert (scorer_config.grid_size, scorer_config.in_channels) == (n, config.feature_config.num_channels)
    assert NetworkConfig.of(scorer_config) == config.network
    model = GraspScorer(scorer_config).eval()
    grids = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (3, 2, n, n, n)).astype(np.float32))
    with torch.inference_mode():
        logits = model(grids, torch.zeros(3, 12))
    assert logits.shape == (3,) and torch.all(torch.isfinite(logits))


def test_the_candidates_are_what_their_names_say():
    fig3, narrow, grid24, strided = (candidate(name) for name in ("fig3", "narrow", "grid24", "strided"))
    assert fig3 == TrainConfig()  # the paper's network and grid, every other setting the default
    assert narrow.network == NetworkConfig(pose_hidden=(32, 32), conv1=(5, 2, 16), conv2=(3, 1, 16),
                                           fusion_hidden=64)
    assert narrow.feature_config == FeatureConfig()
    # 24^3 over the same extent: only the grid's size changes, the network stays Fig. 3's.
    assert grid24.feature_config == dataclasses.replace(FeatureConfig(), grid_size=24)
    assert grid24.network == NetworkConfig() and scorer_config_for(grid24).pooled_size == 4
    assert strided.network == NetworkConfig(conv2=(3, 2, 32), pool=1)
    assert scorer_config_for(strided).pooled_size == scorer_config_for(fig3).pooled_size == 6


def test_the_shipped_checkpoint_is_the_chosen_candidate_and_the_default_is_the_papers():
    """models/scorer/scorer.pt is grid24 (the network study's choice, its card), trained with the
    depth noise on a million samples; `vhgrasp train` without --config trains the paper's Fig. 3."""
    _, feature_config, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    grid24 = candidate("grid24")
    assert scorer_config_for(grid24) == meta["scorer_config"] != scorer_config_for(TrainConfig())
    assert NetworkConfig.of(meta["scorer_config"]) == grid24.network
    assert feature_config == grid24.feature_config != TrainConfig().feature_config
    extra = meta["extra"]
    assert extra["train_data"]["samples"] >= 1_000_000 and extra["train_config"]["init_from"] is None
    assert extra["gpis_config"] is not None
    joined = extra["dataset_manifest"]["joined_folders"]  # the default station's data and the paper view's
    assert len(joined) == 2 and all(part["scene_settings"]["depth_noise"]["enabled"] for part in joined)


def test_bad_network_settings_are_refused_naming_them(tmp_path):
    for text, named in [("network: {conv1: [5, 2]}", "network.conv1"),
                        ("network: {pool: 0}", "network.pool"),
                        ("network: {convv: [3, 1, 8]}", "network.convv"),
                        ("feature_config: {grid_size: 8}", "grid")]:
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=named) as error:
            load_config(TrainConfig, filename=path)
        assert "\n" not in str(error.value)


def test_a_run_with_a_candidate_writes_its_network_and_refuses_another_on_resume_and_init(datasets, tmp_path):
    train_dir, val_dir = datasets
    quiet = dict(val=val_dir, progress=False, log=lambda _: None)
    narrow = dataclasses.replace(candidate("narrow"), feature_config=TINY_FEATURES, epochs=1, batch_size=32,
                                 max_val_samples=8, cpu_threads=1)
    result = train(train_dir, tmp_path / "narrow", narrow, **quiet)
    _, _, meta = load_checkpoint(result.best_checkpoint, expected_feature_config=TINY_FEATURES)
    assert meta["scorer_config"] == scorer_config_for(narrow)
    assert NetworkConfig.of(meta["scorer_config"]) == candidate("narrow").network
    assert meta["extra"]["train_config"]["network"] == candidate("narrow").network.to_dict()

    fig3 = dataclasses.replace(narrow, network=NetworkConfig(), epochs=2)
    with pytest.raises(TrainingDataError, match=r"network\.conv1") as error:
        train(train_dir, tmp_path / "narrow", fig3, resume=True, **quiet)
    assert "\n" not in str(error.value)
    with pytest.raises(TrainingDataError, match=r"--init .*other layers.*conv1 \[5, 2, 16\]") as error:
        train(train_dir, tmp_path / "fig3", dataclasses.replace(fig3, init_from=str(result.best_checkpoint)),
              **quiet)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "fig3").exists()


def test_the_command_line_takes_a_candidate_and_its_options_go_over_it(tmp_path):
    from apps.train import add_train_arguments, train_config_from_arguments

    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    base = ["--data", "d", "--out", str(tmp_path / "out")]
    assert train_config_from_arguments(parser.parse_args(base)) == TrainConfig()
    chosen = train_config_from_arguments(parser.parse_args(base + ["--config", str(NETWORKS / "grid24.yaml")]))
    assert chosen == candidate("grid24")
    settings = tmp_path / "settings.yaml"
    settings.write_text("batch_size: 64\nepochs: 3\nkeep_epochs: true\n")
    args = parser.parse_args(base + ["--config", str(NETWORKS / "narrow.yaml"), "--config", str(settings),
                                     "--batch-size", "8"])
    config = train_config_from_arguments(args)
    assert config.network == candidate("narrow").network
    assert (config.batch_size, config.epochs, config.keep_epochs) == (8, 3, True)  # the option over the file


def test_vhgrasp_train_refuses_a_bad_config_file_with_one_line(datasets, tmp_path, capsys):
    from apps.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("network:\n  conv2: [3, 1]\n")
    code = main(["train", "--data", str(datasets[0]), "--val", str(datasets[1]), "--out", str(tmp_path / "out"),
                 "--config", str(bad)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "network.conv2" in err and "bad.yaml" in err
    assert not (tmp_path / "out").exists()
