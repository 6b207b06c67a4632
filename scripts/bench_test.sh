#!/usr/bin/env bash
# Read a finished run's test set against a local Prefect server (started and stopped here):
#   bash scripts/bench_test.sh PROFILE [--ledger PATH]     (= python -m ragrasp.testset.read --profile PROFILE)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
with_local_server "$VENV/bin/python" -m ragrasp.testset.read --profile "$1" "${@:2}"
