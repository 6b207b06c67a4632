#!/usr/bin/env bash
# Set up, then run the main job against a local Prefect server (started and stopped here):
#   bash scripts/pipeline.sh [profile]      (default: tiny)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
with_local_server .venv/bin/python -m flows.full_pipeline --profile "${1:-tiny}"
