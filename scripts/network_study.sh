#!/bin/bash
# The network study on noisy data: four candidates (configs/networks/) trained on the same data
# with the same gradient steps (EPOCHS epochs of 8,000 samples, batch 32: 250 steps per epoch),
# each evaluated on the same paper-kind observations (one observation cache, made with the
# shipped network).
#
#   scripts/network_study.sh                   # 6 epochs (1,500 steps), out/study: about 50 min on 2 cores
#   EPOCHS=24 TRIALS=30 STUDY=out/study_6000 scripts/network_study.sh   # 6,000 steps, 360 observations
#
# Run from anywhere; re-running resumes the data and skips the candidates already evaluated.
# The data regenerate from these seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
EPOCHS=${EPOCHS:-6}
STUDY=${STUDY:-out/study}
CANDIDATES=${CANDIDATES:-fig3 narrow grid24 strided}
TRIALS=${TRIALS:-10}  # poses per paper-kind object (the first 10 are the cache's; more extend it)
$V generate --objects ../shared/objects --split validation --scenes 100 --seed 1 --workers 2 --scenes-per-shard 10 \
    --out data/val_noise_v1 --no-progress
$V generate --objects ../shared/objects --split train --scenes 1040 --seed 0 --workers 2 --scenes-per-shard 10 \
    --out data/train_noise_v1 --no-progress
[ -f "$STUDY/fc_shipped/results.csv" ] || $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials "$TRIALS" --scorer dnn \
    --cache cache/study_paper_kinds --workers 2 --no-progress --out "$STUDY/fc_shipped"
for candidate in $CANDIDATES; do
  [ -f "$STUDY/fc_$candidate/results.csv" ] && continue
  resume=(); [ -f "$STUDY/$candidate/last.pt" ] && resume=(--resume)
  $V train --config configs/networks/$candidate.yaml --data data/train_noise_v1 --val data/val_noise_v1 \
      --epochs "$EPOCHS" --batch-size 32 --max-train-samples 8000 --max-val-samples 4000 --cpu-threads 2 \
      --class-weighting none --seed 0 --no-progress --out "$STUDY/$candidate" "${resume[@]}"
  $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials "$TRIALS" --scorer dnn --checkpoint "$STUDY/$candidate/best.pt" \
      --cache cache/study_paper_kinds --workers 2 --no-progress --out "$STUDY/fc_$candidate"
done
