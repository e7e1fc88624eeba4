#!/bin/bash
# The network study on noisy data: four candidates (configs/networks/) trained on the same data
# with the same gradient steps (6 epochs of 8,000 samples, batch 32: 1,500 steps), each evaluated
# on the same paper-kind observations (one observation cache, made with the shipped network).
# Run from anywhere; about 50 min on 2 cores. The data regenerate from these seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
$V generate --objects ../shared/objects --split validation --scenes 100 --seed 1 --workers 2 --scenes-per-shard 10 \
    --out data/val_noise_v1 --no-progress
$V generate --objects ../shared/objects --split train --scenes 1040 --seed 0 --workers 2 --scenes-per-shard 10 \
    --out data/train_noise_v1 --no-progress
$V evaluate --scenario configs/paper_kinds_evaluation.yaml --scorer dnn --cache cache/study_paper_kinds --workers 2 \
    --no-progress --out out/study/fc_shipped
for candidate in fig3 narrow grid24 strided; do
  $V train --config configs/networks/$candidate.yaml --data data/train_noise_v1 --val data/val_noise_v1 --epochs 6 \
      --batch-size 32 --max-train-samples 8000 --max-val-samples 4000 --cpu-threads 2 --class-weighting none --seed 0 \
      --no-progress --out out/study/$candidate
  $V evaluate --scenario configs/paper_kinds_evaluation.yaml --scorer dnn --checkpoint out/study/$candidate/best.pt \
      --cache cache/study_paper_kinds --workers 2 --no-progress --out out/study/fc_$candidate
done
