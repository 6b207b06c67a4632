# Sourced by the scripts: project-local Prefect home, telemetry off, headless GL.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export PREFECT_HOME="${PREFECT_HOME:-$ROOT/.prefect-home}"
export DO_NOT_TRACK=1
export PREFECT_SERVER_ANALYTICS_ENABLED=false
export PREFECT_WORKER_QUERY_SECONDS="${PREFECT_WORKER_QUERY_SECONDS:-2}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export PREFECT_PORT="${PREFECT_PORT:-4200}"
VENV="${RAGRASP_VENV:-$ROOT/.venv}"  # another venv (a worktree sharing one): RAGRASP_VENV
PREFECT="$VENV/bin/prefect"
LOGS="${RAGRASP_LOGS:-$ROOT/logs}"
mkdir -p "$LOGS" "$PREFECT_HOME"
