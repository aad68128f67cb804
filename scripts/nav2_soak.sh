#!/usr/bin/env bash
# The Nav2-stack tests N times in a row (default 10) while a busy loop keeps one core busy, as
# docs/testing.md reports: bash scripts/nav2_soak.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
N="${N:-10}"
TESTS=(test/test_nav2_bringup.py test/test_nav2_costmap_updates.py test/test_nav2_stack.py
       test/test_nav2_planner_server.py)
( while :; do :; done ) &
busy=$!
trap 'kill "$busy" 2>/dev/null || true' EXIT
for i in $(seq 1 "$N"); do
  start=$(date +%s)
  if ! .venv/bin/python -m pytest -q -p no:cacheprovider "${TESTS[@]}" "$@"; then
    echo "soak: run $i of $N failed"
    exit 1
  fi
  echo "soak: run $i of $N passed in $(( $(date +%s) - start )) s"
done
echo "soak: all $N runs passed ($(nproc) cores, one kept busy)"
