#!/bin/bash
# The scorer at the paper's scale: about 1.1 M noisy labelled samples (5,600 scenes of the train
# split and its procedural shapes, 0-5 touches, random stable pose, yaw and scale, the depth
# noise on: the default station), the network the study chose (configs/networks/grid24.yaml,
# docs/results.md "The network study"), and its learning curve: the first 520 scenes (~100 k
# samples), the first 1,560 (~300 k) and all, each trained for the same three passes over its
# data (epochs of 20,000 samples, batch 32), each judged on the study's 360 paper-kind
# observations beside the shipped network.
#
#   scripts/paper_scale_training.sh             # all of it; re-running resumes every step
#   STEPS="data" scripts/paper_scale_training.sh  # only some steps: data, curve
#
# About 1 h 20 min for the data on 2 cores (Ray, a local instance over the machine's cores;
# `--address` joins a cluster), then about 1 h 15 min for the three trainings and 10 min for the
# evaluations. The data regenerate byte-identically from these seeds; an interrupted training
# goes on with --resume from its last.pt.
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
STEPS=${STEPS:-data curve}
DATA=data/train_noise_1m
VAL=data/val_noise_0to5
OUT=${OUT:-out/paper_scale}
NETWORK=configs/networks/grid24.yaml
TOUCHES='{generation: {touches: [0, 5]}}'
EPOCH_SAMPLES=20000

if [[ " $STEPS " == *" data "* ]]; then
  $V generate --objects ../shared/objects --split train --scenes 5600 --seed 2 --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $DATA
  $V generate --objects ../shared/objects --split validation --scenes 150 --seed 3 --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $VAL
fi

if [[ " $STEPS " == *" curve "* ]]; then
  [ -f "$OUT/fc_shipped/results.csv" ] || $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials 30 \
      --scorer dnn --cache cache/study_paper_kinds --workers 2 --no-progress --out "$OUT/fc_shipped"
  samples=$(.venv/bin/python -c "import json; print(json.load(open('$DATA/manifest.json'))['samples'])")
  # Three passes over each set: 15 and 45 epochs of 20,000 samples for the ~100 k and ~300 k
  # sets (98,744 samples in the first 520 scenes), three times the whole set's samples for all.
  for point in 520:15 1560:45 all:$(( (3 * samples + EPOCH_SAMPLES - 1) / EPOCH_SAMPLES )); do
    scenes=${point%%:*} epochs=${point##*:}
    name=grid24_$scenes
    [ -f "$OUT/fc_$name/results.csv" ] && continue
    limit=(); [ "$scenes" = all ] || limit=(--max-train-scenes "$scenes")
    resume=(); [ -f "$OUT/$name/last.pt" ] && resume=(--resume)
    $V train --config $NETWORK --data $DATA --val $VAL "${limit[@]}" --epochs "$epochs" --batch-size 32 \
        --max-train-samples $EPOCH_SAMPLES --max-val-samples 4000 --cpu-threads 2 --class-weighting none --seed 0 \
        --no-progress --out "$OUT/$name" "${resume[@]}"
    $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials 30 --scorer dnn \
        --checkpoint "$OUT/$name/best.pt" --cache cache/study_paper_kinds --workers 2 --no-progress --out "$OUT/fc_$name"
  done
  .venv/bin/python scripts/learning_curve.py "$OUT/grid24_520:$OUT/fc_grid24_520" \
      "$OUT/grid24_1560:$OUT/fc_grid24_1560" "$OUT/grid24_all:$OUT/fc_grid24_all" \
      --reference "shipped=$OUT/fc_shipped" --out "$OUT/learning_curve_samples.png"
fi
