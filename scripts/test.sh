#!/usr/bin/env bash
# Set up, then run the whole test suite (unit tests, flow tests under one Prefect test harness,
# and one deployment through a real local server + worker):   bash scripts/test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
.venv/bin/python -m pytest -q "$@"
