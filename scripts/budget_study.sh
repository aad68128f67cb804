#!/usr/bin/env bash
# The budget study: a 5 s dataset with improvement events, then every method trained and
# evaluated at budgets of 1, 2 and 5 s from the same runs (metareason budget-study).
#   bash scripts/budget_study.sh [WORKSPACES] [OUT_DIR]
# Generation is resumable and grows in steps of 25 workspaces, two_passages and forest in turn,
# so a stop at any point leaves both distributions with data; rerun the same command to go on.
# Cost, measured here (2-core VM, 2026-12-21): 74-98 core-seconds per workspace (RRT*, PRM* and Lazy
# PRM* x 4 runs of 5 s on the v3 work clock, one 2 s BIT* reference, the lattice optimum; the
# manifest's history records each call's compute). RAY=ADDRESS
# runs every generate call as Ray tasks.
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET="${1:-150}"
OUT="${2:-data/budget5}"
RAY_ARGS=()
if [ -n "${RAY:-}" ]; then RAY_ARGS=(--ray "$RAY"); fi
MR=.venv/bin/metareason
have() {  # workspaces a dataset directory already plans (0 before its first call)
  .venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["spec"]["workspaces"])' \
    "$OUT/$1/manifest.json" 2>/dev/null || echo 0
}
for ((n = 25; n <= TARGET; n += 25)); do
  for env in two_passages forest; do
    if [ "$(have "$env")" -gt "$n" ]; then continue; fi  # done in an earlier call: datasets only grow
    "$MR" generate --env "$env" --planner RRTstar,PRMstar,LazyPRMstar --workspaces "$n" \
      --runs-per-workspace 4 --running-time 5 --steps 200 --seed 5 \
      --reference-planners BITstar --reference-time 2 --work-model v3 \
      --out "$OUT/$env" --no-progress "${RAY_ARGS[@]}"
  done
done
"$MR" budget-study --data "$OUT/two_passages" "$OUT/forest" --budgets 1 2 5 \
  --json reports/budget_study.json --out reports/budget_study.md --plot reports/budget_study.png
