#!/usr/bin/env bash
# The datasets behind the published results. Resumable: rerun the same command to finish.
#   bash scripts/generate_datasets.sh [OUT_DIR] [WORKSPACES] [RUNS_PER_WORKSPACE] [PREDICTOR_WS]
# 1. Meta-reasoning: one dataset per training distribution, the paper's three planners sharing
#    each workspace and its reference runs (RRT* and BIT*, 3 s each, one seed).
# 2. Normaliser labels: the three predictor distributions, reference runs plus one short RRT*
#    run per workspace (the CNN learns from the workspaces' optima only).
# 3. The optimum of every workspace by the lattice search (`metareason optimum`), and PRM*'s runs
#    again with the faithful recorder on the v2 work clock (`metareason rerun`), both stored
#    beside the runs of steps 1-2 (which are on the v1 work clock: --work-model v1, and without
#    the lattice search or improvement events at generation: --no-lattice-optimum --no-events,
#    as the committed data was made).
# Cost, measured here (2-core VM): 25-55 core-seconds per workspace of the five training
# distributions (3 planners x 4 runs of 1 s plus two 3 s references, on the work clock), about
# 22 per predictor workspace; 1.5-2 per workspace for the optimum, about 5 for the PRM* rerun.
# Each manifest's `history`, `optimum` and `reruns` entries record the compute of every call.
# The defaults are the committed data, the published sizes of `metareason reproduce`: 376
# workspaces per training distribution (forest 368, maze 320, rooms 360: WS_PER_ENV), the
# predictors 80. WORKSPACES sets one size for every distribution (and give reproduce the same
# --workspaces). The paper's sizes (4,500 train / 500 test profiles, 20 runs per held-out
# workspace) are about `bash scripts/generate_datasets.sh data/paper 280 20` on a cluster with
# RAY=ADDRESS (every generate call then runs as Ray tasks; a new OUT_DIR, since a dataset's runs
# per workspace are part of its spec).
# Time is the deterministic work clock (--clock work): a seeded dataset is reproduced exactly.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-data/published}"
WS="${2:-}"
WS_DEFAULT=376
# committed sizes that differ from WS_DEFAULT
declare -A WS_PER_ENV=([forest]=368 [maze]=320 [rooms]=360)
RUNS="${3:-4}"
PWS="${4:-80}"
RAY_ARGS=()
if [ -n "${RAY:-}" ]; then RAY_ARGS=(--ray "$RAY"); fi
# Workspaces per distribution: WS if given, else the committed size (datasets grow: rerun with a
# larger number to extend them, the same problems first).
# WORKERS=N limits the local worker processes (default: all cores).
ws_of() { if [ -n "$WS" ]; then echo "$WS"; else echo "${WS_PER_ENV[$1]:-$WS_DEFAULT}"; fi; }
WORKER_ARGS=()
if [ -n "${WORKERS:-}" ]; then WORKER_ARGS=(--workers "$WORKERS"); fi
# ENVS="forest maze" limits a run to those distributions (grow them in turns, a few at a time).
wanted() { [ -z "${ENVS:-}" ] || [[ " $ENVS " == *" $1 "* ]]; }
for env in two_passages forest maze bugtrap rooms; do
  wanted "$env" || continue
  .venv/bin/metareason generate --env "$env" --planner RRTstar,PRMstar,LazyPRMstar \
    --workspaces "$(ws_of "$env")" --runs-per-workspace "$RUNS" --running-time 1.0 --steps 200 \
    --reference-planners RRTstar BITstar --reference-seeds 1 --reference-time 3.0 \
    --seed 2021 --clock work --work-model v1 --no-lattice-optimum --no-events --no-progress \
    --out "$OUT/$env" "${RAY_ARGS[@]}" "${WORKER_ARGS[@]}"
done
for env in predictor_1 predictor_2 predictor_3; do
  wanted "$env" || continue
  .venv/bin/metareason generate --env "$env" --planner RRTstar \
    --workspaces "$PWS" --runs-per-workspace 1 --running-time 0.25 --steps 50 \
    --reference-planners BITstar RRTstar --reference-seeds 1 --reference-time 1.5 \
    --seed 2021 --clock work --work-model v1 --no-lattice-optimum --no-events --no-progress \
    --out "$OUT/$env" "${RAY_ARGS[@]}" "${WORKER_ARGS[@]}"
done
# 3. (no Ray for these two: each workspace is 2-5 core-seconds; --workers applies)
ALL=()
for env in two_passages predictor_1 predictor_2 predictor_3 forest maze bugtrap rooms; do
  if wanted "$env"; then ALL+=("$OUT/$env"); fi
done
if [ ${#ALL[@]} -gt 0 ]; then
  .venv/bin/metareason optimum --data "${ALL[@]}" --no-progress "${WORKER_ARGS[@]}"
fi
TRAIN=()
for env in two_passages forest maze bugtrap rooms; do
  if wanted "$env"; then TRAIN+=("$OUT/$env"); fi
done
if [ ${#TRAIN[@]} -gt 0 ]; then
  .venv/bin/metareason rerun --planner PRMstar --data "${TRAIN[@]}" --no-progress \
    "${WORKER_ARGS[@]}"
fi
