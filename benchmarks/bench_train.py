"""Training throughput (issue 5): samples per second of `vhgrasp.train` on the CPU.

    .venv/bin/python benchmarks/bench_train.py [--scenes 40] [--samples 1024] [--epochs 3] [--threads 2]

A training step is the feature grids of a batch (`train_data.SceneFeatures`: one
FeatureExtractor per scene, its GPIS fitted and cached when the scene first comes up)
plus the network's forward and backward pass and the Adam step. The scenes are
`dataset.synthetic_scene` records (a ball's camera points, contacts and grasp poses, in
the real shard format, written by `dataset.generate_dataset`), so the GPIS and the
features cost what they cost on generated data. A synthetic scene has 20-60 samples
against about 120 in the shipped model's data, so the per-scene extractor cost weighs
about three times as much per sample here: the rate is a lower bound for real data.

Prints `name: value unit`; the rate is the median over epochs (the trainer's own
`train_samples_per_second`, measured over the epoch's training part).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from vhgrasp.dataset import generate_dataset, plan_scenes, read_dataset, synthetic_scene
from vhgrasp.train import train
from vhgrasp.train_config import TrainConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=40, help="training scenes")
    parser.add_argument("--samples", type=int, default=1024, help="training samples per epoch")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as folder:
        train_dir, val_dir = Path(folder) / "train", Path(folder) / "val"
        # Object-disjoint, as the trainer requires: train on balls a-d, validate on ball v.
        generate_dataset(train_dir, plan_scenes([f"ball_{c}" for c in "abcd"], args.scenes, seed=0),
                         synthetic_scene, progress=False)
        generate_dataset(val_dir, plan_scenes(["ball_v"], 4, seed=1), synthetic_scene, progress=False)
        tables = read_dataset(train_dir)
        config = TrainConfig(epochs=args.epochs, max_train_samples=args.samples, max_val_samples=256,
                             device="cpu", cpu_threads=args.threads, class_weighting="none")
        result = train(train_dir, Path(folder) / "out", config, val=val_dir, progress=False, log=lambda line: None)

    rates = [epoch["train_samples_per_second"] for epoch in result.history]
    train_seconds = [epoch["train_samples"] / epoch["train_samples_per_second"] for epoch in result.history]
    network_share = [epoch["compute_seconds"] / seconds for epoch, seconds in zip(result.history, train_seconds)]
    print(f"train_samples_per_second: {statistics.median(rates):.1f} samples/s")
    print(f"train_samples_per_second_per_epoch: {' '.join(f'{r:.1f}' for r in rates)} samples/s")
    print(f"train_network_share_of_step_time: {100 * statistics.median(network_share):.0f} %")
    print(f"train_samples_per_scene: {tables.num_samples / args.scenes:.0f} samples")
    print(f"train_threads: {args.threads} count")


if __name__ == "__main__":
    main()
