#!/bin/bash
# S2's touch rules side by side on the paper's kinds, depth noise on (the default): the paper's
# rule (variance), the rule aimed at the network's best grasps (grasp_contacts) and random
# touches (the floor), each at 0 and 1 touch on the same object poses (the 0-touch cells are the
# same view in all three). Then each rule's 1-touch cells paired with the paper's rule's, and each
# rule's 1 touch against its 0 (scripts/compare_runs.py). Run from anywhere; about 40 min per rule
# with 2 workers on 2 cores at 25 poses (TRIALS=100: the Table I resolution, about 2.5 h per rule).
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
TRIALS=${TRIALS:-25}
for rule in variance grasp_contacts random; do
  $V evaluate --scenario configs/paper_kinds_evaluation.yaml --touches 0,1 --trials "$TRIALS" \
      --scorer dnn,dnn+check,baseline --touch-rule $rule --workers 2 --no-progress \
      --out out/touch_rules_$TRIALS/$rule
done
for rule in grasp_contacts random; do
  .venv/bin/python scripts/compare_runs.py "$rule=out/touch_rules_$TRIALS/$rule" \
      "variance=out/touch_rules_$TRIALS/variance" --touches 1
done
for rule in variance grasp_contacts random; do
  echo "$rule: 1 touch against 0 (results.md, paired comparisons)"
  grep -E "@ 1 \| .* @ 0 \|" "out/touch_rules_$TRIALS/$rule/results.md" || true
done
