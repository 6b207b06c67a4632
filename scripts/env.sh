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

# Run a command against the local Prefect server on $PREFECT_PORT: started here (and stopped when the
# calling script exits) unless one already answers.
with_local_server() {
  if ! curl -sf "http://127.0.0.1:$PREFECT_PORT/api/health" >/dev/null 2>&1; then
    bash "$ROOT/scripts/prefect_local.sh" server
    trap 'bash "$ROOT/scripts/prefect_local.sh" down >/dev/null' EXIT
  fi
  PREFECT_API_URL="http://127.0.0.1:$PREFECT_PORT/api" "$@"
}
