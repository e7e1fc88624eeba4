"""The options of `vhgrasp train` and the `TrainConfig` they make over a scenario's `training:`
section (`vhgrasp.learning.train.run_train` runs it; `vhgrasp.learning.train_config.check_train_inputs`
checks the folders and files first)."""

from __future__ import annotations

import argparse
import dataclasses

from apps.argument_types import counted_option, float_in_range, path_argument
from vhgrasp.config import load_config
from vhgrasp.learning.train_config import CLASS_WEIGHTING, TrainConfig

__all__ = ["add_train_arguments", "train_config_from_arguments"]

# The options that set a TrainConfig field: {option's dest: the field}.
_SETTING_OF = {"epochs": "epochs", "batch_size": "batch_size", "lr": "learning_rate", "dropout": "dropout",
               "seed": "seed", "max_train_samples": "max_train_samples", "max_val_samples": "max_val_samples",
               "max_train_scenes": "max_train_scenes",
               "class_weighting": "class_weighting", "device": "device", "cpu_threads": "cpu_threads",
               "init": "init_from", "ranking_weight": "ranking_weight", "ranking_margin": "ranking_margin",
               "keep_epochs": "keep_epochs", "loader_workers": "loader_workers"}


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `vhgrasp train`."""
    defaults = TrainConfig()
    parser.add_argument("--data", required=True,
                        help="training dataset folder (vhgrasp generate), or several joined by commas "
                             "(e.g. the train split's and the training shapes')")
    parser.add_argument("--val", type=path_argument, help="validation dataset folder with other objects, or several "
                        "joined by commas (default: split --data by object)")
    parser.add_argument("--epochs", type=counted_option(TrainConfig, "epochs"), default=defaults.epochs)
    parser.add_argument("--batch-size", type=counted_option(TrainConfig, "batch_size"), default=defaults.batch_size)
    parser.add_argument("--out", type=path_argument, required=True, help="output folder (last.pt, best.pt, curves)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--init", type=path_argument, default=None, metavar="CHECKPOINT",
                        help="start from this scorer checkpoint's weights (fine-tuning), e.g. "
                             "models/scorer/scorer.pt")
    parser.add_argument("--lr", type=float_in_range(0, low_open=True), default=defaults.learning_rate,
                        help="Adam learning rate (> 0)")
    parser.add_argument("--dropout", type=float_in_range(0, 1, high_open=True), default=defaults.dropout,
                        help="in [0, 1)")
    parser.add_argument("--seed", type=counted_option(TrainConfig, "seed"), default=defaults.seed,
                        help="shuffling, the validation subset, the split and the initial weights (default: the "
                             "scenario's training.seed, which is its random_seed, 0, unless set)")
    parser.add_argument("--max-train-samples", type=counted_option(TrainConfig, "max_train_samples"), default=None,
                        help="per epoch (default: all)")
    parser.add_argument("--max-val-samples", type=counted_option(TrainConfig, "max_val_samples"),
                        default=defaults.max_val_samples)
    parser.add_argument("--max-train-scenes", type=counted_option(TrainConfig, "max_train_scenes"), default=None,
                        help="train on the first N scenes of --data only (a learning curve's smaller sets; "
                             "default: all)")
    parser.add_argument("--class-weighting", choices=CLASS_WEIGHTING, default=defaults.class_weighting)
    parser.add_argument("--ranking-weight", type=float_in_range(0), default=defaults.ranking_weight,
                        help="add the within-scene pairwise ranking loss with this weight (default 0: BCE only)")
    parser.add_argument("--ranking-margin", type=float_in_range(0, 1, high_open=True), default=defaults.ranking_margin,
                        help="P_G difference above which two samples of one scene are ranked")
    parser.add_argument("--device", choices=("cuda", "cpu"), default=None, help="default: CUDA when present")
    parser.add_argument("--cpu-threads", type=counted_option(TrainConfig, "cpu_threads"), default=defaults.cpu_threads,
                        help="torch threads on the CPU (1 is faster when other jobs share the cores)")
    parser.add_argument("--loader-workers", type=counted_option(TrainConfig, "loader_workers"),
                        default=defaults.loader_workers,
                        help="processes that build the feature grids while the network trains (default 0: "
                             "between the steps)")
    parser.add_argument("--allow-object-overlap", action="store_true",
                        help="accept objects present in both --data and --val")
    parser.add_argument("--keep-epochs", action="store_true",
                        help="also write every epoch's checkpoint (OUT/epoch_NNN.pt), e.g. for `vhgrasp average`")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--config", type=path_argument, action="append", default=[], metavar="FILE",
                        help="a YAML file of training settings (TrainConfig's fields), e.g. a network and its grid "
                             "from configs/networks/ (fig3.yaml, the paper's, is the default; grid24.yaml the shipped one's); several: each "
                             "over the ones before, all over the scenario's training; the options over them all")
    # The defaults above are TrainConfig's. An option not given is None instead, so that a
    # --config file's value stands where no option overrides it.
    parser.set_defaults(**{dest: None for dest in _SETTING_OF})


def train_config_from_arguments(args: argparse.Namespace, base: TrainConfig | None = None) -> TrainConfig:
    """The `TrainConfig` of `vhgrasp train`: `base` (the scenario's `training`, its seed the
    scenario's `random_seed` unless set; None: TrainConfig's defaults, the default scenario's),
    the --config files in order over it (ConfigError naming the file and the setting), then
    the options that were given."""
    config = TrainConfig() if base is None else base
    for path in getattr(args, "config", None) or []:
        config = load_config(TrainConfig, filename=path, defaults=config)
    given = {field: getattr(args, dest) for dest, field in _SETTING_OF.items() if getattr(args, dest, None) is not None}
    if "init_from" in given:
        given["init_from"] = str(given["init_from"])
    return dataclasses.replace(config, **given)
