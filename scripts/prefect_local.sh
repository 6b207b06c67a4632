#!/usr/bin/env bash
# Local Prefect orchestration, idempotent, all processes tracked by PID files under logs/.
#   scripts/prefect_local.sh up        server (127.0.0.1, SQLite in $PREFECT_HOME) + pool + deployments + worker
#   scripts/prefect_local.sh server    start only the server (no-op if healthy)
#   scripts/prefect_local.sh deploy    create pool 'local-2' (limit 2) if missing, deploy prefect.yaml
#   scripts/prefect_local.sh worker    start a worker on 'local-2' with --limit 2
#   scripts/prefect_local.sh run NAME [prefect deployment run args...]   e.g. run evaluate/evaluate -p grasps=...
#   scripts/prefect_local.sh status | down
# Deployments need the full '<flow>/<deployment>' name: evaluate/evaluate, full-pipeline/full-pipeline.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$ROOT"
API="http://127.0.0.1:$PREFECT_PORT/api"
POOL=local-2

healthy() { curl -sf "$API/health" >/dev/null 2>&1; }
alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

server() {
  if healthy; then echo "server: already up at $API"; return; fi
  # The UI reads its API address from PREFECT_UI_API_URL (default: port 4200, whatever --port says),
  # so pass it, and the matching server host/port settings, for a UI that works on any port.
  PREFECT_UI_API_URL="$API" PREFECT_UI_URL="http://127.0.0.1:$PREFECT_PORT" \
  PREFECT_SERVER_API_HOST=127.0.0.1 PREFECT_SERVER_API_PORT="$PREFECT_PORT" \
  nohup "$PREFECT" server start --host 127.0.0.1 --port "$PREFECT_PORT" --analytics-off \
    > "$LOGS/prefect-server.log" 2>&1 &
  echo $! > "$LOGS/prefect-server.pid"
  for _ in $(seq 1 720); do healthy && { echo "server: up at $API (pid $(cat "$LOGS/prefect-server.pid"))"; return; }; sleep 0.25; done
  echo "server: did not become healthy in 180 s; see $LOGS/prefect-server.log" >&2; tail -20 "$LOGS/prefect-server.log" >&2; exit 1
}

deploy() {
  export PREFECT_API_URL="$API"
  "$PREFECT" work-pool inspect "$POOL" >/dev/null 2>&1 || "$PREFECT" work-pool create "$POOL" --type process >/dev/null
  "$PREFECT" work-pool set-concurrency-limit "$POOL" 2 >/dev/null
  "$PREFECT" --no-prompt deploy --all >/dev/null
  echo "deploy: pool $POOL (limit 2); deployments: $("$PREFECT" deployment ls 2>/dev/null | grep -oE '[a-z0-9-]+/[a-z0-9-]+' | sort -u | tr '\n' ' ')"
}

worker() {
  export PREFECT_API_URL="$API"
  if alive "$LOGS/prefect-worker.pid"; then echo "worker: already running (pid $(cat "$LOGS/prefect-worker.pid"))"; return; fi
  # set -m: job control, so the worker does not inherit an ignored SIGINT and stops on one SIGTERM
  set -m
  nohup "$PREFECT" worker start --pool "$POOL" --limit 2 > "$LOGS/prefect-worker.log" 2>&1 &
  echo $! > "$LOGS/prefect-worker.pid"
  set +m
  echo "worker: started (pid $(cat "$LOGS/prefect-worker.pid"))"
}

stop_pid() {
  local f="$LOGS/$1.pid"
  if alive "$f"; then
    kill -TERM "$(cat "$f")" 2>/dev/null || true
    for _ in $(seq 1 40); do alive "$f" || break; sleep 0.25; done
    alive "$f" && kill -KILL "$(cat "$f")" 2>/dev/null || true
    echo "$1: stopped"
  fi
  rm -f "$f"
}

case "${1:-}" in
  server) server ;;
  deploy) deploy ;;
  worker) worker ;;
  up) server; deploy; worker ;;
  run) shift; export PREFECT_API_URL="$API"; "$PREFECT" deployment run "$@" ;;
  status) healthy && echo "server: up at $API" || echo "server: down"
          alive "$LOGS/prefect-worker.pid" && echo "worker: running" || echo "worker: not running" ;;
  down) stop_pid prefect-worker; stop_pid prefect-server ;;
  *) sed -n '2,10p' "$0"; exit 2 ;;
esac
