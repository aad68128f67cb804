#!/usr/bin/env bash
# Every benchmark behind the README's figures, JSON into reports/ (one machine, one date).
#   bash scripts/benchmarks.sh [quick]
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 100) + 1 ))}"
q=()
if [ "${1:-}" = quick ]; then q=(--quick); fi
mkdir -p reports
.venv/bin/metareason bench normaliser --models models --repeats 40 --out reports/bench_normaliser.json
.venv/bin/metareason bench ros --json --out reports/bench_ros.json
.venv/bin/metareason bench policies --json --out reports/bench_policies.json
.venv/bin/metareason bench generate --json --out reports/bench_generate.json
.venv/bin/metareason bench planner "${q[@]}" --json --out reports/bench_planner.json
if [ "${1:-}" != quick ]; then  # about 13 minutes on 2 cores
  .venv/bin/metareason bench clock --problems 4 --repeats 3 --out reports/bench_clock.json
fi
