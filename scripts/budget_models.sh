#!/usr/bin/env bash
# The models shipped for the 5 s budget (models/budgets/5s), from the budget study's dataset, and
# their held-out evaluation beside the 1 s models' on the same 5 s profiles.
#   bash scripts/budget_models.sh [DATA_DIR] [--evaluate-only]
# --evaluate-only scores the shipped sets on DATA_DIR's held-out profiles without training (the
# held-out workspaces are never trained on, so a grown dataset's are a superset), and judges the
# 5 s set through the gate (offline/evaluation/ship_models.py; outcome in reports/checks.json).
# Trained as the 1 s set is (`metareason reproduce`: the CNN normaliser, seed 2021): DOS and the
# model-based method, below fixed time in no cell at any budget of the budget study
# (docs/results.md), and the fixed-time baselines. The meta-reasoner decides an episode
# that runs 5 s with this set (docs/ros.md).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${1:-data/budget5}"
TRAIN=1
if [ "${2:-}" = "--evaluate-only" ]; then TRAIN=0; elif [ -n "${2:-}" ]; then
  echo "usage: bash scripts/budget_models.sh [DATA_DIR] [--evaluate-only]" >&2; exit 2
fi
MR=.venv/bin/metareason
PY=.venv/bin/python
SETS=("$DATA/two_passages" "$DATA/forest")
if [ "$TRAIN" = 1 ]; then
  # trained into build/ (git-ignored), then through the gate: a file below fixed time in some
  # held-out cell is not written into models/budgets/5s (the message names the cell)
  CAND=build/candidates_5s
  rm -rf "$CAND"
  "$MR" train --method all --methods dos model_based best_fixed_time fixed_time \
    --data "${SETS[@]}" --normaliser cnn --models models --seed 2021 \
    --out "$CAND/policies" --no-progress
  "$MR" evaluate --data "${SETS[@]}" --models "$CAND" --normaliser cnn --normaliser-models models \
    --no-table2 --json "$CAND/table3.json" --out "$CAND/table3.md"
  "$PY" -m metareason_ros.offline.evaluation.ship_models --candidates "$CAND" --evaluation "$CAND/table3.json" \
    --into models/budgets/5s
fi
for m in models/budgets/5s models; do  # the 5 s set, then the 1 s set on the same 5 s profiles
  tag=$([ "$m" = models ] && echo 1s || echo 5s)
  "$MR" evaluate --data "${SETS[@]}" --models "$m" --normaliser cnn --normaliser-models models \
    --no-table2 --json "reports/budget5_models_$tag.json" --out "reports/budget5_models_$tag.md"
done
.venv/bin/python -m metareason_ros.offline.studies.compare_budget_sets reports/budget5_models_5s.json \
  reports/budget5_models_1s.json --methods dos model_based --json reports/budget5_models.json \
  | tee reports/budget5_models.md
# the gate on the shipped 5 s set, from its own held-out evaluation: each manifest records its
# cells, reports/checks.json the outcome per file; exit 1 if a shipped file is below fixed time
"$PY" -m metareason_ros.offline.evaluation.ship_models --evaluation reports/budget5_models_5s.json --into models/budgets/5s
