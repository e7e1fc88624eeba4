"""Training throughput (issue 5): samples per second of `vhgrasp.learning.train` on the CPU.

    .venv/bin/python benchmarks/bench_train.py [--scenes 40] [--samples 1024] [--epochs 3] [--threads 2] \
        [--loader-workers 0,1] [--config configs/networks/grid24.yaml]

A training step is the feature grids of a batch (`train_data.SceneFeatures`: one
FeatureExtractor per scene, its GPIS fitted and cached when the scene first comes up)
plus the network's forward and backward pass and the Adam step. The scenes are
`dataset.synthetic_scene` records (a ball's camera points, contacts and grasp poses, in
the real shard format, written by `dataset.generate_dataset`), so the GPIS and the
features cost what they cost on generated data. A synthetic scene has 20-60 samples
against about 120 in the shipped model's data, so the per-scene extractor cost weighs
about three times as much per sample here: the rate is a lower bound for real data.

Prints `name: value unit` per loader setting (`TrainConfig.loader_workers`: 0 builds the
features between the steps, N > 0 in N worker processes ahead of the network); the rate is the
median over runs of the second epoch's rate (the trainer's own `train_samples_per_second`,
measured over the epoch's training part; the first epoch holds the start-up of the workers and
the compiled kernels), the settings run alternately on the same data. `--config` (a TrainConfig YAML, as `vhgrasp train
--config` takes: one of configs/networks/) times that network and its feature grid instead of the
default one (Fig. 3's, `fig3.yaml`); `train_network` names it.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

from vhgrasp.config import load_config
from vhgrasp.learning.dataset import generate_dataset, plan_scenes, read_dataset, synthetic_scene
from vhgrasp.learning.train import train
from vhgrasp.learning.train_config import TrainConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=40, help="training scenes")
    parser.add_argument("--samples", type=int, default=1024, help="training samples per epoch")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--loader-workers", default="0,1", help="loader worker counts to compare, comma-separated")
    parser.add_argument("--config", type=Path, default=None,
                        help="a TrainConfig YAML whose network is timed (default: TrainConfig's, Fig. 3)")
    args = parser.parse_args()
    base = TrainConfig() if args.config is None else load_config(TrainConfig, filename=args.config)
    loader_workers = [int(part) for part in args.loader_workers.split(",")]

    with tempfile.TemporaryDirectory() as folder:
        train_dir, val_dir = Path(folder) / "train", Path(folder) / "val"
        # Object-disjoint, as the trainer requires: train on balls a-d, validate on ball v.
        generate_dataset(train_dir, plan_scenes([f"ball_{c}" for c in "abcd"], args.scenes, seed=0),
                         synthetic_scene, progress=False)
        generate_dataset(val_dir, plan_scenes(["ball_v"], 4, seed=1), synthetic_scene, progress=False)
        tables = read_dataset(train_dir)
        rates: dict[int, list[float]] = {k: [] for k in loader_workers}
        shares: dict[int, list[float]] = {k: [] for k in loader_workers}
        for epoch in range(args.epochs):  # one run per setting in turn: the same load on each
            for workers in loader_workers:
                # Two epochs, the second timed: the first holds the workers' start-up (once per run).
                config = dataclasses.replace(
                    base, epochs=2, max_train_samples=args.samples, max_val_samples=256, device="cpu",
                    cpu_threads=args.threads, class_weighting="none", loader_workers=workers, seed=epoch)
                result = train(train_dir, Path(folder) / f"out_{workers}_{epoch}", config, val=val_dir,
                               progress=False, log=lambda line: None)
                record = result.history[1]
                rates[workers].append(record["train_samples_per_second"])
                seconds = record["train_samples"] / record["train_samples_per_second"]
                shares[workers].append(record["compute_seconds"] / seconds)

    for workers in loader_workers:
        suffix = "" if workers == 0 else f"_loader_workers_{workers}"
        print(f"train_samples_per_second{suffix}: {statistics.median(rates[workers]):.1f} samples/s")
        print(f"train_samples_per_second{suffix}_per_epoch: {' '.join(f'{r:.1f}' for r in rates[workers])} samples/s")
        print(f"train_network_share_of_step_time{suffix}: {100 * statistics.median(shares[workers]):.0f} %")
    if 0 in loader_workers:
        for workers in loader_workers:
            if workers:
                print(f"train_speedup_loader_workers_{workers}: "
                      f"{statistics.median(rates[workers]) / statistics.median(rates[0]):.2f} x")
    print(f"train_samples_per_scene: {tables.num_samples / args.scenes:.0f} samples")
    print(f"train_threads: {args.threads} count")
    print(f"train_network: {args.config or 'TrainConfig default (configs/networks/fig3.yaml)'}")


if __name__ == "__main__":
    main()
