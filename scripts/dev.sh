#!/usr/bin/env bash
# One entry point for a fresh Debian machine with Python 3.11:
#   bash scripts/dev.sh demo   set up .venv/ and run the main job
#   bash scripts/dev.sh test   set up .venv/ and run the test suite
# Set-up is idempotent: it reinstalls only when the requirements files or setup.py changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-$(command -v python3.11 || command -v python3)}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.metareason-installed
want="$(cat requirements.txt requirements-analysis.txt setup.py | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first, pinned: a looser request would make pip download a multi-GB CUDA build.
  .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -r requirements.txt -r requirements-analysis.txt
  .venv/bin/python -m pip install -q --no-deps -e .
  echo "$want" > "$stamp"
fi
# The metareason_msgs interfaces (rosidl, C/C++): rebuilt only when their sources change; without
# a compiler it says what to install and goes on (the rest of the package does not need them).
.venv/bin/python scripts/build_msgs.py
# DDS stays on this machine: localhost discovery, and a domain id of this run's own.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 100) + 1 ))}"
cmd="${1:-demo}"
shift || true
case "$cmd" in
  demo) exec .venv/bin/metareason demo "$@" ;;
  test) exec .venv/bin/python -m pytest -q "$@" ;;
  *) echo "usage: bash scripts/dev.sh {demo|test} [args...]" >&2; exit 2 ;;
esac
