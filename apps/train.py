"""The options of `vhgrasp train` and the `TrainConfig` they make (`vhgrasp.learning.train.run_train`
runs it; `vhgrasp.learning.train_config.check_train_inputs` checks the folders and files first)."""

from __future__ import annotations

import argparse
from pathlib import Path

from apps.argument_types import float_in_range, int_in_range
from vhgrasp.learning.train_config import CLASS_WEIGHTING, TrainConfig

__all__ = ["add_train_arguments", "train_config_from_arguments"]


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `vhgrasp train`."""
    defaults = TrainConfig()
    parser.add_argument("--data", required=True,
                        help="training dataset folder (vhgrasp generate), or several joined by commas "
                             "(e.g. the train split's and the training shapes')")
    parser.add_argument("--val", type=Path, help="validation dataset folder with other objects "
                        "(default: split --data by object)")
    parser.add_argument("--epochs", type=int_in_range(1), default=defaults.epochs)
    parser.add_argument("--batch-size", type=int_in_range(1), default=defaults.batch_size)
    parser.add_argument("--out", type=Path, required=True, help="output folder (last.pt, best.pt, curves)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--init", type=Path, default=None, metavar="CHECKPOINT",
                        help="start from this scorer checkpoint's weights (fine-tuning), e.g. "
                             "models/scorer/scorer.pt")
    parser.add_argument("--lr", type=float_in_range(0, low_open=True), default=defaults.learning_rate,
                        help="Adam learning rate (> 0)")
    parser.add_argument("--dropout", type=float_in_range(0, 1, high_open=True), default=defaults.dropout,
                        help="in [0, 1)")
    parser.add_argument("--seed", type=int_in_range(0), default=defaults.seed)
    parser.add_argument("--max-train-samples", type=int_in_range(1), default=None, help="per epoch (default: all)")
    parser.add_argument("--max-val-samples", type=int_in_range(1), default=defaults.max_val_samples)
    parser.add_argument("--class-weighting", choices=CLASS_WEIGHTING, default=defaults.class_weighting)
    parser.add_argument("--ranking-weight", type=float_in_range(0), default=defaults.ranking_weight,
                        help="add the within-scene pairwise ranking loss with this weight (default 0: BCE only)")
    parser.add_argument("--ranking-margin", type=float_in_range(0, 1, high_open=True), default=defaults.ranking_margin,
                        help="P_G difference above which two samples of one scene are ranked")
    parser.add_argument("--device", choices=("cuda", "cpu"), default=None, help="default: CUDA when present")
    parser.add_argument("--cpu-threads", type=int_in_range(1), default=defaults.cpu_threads,
                        help="torch threads on the CPU (1 is faster when other jobs share the cores)")
    parser.add_argument("--loader-workers", type=int_in_range(0), default=defaults.loader_workers,
                        help="processes that build the feature grids while the network trains (default 0: "
                             "between the steps)")
    parser.add_argument("--allow-object-overlap", action="store_true",
                        help="accept objects present in both --data and --val")
    parser.add_argument("--keep-epochs", action="store_true",
                        help="also write every epoch's checkpoint (OUT/epoch_NNN.pt), e.g. for `vhgrasp average`")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def train_config_from_arguments(args: argparse.Namespace) -> TrainConfig:
    """The `TrainConfig` of `vhgrasp train`'s options."""
    return TrainConfig(epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr,
                       dropout=args.dropout, seed=args.seed, max_train_samples=args.max_train_samples,
                       max_val_samples=args.max_val_samples, class_weighting=args.class_weighting,
                       device=args.device, cpu_threads=args.cpu_threads,
                       init_from=str(args.init) if args.init else None,
                       ranking_weight=args.ranking_weight, ranking_margin=args.ranking_margin,
                       keep_epochs=args.keep_epochs, loader_workers=args.loader_workers)
