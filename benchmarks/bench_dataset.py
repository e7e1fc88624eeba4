"""Training-data generation: scene time, samples per second per core, bytes stored per sample.

    .venv/bin/python benchmarks/bench_dataset.py [--scenes N] [--dataset DIR]

Runs `apps.scenes.generate_scene` on N planned scenes (one process pinned to one core and
one thread, so the rate is per core; the first scene of each object variant also builds its ground-truth distance field),
writes them as one shard, and reads a dataset folder back (default: data/train_v1 when
present) for the bytes per sample of real shards. Medians over scenes.
"""

from __future__ import annotations

import os

# One core, as a `vhgrasp generate --workers N` worker runs (workers.one_thread_per_worker): the
# figures are per core, and a second thread of the compiled kernels only spins on a 2-core machine.
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "IGL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from apps.scenes import generate_scene
from vhgrasp.learning import dataset
from vhgrasp.learning.dataset import plan_scenes, read_dataset, shard_path, write_shard
from vhgrasp.perception.gpis import GpisDataWarning
from vhgrasp.paths import REPO_ROOT


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--dataset", default=str(REPO_ROOT / "data" / "train_v1"))
    args = parser.parse_args()

    specs = plan_scenes(["cylinder", "box"], args.scenes, seed=0, scenes_per_variant=2)
    records, seconds, cpu_seconds = [], [], []
    for spec in specs:
        start, cpu_start = time.perf_counter(), time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GpisDataWarning)
            records.append(generate_scene(spec))
        seconds.append(time.perf_counter() - start)
        cpu_seconds.append(time.process_time() - cpu_start)
    samples = np.array([len(r["label"]) for r in records])
    labels = np.concatenate([r["label"] for r in records])
    print(f"scene time (median of {len(specs)}, procedural cylinder/box): {np.median(seconds):.2f} s")
    print(f"samples per scene (median): {np.median(samples):.0f} samples")
    print(f"scene CPU time (median): {np.median(cpu_seconds):.2f} s")
    print(f"generated samples per second per core (wall clock): {samples.sum() / sum(seconds):.1f} samples/s")
    print(f"generated samples per CPU second (load-independent): {samples.sum() / sum(cpu_seconds):.1f} samples/s")
    print(f"positive share (P_G >= 0.8), procedural scenes: {np.mean(labels >= 0.8):.3f}")

    with tempfile.TemporaryDirectory() as folder:
        path = shard_path(folder, 0)
        write_shard(path, dataset._assemble_shard(specs, records, [None] * len(records)))
        print(f"bytes stored per sample (procedural shard): {path.stat().st_size / samples.sum():.0f} B")
        print(f"bytes stored per scene (procedural shard): {path.stat().st_size / len(records):.0f} B")

    folder = Path(args.dataset)
    shards = sorted(folder.glob("shard_*.npz"))
    if shards:
        start = time.perf_counter()
        tables = read_dataset(folder)
        read_time = time.perf_counter() - start
        size = sum(p.stat().st_size for p in shards)
        print(f"bytes stored per sample ({folder.name}, {len(shards)} shards): {size / tables.num_samples:.0f} B")
        print(f"samples in {folder.name}: {tables.num_samples} samples")
        print(f"positive share (P_G >= 0.8), {folder.name}: {np.mean(tables.sample_label >= 0.8):.3f}")
        print(f"read_dataset rate: {tables.num_samples / read_time:.0f} samples/s")


if __name__ == "__main__":
    main()
