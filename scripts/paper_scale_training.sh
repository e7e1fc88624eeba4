#!/bin/bash
# The scorer at the paper's scale: about 1.05 M noisy labelled samples, the network the study
# chose (configs/networks/grid24.yaml, docs/results.md "The network study"), and its learning
# curve. The data: 4,500 scenes of the default station (the train split and its procedural
# shapes, 0-5 touches, random stable pose, yaw and scale, the depth noise on) and 1,000 scenes of
# the paper view (configs/paper_view.yaml: the same objects turned at random in 3D). The curve:
# the first 520 default scenes (~100 k samples), the first 1,560 (~300 k) and all of both sets
# (~1.05 M), each trained for the same number of passes over its data (PASSES, epochs of 20,000
# samples, batch 32), each judged on the study's 360 paper-kind observations beside the shipped
# network.
#
#   scripts/paper_scale_training.sh             # all of it; re-running resumes every step
#   STEPS="data" scripts/paper_scale_training.sh  # only some steps: data, curve
#   POINTS="520 1560" STEPS=curve scripts/paper_scale_training.sh  # some points of the curve
#   SCORERS=dnn,dnn+check,baseline,oracle POINTS=all scripts/paper_scale_training.sh  # judged by all four
#   STEPS=view scripts/paper_scale_training.sh  # the whole-set network and the shipped one in the paper view
#
# On 2 cores with nothing beside it (docs/results.md, "grid24 at the paper's scale"): the data
# 95-110 min (Ray, a local instance over the machine's cores; `--address` joins a cluster; its
# workers run at nice 15, so any other job beside them slows them about tenfold); grid24 trains at
# 290-850 samples/s depending on the machine, so one pass over the whole set takes 20-60 min; each
# evaluation 4 min (the first, which builds the observation cache, 30-45 min). A point of the
# curve needs only its first scenes, so the smaller ones can train once those are written. The
# data regenerate byte-identically from these seeds; an interrupted training goes on with
# --resume from its last.pt. The view step judges the whole-set network and the shipped one on the
# paper view's first 20 poses per object at 0 and 1 touches (one observation cache for both; the
# first run about 30 min, the second a few) and pairs them.
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
STEPS=${STEPS:-data curve}
DATA=data/train_noise_1m
VAL=data/val_noise_0to5
VIEW_DATA=data/train_paper_view
VIEW_VAL=data/val_paper_view
OUT=${OUT:-out/paper_scale}
PASSES=${PASSES:-1}
POINTS=${POINTS:-520 1560 all}
SCORERS=${SCORERS:-dnn}  # the points' judgement; the curve and the comparison read the dnn rows
NETWORK=configs/networks/grid24.yaml
TOUCHES='{generation: {touches: [0, 5]}}'
EPOCH_SAMPLES=20000

if [[ " $STEPS " == *" data "* ]]; then
  VIEW=(--scenario configs/paper_view.yaml)
  $V generate --objects ../shared/objects --split train --scenes 1000 --seed 4 "${VIEW[@]}" --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $VIEW_DATA
  $V generate --objects ../shared/objects --split validation --scenes 40 --seed 5 "${VIEW[@]}" --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $VIEW_VAL
  $V generate --objects ../shared/objects --split validation --scenes 150 --seed 3 --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $VAL
  $V generate --objects ../shared/objects --split train --scenes 4500 --seed 2 --scenario-text "$TOUCHES" \
      --backend ray --scenes-per-shard 10 --no-progress --out $DATA
fi

if [[ " $STEPS " == *" curve "* ]]; then
  [ -f "$OUT/fc_shipped/results.csv" ] || $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials 30 \
      --scorer dnn --cache cache/study_paper_kinds --workers 2 --no-progress --out "$OUT/fc_shipped"
  for scenes in $POINTS; do
    name=grid24_$scenes
    [ -f "$OUT/fc_$name/results.csv" ] && continue
    # The smaller points: the first scenes of the default station's set; all: both sets.
    data=$DATA; val=$VAL; [ "$scenes" = all ] && { data=$DATA,$VIEW_DATA; val=$VAL,$VIEW_VAL; }
    # PASSES times the set's samples (the first $scenes scenes' of the shards written so far).
    epochs=$(.venv/bin/python - "$data" "$scenes" "$PASSES" $EPOCH_SAMPLES <<'EOF'
import math, sys
from vhgrasp.learning.train_data import read_scenes
data, scenes, passes, epoch_samples = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
table = read_scenes(data)
samples = table.num_samples
if scenes != "all":
    if table.num_scenes < int(scenes):
        sys.exit(f"{data} holds {table.num_scenes} scenes, fewer than {scenes}: generate them first (STEPS=data)")
    samples = int((table.sample_scene < int(scenes)).sum())
print(math.ceil(passes * samples / epoch_samples))
EOF
)
    limit=(); [ "$scenes" = all ] || limit=(--max-train-scenes "$scenes")
    resume=(); [ -f "$OUT/$name/last.pt" ] && resume=(--resume)
    done_epochs=$(.venv/bin/python -c "import json, sys; print(len(json.load(open(sys.argv[1]))))" \
        "$OUT/$name/history.json" 2>/dev/null || echo 0)
    [ "$done_epochs" -ge "$epochs" ] || $V train --config $NETWORK --data "$data" --val "$val" "${limit[@]}" --epochs "$epochs" --batch-size 32 \
        --max-train-samples $EPOCH_SAMPLES --max-val-samples 4000 --cpu-threads 2 --class-weighting none --seed 0 \
        --no-progress --out "$OUT/$name" "${resume[@]}"
    $V evaluate --scenario configs/paper_kinds_evaluation.yaml --trials 30 --scorer "$SCORERS" \
        --checkpoint "$OUT/$name/best.pt" --cache cache/study_paper_kinds --workers 2 --no-progress --out "$OUT/fc_$name"
  done
  if [ "$POINTS" = "520 1560 all" ]; then
    .venv/bin/python scripts/learning_curve.py "$OUT/grid24_520:$OUT/fc_grid24_520" \
        "$OUT/grid24_1560:$OUT/fc_grid24_1560" "$OUT/grid24_all:$OUT/fc_grid24_all" \
        --reference "shipped=$OUT/fc_shipped" --out "$OUT/learning_curve_samples.png"
  fi
fi

if [[ " $STEPS " == *" view "* ]]; then
  [ -f "$OUT/grid24_all/best.pt" ] || { echo "$OUT/grid24_all/best.pt is missing: train it first (STEPS=curve POINTS=all)" >&2; exit 2; }
  VIEW_EVALUATION=(--scenario configs/paper_kinds_evaluation.yaml --scenario configs/paper_view.yaml --touches 0,1
        --trials 20 --scorer dnn --cache cache/paper_view_kinds --workers 2 --no-progress)
  [ -f "$OUT/view_grid24_all/results.csv" ] || $V evaluate "${VIEW_EVALUATION[@]}" --checkpoint "$OUT/grid24_all/best.pt" \
      --out "$OUT/view_grid24_all"
  [ -f "$OUT/view_shipped/results.csv" ] || $V evaluate "${VIEW_EVALUATION[@]}" --out "$OUT/view_shipped"
  .venv/bin/python scripts/compare_runs.py grid24_all="$OUT/view_grid24_all" shipped="$OUT/view_shipped"
fi
