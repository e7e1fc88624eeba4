#!/bin/bash
# S2's touch rules side by side on the paper's kinds, depth noise on (the default): the paper's
# rule (variance), the rule aimed at the network's best grasps (grasp_contacts), random touches
# (the floor) and the oracle touch (chosen with the true surface: where the estimate misses the
# object most; the ceiling), each at the TOUCHES counts on the same object poses (the 0-touch
# cells are the same view for every rule, so only the first rule of RULES makes them; the counts
# of one pose are one nested touch sequence). Then each rule's 1-touch cells paired with the
# first rule's, and each rule's touches against the 0-touch cells (scripts/compare_runs.py).
# Run from anywhere.
#
#   scripts/touch_rules_study.sh                               # the default station, 0 and 1 touch, 25 poses
#   VIEW=configs/paper_view.yaml TOUCHES=0..5 TRIALS=30 OUT=out/touch_rules_paper_view scripts/touch_rules_study.sh
#
# Without the oracle scorer (SCORERS=dnn,dnn+check,baseline), with 2 workers on 2 cores and other
# jobs beside it, in the paper view: the first rule at 30 poses and 0,1 touches 53 min, a later
# rule at 1 touch 40 min at 20 poses and 11 min at 10 (TRIALS=100, the Table I resolution, about
# 3 h for the first rule); the oracle scorer labels every hypothesis with the ground truth and
# costs more. Rules may run at fewer poses than the first: the pairs are the poses both have.
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin/vhgrasp
TRIALS=${TRIALS:-25}
TOUCHES=${TOUCHES:-0,1}
RULES=${RULES:-variance grasp_contacts random oracle}
SCORERS=${SCORERS:-dnn,dnn+check,baseline,oracle}
OUT=${OUT:-out/touch_rules_$TRIALS}
view=(); [ -n "${VIEW:-}" ] && view=(--scenario "$VIEW")  # a scenario over the paper-kind one
first=${RULES%% *}
with_touches=$(echo "$TOUCHES" | sed -E 's/^0\.\./1../; s/^0,//')  # TOUCHES less the 0-touch cells
for rule in $RULES; do
  [ -f "$OUT/$rule/results.csv" ] && continue
  counts=$TOUCHES; [ "$rule" = "$first" ] || counts=$with_touches
  $V evaluate --scenario configs/paper_kinds_evaluation.yaml "${view[@]}" --touches "$counts" --trials "$TRIALS" \
      --scorer "$SCORERS" --touch-rule $rule --workers 2 --no-progress --out "$OUT/$rule"
done
for rule in $RULES; do
  [ "$rule" = "$first" ] || .venv/bin/python scripts/compare_runs.py "$rule=$OUT/$rule" "$first=$OUT/$first" --touches 1
done
for rule in $RULES; do
  echo "$rule: its touches against none (the 0-touch cells of $first)"
  .venv/bin/python scripts/compare_runs.py "$rule=$OUT/$rule" "$first=$OUT/$first" --b-touches 0
done
