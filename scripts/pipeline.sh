#!/usr/bin/env bash
# Set up, then run the main job against a local Prefect server (started and stopped here):
#   bash scripts/pipeline.sh [profile]      (default: tiny)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
started=0
if ! curl -sf "http://127.0.0.1:$PREFECT_PORT/api/health" >/dev/null 2>&1; then
  bash scripts/prefect_local.sh server; started=1
fi
trap '[ "$started" = 1 ] && bash scripts/prefect_local.sh down >/dev/null' EXIT
export PREFECT_API_URL="http://127.0.0.1:$PREFECT_PORT/api"
.venv/bin/python -m flows.full_pipeline --profile "${1:-tiny}"
