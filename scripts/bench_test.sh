#!/usr/bin/env bash
# Read a finished run's test set against a local Prefect server (started and stopped here):
#   bash scripts/bench_test.sh PROFILE [--ledger PATH]     (= python -m ragrasp.bench.test --profile PROFILE)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
started=0
if ! curl -sf "http://127.0.0.1:$PREFECT_PORT/api/health" >/dev/null 2>&1; then
  bash scripts/prefect_local.sh server; started=1
fi
trap '[ "$started" = 1 ] && bash scripts/prefect_local.sh down >/dev/null' EXIT
export PREFECT_API_URL="http://127.0.0.1:$PREFECT_PORT/api"
"$VENV/bin/python" -m ragrasp.bench.test --profile "$1" "${@:2}"
