#!/usr/bin/env bash
# The learned stages on a GPU against the CPU (issue #34): trains a tiny nflow + diffusion on both, compares
# losses, samples and the exact inverse within stated tolerances (python -m ragrasp.bench.device_check).
# Without CUDA (CI, a CPU machine) a dry run: says what it would check, exits 0.
#   bash scripts/device_check.sh [--iters N] [--loss-tol X] [--pose-tol X] [--dry-run]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
"$VENV/bin/python" -m ragrasp.bench.device_check "$@"
